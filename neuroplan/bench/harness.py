"""The bench harness: every solver on every bank problem, judged by one test."""

from __future__ import annotations

import copy
import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConfigError, vehicle_from_resolved
from .bank import Bank, primary_start

SOLVERS = ("cno", "ipopt_warm", "ipopt_multi10", "slsqp_warm")


BENCH_COLUMNS = ["problem", "vehicle", "solver", "solve_time_s", "objective", "feasible", "gap"]


MULTISTARTS = 10


class _Problems:
    """HorizonProblem objects and solvers shared by every bank problem of the same type."""

    def __init__(self):
        self._cache: dict = {}

    def get(self, resolved: dict, kind: str, n_facets: int, K: int | None = None):
        key = (json.dumps(resolved["vehicle"], sort_keys=True, default=float), kind, n_facets, K)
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


def judge(P, X: np.ndarray, pvec: np.ndarray, feas_tol: float):
    """(unscaled objective J, feasible) of candidates X (k, n) by the common test."""
    X = np.clip(np.atleast_2d(X), -1.0, 1.0)
    _, g, h = P.fgh(X, pvec)
    viol = P.violation(g, h)
    J = np.array([P.objective(x, pvec) for x in X])
    ok = np.isfinite(J) & np.isfinite(viol) & (viol <= feas_tol)
    return J, ok


def solve_cno(P, res: dict, cache: dict, pvec, warm, rng, M: int | None = None):
    from ..solvers.cno import CNO
    key = ("cno", M)
    if key not in cache:
        cno_cfg = dict(res["cno"])
        if M is not None:
            cno_cfg["particles"] = M
        cache[key] = CNO(P, res["neuro"], cno_cfg)
    r = cache[key].solve(pvec, list(warm), rng, float(res["cno"]["budget_s"]))
    return r.x


def _ipopt(P, res, cache):
    from ..solvers.ipopt import IpoptSolver
    if "ipopt" not in cache:
        cache["ipopt"] = IpoptSolver(P, res)
    return cache["ipopt"]


def solve_ipopt_warm(P, res, cache, pvec, warm, rng):
    x, _, _ = _ipopt(P, res, cache)._run(primary_start(warm), pvec)
    return x


def solve_ipopt_multi(P, res, cache, pvec, warm, rng, n_starts: int = MULTISTARTS):
    """IPOPT from ``n_starts`` random starts; the best feasible result (else the least violated)."""
    ip = _ipopt(P, res, cache)
    feas_tol = float(res["cno"]["feas_tol"])
    xs = [ip._run(rng.uniform(-1.0, 1.0, P.n), pvec)[0] for _ in range(n_starts)]
    from ..solvers.ipopt import best_candidate
    X = np.array([x if np.all(np.isfinite(x)) else np.zeros(P.n) for x in xs])
    return X[best_candidate(P, X, pvec, feas_tol)[0]]


def solve_slsqp(P, res, cache, pvec, warm, rng, maxiter: int = 200):
    """scipy SLSQP on the scaled problem from the primary warm start (``solvers.slsqp``)."""
    from ..solvers.slsqp import SlsqpSolver
    key = ("slsqp", maxiter)
    if key not in cache:
        cache[key] = SlsqpSolver(P, maxiter=maxiter)
    return cache[key].run(primary_start(warm), pvec)


SOLVE = {"cno": solve_cno, "ipopt_warm": solve_ipopt_warm, "ipopt_multi10": solve_ipopt_multi, "slsqp_warm": solve_slsqp}


def _rng(i: int, solver: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([2022, i, SOLVERS.index(solver) if solver in SOLVERS else 99]))


#: sections of a resolved config that configure the solvers; the bench takes them from the
#: current defaults (not from the recorded run), so a bank recorded once measures the solver
#: code and settings of today. The problem itself (vehicle, horizon, weights, geometry)
#: stays as recorded: the parameter vectors were built for it.
SOLVER_SECTIONS = ("neuro", "cno", "ipopt")


def apply_settings(resolved: dict, settings: dict) -> dict:
    """A copy of ``resolved`` with today's solver defaults (SOLVER_SECTIONS) and then the
    dotted ``section.key`` settings applied (values type-checked against the defaults);
    ConfigError names a bad key or value."""
    from ..config import check_against_default, load_defaults
    out = copy.deepcopy(resolved)
    defaults = load_defaults()
    for sec in SOLVER_SECTIONS:
        out[sec] = copy.deepcopy(defaults[sec])
    for dotted, value in settings.items():
        parts = dotted.split(".")
        if len(parts) != 2 or parts[0] not in out or not isinstance(out[parts[0]], dict) or parts[1] not in out[parts[0]]:
            raise ConfigError("--set", dotted, "unknown setting (use section.key, e.g. neuro.max_steps)")
        out[parts[0]][parts[1]] = check_against_default(value, out[parts[0]][parts[1]], "--set", dotted)
    return out


def run_bank(bank: Bank, solvers=SOLVERS, log=print, settings: dict | None = None) -> pd.DataFrame:
    from ..vehicles import make_vehicle
    store = _Problems()
    rows = []
    warmed: set = set()
    runs = [apply_settings(r, settings or {}) for r in bank.runs]
    for i, bp in enumerate(bank.problems):
        resolved = runs[bp.run]
        nx = make_vehicle(vehicle_from_resolved(resolved)).nx
        P, res, cache = store.get(resolved, bp.kind, _n_facets(nx, bp.pvec))
        feas_tol = float(res["cno"]["feas_tol"])
        for s in solvers:
            if (id(P), s) not in warmed:  # one discarded solve per problem type and solver
                with np.errstate(all="ignore"):
                    SOLVE[s](P, res, cache, bp.pvec, bp.warm, np.random.default_rng(0))
                warmed.add((id(P), s))
            rng = _rng(i, s)
            t0 = time.perf_counter()
            with np.errstate(all="ignore"):
                try:
                    x = SOLVE[s](P, res, cache, bp.pvec, bp.warm, rng)
                except (ArithmeticError, np.linalg.LinAlgError, RuntimeError, ValueError):
                    x = None
            dt = time.perf_counter() - t0
            if x is None or not np.all(np.isfinite(x)):
                J, ok = float("nan"), False
            else:
                Jv, okv = judge(P, x, bp.pvec, feas_tol)
                J, ok = float(Jv[0]), bool(okv[0])
            rows.append({"problem": bp.problem, "vehicle": bp.vehicle, "solver": s, "solve_time_s": dt,
                         "objective": J, "feasible": ok})
        if log is not None and (i + 1) % 10 == 0:
            log(f"bench: {i + 1}/{len(bank.problems)} problems")
    return add_gaps(pd.DataFrame(rows, columns=BENCH_COLUMNS[:-1]))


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
    """gap = (J - J_best) / max(|J_best|, 1e-12), J_best the best feasible J on the problem
    over all solvers; empty (NaN) for an infeasible result or a problem nobody solved."""
    df = df.copy()
    best = df[df["feasible"]].groupby("problem")["objective"].min()
    jb = df["problem"].map(best)
    df["gap"] = np.where(df["feasible"] & jb.notna(), (df["objective"] - jb) / np.maximum(np.abs(jb), 1e-12), np.nan)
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
