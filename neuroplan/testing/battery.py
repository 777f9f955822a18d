"""The conformance battery's checks (SPEC §10): plain functions any plugin's tests call.

Every check raises :class:`BatteryFailure` (an ``AssertionError``) whose message is one line
naming the plugin, the contract and what was measured, e.g. ``solver 'mysolver' under-reports
its violation on problem 'infeasible': it reports 0, the problem recomputes 0.42 at its
point``. The cases are tiny (terrain ``quick``, the plugin's settings plus whatever overrides
the caller gives), so that a battery runs in seconds.

Solvers (``factory(problem, resolved) -> solver``, :class:`~neuroplan.api.HorizonSolver`),
on the problems of :func:`horizon_cases` (the first navigation problem from the start at
rest, the second step's problem from the moving state with two warm starts, and three
degenerate ones: cells out of reach so nothing is feasible, a start at rest facing a wall
at the inflation's distance, NaN in the step's state):

* :func:`check_solver_deterministic`: two fresh solvers given the same problems, warm
  starts and generator seed return the same results, bit for bit;
* :func:`check_solver_honest`: the reported objective and violation are what the problem
  recomputes at the returned point, the point is in the box, ``feasible`` agrees with
  ``cno.feas_tol``;
* :func:`check_solver_budget`: a solve given a small budget returns within
  :data:`BUDGET_MULTIPLE` x budget + :data:`BUDGET_SLACK_S` (judged as :func:`over_budget`
  judges it: by the work done, which a loaded machine does not stretch);
* :func:`check_solver_degenerate`: on the degenerate problems Procedure 1's guarded solve
  returns (an exception other than a numerical fault would crash the run) and NaN is never
  called feasible.

Planners (a registered planner name, or a solver name: Procedure 1 with it), run in closed
loop through neuroplan's runner and plant on a tiny case (:func:`planner_run`):

* :func:`check_planner_deterministic`: two runs of the same case and seed write the same
  trajectory.csv bytes;
* :func:`check_planner_safe`: ``neuroplan verify``'s checks pass on its run folder;
* :func:`check_planner_budget`: every step's ``plan`` returns within the multiple of the
  step's budget (its solver's ``budget_s``, else Tc), judged the same way;
* :func:`check_planner_degenerate`: from a start at rest facing a wall the case completes,
  verified, or crashes cleanly (an ordinary exception, ``traceback.txt`` in its folder);
* :func:`check_planner_nan`: a NaN measurement gives finite inputs, or an ordinary exception.

Vehicles (a :class:`~neuroplan.api.Vehicle` instance):

* :func:`check_vehicle_bounds`: bounds, footprint and horizon make sense;
* :func:`check_vehicle_rk4`: its RK4 rollout matches its continuous dynamics (scipy's
  ``solve_ivp``, DOP853 at 1e-11) within :data:`RK4_TOL` of each state's scale, and its
  numpy, CasADi and float evaluations of ``rhs`` agree;
* :func:`check_vehicle_inverse`: ``inverse_dynamics`` inverts the dynamics on the tracked
  velocities;
* :func:`check_vehicle_auxiliary`: the auxiliary control's inputs keep their bounds, its
  states are the rollout of its inputs, it ends at rest.

Randomness comes only from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import copy
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import (
    Experiment,
    case_seed,
    load_terrain,
    load_vehicle,
    resolve_case,
    run_id,
    terrain_from_dict,
    terrain_from_resolved,
    vehicle_from_resolved,
)
from ..config.registry import planner as registered_planner
from ..planners import make_planner
from ..planners.acceptance import navigation_context, problem_vectors
from ..planners.procedure import guarded_solve, shared_problem
from ..problems import HorizonProblem, ProblemData
from ..results import compute_metrics, write_run_folder
from ..sim import Planner, run_closed_loop
from ..solvers.base import SolveResult
from ..vehicles import Vehicle, make_vehicle
from ..world.gridpath import plan_route

#: a budgeted call returns within BUDGET_MULTIPLE x budget + BUDGET_SLACK_S (one iteration, the
#: final evaluation of candidates), judged by :func:`over_budget`
BUDGET_MULTIPLE = 2.0
BUDGET_SLACK_S = 0.5
#: a call whose wall time alone passes WAIT_MULTIPLE x the limit is over budget whatever its CPU
#: time (it sleeps or waits on something else past its budget); below that, waiting is taken for
#: a loaded machine's run queue (see :func:`over_budget`)
WAIT_MULTIPLE = 10.0
#: the small budget of :func:`check_solver_budget` (s)
SMALL_BUDGET_S = 0.1
#: RK4 at the vehicle's h against the continuous dynamics, per step, relative to the state scale
#: (measured: 1.8e-6 for the UWV at its wheel-speed bound); and RK4's order: two half steps
#: miss by at least RK4_ORDER_FACTOR times less than one step (2^5 = 32 for a fifth-order local error)
RK4_TOL = 1e-4
RK4_ORDER_FACTOR = 8.0
#: the reported objective and violation against the recomputed ones: absolute + relative
REPORT_ATOL, REPORT_RTOL = 1e-9, 1e-6
#: exceptions Procedure 1's guarded solve turns into a failed solve (the backup carries on)
NUMERICAL_FAULTS = (ArithmeticError, np.linalg.LinAlgError, RuntimeError, ValueError)
#: cheap settings of the built-ins for the tiny cases
TINY_OVERRIDES = {"cno.particles": 4, "cno.max_iterations": 2}


class BatteryFailure(AssertionError):
    """A plugin broke a contract of the battery (the message says which, and by how much)."""


def _fail(msg: str) -> None:
    raise BatteryFailure(msg)


# ============================================================================ cases
def tiny_case(planner: str, vehicle: str = "uwv", terrain: str = "quick", overrides: dict | None = None,
              start: int = 0, seed: int = 0, Tp: float | None = 6.0) -> dict:
    """The resolved run config of one small case (terrain ``quick`` and Tp 6 s by default),
    with :data:`TINY_OVERRIDES` and ``overrides`` applied (checked like an experiment's)."""
    t = terrain if not isinstance(terrain, str) else load_terrain(terrain)
    v = load_vehicle(vehicle)
    ov = {**TINY_OVERRIDES, **({"horizon.Tp": float(Tp)} if Tp is not None else {}), **(overrides or {})}
    exp = Experiment("battery", (t,), (t.name,), (v,), (planner,), (start,), (seed,), Path(tempfile.gettempdir()),
                     ov, "<battery>")
    return resolve_case(exp, t, v, planner, start, seed)


def wall_terrain(e: float = 0.25, inflation: float = 0.25):
    """A room whose start is at rest facing the west wall at distance ``e`` (the smallest the
    route allows: the vehicle's inflation e, see :func:`wall_case`), the goal behind it."""
    return terrain_from_dict({"name": "battery_wall", "box": [0.0, 4.0, 0.0, 3.0], "inflation": float(inflation),
                              "obstacles": [{"rect": [1.8, 2.2, 1.9, 3.0]}],
                              "starts": [[float(e) + 1e-3, 1.0, math.pi]], "goal": [3.0, 1.2, 0.0]},
                             "<battery wall terrain>")


def wall_case(resolved: dict) -> dict:
    """The case of ``resolved`` (the same vehicle, planner and settings) on :func:`wall_terrain`,
    its start 1 mm farther from the wall than the vehicle's inflation e (footprint, clearance)."""
    from ..world.gridpath import prepare_grid
    wall = copy.deepcopy(resolved)
    V = make_vehicle(vehicle_from_resolved(resolved))
    grid, _, _ = prepare_grid(wall_terrain(), V, resolved["geometry"])
    t = wall_terrain(grid.e)
    wall["terrain"] = t.to_dict()
    wall["run"]["terrain"], wall["run"]["start"] = t.name, 0
    return wall


@dataclass
class HorizonCase:
    """One horizon problem as Procedure 1 poses it: the problem, its parameters, warm starts."""

    name: str
    problem: HorizonProblem
    pvec: np.ndarray
    warm: list
    resolved: dict
    degenerate: bool = False
    feas_tol: float = field(default=1e-6)

    def warm_copy(self) -> list:
        return [np.array(w, float, copy=True) for w in self.warm]


def _first_problems(resolved: dict):
    V = make_vehicle(vehicle_from_resolved(resolved))
    terrain = terrain_from_resolved(resolved)
    route = plan_route(terrain, V, resolved["geometry"], int(resolved["run"]["start"]))
    max_facets = max(8, max(c.n_facets for c in route.cells))
    prob = shared_problem(resolved, V, "navigate", max_facets)
    pcfg, prc, beta = resolved["problem"], resolved["procedure"], float(resolved["geometry"]["beta"])
    tol_m = float(resolved["cno"]["feas_tol"]) * float(pcfg["obstacle_scale"])
    z = V.rest_state(*route.start)
    bk_tau = np.zeros((V.K - V.n_exec, V.m))
    ctx = navigation_context(V, route, 0, bk_tau, V.rollout(z, bk_tau), pcfg, prc, beta, tol_m)
    _, pvec, x_bk = problem_vectors(prob, z, ctx, np.zeros(V.m))
    return V, route, prob, ctx, z, pvec, x_bk


def horizon_cases(resolved: dict, wall: dict | None = None) -> dict[str, HorizonCase]:
    """The battery's horizon problems for the vehicle and settings of ``resolved`` (see the
    module docstring): start, moving, infeasible, wall (from ``wall``, a resolved config of
    :func:`wall_case`; default: built for the same vehicle and overrides), nan."""
    feas_tol = float(resolved["cno"]["feas_tol"])
    V, route, prob, ctx, z, pvec, x_bk = _first_problems(resolved)
    out = {"start": HorizonCase("start", prob, pvec, [x_bk], resolved, feas_tol=feas_tol)}
    # the second step: from the state the extended backup reaches after Tc, its rest as the
    # backup, warm starts the new extended backup and the first one shifted (as Procedure 1)
    ne = V.n_exec
    z1, bk_tau1, bk_z1 = ctx.ext_z[ne], ctx.ext_tau[ne:], ctx.ext_z[ne:]
    pcfg, prc, beta = resolved["problem"], resolved["procedure"], float(resolved["geometry"]["beta"])
    ctx1 = navigation_context(V, route, 0, bk_tau1, bk_z1, pcfg, prc, beta,
                              feas_tol * float(pcfg["obstacle_scale"]))
    x_last = ctx.ext_tau[ne - 1] / V.tau_max
    _, pvec1, x_bk1 = problem_vectors(prob, z1, ctx1, x_last)
    shifted = np.concatenate([x_bk[ne * V.m:], np.zeros(ne * V.m)])
    out["moving"] = HorizonCase("moving", prob, pvec1, [x_bk1, shifted], resolved, feas_tol=feas_tol)
    # nothing feasible: one small cell 10 m away, which no position of the horizon can reach
    far = np.asarray(route.start[:2], float) + 10.0
    A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    b = np.array([far[0] + 0.05, -(far[0] - 0.05), far[1] + 0.05, -(far[1] - 0.05)])
    p_inf = prob.pack(ProblemData(z, ctx.target, [A], [b], 1, 1.0, x_prev=np.zeros(V.m)))
    out["infeasible"] = HorizonCase("infeasible", prob, p_inf, [x_bk], resolved, True, feas_tol)
    # a start at rest facing a wall at the inflation's distance
    wall = wall_case(resolved) if wall is None else wall
    _, _, prob_w, _, _, pvec_w, x_bk_w = _first_problems(wall)
    out["wall"] = HorizonCase("wall", prob_w, pvec_w, [x_bk_w], wall, True, feas_tol)
    # NaN from the model: the step's state is NaN, so is every row
    p_nan = np.array(pvec, float, copy=True)
    p_nan[:V.nx] = np.nan
    out["nan"] = HorizonCase("nan", prob, p_nan, [x_bk], resolved, True, feas_tol)
    return out


# ============================================================================ solvers
def _label(kind: str, name) -> str:
    return f"{kind} {name!r}"


def _clocks() -> tuple[float, float]:
    """(wall time, CPU time) now: the CPU time of every thread of this process and of its
    children that have ended (a solver that hands its work to a subprocess is counted too)."""
    t = os.times()
    return time.perf_counter(), time.process_time() + t.children_user + t.children_system


@dataclass(frozen=True)
class Took:
    """What a budgeted call took: wall time and CPU time (s), as :func:`_clocks` counts them."""
    wall: float
    cpu: float


def _since(start: tuple[float, float]) -> Took:
    wall, cpu = _clocks()
    return Took(wall - start[0], cpu - start[1])


def over_budget(took: Took, limit: float) -> bool:
    """Whether a call that took ``took`` ran past ``limit`` seconds, judged so that a loaded
    machine cannot fail a call that keeps its budget, and a call that ignores it still fails.

    Wall time alone cannot tell: on a machine shared with other work a call waits for a CPU,
    and its wall time stretches by the length of the run queue (on 2 cores running a test
    suite, a background sweep and other jobs, DSP's steps took 0.03-0.16 s of CPU time and twice
    that of wall time, and in a full suite on a fresh clone one passed its limit). The CPU time of the call is its work, which the queue does not stretch: a call is
    over budget when its CPU time passes the limit, and its wall time too (a call that spreads
    its work over threads may spend more CPU time than wall time within its budget). A call
    that ignores its budget by sleeping or waiting on something the CPU time does not see is
    over budget when its wall time alone passes WAIT_MULTIPLE x the limit, which no run queue
    of a working machine reaches."""
    return (took.wall > limit and took.cpu > limit) or took.wall > WAIT_MULTIPLE * limit


def _took_text(took: Took) -> str:
    return f"{took.wall:.3f} s of wall time and {took.cpu:.3f} s of CPU time"


def _limit_text(budget_s: float, limit: float) -> str:
    return (f"limit {BUDGET_MULTIPLE:g} x budget + {BUDGET_SLACK_S:g} s = {limit:g} s of CPU and wall time, "
            f"or {WAIT_MULTIPLE * limit:g} s of wall time")


def _solve(factory, case: HorizonCase, seed: int, budget_s: float | None, solver=None,
           resolved: dict | None = None) -> tuple[SolveResult, Took, object]:
    solver = solver if solver is not None else factory(case.problem, resolved or case.resolved)
    if budget_s is None:
        budget_s = float(getattr(solver, "budget_s", case.problem.vehicle.Tc))
    start = _clocks()
    res = solver.solve(np.array(case.pvec, float, copy=True), case.warm_copy(), np.random.default_rng(seed),
                       budget_s, False)
    return res, _since(start), solver


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def check_solver_deterministic(factory, cases: dict[str, HorizonCase], name: str = "solver", seed: int = 7) -> None:
    """Two fresh solvers, each solving the start then the moving problem with a generator of
    the same seed, return the same results bit for bit (point, objective, violation,
    feasibility, iteration and evaluation counts)."""
    order = [c for c in ("start", "moving") if c in cases]
    runs = []
    for _ in range(2):
        solver, out = None, []
        for c in order:
            res, _, solver = _solve(factory, cases[c], seed, None, solver if solver is not None and
                                    cases[c].problem is cases[order[0]].problem else None)
            out.append(res)
        runs.append(out)
    for c, r1, r2 in zip(order, *runs, strict=True):
        diffs = []
        if not _same(r1.x, r2.x):
            dx = (float(np.nanmax(np.abs(np.asarray(r1.x, float) - np.asarray(r2.x, float))))
                  if r1.x is not None and r2.x is not None and np.shape(r1.x) == np.shape(r2.x) else float("nan"))
            diffs.append(f"points (max |dx| = {dx:.3g})")
        for fld in ("f", "violation", "feasible", "iterations", "evaluations"):
            a, b = getattr(r1, fld), getattr(r2, fld)
            if not (a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))):
                diffs.append(f"{fld} ({a!r} vs {b!r})")
        if diffs:
            _fail(f"{_label('solver', name)} is not deterministic: two solves of problem {c!r} with the same "
                  f"warm starts and seed {seed} returned different " + ", ".join(diffs))


