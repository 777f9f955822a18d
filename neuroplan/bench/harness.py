"""The bench harness: every solver on every bank problem, judged by one test.

One feasibility tolerance for every solver: a returned point is feasible when its max
scaled violation (``HorizonProblem.violation`` on the problem's own g and h, Omega by
clipping) is <= ``cno.feas_tol`` of today's defaults (1e-6, SPEC §9 rev. 2). The gap is
``(J - J_best) / max(|J_best|, 1)``, J the unscaled objective and J_best the best feasible J
any solver found on that problem (the floor 1 keeps objectives near zero, such as terminal
problems close to the goal, from turning rounding into percent).

Per result the bench also records ``violation`` (the max scaled violation of the returned
point) and ``kkt``, its KKT residual with the multipliers the solver itself returned, by
:func:`neuroplan.solvers.neurodynamics.kkt_residual` for every solver alike: max of the
natural residual ||x - P_Omega(x - grad_x L)||_inf of L = f + lam.g + mu.h (which covers the
box multipliers), the violation and the complementarity max |min(lam, -g)|, on the scaled
problem (2). CNO: the multipliers of its best model (``SolveResult.lam``/``mu``). IPOPT: its
``lam_g`` split into the parts of g <= 0 and h = 0 (CasADi's sign convention is that of L;
``lam_x`` is not needed, the natural residual covers the box). SLSQP: NaN, as SPEC §9 says
for a solver that returns no multipliers (``solvers.slsqp.SlsqpSolver.run`` returns the
point only; no least-squares estimate is made up for it).

IPOPT runs through :class:`BenchIpopt` (in :mod:`neuroplan.bench.ipopt`, a leaf bank.py
shares): a cold solve is ``solvers.ipopt.IpoptSolver``'s own NLP object with its bounds (so
from the same start it returns the planner's point bit for bit; ``tests/test_bench.py`` checks it), a warm one the same NLP built from the problem's
public symbols (x_sym, p_sym, f_sym, g_sym, h_sym) with the planner's options; both return
the multipliers (``lam_g``, ``lam_x``), and the warm one takes them as a start. ``ipopt_warm`` starts from the Procedure's primary warm start and,
where the bank holds them (see :mod:`neuroplan.bench.bank`: the multipliers of the
previous step's IPOPT solve, shifted like the inputs), from those multipliers too
(:data:`IPOPT_WARM_START`: ``warm_start_init_point``). Without recorded multipliers (the
first step of a run, a step after a fallback) it starts primal-only, exactly as the IPOPT
planner does. ``ipopt_multi10`` starts from 10 random points, primal-only (there is no
previous solve to take multipliers from).
"""

from __future__ import annotations

import copy
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConfigError, vehicle_from_resolved
from .bank import Bank, primary_start
from .ipopt import IPOPT_WARM_START as IPOPT_WARM_START  # a leaf bank.py shares (re-exported)
from .ipopt import BenchIpopt
from .ipopt import IpoptRun as IpoptRun

SOLVERS = ("cno", "ipopt_warm", "ipopt_multi10", "slsqp_warm", "fatrop_warm", "fatrop_multi10")


#: bench.csv (SPEC §9, revision 2)
BENCH_COLUMNS = ["problem", "vehicle", "solver", "solve_time_s", "objective", "feasible", "gap", "violation", "kkt"]


MULTISTARTS = 10


#: the gap's floor: gap = (J - J_best) / max(|J_best|, GAP_FLOOR) (SPEC §9 rev. 2)
GAP_FLOOR = 1.0


class _Problems:
    """HorizonProblem objects and solvers shared by every bank problem of the same type."""

    def __init__(self):
        self._cache: dict = {}

    def get(self, resolved: dict, kind: str, n_facets: int, K: int | None = None):
        key = (json.dumps([resolved["vehicle"], resolved["problem"]], sort_keys=True, default=float), kind, n_facets, K)
        if key not in self._cache:
            from ..problems import HorizonProblem
            from ..vehicles import make_vehicle
            res = copy.deepcopy(resolved)
            if K is not None:
                res["horizon"]["T"] = K * float(res["horizon"]["h"])
            V = make_vehicle(vehicle_from_resolved(res))
            P = HorizonProblem(V, res["problem"], res["geometry"]["beta"], kind, max_facets=n_facets)
            self._cache[key] = (P, res, {})
        return self._cache[key]


