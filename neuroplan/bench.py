"""``neuroplan bench``: the horizon-problem bank, solvers side by side, and how cost grows.

Bank. Horizon problems (4) and (5) recorded from real closed-loop runs of Procedure 1 with
the IPOPT reference planner (deterministic, and independent of the solver under test, so
the bank does not move when NDP changes): UWV on terrains (a) and (b), ASV on terrain (d),
both starts. From each run the bank keeps the first step, every step right after a
waypoint switch, the first terminal step, and evenly spaced steps to fill its quota (10 per
UWV run, 20 per ASV run: 40 problems per vehicle). Each problem keeps its parameter vector
and the warm starts the Procedure gave the solver (extended backup, shifted previous
solution), so every solver sees the same problem and the same warm start. The bank is
written to ``results/bench/bank.npz`` and reused until ``--rebuild-bank``.

Solvers, in one process, one after another, on every problem:

* ``cno``: NDP's collaborative neurodynamic optimisation with the default settings;
* ``ipopt_warm``: IPOPT from the Procedure's primary warm start (as the IPOPT planner);
* ``ipopt_multi10``: IPOPT from 10 random starts uniform in Omega, the best feasible kept;
* ``slsqp_warm``: scipy's SLSQP from the same warm start, exact CasADi derivatives.

Every result is judged by the same test (max scaled violation <= ``cno.feas_tol`` on the
problem's own constraints) and scored by the unscaled objective J; the gap is relative to
the best feasible J any solver found on that problem. Solve times are wall-clock times of
the solve call, after one discarded warm-up solve per problem type (the compiled functions
and CasADi maps exist before the clock starts).

Scaling: CNO's solve time and gap against the horizon length K (M = 10) and the population
M (K = 20) on a subset of the bank's navigation problems, K changed by rebuilding the problem
with T = K h (warm starts cut or padded with zero input); gaps there are relative to the best
of CNO, warm-started IPOPT and 10-start IPOPT on the same problem. And the end-to-end wall
time of one full NDP run per vehicle.
"""

from __future__ import annotations

import copy
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .config import PROJECT_ROOT, ConfigError, vehicle_from_resolved

SOLVERS = ("cno", "ipopt_warm", "ipopt_multi10", "slsqp_warm")
BENCH_COLUMNS = ["problem", "vehicle", "solver", "solve_time_s", "objective", "feasible", "gap"]
#: runs the bank is recorded from: (terrain, vehicle, start, problems kept)
BANK_RUNS = (("a", "uwv", 0, 10), ("a", "uwv", 1, 10), ("b", "uwv", 0, 10), ("b", "uwv", 1, 10),
             ("d", "asv", 0, 20), ("d", "asv", 1, 20))
QUICK_RUNS = (("a", "uwv", 0, 4), ("d", "asv", 0, 4))
GAP_TOL = 1e-3
MULTISTARTS = 10


@dataclass
class BankProblem:
    problem: str
    vehicle: str
    terrain: str
    start: int
    step: int
    kind: str  # navigate | terminal
    tag: str  # first | switch | terminal | regular
    run: int  # index into Bank.runs
    pvec: np.ndarray
    warm: np.ndarray  # (n_warm, n)


@dataclass
class Bank:
    runs: list  # resolved run configs the problems came from
    problems: list


# ----------------------------------------------------------------------------- recording
def _resolved_case(terrain: str, vehicle: str, start: int, planner: str = "ipopt", overrides: dict | None = None) -> dict:
    from .config import Experiment, load_defaults, load_terrain, load_vehicle, resolve_case
    exp = Experiment(name="bench", terrains=(load_terrain(terrain),), terrain_refs=(terrain,),
                     vehicles=(load_vehicle(vehicle),), planners=(planner,), starts=(start,), seeds=(0,),
                     output=PROJECT_ROOT / "results", overrides=dict(overrides or {}), source="<bench>")
    return resolve_case(exp, exp.terrains[0], exp.vehicles[0], planner, start, 0, None, load_defaults())


