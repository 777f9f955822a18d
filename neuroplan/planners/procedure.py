"""The receding-horizon Procedure 1 (SPEC §4.3), solver-agnostic.

Time runs along axis 0 of every trajectory array here (one row per sub-step h).

Per step, from the executed state z(t) and the backup (tau^, z^) on [t, t+dT], dT = T - Tc:

1. extend the backup on (t+dT, t+T] by the auxiliary control toward waypoint i if it is
   visible from p^(t+dT), else toward waypoint i-1 (recovery): a feasible candidate ending
   at rest;
2. solve problem (4) (navigation) or (5) (terminal) with warm starts {extended backup,
   shifted previous solution}; (5) in two stages, "reach" (target heading the bearing from
   the backup's rest point to p_d, while that point is farther than success_pos from p_d)
   and "align" (psi_d, once it is within procedure.align_within);
3. accept the plan iff it passes the dense feasibility check and (4f)/(4g) at its end (the
   end in a cell containing the anchor, the smooth progress V_s no worse than the extended
   backup's; see neuroplan/acceptance.py): since revision 2 these are constraints of the
   problem itself, so a feasible plan is accepted and a rejection means the solver failed;
   otherwise execute the extended backup (fallback);
4. execute Tc; the executed part of the chosen trajectory becomes history and its rest
   becomes the new backup; switch to the next waypoint when p(t) or the backup's end is in
   its disc and the backup is a feasible point of the next waypoint's (4d)/(4f)
   (acceptance.switch_ready);
5. in the terminal phase, once the backup comes to rest at the goal (its rest state passes the
   success test), execute it, held at rest past its end, without solving (5) again
   (``procedure.hold_at_goal``; steps.csv phase ``hold``).

The dense check here is the planner's own acceptance test (fine RK4 at ``dense_samples``
points per sub-step, footprint distance to the uninflated obstacles and box, every
velocity within its bound, the end at rest). ``neuroplan verify`` re-checks the executed
run independently of this code.
"""

from __future__ import annotations

import json
import os
import time
from collections import OrderedDict

import numpy as np
import shapely

from ..config import Terrain
from ..problems import HorizonProblem
from ..sim import Planner, PlanStep, run_closed_loop
from ..solvers.base import SolveResult
from ..vehicles import Vehicle
from ..world.geometry import cells_for_waypoint
from .acceptance import (
    acceptance_reason,
    navigation_context,
    problem_vectors,
    switch_ready,
    terminal_context,
    terminal_ready,
)
from .common import PHASE_HOLD, RunOutput, StepRecord, success

#: relative rounding allowance of the velocity bounds at the nodes (the verifier's BOUND_TOL)
NODE_BOUND_TOL = 1e-9