def _n_facets(nx: int, pvec: np.ndarray, max_cells: int = 3) -> int:
    """max_facets of the HorizonProblem a parameter vector was packed for (see HorizonProblem.n_param)."""
    # revision 2 appends m + max_cells + 7 parameters ((4f), (4g), input rate; m = 2 for both vehicles)
    return (pvec.size - nx - 3 - 2 - (2 + max_cells + 7)) // (max_cells * 3)


@dataclass
class Solved:
    """What a bench solver returns: the point and, where the solver has them, its multipliers."""

    x: np.ndarray | None
    lam: np.ndarray | None = None  # (n_g,) of g <= 0
    mu: np.ndarray | None = None  # (n_h,) of h = 0


def judge(P, X: np.ndarray, pvec: np.ndarray, feas_tol: float):
    """(unscaled objective J, feasible) of candidates X (k, n) by the common test."""
    J, ok, _ = judge_full(P, X, pvec, feas_tol)
    return J, ok


def judge_full(P, X: np.ndarray, pvec: np.ndarray, feas_tol: float):
    """(unscaled J, feasible, max scaled violation) of candidates X (k, n) by the common test."""
    X = np.clip(np.atleast_2d(X), -1.0, 1.0)
    _, g, h = P.fgh(X, pvec)
    viol = P.violation(g, h)
    J = np.array([P.objective(x, pvec) for x in X])
    ok = np.isfinite(J) & np.isfinite(viol) & (viol <= feas_tol)
    return J, ok, viol


def kkt_of(P, x: np.ndarray, pvec: np.ndarray, lam, mu) -> float:
    """KKT residual of x with the solver's multipliers (neurodynamics.kkt_residual), NaN without them."""
    if lam is None or mu is None:
        return float("nan")
    from ..solvers.neurodynamics import kkt_residual
    lam = np.atleast_2d(np.asarray(lam, float))
    mu = np.atleast_2d(np.asarray(mu, float)).reshape(1, P.n_h)
    if lam.shape[1] != P.n_g or not (np.all(np.isfinite(lam)) and np.all(np.isfinite(mu))):
        return float("nan")
    X = np.clip(np.atleast_2d(np.asarray(x, float)), -1.0, 1.0)
    return float(kkt_residual(P, X, pvec, lam, mu)[0])


def solve_cno(P, res: dict, cache: dict, pvec, warm, rng, M: int | None = None, duals=None) -> Solved:
    from ..solvers.cno import CNO
    key = ("cno", M)
    if key not in cache:
        cno_cfg = dict(res["cno"])
        if M is not None:
            cno_cfg["particles"] = M
        cache[key] = CNO(P, res["neuro"], cno_cfg)
    r = cache[key].solve(pvec, list(warm), rng, float(res["cno"]["budget_s"]))
    return Solved(r.x, r.lam, r.mu)


def _ipopt(P, res, cache) -> BenchIpopt:
    if "ipopt" not in cache:
        cache["ipopt"] = BenchIpopt(P, res)
    return cache["ipopt"]


def solve_ipopt_warm(P, res, cache, pvec, warm, rng, duals=None) -> Solved:
    """IPOPT from the primary warm start and, where given, the recorded multipliers
    ``duals = (lam_g0, lam_x0)`` of the previous step's solve (shifted like the inputs)."""
    lam_g0, lam_x0 = duals if duals is not None else (None, None)
    r = _ipopt(P, res, cache).run(primary_start(warm), pvec, lam_g0, lam_x0)
    return Solved(r.x, r.lam(P.n_g), r.mu(P.n_g))


def solve_ipopt_multi(P, res, cache, pvec, warm, rng, n_starts: int = MULTISTARTS, duals=None) -> Solved:
    """IPOPT from ``n_starts`` random starts; the best feasible result (else the least violated)."""
    ip = _ipopt(P, res, cache)
    feas_tol = float(res["cno"]["feas_tol"])
    runs = [ip.run(rng.uniform(-1.0, 1.0, P.n), pvec) for _ in range(n_starts)]
    from ..solvers.ipopt import best_candidate
    X = np.array([r.x if np.all(np.isfinite(r.x)) else np.zeros(P.n) for r in runs])
    ib = best_candidate(P, X, pvec, feas_tol)[0]
    return Solved(X[ib], runs[ib].lam(P.n_g), runs[ib].mu(P.n_g))