def record_run(resolved: dict) -> list[dict]:
    """Run Procedure 1 with ``resolved``'s planner and return every horizon problem it posed."""
    from .procedure import run_procedure
    from .runner import case_seed
    from .solvers import make_solver_factory

    inner = make_solver_factory(resolved)
    rec: list[dict] = []

    class Recorder:
        def __init__(self, prob):
            self.prob, self.solver = prob, inner(prob)

        def solve(self, pvec, warm, rng, budget_s, record=False):
            rec.append({"kind": self.prob.kind, "pvec": np.array(pvec, float),
                        "warm": np.array([np.asarray(w, float) for w in warm])})
            return self.solver.solve(pvec, warm, rng, budget_s, record)

    run_procedure(resolved, Recorder, np.random.default_rng(case_seed(resolved)))
    return rec


def select_steps(rec: list[dict], nx: int, quota: int) -> list[tuple[int, str]]:
    """Indices (and tags) of the problems kept from one run: the first step, the steps right
    after a waypoint switch, the first terminal step, then evenly spaced others."""
    chosen: dict[int, str] = {0: "first"}
    prev_target = rec[0]["pvec"][nx:nx + 2]
    for k in range(1, len(rec)):
        tgt = rec[k]["pvec"][nx:nx + 2]
        if rec[k]["kind"] == "terminal" and rec[k - 1]["kind"] != "terminal":
            chosen.setdefault(k, "terminal")
        elif rec[k]["kind"] == "navigate" and not np.allclose(tgt, prev_target):
            chosen.setdefault(k, "switch")
        prev_target = tgt
    keep = sorted(chosen)
    if len(keep) > quota:  # too many switches: keep the first, the terminal, every other switch
        must = [k for k in keep if chosen[k] in ("first", "terminal")]
        rest = [k for k in keep if k not in must]
        idx = np.linspace(0, len(rest) - 1, quota - len(must)).round().astype(int) if quota > len(must) else []
        keep = sorted(set(must) | {rest[i] for i in idx})
    others = [k for k in range(len(rec)) if k not in keep]
    if len(keep) < quota and others:
        idx = np.linspace(0, len(others) - 1, min(quota - len(keep), len(others))).round().astype(int)
        keep = sorted(set(keep) | {others[i] for i in idx})
    return [(k, chosen.get(k, "regular")) for k in keep]


def build_bank(runs=BANK_RUNS, log=print) -> Bank:
    from .vehicles import make_vehicle
    bank = Bank([], [])
    for terrain, vehicle, start, quota in runs:
        resolved = _resolved_case(terrain, vehicle, start)
        t0 = time.perf_counter()
        rec = record_run(resolved)
        nx = make_vehicle(vehicle_from_resolved(resolved)).nx
        sel = select_steps(rec, nx, quota)
        ri = len(bank.runs)
        bank.runs.append(resolved)
        for k, tag in sel:
            r = rec[k]
            pid = f"{terrain}-{vehicle}-s{start}-k{k:03d}"
            bank.problems.append(BankProblem(pid, vehicle, terrain, start, k, r["kind"], tag, ri, r["pvec"], r["warm"]))
        log(f"bank: {terrain}-{vehicle}-s{start}: {len(rec)} horizon problems in {time.perf_counter() - t0:.1f} s, kept {len(sel)}")
    return bank