def _check_report(res: SolveResult, case: HorizonCase, name: str) -> None:
    where = f"{_label('solver', name)} on problem {case.name!r}"
    if not isinstance(res, SolveResult):
        _fail(f"{where} returned {type(res).__name__}, not a SolveResult")
    if res.x is None or not np.all(np.isfinite(np.asarray(res.x, float))):
        if res.feasible:
            _fail(f"{where} reports feasible without a finite point")
        return
    x = np.asarray(res.x, float)
    P = case.problem
    if x.shape != (P.n,):
        _fail(f"{where} returned a point of shape {x.shape}, expected ({P.n},)")
    if np.any(np.abs(x) > 1.0 + 1e-12):
        _fail(f"{where} returned a point outside the box [-1, 1]^n (max |x| = {float(np.max(np.abs(x))):.6g})")
    with np.errstate(all="ignore"):
        f, g, h = P.fgh(x[None], np.asarray(case.pvec, float))
        viol = float(P.violation(g, h)[0])
    f = float(f[0])
    rv, rf = float(res.violation), float(res.f)
    if not math.isfinite(viol):  # NaN or inf at the point: only "not finite" is honest
        if math.isfinite(rv) or res.feasible:
            _fail(f"{where} under-reports its violation: it reports {rv:.6g}, the problem recomputes {viol:.6g} "
                  f"at its point")
        return
    if math.isnan(rv) or viol > rv + REPORT_ATOL + REPORT_RTOL * abs(viol):
        _fail(f"{where} under-reports its violation: it reports {rv:.6g}, the problem recomputes {viol:.6g} "
              f"at its point")
    if rv > viol + REPORT_ATOL + REPORT_RTOL * abs(viol):
        _fail(f"{where} over-reports its violation: it reports {rv:.6g}, the problem recomputes {viol:.6g}")
    if res.feasible and not viol <= case.feas_tol * (1 + 1e-9):
        _fail(f"{where} calls its point feasible, but its violation is {viol:.6g} > cno.feas_tol = {case.feas_tol:g}")
    if not res.feasible and viol <= case.feas_tol and math.isfinite(f):
        _fail(f"{where} calls its point infeasible, but its violation is {viol:.6g} <= cno.feas_tol = {case.feas_tol:g}")
    if math.isfinite(f) and not abs(rf - f) <= REPORT_ATOL + REPORT_RTOL * abs(f):
        _fail(f"{where} reports objective {rf:.10g}, the problem recomputes {f:.10g} at its point")