def solve_slsqp(P, res, cache, pvec, warm, rng, maxiter: int = 200, duals=None) -> Solved:
    """scipy SLSQP on the scaled problem from the primary warm start (``solvers.slsqp``);
    no multipliers (``SlsqpSolver.run`` returns the point only)."""
    from ..solvers.slsqp import SlsqpSolver
    key = ("slsqp", maxiter)
    if key not in cache:
        cache[key] = SlsqpSolver(P, maxiter=maxiter)
    return Solved(cache[key].run(primary_start(warm), pvec))


class BenchFatrop:
    """FATROP on the stage-wise form (:class:`~neuroplan.problems.multiple_shooting.StagewiseProblem`)
    of one HorizonProblem, the planner ``fatrop``'s :class:`~neuroplan.solvers.fatrop.FatropNLP`:
    started from the states that the inputs x0 roll out (primal only: CasADi's FATROP
    interface takes no multipliers), with IPOPT's options where FATROP has them (``ipopt.tol``,
    ``ipopt.max_iter``; FATROP's tol is, like IPOPT's, on its scaled KKT error), the
    inequalities aimed at g <= -neuro.margin like IPOPT's and CNO's, and the problem's
    functions compiled like every solver's (``problem.jit``); the returned inputs and the path
    rows' multipliers are those of the single-shooting problem, judged like every other solver's."""

    def __init__(self, P, res: dict):
        from ..solvers.fatrop import FatropNLP
        self.nlp = FatropNLP(P, float(res["ipopt"]["tol"]), int(res["ipopt"]["max_iter"]), float(res["neuro"]["margin"]))
        self.sw = self.nlp.sw

    def run(self, x0: np.ndarray, pvec: np.ndarray) -> Solved:
        x, lam, mu, _, _ = self.nlp.run(x0, pvec)
        return Solved(x, lam, mu)


def _fatrop(P, res, cache) -> BenchFatrop:
    if "fatrop" not in cache:
        cache["fatrop"] = BenchFatrop(P, res)
    return cache["fatrop"]


def solve_fatrop_warm(P, res, cache, pvec, warm, rng, duals=None) -> Solved:
    """FATROP from the primary warm start (its rolled-out states)."""
    return _fatrop(P, res, cache).run(primary_start(warm), pvec)


def solve_fatrop_multi(P, res, cache, pvec, warm, rng, n_starts: int = MULTISTARTS, duals=None) -> Solved:
    """FATROP from ``n_starts`` random inputs (uniform in Omega, rolled out), like ``ipopt_multi10``;
    the best feasible result (else the least violated)."""
    fa = _fatrop(P, res, cache)
    runs = [fa.run(rng.uniform(-1.0, 1.0, P.n), pvec) for _ in range(n_starts)]
    from ..solvers.ipopt import best_candidate
    X = np.array([r.x if np.all(np.isfinite(r.x)) else np.zeros(P.n) for r in runs])
    ib = best_candidate(P, X, pvec, float(res["cno"]["feas_tol"]))[0]
    return Solved(X[ib], runs[ib].lam, runs[ib].mu)


SOLVE = {"cno": solve_cno, "ipopt_warm": solve_ipopt_warm, "ipopt_multi10": solve_ipopt_multi, "slsqp_warm": solve_slsqp,
         "fatrop_warm": solve_fatrop_warm, "fatrop_multi10": solve_fatrop_multi}


#: what a failing solve raises (numerics, CasADi's RuntimeError): the result counts as infeasible
SOLVE_ERRORS = (ArithmeticError, np.linalg.LinAlgError, RuntimeError, ValueError)


def _rng(i: int, solver: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([2022, i, SOLVERS.index(solver) if solver in SOLVERS else 99]))


#: sections of a resolved config that configure the solvers; the bench takes them from the
#: current defaults (not from the recorded run), so a bank recorded once measures the solver
#: code and settings of today. The problem itself (vehicle, horizon, weights, geometry)
#: stays as recorded: the parameter vectors were built for it; only the bounds are today's
#: (see apply_settings).
SOLVER_SECTIONS = ("neuro", "cno", "ipopt")


#: keys of the problem section that set the bounds (4c)/(4e) (tolerance, margin, rows between the nodes), taken from today's defaults
BOUND_KEYS = ("bound_tolerance", "bound_margin", "between_bounds", "between_samples", "between_sharpness")