def save_bank(bank: Bank, path: Path) -> None:
    arrays = {}
    meta = []
    for i, p in enumerate(bank.problems):
        arrays[f"pvec_{i}"] = p.pvec
        arrays[f"warm_{i}"] = p.warm
        meta.append({k: getattr(p, k) for k in ("problem", "vehicle", "terrain", "start", "step", "kind", "tag", "run")})
    arrays["meta"] = np.array(json.dumps({"runs": bank.runs, "problems": meta}, default=float))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def load_bank(path: Path) -> Bank:
    try:
        z = np.load(path, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        probs = [BankProblem(**m, pvec=z[f"pvec_{i}"], warm=z[f"warm_{i}"]) for i, m in enumerate(meta["problems"])]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ConfigError(path, "bank", f"unreadable ({type(exc).__name__}: {exc}); rebuild it with --rebuild-bank") from None
    return Bank(meta["runs"], probs)


# ----------------------------------------------------------------------------- solvers
class _Problems:
    """HorizonProblem objects and solvers shared by every bank problem of the same type."""

    def __init__(self):
        self._cache: dict = {}

    def get(self, resolved: dict, kind: str, n_facets: int, K: int | None = None):
        key = (json.dumps(resolved["vehicle"], sort_keys=True, default=float), kind, n_facets, K)
        if key not in self._cache:
            from .problems import HorizonProblem
            from .vehicles import make_vehicle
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


def primary_start(warm: np.ndarray) -> np.ndarray:
    """The start a warm-started solver uses: the shifted previous solution if given, else the backup."""
    return warm[-1] if len(warm) > 1 else warm[0]


def judge(P, X: np.ndarray, pvec: np.ndarray, feas_tol: float):
    """(unscaled objective J, feasible) of candidates X (k, n) by the common test."""
    X = np.clip(np.atleast_2d(X), -1.0, 1.0)
    _, g, h = P.fgh(X, pvec)
    viol = P.violation(g, h)
    J = np.array([P.objective(x, pvec) for x in X])
    ok = np.isfinite(J) & np.isfinite(viol) & (viol <= feas_tol)
    return J, ok


def solve_cno(P, res: dict, cache: dict, pvec, warm, rng, M: int | None = None):
    from .solvers.cno import CNO
    key = ("cno", M)
    if key not in cache:
        cno_cfg = dict(res["cno"])
        if M is not None:
            cno_cfg["particles"] = M
        cache[key] = CNO(P, res["neuro"], cno_cfg)
    r = cache[key].solve(pvec, list(warm), rng, float(res["cno"]["budget_s"]))
    return r.x


def _ipopt(P, res, cache):
    from .solvers.ipopt import IpoptSolver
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
    from .solvers.ipopt import best_candidate
    X = np.array([x if np.all(np.isfinite(x)) else np.zeros(P.n) for x in xs])
    return X[best_candidate(P, X, pvec, feas_tol)[0]]


def solve_slsqp(P, res, cache, pvec, warm, rng, maxiter: int = 200):
    """scipy SLSQP on the scaled problem: exact gradients and Jacobians from CasADi."""
    from scipy.optimize import minimize

    memo: dict = {}

    def ev(x):
        k = x.tobytes()
        if k not in memo:
            memo.clear()
            memo[k] = P.derivs(x[None, :], pvec)
        return memo[k]

    cons = [{"type": "ineq", "fun": lambda x: -ev(x)["g"][0], "jac": lambda x: -ev(x)["J_g"][0]}]
    if P.n_h:
        cons.append({"type": "eq", "fun": lambda x: ev(x)["h"][0], "jac": lambda x: ev(x)["J_h"][0]})
    with np.errstate(all="ignore"):
        out = minimize(lambda x: float(ev(x)["f"][0]), primary_start(warm).copy(), jac=lambda x: ev(x)["grad_f"][0],
                       bounds=[(-1.0, 1.0)] * P.n, constraints=cons, method="SLSQP",
                       options={"maxiter": maxiter, "ftol": 1e-10})
    return np.clip(out.x, -1.0, 1.0)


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
    from .config import check_against_default, load_defaults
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
    from .vehicles import make_vehicle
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
    from .config import parse_yaml_text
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


# ----------------------------------------------------------------------------- summaries
def summarise(df: pd.DataFrame) -> pd.DataFrame:
    out = []
    for (veh, s), g in df.groupby(["vehicle", "solver"], sort=False):
        t = g["solve_time_s"].to_numpy()
        gap = g["gap"].to_numpy()
        out.append({"vehicle": veh, "solver": s, "problems": len(g),
                    "median_s": float(np.median(t)), "p95_s": float(np.percentile(t, 95)), "max_s": float(t.max()),
                    "feasible": float(g["feasible"].mean()),
                    "within_1e-3": float(np.mean(np.nan_to_num(gap, nan=np.inf) <= GAP_TOL)),
                    "median_gap": float(np.nanmedian(gap)) if np.isfinite(gap).any() else float("nan")})
    return pd.DataFrame(out)


def goals(df: pd.DataFrame, tc: dict) -> list[tuple[str, bool, str]]:
    """The issue's goals, each as (goal, met, measured)."""
    res = []
    c = df[df.solver == "cno"].set_index("problem")
    within = float(np.mean(np.nan_to_num(c["gap"].to_numpy(), nan=np.inf) <= GAP_TOL))
    res.append(("CNO within 1e-3 of the best on >= 95% of the bank", within >= 0.95, f"{100 * within:.1f}%"))
    ip = df[df.solver == "ipopt_warm"].set_index("problem")
    stalls = ip.index[(np.nan_to_num(ip["gap"].to_numpy(), nan=np.inf) > GAP_TOL)]
    if len(stalls):
        better = [(np.nan_to_num(c.loc[p, "gap"], nan=np.inf) < np.nan_to_num(ip.loc[p, "gap"], nan=np.inf)) for p in stalls]
        res.append(("CNO strictly better than warm IPOPT where IPOPT stalls (gap > 1e-3 or infeasible)",
                    all(better), f"{sum(better)}/{len(stalls)} problems"))
    else:
        res.append(("CNO strictly better than warm IPOPT where IPOPT stalls", True, "warm IPOPT never stalled"))
    for veh, g in df.groupby("vehicle"):
        ct = g[g.solver == "cno"]["solve_time_s"]
        mt = g[g.solver == "ipopt_multi10"]["solve_time_s"]
        if len(mt):
            ratio = float(ct.median() / mt.median())
            res.append((f"{veh}: CNO median <= 10-start IPOPT median", ratio <= 1.0, f"ratio {ratio:.2f}"))
        T = float(tc.get(veh, float("nan")))
        res.append((f"{veh}: CNO median <= 0.2 Tc = {0.2 * T * 1e3:.0f} ms", ct.median() <= 0.2 * T,
                    f"{ct.median() * 1e3:.0f} ms"))
        res.append((f"{veh}: CNO p95 <= Tc = {T * 1e3:.0f} ms", np.percentile(ct, 95) <= T,
                    f"{np.percentile(ct, 95) * 1e3:.0f} ms"))
    return res


def plot_bench(df: pd.DataFrame, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    vehicles = list(dict.fromkeys(df["vehicle"]))
    fig, axes = plt.subplots(1, len(vehicles), figsize=(6 * len(vehicles), 4.5), squeeze=False)
    colours = dict(zip(SOLVERS, ["tab:red", "tab:blue", "tab:green", "tab:orange"], strict=True))
    for ax, veh in zip(axes[0], vehicles, strict=True):
        g = df[df.vehicle == veh]
        for s in SOLVERS:
            gs = g[g.solver == s]
            if not len(gs):
                continue
            gap = gs["gap"].to_numpy()
            feas = np.isfinite(gap)
            ax.scatter(gs["solve_time_s"][feas], np.maximum(gap[feas], 1e-9), s=14, color=colours[s], alpha=0.75,
                       label=f"{s} ({feas.sum()}/{len(gs)} feasible)")
            if (~feas).any():  # infeasible results: drawn at the top edge
                ax.scatter(gs["solve_time_s"][~feas], np.full((~feas).sum(), 3.0), marker="x", s=18, color=colours[s])
        ax.axhline(GAP_TOL, color="k", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(5e-10, 6.0)
        ax.set_xlabel("solve time [s]")
        ax.set_ylabel("relative gap to best feasible (1e-9 floor; x = infeasible)")
        ax.set_title(f"{veh.upper()}: {g['problem'].nunique()} horizon problems")
        ax.legend(fontsize=8, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------- scaling
def _resize_warm(warm: np.ndarray, n_old: int, n_new: int) -> np.ndarray:
    if n_new <= n_old:
        return warm[:, :n_new].copy()
    return np.hstack([warm, np.zeros((warm.shape[0], n_new - n_old))])


def run_scaling(bank: Bank, per_vehicle: int, Ks=(10, 20, 40), Ms=(5, 10, 20), log=print,
                settings: dict | None = None) -> pd.DataFrame:
    """CNO time and gap against K (M = 10) and M (K = 20) on navigation problems of the bank."""
    from .vehicles import make_vehicle
    store = _Problems()
    rows = []
    chosen = []
    runs = [apply_settings(r, settings or {}) for r in bank.runs]
    for veh in dict.fromkeys(p.vehicle for p in bank.problems):
        nav = [p for p in bank.problems if p.vehicle == veh and p.kind == "navigate"]
        idx = np.linspace(0, len(nav) - 1, min(per_vehicle, len(nav))).round().astype(int)
        chosen += [nav[i] for i in sorted(set(idx))]
    configs = [(K, 10) for K in Ks] + [(20, M) for M in Ms if M != 10]
    for K in Ks:
        for j, bp in enumerate(chosen):
            resolved = runs[bp.run]
            nx = make_vehicle(vehicle_from_resolved(resolved)).nx
            P, res, cache = store.get(resolved, bp.kind, _n_facets(nx, bp.pvec), K)
            m = P.m
            warm = _resize_warm(bp.warm, bp.warm.shape[1], K * m)
            results = {}
            for (Kc, M) in configs:
                if Kc != K:
                    continue
                if ("cno", M) not in cache:  # one discarded warm-up solve per problem type and M
                    with np.errstate(all="ignore"):
                        solve_cno(P, res, cache, bp.pvec, warm, np.random.default_rng(0), M)
                t0 = time.perf_counter()
                with np.errstate(all="ignore"):
                    x = solve_cno(P, res, cache, bp.pvec, warm, _rng(j, "cno"), M)
                results[("cno", M)] = (x, time.perf_counter() - t0)
            for s in ("ipopt_warm", "ipopt_multi10"):
                with np.errstate(all="ignore"):
                    results[(s, 0)] = (SOLVE[s](P, res, cache, bp.pvec, warm, _rng(j, s)), 0.0)
            feas_tol = float(res["cno"]["feas_tol"])
            J = {k: judge(P, v[0], bp.pvec, feas_tol) for k, v in results.items()}
            best = min([float(j[0][0]) for j in J.values() if j[1][0]], default=float("nan"))
            for (s, M), (_x, dt) in results.items():
                if s != "cno":
                    continue
                Jv, ok = J[(s, M)]
                gap = (float(Jv[0]) - best) / max(abs(best), 1e-12) if ok[0] and math.isfinite(best) else float("nan")
                rows.append({"vehicle": bp.vehicle, "problem": bp.problem, "K": K, "M": M, "n": P.n,
                             "solve_time_s": dt, "gap": gap, "feasible": bool(ok[0])})
        if log is not None:
            log(f"scaling: K = {K} done")
    return pd.DataFrame(rows)


def scaling_table(raw: pd.DataFrame) -> pd.DataFrame:
    out = []
    for (veh, K, M), g in raw.groupby(["vehicle", "K", "M"]):
        gap = g["gap"].to_numpy()
        out.append({"vehicle": veh, "K": K, "M": M, "n": int(g["n"].iloc[0]), "problems": len(g),
                    "median_s": float(g["solve_time_s"].median()), "p95_s": float(np.percentile(g["solve_time_s"], 95)),
                    "feasible": float(g["feasible"].mean()),
                    "within_1e-3": float(np.mean(np.nan_to_num(gap, nan=np.inf) <= GAP_TOL)),
                    "median_gap": float(np.nanmedian(gap)) if np.isfinite(gap).any() else float("nan")})
    return pd.DataFrame(out)


def end_to_end(cases=(("a", "uwv", 0), ("d", "asv", 0)), log=print, settings: dict | None = None) -> pd.DataFrame:
    """Wall time of full NDP runs (Procedure 1 with CNO, default settings), one per vehicle."""
    from .procedure import run_procedure
    from .runner import case_seed
    from .solvers import make_solver_factory
    rows = []
    for terrain, vehicle, start in cases:
        resolved = _resolved_case(terrain, vehicle, start, planner="ndp", overrides=settings)
        t0 = time.perf_counter()
        out = run_procedure(resolved, make_solver_factory(resolved), np.random.default_rng(case_seed(resolved)))
        wall = time.perf_counter() - t0
        st = out.steps["solve_time_s"].to_numpy()
        sim_t = float(out.trajectory["t"].iloc[-1])
        rows.append({"run": f"{terrain}-{vehicle}-s{start}", "vehicle": vehicle, "steps": len(st), "wall_s": wall,
                     "simulated_s": sim_t, "real_time_factor": wall / sim_t if sim_t > 0 else float("nan"),
                     "median_solve_s": float(np.median(st)), "p95_solve_s": float(np.percentile(st, 95)),
                     "accepted": float(out.steps["accepted"].mean())})
        if log is not None:
            log(f"end-to-end: {rows[-1]['run']}: {wall:.1f} s wall for {sim_t:.1f} s simulated")
    return pd.DataFrame(rows)


def plot_scaling(tab: pd.DataFrame, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter, NullLocator
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for (veh, g), col in zip(tab.groupby("vehicle"), ("tab:blue", "tab:green", "tab:purple", "tab:brown"), strict=False):
        gk = g[g.M == 10].sort_values("K")
        axes[0].plot(gk["K"], gk["median_s"], "o-", color=col, label=f"{veh} median")
        axes[0].plot(gk["K"], gk["p95_s"], "o--", color=col, alpha=0.5, label=f"{veh} p95")
        gm = g[g.K == 20].sort_values("M")
        axes[1].plot(gm["M"], gm["median_s"], "o-", color=col, label=f"{veh} median")
        axes[1].plot(gm["M"], gm["p95_s"], "o--", color=col, alpha=0.5, label=f"{veh} p95")
    for ax, xl, xs in ((axes[0], "horizon length K (M = 10)", (10, 20, 40)), (axes[1], "population M (K = 20)", (5, 10, 20))):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(xs)
        ax.set_xticklabels([str(x) for x in xs])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.set_xlabel(xl)
        ax.set_ylabel("CNO solve time [s]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("CNO cost against horizon length and population")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def growth_exponent(tab: pd.DataFrame, vehicle: str, axis: str) -> float:
    """Least-squares slope of log(median time) against log(K) or log(M)."""
    g = tab[(tab.vehicle == vehicle) & ((tab.M == 10) if axis == "K" else (tab.K == 20))].sort_values(axis)
    if len(g) < 2:
        return float("nan")
    return float(np.polyfit(np.log(g[axis].to_numpy(float)), np.log(g["median_s"].to_numpy()), 1)[0])


# ----------------------------------------------------------------------------- profile
def profile_cno(bank: Bank, settings: dict | None = None, top: int = 25) -> str:
    """cProfile of CNO on every bank problem (after one warm-up solve per problem type):
    the functions with the most own time, as text."""
    import cProfile
    import io
    import pstats

    from .vehicles import make_vehicle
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
    return buf.getvalue().replace(str(PROJECT_ROOT) + os.sep, "")


# ----------------------------------------------------------------------------- command
def _fmt_table(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            if isinstance(v, float):
                cells.append(f"{v:.4g}")
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bench_command(out: Path, quick: bool = False, rebuild_bank: bool = False, scaling: bool = True,
                  solvers: list[str] | None = None, settings: list[str] | None = None,
                  profile: bool = False) -> int:
    out = Path(out)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    solvers = tuple(solvers) if solvers else SOLVERS
    for sname in solvers:
        if sname not in SOLVERS:
            raise ConfigError("--solver", sname, f"unknown solver (one of {', '.join(SOLVERS)})")
    settings_d = parse_settings(settings or [])
    from .config import load_defaults
    probe = {k: v for k, v in load_defaults().items() if isinstance(v, dict)}
    probe.update({"vehicle": {}, "horizon": {}})
    apply_settings(probe, settings_d)  # bad keys or values: exit 2 before anything runs
    bank_path = out / "bank.npz"
    full_bank = PROJECT_ROOT / "results" / "bench" / "bank.npz"
    src = bank_path if bank_path.exists() else full_bank if full_bank.exists() else None
    if rebuild_bank or src is None:
        bank = build_bank(QUICK_RUNS if quick else BANK_RUNS, log)
    else:
        bank = load_bank(src)
        if quick:
            bank = _quick_subset(bank)
    out.mkdir(parents=True, exist_ok=True)
    save_bank(bank, bank_path)
    pd.DataFrame([{k: getattr(p, k) for k in ("problem", "vehicle", "terrain", "start", "step", "kind", "tag")}
                  for p in bank.problems]).to_csv(out / "bank.csv", index=False)
    if profile:
        text = profile_cno(bank, settings_d)
        (out / "profile.txt").write_text(text)
        print(text)
        return 0
    t0 = time.perf_counter()
    df = run_bank(bank, solvers=solvers, log=log, settings=settings_d)
    log(f"bench: {len(bank.problems)} problems x {len(SOLVERS)} solvers in {time.perf_counter() - t0:.0f} s")
    df.to_csv(out / "bench.csv", index=False)
    summ = summarise(df)
    summ.to_csv(out / "summary.csv", index=False)
    plot_bench(df, out / "bench.png")
    tc = {}
    for p in bank.problems:
        tc.setdefault(p.vehicle, float(bank.runs[p.run]["horizon"]["Tc"]))
    gl = goals(df, tc)
    text = ["# neuroplan bench", "", f"{len(bank.problems)} horizon problems "
            f"({', '.join(f'{v}: {n}' for v, n in df.drop_duplicates('problem')['vehicle'].value_counts().items())}); "
            "times are wall-clock seconds on this machine.", "", _fmt_table(summ), "", "## Goals", ""]
    text += [f"- [{'x' if ok else ' '}] {name}: {meas}" for name, ok, meas in gl]
    print("\n".join(text[2:]))
    if scaling:
        per = 3 if quick else 8
        raw = run_scaling(bank, per, Ks=(10, 20) if quick else (10, 20, 40), Ms=(5, 10) if quick else (5, 10, 20), log=log,
                          settings=settings_d)
        raw.to_csv(out / "scaling_raw.csv", index=False)
        tab = scaling_table(raw)
        e2e = end_to_end(log=log, settings=settings_d) if not quick else pd.DataFrame()
        tab.to_csv(out / "scaling.csv", index=False)
        if len(e2e):
            e2e.to_csv(out / "end_to_end.csv", index=False)
        plot_scaling(tab, out / "scaling.png")
        text += ["", "## Scaling (CNO)", "", _fmt_table(tab), ""]
        for veh in dict.fromkeys(tab["vehicle"]):
            text.append(f"- {veh}: time ~ K^{growth_exponent(tab, veh, 'K'):.2f} (M = 10), "
                        f"~ M^{growth_exponent(tab, veh, 'M'):.2f} (K = 20)")
        if len(e2e):
            text += ["", "## End-to-end NDP runs", "", _fmt_table(e2e)]
        print("\n".join(text[text.index("## Scaling (CNO)"):]))
    (out / "summary.md").write_text("\n".join(text) + "\n")
    return 0


def _quick_subset(bank: Bank) -> Bank:
    keep, seen = [], {}
    for p in bank.problems:
        if seen.get(p.vehicle, 0) < 4:
            keep.append(p)
            seen[p.vehicle] = seen.get(p.vehicle, 0) + 1
    return Bank(bank.runs, keep)