def check_solver_honest(factory, cases: dict[str, HorizonCase], name: str = "solver", seed: int = 7) -> None:
    """On every problem (degenerate ones too) the reported violation and objective are what the
    problem recomputes at the returned point, the point is in the box, and ``feasible`` says
    whether the violation is within ``cno.feas_tol``."""
    for case in cases.values():
        with np.errstate(all="ignore"):
            res = guarded_solve(factory(case.problem, case.resolved), np.array(case.pvec, float, copy=True),
                                case.warm_copy(), np.random.default_rng(seed),
                                float(case.problem.vehicle.Tc), False)
        _check_report(res, case, name)


def check_solver_budget(factory, cases: dict[str, HorizonCase], name: str = "solver", budget_s: float = SMALL_BUDGET_S,
                        settings: dict | None = None, seed: int = 7) -> None:
    """A solve given ``budget_s`` (the start and the infeasible problem, where a solver works
    longest) returns within ``BUDGET_MULTIPLE * budget_s + BUDGET_SLACK_S``, as
    :func:`over_budget` judges it (by its CPU time, and by its wall time only grossly). ``settings``:
    dotted keys of the resolved config set to ``budget_s`` first (where the solver's own
    settings hold its budget, e.g. ``{"ipopt.budget_s"}``); the solve is passed ``budget_s``."""
    limit = BUDGET_MULTIPLE * budget_s + BUDGET_SLACK_S
    for c in ("start", "infeasible"):
        if c not in cases:
            continue
        resolved = copy.deepcopy(cases[c].resolved)
        for key in settings or ():
            section, _, k = key.partition(".")
            resolved[section][k] = type(resolved[section][k])(budget_s)
        with np.errstate(all="ignore"):
            try:
                _, took, _ = _solve(factory, cases[c], seed, budget_s, resolved=resolved)
            except NUMERICAL_FAULTS:
                continue  # a failed solve; check_solver_degenerate judges what raises
        if over_budget(took, limit):
            _fail(f"{_label('solver', name)} ignores its wall-clock budget: a solve of problem {c!r} given "
                  f"{budget_s:g} s took {_took_text(took)} ({_limit_text(budget_s, limit)})")