def apply_settings(resolved: dict, settings: dict) -> dict:
    """A copy of ``resolved`` with today's solver defaults (SOLVER_SECTIONS), today's bounds
    and then the dotted ``section.key`` settings applied (values type-checked against the
    defaults); ConfigError names a bad key or value.

    Today's bounds: the velocity bounds of today's ``configs/vehicles/<name>.yaml`` (SPEC's
    exact bounds, e.g. the ASV's u >= 0) and, of today's defaults, the tolerance inside them
    ``problem.bound_tolerance``, the margin ``problem.bound_margin`` and the rows between the nodes (``problem.between_bounds``,
    ``between_samples``, ``between_sharpness``), not those the bank was recorded with: the bounds do not enter the parameter vectors, so a recorded problem stays valid
    under them (its warm starts may then be slightly infeasible, for every solver alike).
    Problem keys newer than the recording take today's defaults (whether the problem's rows
    then still fit the recorded multipliers is :func:`bank_misfit`'s question)."""
    from ..config import check_against_default, load_defaults, load_vehicle
    out = copy.deepcopy(resolved)
    defaults = load_defaults()
    for sec in SOLVER_SECTIONS:
        out[sec] = copy.deepcopy(defaults[sec])
    if isinstance(out.get("problem"), dict):
        for k, v in defaults.get("problem", {}).items():
            if k in BOUND_KEYS or k not in out["problem"]:  # today's bounds; keys newer than the recording
                out["problem"][k] = copy.deepcopy(v)
    veh = out.get("vehicle")
    if isinstance(veh, dict) and veh.get("name") and "bounds" in veh:
        try:
            today = load_vehicle(str(veh["name"])).to_dict()
        except ConfigError:
            today = None  # a vehicle that is not one of configs/vehicles keeps its recorded bounds
        if today is not None and today.get("model") == veh.get("model"):
            veh["bounds"] = copy.deepcopy(today["bounds"])
    for dotted, value in settings.items():
        parts = dotted.split(".")
        if len(parts) != 2 or parts[0] not in out or not isinstance(out[parts[0]], dict) or parts[1] not in out[parts[0]]:
            raise ConfigError("--set", dotted, "unknown setting (use section.key, e.g. neuro.max_steps)")
        out[parts[0]][parts[1]] = check_against_default(value, out[parts[0]][parts[1]], "--set", dotted)
    return out


def bank_duals(bp, P=None) -> tuple[np.ndarray, np.ndarray] | None:
    """The recorded multipliers (lam_g0, lam_x0) of a bank problem, None where it has none
    (or, given its problem P, where they do not have P's numbers of rows)."""
    lg = getattr(bp, "lam_g0", None)
    if lg is None or not np.size(lg):
        return None
    lx = getattr(bp, "lam_x0", None)
    if P is not None and (np.size(lg) != P.n_g + P.n_h or np.size(lx) != P.n):
        return None
    return lg, lx


def bank_misfit(bank: Bank, settings: dict | None = None, store: _Problems | None = None) -> str:
    """'' if every recorded problem fits today's HorizonProblem (its parameter vector has
    today's length and its recorded multipliers today's rows), else what does not fit (the
    bank must then be recorded again). The problems are built through ``store``, which
    ``run_bank`` may reuse."""
    from ..vehicles import make_vehicle
    store = store if store is not None else _Problems()
    runs = [apply_settings(r, settings or {}) for r in bank.runs]
    bad_p, bad_d = [], []
    for bp in bank.problems:
        resolved = runs[bp.run]
        nx = make_vehicle(vehicle_from_resolved(resolved)).nx
        P, _, _ = store.get(resolved, bp.kind, _n_facets(nx, bp.pvec))
        if bp.pvec.size != P.n_param:
            bad_p.append(bp.problem)
        elif bank_duals(bp) is not None and bank_duals(bp, P) is None:
            bad_d.append(bp.problem)
    why = []
    if bad_p:
        why.append(f"{len(bad_p)} parameter vectors of another length, e.g. {bad_p[0]}")
    if bad_d:
        why.append(f"{len(bad_d)} sets of multipliers for other constraint rows, e.g. {bad_d[0]}")
    return "; ".join(why)