class SafetyChecker:
    """Dense feasibility of a planned trajectory (the Procedure's acceptance test)."""

    def __init__(self, vehicle: Vehicle, terrain: Terrain, samples: int, rest_tol: float, bound_tol: float = 0.0):
        self.V, self.samples = vehicle, int(samples)
        #: non-zero velocity bounds between the nodes hold to this fraction of each velocity's
        #: scale (the feasibility tolerance: problem (4) constrains the nodes, with the tolerance
        #: inside every non-zero bound, and between_samples - 1 samples inside every sub-step where
        #: a rate depends on the state, with a margin on the ASV's surge and yaw rate there);
        #: the nodes themselves, which are what gets executed, hold to rounding (NODE_BOUND_TOL,
        #: as the verifier)
        self.bound_tol = float(bound_tol)
        s = vehicle.nu_scale
        # between the nodes a zero bound is not sampled (problem (4) has no rows for it there):
        # under zero-order-hold inputs the ASV's surge dips below 0 by ~2e-5 m/s within a
        # sub-step of a turn in place (the m22 v r coupling), the auxiliary control's too
        self._dense_hi = np.where(vehicle.nu_max != 0.0, vehicle.nu_max + self.bound_tol * s, np.inf)
        self._dense_lo = np.where(vehicle.nu_min != 0.0, vehicle.nu_min - self.bound_tol * s, -np.inf)
        self._node_hi = vehicle.nu_max + NODE_BOUND_TOL * s
        self._node_lo = vehicle.nu_min - NODE_BOUND_TOL * s
        self.union = shapely.union_all([shapely.Polygon(o) for o in terrain.obstacles])
        shapely.prepare(self.union)
        self.box = terrain.box
        self.rest_tol = rest_tol

    def dense_positions(self, z0: np.ndarray, taus: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """Dense states of a plan: ``samples`` RK4 steps of h/samples through every sub-step,
        restarted at each of the plan's nodes ``states`` (K+1, nx) as the verifier does
        (so the samples between two nodes differ from the nodes by one sub-step's truncation
        error, not by the error accumulated over the horizon: integrated through from z0
        the fine and the coarse RK4 parted by ~1e-6 m/s in the ASV's surge after 6 s).
        Without ``states`` the nodes are the RK4 rollout of ``taus`` from z0. Returns
        (K*samples + 1, nx): node k, its samples, ..., node K."""
        V, S = self.V, self.samples
        taus = np.asarray(taus, float)
        zs = V.rollout(z0, taus) if states is None else np.asarray(states, float)
        K = taus.shape[0]
        hs = V.h / S
        zk = zs[:-1].copy()
        pts = np.empty((K, S, zs.shape[1]))
        for j in range(S):
            pts[:, j] = zk
            zk = V.rk4_step(zk, taus, hs)
        return np.vstack([pts.reshape(-1, zs.shape[1]), zs[-1:]])

    def check(self, z0: np.ndarray, taus: np.ndarray, states: np.ndarray, rest: bool = True) -> str:
        """'' if the plan is safe, else the reason it is not (``rest``: its end at rest too)."""
        V = self.V
        if not np.all(np.isfinite(states)) or not np.all(np.isfinite(taus)):
            return "non-finite plan"
        if np.any(np.abs(taus) > V.tau_max * (1 + 1e-12)):
            return "input bound"
        node = np.asarray(states)[1:, 3:]
        if np.any(node > self._node_hi) or np.any(node < self._node_lo):
            return "velocity bound"
        dense = self.dense_positions(z0, taus, states)
        nu = dense[:, 3:]
        if np.any(nu > self._dense_hi) or np.any(nu < self._dense_lo):
            return "velocity bound between nodes"
        xy = dense[:, :2]
        fp = V.footprint
        b = self.box
        if np.any(xy[:, 0] < b[0] + fp) or np.any(xy[:, 0] > b[1] - fp) or np.any(xy[:, 1] < b[2] + fp) or np.any(xy[:, 1] > b[3] - fp):
            return "box"
        if not self.union.is_empty:
            d = shapely.distance(shapely.points(xy), self.union)
            if np.any(d < fp):
                return "collision"
        return self.rest_reason(states[-1, 3:]) if rest else ""

    def rest_reason(self, end: np.ndarray) -> str:
        """'' if the velocities ``end`` at a plan's end are at rest ((4e): within rest_tol of
        their scale, SPEC's |v_K| <= 0.005 for the ASV's sway), else "not at rest"."""
        V = self.V
        for j in V.rest_equal:
            if abs(end[j]) > self.rest_tol * V.nu_scale[j]:
                return "not at rest"
        for j, tol in V.terminal_tol:
            if abs(end[j]) > tol:
                return "not at rest"
        return ""


def rest_tolerance(resolved: dict) -> float:
    """The rest test's tolerance on a plan's end (relative to each velocity's scale): what a
    point feasible to ``cno.feas_tol`` can leave of (4e) (SPEC §3: such a point must pass the
    acceptance test). An equality nu_K = 0 leaves feas_tol; a velocity at rest on its bound
    (the ASV's surge, 0 <= u_K / s <= ``problem.rest_band``) up to rest_band + feas_tol.
    Twice feas_tol at least, as before ``rest_band`` counted."""
    tol = float(resolved["cno"]["feas_tol"])
    return max(2.0 * tol, float(resolved["problem"]["rest_band"]) + tol)


def procedure_checker(resolved: dict, V: Vehicle, terrain: Terrain) -> SafetyChecker:
    """The Procedure's dense check of a resolved run config (its rest and bound tolerances)."""
    return SafetyChecker(V, terrain, resolved["procedure"]["dense_samples"], rest_tol=rest_tolerance(resolved),
                         bound_tol=float(resolved["cno"]["feas_tol"]))


def guarded_solve(solver, pvec, warm, rng, budget_s, record) -> SolveResult:
    """``solver.solve``; a numerical fault inside the solver counts as a failed solve (no point,
    failure "solver error: <type>"), so the backup carries on."""
    try:
        with np.errstate(all="ignore"):
            return solver.solve(pvec, warm, rng, budget_s, record)
    except (ArithmeticError, np.linalg.LinAlgError, RuntimeError, ValueError) as exc:
        return SolveResult(None, float("nan"), False, float("inf"), 0, 0, 0.0, 0.0, False, None,
                           f"solver error: {type(exc).__name__}")


def plan_verdict(res: SolveResult, prob: HorizonProblem, V: Vehicle, z: np.ndarray, ctx, checker: SafetyChecker,
                 pcfg: dict, beta: float, feas_tol: float):
    """Procedure 1's verdict on a solve's result at state ``z``: (x_star, taus, zs, reason),
    x_star the point clipped to Omega (None without a finite point), taus/zs its inputs and
    states (None unless it was put to the acceptance test), reason '' if accepted."""
    if res.x is None or not np.all(np.isfinite(res.x)):
        return None, None, None, (res.failure if res.failure.startswith("solver error") else "solver failed")
    x_star = np.clip(res.x, -1.0, 1.0)
    if not res.feasible:
        return x_star, None, None, ("budget expired, " if getattr(res, "timed_out", False) else "") + (res.failure or "infeasible")
    taus = prob.taus(x_star)
    zs = V.rollout(z, taus)
    return x_star, taus, zs, acceptance_reason(ctx, checker, z, taus, zs, pcfg, beta, feas_tol)


def cells_data(cells) -> tuple[list[np.ndarray], list[np.ndarray], int]:
    """Free-space cells -> (facet normals per cell, offsets per cell, count) for ProblemData;
    HorizonProblem.pack pads them to its fixed size."""
    return [c.A for c in cells], [c.b for c in cells], len(cells)


#: the HorizonProblems of this process, by what builds them (vehicle, horizon, problem settings,
#: beta, kind, facets, NEUROPLAN_JIT): a sweep worker that runs many cases builds each one, and
#: loads its compiled functions (which means generating their C to find them in the cache: 1-2 s
#: for a K = 20 Hessian), once rather than once per run. The same functions, so the same numbers
_PROBLEMS: OrderedDict = OrderedDict()
_PROBLEMS_MAX = 4


def shared_problem(resolved: dict, V: Vehicle, kind: str, max_facets: int) -> HorizonProblem:
    """The HorizonProblem of this run's vehicle and settings, built once per process."""
    key = json.dumps([resolved["vehicle"], resolved["horizon"], resolved["problem"], resolved["geometry"]["beta"],
                      kind, int(max_facets), os.environ.get("NEUROPLAN_JIT", "1")], sort_keys=True, default=str)
    P = _PROBLEMS.pop(key, None)
    if P is None:
        P = HorizonProblem(V, resolved["problem"], resolved["geometry"]["beta"], kind, max_facets=max_facets)
    _PROBLEMS[key] = P
    while len(_PROBLEMS) > _PROBLEMS_MAX:
        _PROBLEMS.popitem(last=False)
    return P


class ProcedurePlanner(Planner):
    """Procedure 1 (SPEC §4.3) with a horizon-problem solver, as a closed-loop planner.

    ``solver_factory(problem) -> solver`` with ``solver.solve(pvec, warm, rng, budget_s,
    record) -> SolveResult`` (see solvers/cno.py). ``step_hook(info)``, if given, receives
    per step a dict with the state ``z``, waypoint index ``i`` (0-based), ``phase``, the
    unextended backup ``backup_tau``/``backup_z``, the input executed last ``x_last``,
    ``pvec``, the step context ``ctx``, the plan ``x_star`` and the verdict (``accepted``,
    ``reason``): what tests replay. It is called for the steps that solve a problem only,
    not for hold steps (``procedure.hold_at_goal``).

    Under a plant that differs from the model the measured state is not the one the last
    plan predicted: the backup's inputs are then re-rolled from the measured state and put
    to the dense check (collisions, box, velocity bounds; not the rest test, which a state
    off the model's prediction cannot meet exactly); a failure is recorded in the step's
    ``backup`` column (steps.csv) with its reason, and the step goes on as usual (the plan
    is accepted only if it passes the acceptance test from the measured state; otherwise
    the re-rolled, extended backup is what is executed, and the run says so).
    """

    def __init__(self, resolved: dict, solver_factory, step_hook=None):
        self.resolved = resolved
        self.solver_factory = solver_factory
        self.step_hook = step_hook
        self.name = str(resolved["run"]["planner"])

    # ------------------------------------------------------------------ set-up
    def reset(self, world) -> None:
        super().reset(world)
        resolved = self.resolved
        V, route, terrain = world.vehicle, world.route, world.terrain
        self.V, self.route, self.rng = V, route, world.rng
        self.gcfg, self.pcfg, self.prc = resolved["geometry"], resolved["problem"], resolved["procedure"]
        max_facets = max(8, max(c.n_facets for c in route.cells))
        self.prob_nav = shared_problem(resolved, V, "navigate", max_facets)
        self.prob_term = shared_problem(resolved, V, "terminal", max_facets)
        self.solvers = {"navigate": self.solver_factory(self.prob_nav), "terminal": self.solver_factory(self.prob_term)}
        # each solve's wall-clock budget: the solver's own (``budget_s``: cno.budget_s, ipopt.budget_s,
        # a plugin's from its own settings), else one step, Tc: a plan must be ready before it is due
        self.budget = float(getattr(self.solvers["navigate"], "budget_s", V.Tc))
        self.checker = procedure_checker(resolved, V, terrain)
        self.beta = float(self.gcfg["beta"])
        self.feas_tol = float(resolved["cno"]["feas_tol"])
        self.tol_m = self.feas_tol * float(self.pcfg["obstacle_scale"])  # (4d)/(4f) tolerance in metres
        self.K, self.ne = V.K, V.n_exec
        z = V.rest_state(*route.start)
        self.z = z
        self.z_pred = z.copy()  # the state the last execution leads to, by the model
        self.backup_tau = np.zeros((self.K - self.ne, V.m))  # backup on [t, t + dT]: at rest
        self.backup_z = V.rollout(z, self.backup_tau)
        self.backup_reason = ""
        self.prev_x = None
        self.last_tau = None  # the input executed last (the planner's own, before any plant delay)
        self.n_solves = 0
        self.record_n = int(self.prc["record_solves"])
        self.reaching = False  # terminal phase: (5) toward the bearing to p_d (True) or toward psi_d
        self.success_pos, self.align_within = float(self.prc["success_pos"]), float(self.prc["align_within"])
        self.hold_at_goal = bool(self.prc["hold_at_goal"])
        self._use = None

    # ------------------------------------------------------------------ the runner's questions
    def observe(self, t: float, z: np.ndarray) -> None:
        self.z = np.asarray(z, float)
        self.backup_reason = ""
        if not np.array_equal(self.z, self.z_pred):
            # the plant disagreed with the model (or the measurement is noisy): the backup's
            # inputs from the measured state, and whether they still keep the vehicle safe
            self.backup_z = self.V.rollout(self.z, self.backup_tau)
            self.backup_reason = self.checker.check(self.z, self.backup_tau, self.backup_z, rest=False)

    def switch_ready(self, i: int, z: np.ndarray) -> bool:
        return switch_ready(self.route, i, z, self.backup_z[1:, :2], self.beta, self.tol_m)

    def terminal_ready(self, i: int, z: np.ndarray) -> bool:
        return terminal_ready(self.route, i, z, self.backup_z[-1], self.beta, self.tol_m)

    def executed(self, n: int) -> None:
        use_tau, use_z = self._use
        self.z_pred, self.backup_tau, self.backup_z = use_z[n].copy(), use_tau[n:].copy(), use_z[n:].copy()
        self.last_tau = use_tau[n - 1]

    # ------------------------------------------------------------------ one step
    def plan(self, obs) -> PlanStep:
        V, route, prc, pcfg = self.V, self.route, self.prc, self.pcfg
        K, ne, beta = self.K, self.ne, self.beta
        N, goal = route.n_waypoints, route.goal
        z, t, i, phase = self.z, obs.t, obs.waypoint, obs.phase
        backup_tau, backup_z = self.backup_tau, self.backup_z
        if phase == "navigation":
            # 1. extend the backup by the auxiliary control (a feasible point of (4a)-(4g)), the
            # anchor of (4f)/(4g) (waypoint i, or waypoint i-1 while recovering)
            ctx = navigation_context(V, route, i, backup_tau, backup_z, pcfg, prc, beta, self.tol_m)
        else:
            if self.hold_at_goal and success(backup_z[-1], goal, V, prc):
                # the backup (the plan accepted last) already brings the vehicle to rest at the
                # goal, the success test: execute it, held at rest (zero input) past its end,
                # without solving (5) again. Every new plan of (5) ends at rest only at the end
                # of its own horizon, so re-planning inside the goal's tolerance only moves the
                # vehicle within it and puts off the rest (measured: terrain b, ASV, start 1,
                # the plan accepted at t = 21 s rests at the goal at 27.0 s; re-planned every
                # Tc, the vessel crept 1.2 cm and came to rest at 30.9 s). Safe: the backup is
                # feasible by Procedure 1, and the hold is checked by the dense check too.
                rest = np.zeros((K - len(backup_tau), V.m))
                hold_tau = np.vstack([backup_tau, rest])
                hold_z = np.vstack([backup_z, V.rollout(backup_z[-1], rest)[1:]])  # backup_z[0] is z
                if self.checker.check(z, hold_tau, hold_z) == "":  # '' = safe (else: solve (5) as usual)
                    rec = StepRecord(round(t, 9), PHASE_HOLD, N, True, float("nan"), float("nan"), 0, 0,
                                     0.0, False, "", False, self.backup_reason)
                    self._use = (hold_tau, hold_z)
                    self.prev_x = self.prob_term.to_x(hold_tau)
                    return PlanStep(hold_tau, rec, (hold_z, hold_tau, None, None, cells_for_waypoint(route.cells, N - 1)),
                                    progress_waypoint=N)
            # problem (5) in two stages, like the terminal auxiliary control: while the backup's
            # rest point p^(t+dT) is farther than success_pos from p_d, (5) toward p_d with the
            # bearing from that rest point as the target heading ("reach"), until the rest point
            # is within procedure.align_within of p_d; then (5) toward (p_d, psi_d) ("align").
            # (5) toward psi_d alone trades position for heading: a vessel that cannot move
            # sideways rests 0.06-0.15 m beside or past p_d with psi_d exact, since turning
            # away, driving and turning back costs more heading error within one horizon than
            # the offset costs (measured on generated worlds, tests/test_terminal.py).
            d_end = float(np.hypot(*(backup_z[-1][:2] - goal[:2])))
            if self.reaching and d_end <= self.align_within:
                self.reaching = False
            elif not self.reaching and d_end > self.success_pos:
                self.reaching = True
            ctx = terminal_context(V, route, backup_tau, backup_z, pcfg, prc, beta, self.reaching)
        kind, recovering = ctx.kind, ctx.recovering
        bk_tau, bk_z = ctx.ext_tau, ctx.ext_z
        # 2. solve the horizon problem
        prob = self.prob_nav if kind == "navigate" else self.prob_term
        x_last = np.asarray(self.last_tau, float) / V.tau_max if self.last_tau is not None else np.zeros(V.m)
        p1, pvec, x_bk = problem_vectors(prob, z, ctx, x_last)
        warm = [x_bk]
        if self.prev_x is not None:
            shifted = np.concatenate([self.prev_x[ne * V.m:], np.zeros(ne * V.m)])
            warm.append(shifted)
        neurons = self.neurons
        record = self.n_solves < self.record_n or (kind == "terminal" and "terminal_x" not in neurons)
        t0 = time.perf_counter()
        res = guarded_solve(self.solvers[kind], pvec, warm, self.rng, self.budget, record)
        solve_time = time.perf_counter() - t0
        self.n_solves += 1
        # 3. acceptance test
        x_star, taus, zs, reason = plan_verdict(res, prob, V, z, ctx, self.checker, pcfg, beta, self.feas_tol)
        accepted = not reason
        if self.step_hook is not None:
            self.step_hook(dict(z=z.copy(), i=i, phase=phase, backup_tau=backup_tau.copy(), backup_z=backup_z.copy(),
                                x_last=x_last, pvec=pvec, ctx=ctx, x_star=x_star, accepted=accepted, reason=reason))
        if accepted:
            use_tau, use_z = taus, zs
            self.prev_x = x_star
        else:
            use_tau, use_z = bk_tau, bk_z
            self.prev_x = prob.to_x(bk_tau)
        if record and res.trace is not None:
            key = "terminal" if kind == "terminal" and "terminal_x" not in neurons else f"solve{self.n_solves - 1}"
            for k, v in res.trace.items():
                neurons[f"{key}_{k}"] = np.asarray(v, float)
        obj = prob.objective(x_star, p1) if x_star is not None else float("nan")
        rec = StepRecord(round(t, 9), phase, i + 1 if phase == "navigation" else N, accepted, obj, solve_time,
                         res.iterations, res.evaluations, float(res.violation), recovering, reason,
                         bool(getattr(res, "timed_out", False)), self.backup_reason)
        # plans.npz: the solver's point rolled out (also when rejected) and the extended backup
        p_tau = prob.taus(x_star) if x_star is not None else None
        with np.errstate(all="ignore"):
            p_z = V.rollout(z, p_tau) if p_tau is not None else None
        # 4. the runner executes Tc; the rest becomes the new backup (executed())
        self._use = (use_tau, use_z)
        return PlanStep(use_tau, rec, (p_z, p_tau, bk_z, bk_tau, ctx.cells))


def run_procedure(resolved: dict, solver_factory, rng: np.random.Generator, progress=None,
                  step_hook=None) -> RunOutput:
    """Procedure 1 for one resolved run config, in closed loop with the case's plant
    (:func:`neuroplan.sim.run_closed_loop`); see :class:`ProcedurePlanner`.

    ``progress(t, waypoint, solve_time_s)`` is called after every step.
    """
    return run_closed_loop(resolved, ProcedurePlanner(resolved, solver_factory, step_hook), rng, progress)