def check_solver_degenerate(factory, cases: dict[str, HorizonCase], name: str = "solver", seed: int = 7) -> None:
    """On the degenerate problems (nothing feasible, a start against a wall, NaN in the state)
    the solve returns or fails with a numerical fault (Procedure 1 then executes the backup);
    any other exception would crash the run. Nothing is called feasible on the infeasible or
    the NaN problem."""
    for case in cases.values():
        if not case.degenerate:
            continue
        try:
            with np.errstate(all="ignore"):
                res = guarded_solve(factory(case.problem, case.resolved), np.array(case.pvec, float, copy=True),
                                    case.warm_copy(), np.random.default_rng(seed), float(case.problem.vehicle.Tc), False)
        except Exception as exc:
            _fail(f"{_label('solver', name)} crashes the run on degenerate problem {case.name!r}: "
                  f"{type(exc).__name__}: {exc} (return feasible=False, or raise a numerical fault)")
        if case.name in ("infeasible", "nan") and res.feasible:
            _fail(f"{_label('solver', name)} calls a point of problem {case.name!r} feasible (nothing is)")


# ============================================================================ planners
class _Timed(Planner):
    """A planner with every ``plan`` call timed, wall and CPU time (the runner sees the planner
    itself)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = getattr(inner, "name", "planner")
        self.times: list[Took] = []

    def reset(self, world):
        self.inner.reset(world)

    def observe(self, t, z):
        self.inner.observe(t, z)

    def switch_ready(self, i, z):
        return self.inner.switch_ready(i, z)

    def terminal_ready(self, i, z):
        return self.inner.terminal_ready(i, z)

    def plan(self, obs):
        start = _clocks()
        try:
            return self.inner.plan(obs)
        finally:
            self.times.append(_since(start))

    def executed(self, n):
        self.inner.executed(n)

    @property
    def neurons(self):
        return getattr(self.inner, "neurons", {})

    @property
    def extra(self):
        return getattr(self.inner, "extra", {})

    @property
    def budget(self) -> float | None:
        return getattr(self.inner, "budget", None)


@dataclass
class PlannerRun:
    run_dir: Path
    metrics: dict
    step_times: list  # of Took, one per plan call
    budget_s: float


def planner_run(resolved: dict, folder: str | Path) -> PlannerRun:
    """Run the case's planner in closed loop (neuroplan's runner and plant, the case's seeded
    generator, as ``neuroplan run`` does) and write its run folder under ``folder``."""
    planner = _Timed(make_planner(resolved))
    rng = np.random.default_rng(case_seed(resolved))
    t0 = time.perf_counter()
    out = run_closed_loop(resolved, planner, rng)
    metrics = compute_metrics(resolved, out.trajectory, out.steps, time.perf_counter() - t0, plant=out.plant or None)
    rid = run_id(resolved)
    metrics["run_id"] = rid
    run_dir = write_run_folder(Path(folder) / rid, resolved, out.trajectory, out.steps, out.neurons, metrics,
                               plans=out.plans or None, plant=out.plant or None)
    budget = planner.budget if planner.budget is not None else float(resolved["horizon"]["Tc"])
    return PlannerRun(Path(run_dir), metrics, planner.times, float(budget))


def check_planner_deterministic(resolved: dict, folder: str | Path, name: str | None = None) -> PlannerRun:
    """Two runs of the same case and seed write the same trajectory.csv, byte for byte.
    Returns the first run."""
    name = name or resolved["run"]["planner"]
    a = planner_run(resolved, Path(folder) / "first")
    b = planner_run(resolved, Path(folder) / "second")
    ta, tb = (a.run_dir / "trajectory.csv").read_bytes(), (b.run_dir / "trajectory.csv").read_bytes()
    if ta != tb:
        la, lb = ta.decode().splitlines(), tb.decode().splitlines()
        row = next((i for i, (x, y) in enumerate(zip(la, lb, strict=False)) if x != y), min(len(la), len(lb)))
        _fail(f"{_label('planner', name)} is not deterministic: two runs of case {run_id(resolved)} with the same "
              f"seed wrote different trajectory.csv (first difference at line {row + 1} of {len(la)} / {len(lb)})")
    return a


def check_planner_safe(run: PlannerRun, name: str) -> None:
    """``neuroplan verify``'s checks pass on the run folder (dynamics, collisions, bounds unless
    the planner declares them reported, honesty of metrics.json)."""
    from ..verify import verify_run
    v = verify_run(run.run_dir)
    if not v.ok:
        _fail(f"{_label('planner', name)}: neuroplan verify finds {v.verdict} on {run.run_dir.name}"
              + (f" ({'; '.join(v.messages)})" if v.messages else ""))


def check_planner_budget(run: PlannerRun, name: str) -> None:
    """Every step's ``plan`` returned within ``BUDGET_MULTIPLE`` x the step's budget (its
    solver's ``budget_s`` for Procedure 1, else Tc) + ``BUDGET_SLACK_S``, as :func:`over_budget`
    judges it (by its CPU time, and by its wall time only grossly)."""
    if not run.step_times:
        _fail(f"{_label('planner', name)} planned no step")
    limit = BUDGET_MULTIPLE * run.budget_s + BUDGET_SLACK_S
    over = [k for k, took in enumerate(run.step_times) if over_budget(took, limit)]
    if over:
        worst = max(over, key=lambda k: run.step_times[k].cpu)
        _fail(f"{_label('planner', name)} ignores its wall-clock budget: step {worst} took "
              f"{_took_text(run.step_times[worst])}, its budget is {run.budget_s:g} s ({_limit_text(run.budget_s, limit)}; "
              f"{len(over)} of {len(run.step_times)} steps over)")


def check_planner_degenerate(resolved: dict, folder: str | Path, name: str | None = None) -> str:
    """The case of ``resolved`` (e.g. :func:`wall_case`) run as ``neuroplan run`` runs a case:
    it completes and passes ``neuroplan verify``, or it crashes cleanly (an ordinary
    exception, its traceback saved in the case's folder, the other cases unaffected).
    Returns "completed" or "crashed"."""
    from ..experiments.driver import TRACEBACK_FILE, run_case
    name = name or resolved["run"]["planner"]
    try:
        run_case(resolved, str(folder))
    except Exception as exc:
        if not (Path(folder) / run_id(resolved) / TRACEBACK_FILE).is_file():
            _fail(f"{_label('planner', name)} crashed ({type(exc).__name__}) without its traceback saved")
        return "crashed"
    except BaseException as exc:  # SystemExit, KeyboardInterrupt: would stop every case
        _fail(f"{_label('planner', name)} stops the whole run on a degenerate case: {type(exc).__name__}")
    check_planner_safe(PlannerRun(Path(folder) / run_id(resolved), {}, [], 0.0), name)
    return "completed"


def check_planner_nan(resolved: dict, name: str | None = None, planner: Planner | None = None) -> str:
    """NaN from the model: a measurement whose x is NaN, at the start. The planner (``planner``,
    else the case's, reset with the case's world) returns finite inputs of the right shape
    (what the plant would execute), or raises an ordinary exception (the case then crashes
    cleanly, its traceback saved). Returns "returned" or "raised"."""
    from ..sim import Observation, World
    name = name or resolved["run"]["planner"]
    V = make_vehicle(vehicle_from_resolved(resolved))
    terrain = terrain_from_resolved(resolved)
    route = plan_route(terrain, V, resolved["geometry"], int(resolved["run"]["start"]))
    p = planner if planner is not None else make_planner(resolved)
    p.reset(World(resolved, terrain, V, route, np.random.default_rng(case_seed(resolved))))
    z = V.rest_state(*route.start)
    z[0] = np.nan
    try:
        with np.errstate(all="ignore"):
            p.observe(0.0, z)
            p.switch_ready(0, z)
            p.terminal_ready(0, z)
            step = p.plan(Observation(0.0, z, 0, "navigation"))
    except Exception:
        return "raised"
    except BaseException as exc:  # SystemExit, KeyboardInterrupt: would stop every case
        _fail(f"{_label('planner', name)} stops the whole run on a NaN measurement: {type(exc).__name__}")
    tau = np.asarray(step.tau, float)
    if tau.ndim != 2 or tau.shape[0] < V.n_exec or tau.shape[1] != V.m:
        _fail(f"{_label('planner', name)} returns inputs of shape {tau.shape} for a NaN measurement")
    if not np.all(np.isfinite(tau[:V.n_exec])):
        _fail(f"{_label('planner', name)} returns non-finite inputs for a NaN measurement (the plant would "
              f"execute them): return finite ones (e.g. from its own prediction) or raise")
    return "returned"


def planner_uses_solver(name: str) -> bool:
    """Whether the planner name runs Procedure 1 (a horizon-problem solver)."""
    return registered_planner(name).solver is not None


# ============================================================================ vehicles
def _vname(V: Vehicle) -> str:
    return _label("vehicle", getattr(V, "model", "") or V.name)


def _state_scale(V: Vehicle) -> np.ndarray:
    return np.concatenate([[1.0, 1.0, 1.0], np.where(V.nu_scale > 0, V.nu_scale, 1.0)])


def _samples(V: Vehicle, rng: np.random.Generator, n: int):
    z = np.zeros((n, V.nx))
    z[:, :2] = rng.uniform(-5, 5, (n, 2))
    z[:, 2] = rng.uniform(-math.pi, math.pi, n)
    z[:, 3:] = rng.uniform(V.nu_min, V.nu_max, (n, V.nv))
    tau = rng.uniform(-V.tau_max, V.tau_max, (n, V.m))
    return z, tau


def check_vehicle_bounds(V: Vehicle) -> None:
    """Names, bounds, footprint and horizon that the rest of neuroplan can work with."""
    who = _vname(V)
    if len(V.state_names) < 4 or tuple(V.state_names[:3]) != ("x", "y", "psi"):
        _fail(f"{who}: state_names must start with x, y, psi and have a velocity, got {V.state_names}")
    if len(V.tracked) != V.m or any(not 0 <= j < V.nv for j in V.tracked):
        _fail(f"{who}: tracked must name one velocity per input, got {V.tracked} for {V.m} inputs")
    if not (np.all(V.tau_max > 0) and np.all(V.nu_min <= 0) and np.all(V.nu_max >= 0) and np.all(V.nu_scale > 0)):
        _fail(f"{who}: bounds must have tau_max > 0 and nu_min <= 0 <= nu_max (rest is feasible)")
    if not V.footprint > 0 or V.K < 1 or V.n_exec < 1 or V.n_exec > V.K:
        _fail(f"{who}: footprint must be > 0 and 1 <= Tc/h <= T/h")


def check_vehicle_rk4(V: Vehicle, seed: int = 0, n: int = 8, steps: int = 5) -> float:
    """``rollout`` (RK4 at h) against scipy's solve_ivp of ``f`` (DOP853, rtol 1e-11) from
    random states and piecewise-constant inputs within bounds: every step within
    :data:`RK4_TOL` of the state scale; and ``rhs`` on numpy, CasADi and floats agree to
    1e-12 (the problems differentiate the CasADi one). Returns the largest error."""
    import casadi as ca
    from scipy.integrate import solve_ivp

    who = _vname(V)
    rng = np.random.default_rng(seed)
    z0, _ = _samples(V, rng, n)
    taus = rng.uniform(-V.tau_max, V.tau_max, (n, steps, V.m))
    Z = V.rollout(z0, taus)
    scale = _state_scale(V)
    worst = 0.0
    for i in range(n):
        z = z0[i].copy()
        for k in range(steps):
            sol = solve_ivp(lambda _t, y, u=taus[i, k]: V.f(y, u), (0.0, V.h), z, method="DOP853", rtol=1e-11, atol=1e-13)
            if not sol.success:
                _fail(f"{who}: solve_ivp fails on its dynamics ({sol.message})")
            ref = sol.y[:, -1]
            rk = V.rk4_step(z, taus[i, k])
            err = float(np.max(np.abs(rk - ref) / scale))
            worst = max(worst, err)
            if not np.isfinite(err) or err > RK4_TOL:
                _fail(f"{who}: its RK4 step misses its continuous dynamics by {err:.3g} of the state scale "
                      f"(tolerance {RK4_TOL:g}) from state {np.round(z, 4).tolist()} under input {taus[i, k].tolist()}")
            half = V.rk4_step(V.rk4_step(z, taus[i, k], 0.5 * V.h), taus[i, k], 0.5 * V.h)
            err2 = float(np.max(np.abs(half - ref) / scale))
            if err > 1e-10 and not err2 * RK4_ORDER_FACTOR <= err:
                _fail(f"{who}: its rk4_step is not fourth order: halving the step cut the error from {err:.3g} "
                      f"to {err2:.3g} only (expected at least {RK4_ORDER_FACTOR:g} times less)")
            if not np.allclose(rk, Z[i, k + 1], rtol=0, atol=1e-12 * max(1.0, float(np.max(np.abs(rk))))):
                _fail(f"{who}: rollout disagrees with rk4_step at step {k}")
            z = Z[i, k + 1]
    zs, us = ca.SX.sym("z", V.nx), ca.SX.sym("u", V.m)
    fun = ca.Function("f", [zs, us], [ca.vertcat(*V.rhs([zs[j] for j in range(V.nx)], [us[j] for j in range(V.m)], ca))])
    zz, tt = _samples(V, rng, n)
    fn = V.f(zz, tt)
    for i in range(n):
        fc = np.asarray(fun(zz[i], tt[i])).ravel()
        fm = np.asarray(V.rhs([float(v) for v in zz[i]], [float(v) for v in tt[i]], math), float)
        tol = 1e-12 * max(1.0, float(np.max(np.abs(fn[i]))))
        if not (np.allclose(fc, fn[i], rtol=0, atol=tol) and np.allclose(fm, fn[i], rtol=0, atol=tol)):
            _fail(f"{who}: rhs gives different dynamics on numpy, CasADi and floats "
                  f"(max difference {float(max(np.max(np.abs(fc - fn[i])), np.max(np.abs(fm - fn[i])))):.3g})")
    return worst


def check_vehicle_inverse(V: Vehicle, seed: int = 0, n: int = 32) -> float:
    """``inverse_dynamics(nu, nu_dot)`` gives inputs under which ``f`` has the tracked
    velocities' rates ``nu_dot`` (to 1e-9 of their scale per second). Returns the largest error."""
    who = _vname(V)
    rng = np.random.default_rng(seed)
    z, _ = _samples(V, rng, n)
    nu_dot = rng.uniform(-1, 1, (n, V.nv)) * V.nu_scale
    tau = np.asarray(V.inverse_dynamics(z[:, 3:], nu_dot), float)
    if tau.shape != (n, V.m):
        _fail(f"{who}: inverse_dynamics returned shape {tau.shape}, expected ({n}, {V.m})")
    got = V.f(z, tau)[:, 3:]
    idx = list(V.tracked)
    err = np.abs(got[:, idx] - nu_dot[:, idx]) / V.nu_scale[idx]
    worst = float(np.max(err))
    if not np.isfinite(worst) or worst > 1e-9:
        i, j = np.unravel_index(int(np.argmax(err)), err.shape)
        _fail(f"{who}: inverse_dynamics does not invert its dynamics: asked {nu_dot[i, idx[j]]:.6g} for "
              f"{V.vel_names[idx[j]]}' at {np.round(z[i, 3:], 4).tolist()}, the dynamics give {got[i, idx[j]]:.6g}")
    return worst


def check_vehicle_auxiliary(V: Vehicle, distance_m: float = 1.0) -> None:
    """The auxiliary control from rest toward a point ``distance_m`` away at 60 degrees: its
    inputs keep their bounds, its states are ``rollout`` of its inputs, its velocities keep
    their bounds (to 1e-6 of the scale) and it ends at rest (SPEC §3's 1 %)."""
    who = _vname(V)
    z0 = V.rest_state(0.0, 0.0, 0.0)
    target = np.array([distance_m * math.cos(math.pi / 3), distance_m * math.sin(math.pi / 3)])
    taus, zs = V.auxiliary_control(z0, target, V.T)
    if taus.shape != (V.K, V.m) or zs.shape != (V.K + 1, V.nx):
        _fail(f"{who}: auxiliary_control returned shapes {taus.shape}, {zs.shape}, expected ({V.K}, {V.m}), ({V.K + 1}, {V.nx})")
    if np.any(np.abs(taus) > V.tau_max * (1 + 1e-12)):
        _fail(f"{who}: the auxiliary control exceeds the input bounds")
    if not np.allclose(zs, V.rollout(z0, taus), rtol=0, atol=1e-12):
        _fail(f"{who}: the auxiliary control's states are not the rollout of its inputs")
    nu = zs[:, 3:]
    if np.any(nu > V.nu_max + 1e-6 * V.nu_scale) or np.any(nu < V.nu_min - 1e-6 * V.nu_scale):
        _fail(f"{who}: the auxiliary control exceeds the velocity bounds")
    if not V.at_rest(zs[-1], 0.01):
        _fail(f"{who}: the auxiliary control does not end at rest (velocities {np.round(zs[-1, 3:], 6).tolist()})")
    if float(np.hypot(*(zs[-1, :2] - z0[:2]))) < 1e-3:
        _fail(f"{who}: the auxiliary control does not move toward its target in T = {V.T:g} s")