def run_bank(bank: Bank, solvers=SOLVERS, log=print, settings: dict | None = None,
             store: _Problems | None = None) -> pd.DataFrame:
    from ..vehicles import make_vehicle
    store = store if store is not None else _Problems()
    rows = []
    warmed: set = set()
    runs = [apply_settings(r, settings or {}) for r in bank.runs]
    for i, bp in enumerate(bank.problems):
        resolved = runs[bp.run]
        nx = make_vehicle(vehicle_from_resolved(resolved)).nx
        P, res, cache = store.get(resolved, bp.kind, _n_facets(nx, bp.pvec))
        feas_tol = float(res["cno"]["feas_tol"])
        duals = bank_duals(bp, P)  # None if they do not fit P (bank_misfit says so before)
        for s in solvers:
            if (id(P), s) not in warmed:  # one discarded solve per problem type and solver
                with np.errstate(all="ignore"):
                    SOLVE[s](P, res, cache, bp.pvec, bp.warm, np.random.default_rng(0), duals=duals)
                warmed.add((id(P), s))
            rng = _rng(i, s)
            t0 = time.perf_counter()
            with np.errstate(all="ignore"):
                try:
                    out = SOLVE[s](P, res, cache, bp.pvec, bp.warm, rng, duals=duals)
                except SOLVE_ERRORS:
                    out = Solved(None)
            dt = time.perf_counter() - t0
            x = out.x
            viol, kkt = float("nan"), float("nan")
            if x is None or not np.all(np.isfinite(x)):
                J, ok = float("nan"), False
            else:
                with np.errstate(all="ignore"):
                    Jv, okv, vv = judge_full(P, x, bp.pvec, feas_tol)
                    kkt = kkt_of(P, x, bp.pvec, out.lam, out.mu)
                J, ok, viol = float(Jv[0]), bool(okv[0]), float(vv[0])
            rows.append({"problem": bp.problem, "vehicle": bp.vehicle, "solver": s, "solve_time_s": dt,
                         "objective": J, "feasible": ok, "violation": viol, "kkt": kkt})
        if log is not None and (i + 1) % 10 == 0:
            log(f"bench: {i + 1}/{len(bank.problems)} problems")
    return add_gaps(pd.DataFrame(rows, columns=[c for c in BENCH_COLUMNS if c != "gap"]))


def parse_settings(items: list[str]) -> dict:
    """``KEY=VALUE`` strings (VALUE as YAML) -> dict; ConfigError on a malformed item."""
    from ..config import parse_yaml_text
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ConfigError("--set", it, "expected KEY=VALUE, e.g. neuro.max_steps=8")
        k, v = it.split("=", 1)
        out[k.strip()] = parse_yaml_text(v, "--set")
    return out


def add_gaps(df: pd.DataFrame) -> pd.DataFrame:
    """gap = (J - J_best) / max(|J_best|, 1), J_best the best feasible J on the problem over
    the solvers that ran (SPEC §9 rev. 2: the floor keeps objectives near zero from turning
    rounding into percent); empty (NaN) for an infeasible result or a problem nobody solved.
    Missing ``violation``/``kkt`` columns are added as NaN."""
    df = df.copy()
    for col in ("violation", "kkt"):
        if col not in df:
            df[col] = np.nan
    best = df[df["feasible"].astype(bool)].groupby("problem")["objective"].min()
    jb = df["problem"].map(best)
    df["gap"] = np.where(df["feasible"].astype(bool) & jb.notna(),
                         (df["objective"] - jb) / np.maximum(np.abs(jb), GAP_FLOOR), np.nan)
    return df[BENCH_COLUMNS]


def profile_cno(bank: Bank, settings: dict | None = None, top: int = 25) -> str:
    """cProfile of CNO on every bank problem (after one warm-up solve per problem type):
    the functions with the most own time, as text."""
    import cProfile
    import io
    import pstats

    from ..vehicles import make_vehicle
    store = _Problems()
    runs = [apply_settings(r, settings or {}) for r in bank.runs]
    jobs = []
    for i, bp in enumerate(bank.problems):
        resolved = runs[bp.run]
        nx = make_vehicle(vehicle_from_resolved(resolved)).nx
        P, res, cache = store.get(resolved, bp.kind, _n_facets(nx, bp.pvec))
        if ("cno", None) not in cache:
            with np.errstate(all="ignore"):
                solve_cno(P, res, cache, bp.pvec, bp.warm, np.random.default_rng(0))
        jobs.append((i, P, res, cache, bp))
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    with np.errstate(all="ignore"):
        for i, P, res, cache, bp in jobs:
            solve_cno(P, res, cache, bp.pvec, bp.warm, _rng(i, "cno"))
    prof.disable()
    wall = time.perf_counter() - t0
    buf = io.StringIO()
    buf.write(f"cProfile of CNO on {len(jobs)} bank problems: {wall:.1f} s under the profiler "
              f"({1e3 * wall / max(len(jobs), 1):.0f} ms per solve, profiler overhead included)\n\n")
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    return buf.getvalue().replace(str(Path(__file__).resolve().parents[2]) + os.sep, "")
