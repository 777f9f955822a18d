"""How cost grows: CNO (and FATROP beside it) against the horizon length K and the population M, and end-to-end runs."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import vehicle_from_resolved
from .bank import Bank, _resolved_case
from .harness import (
    GAP_FLOOR,
    SOLVE,
    SOLVE_ERRORS,
    _n_facets,
    _Problems,
    _rng,
    apply_settings,
    judge,
    solve_cno,
)
from .report import GAP_TOL

#: the reference solves of the scaling study, whose best feasible objective the gap is taken
#: against (fatrop_multi10 rather than ipopt_multi10: ten random starts too, at K = 80 in a
#: fraction of the time); fatrop_warm's times are recorded beside CNO's
REFERENCES = ("ipopt_warm", "fatrop_warm", "fatrop_multi10")


def _resize_warm(warm: np.ndarray, n_old: int, n_new: int) -> np.ndarray:
    if n_new <= n_old:
        return warm[:, :n_new].copy()
    return np.hstack([warm, np.zeros((warm.shape[0], n_new - n_old))])


def run_scaling(bank: Bank, per_vehicle: int, Ks=(10, 20, 40, 80), Ms=(5, 10, 20, 40), log=print,
                settings: dict | None = None, sources: list | None = None) -> pd.DataFrame:
    """CNO time and gap against K (M = 10) and M (K = 20) on navigation problems of the main
    set of the bank, and fatrop_warm's time against K (rows with solver 'fatrop_warm', M = 1).
    The reference solves (:data:`REFERENCES`) start primal-only (the recorded multipliers are
    those of K = 20), and the gap is the bench's: (J - J_best) / max(|J_best|, 1).

    ``sources`` (a list) receives one row per vehicle, K and solver family (cno: the problem's
    functions, CNO's; ipopt; fatrop) with the largest C source generated for it (see
    :data:`neuroplan.problems.codegen.GENERATED`; empty where nothing is compiled)."""
    from ..problems import codegen
    from ..vehicles import make_vehicle
    store = _Problems()
    rows = []
    chosen = []
    runs = [apply_settings(r, settings or {}) for r in bank.runs]
    for veh in dict.fromkeys(p.vehicle for p in bank.problems):
        nav = [p for p in bank.problems if p.vehicle == veh and p.kind == "navigate" and getattr(p, "set", "main") == "main"]
        idx = np.linspace(0, len(nav) - 1, min(per_vehicle, len(nav))).round().astype(int)
        chosen += [nav[i] for i in sorted(set(idx))]
    configs = [(K, 10) for K in Ks] + [(20, M) for M in Ms if M != 10]
    for K in Ks:
        for j, bp in enumerate(chosen):
            n_gen = len(codegen.GENERATED)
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
                    x = solve_cno(P, res, cache, bp.pvec, warm, _rng(j, "cno"), M).x
                results[("cno", M)] = (x, time.perf_counter() - t0)
            for s in REFERENCES:
                if s == "fatrop_warm" and (s, 1) not in cache:  # its first solve loads the compiled functions
                    with np.errstate(all="ignore"):
                        SOLVE[s](P, res, cache, bp.pvec, warm, _rng(j, s))
                    cache[(s, 1)] = True
                t0 = time.perf_counter()
                with np.errstate(all="ignore"):
                    try:
                        x = SOLVE[s](P, res, cache, bp.pvec, warm, _rng(j, s)).x
                    except SOLVE_ERRORS:  # a failed solve is an infeasible result, as in run_bank
                        x = None
                x = np.full(P.n, np.nan) if x is None else x
                results[(s, 1 if s == "fatrop_warm" else 0)] = (x, time.perf_counter() - t0)
            feas_tol = float(res["cno"]["feas_tol"])
            J = {k: judge(P, v[0], bp.pvec, feas_tol) for k, v in results.items()}
            best = min([float(j[0][0]) for j in J.values() if j[1][0]], default=float("nan"))
            for (s, M), (_x, dt) in results.items():
                if s not in ("cno", "fatrop_warm"):
                    continue
                Jv, ok = J[(s, M)]
                gap = (float(Jv[0]) - best) / max(abs(best), GAP_FLOOR) if ok[0] and math.isfinite(best) else float("nan")
                rows.append({"vehicle": bp.vehicle, "problem": bp.problem, "solver": s, "K": K, "M": M, "n": P.n,
                             "solve_time_s": dt, "gap": gap, "feasible": bool(ok[0])})
            if sources is not None:
                for owner, fname, size in codegen.GENERATED[n_gen:]:
                    sources.append({"vehicle": bp.vehicle, "K": K, "kind": bp.kind, "family": _family(owner),
                                    "function": fname, "bytes": size})
        if log is not None:
            log(f"scaling: K = {K} done")
    return pd.DataFrame(rows)


def _family(owner: str) -> str:
    """The solver family of a generated source's owner (codegen.GENERATED)."""
    return "cno" if owner == "problem" else "fatrop" if owner.startswith("fatrop") else "ipopt"


def codegen_table(sources: list) -> pd.DataFrame:
    """Per vehicle, K and family, the largest generated C source and its function (MB)."""
    if not sources:
        return pd.DataFrame(columns=["vehicle", "K", "family", "largest", "MB"])
    df = pd.DataFrame(sources)
    out = []
    for (veh, K, fam), g in df.groupby(["vehicle", "K", "family"], sort=True):
        r = g.loc[g["bytes"].idxmax()]
        out.append({"vehicle": veh, "K": int(K), "family": fam, "largest": r["function"], "MB": r["bytes"] / 1e6})
    return pd.DataFrame(out)


def scaling_table(raw: pd.DataFrame) -> pd.DataFrame:
    out = []
    if "solver" not in raw:
        raw = raw.assign(solver="cno")
    for (veh, solver, K, M), g in raw.groupby(["vehicle", "solver", "K", "M"], sort=True):
        gap = g["gap"].to_numpy()
        out.append({"vehicle": veh, "solver": solver, "K": K, "M": M, "n": int(g["n"].iloc[0]), "problems": len(g),
                    "median_s": float(g["solve_time_s"].median()), "p95_s": float(np.percentile(g["solve_time_s"], 95)),
                    "feasible": float(g["feasible"].mean()),
                    "within_1e-3": float(np.mean(np.nan_to_num(gap, nan=np.inf) <= GAP_TOL)),
                    "median_gap": float(np.nanmedian(gap)) if np.isfinite(gap).any() else float("nan")})
    return pd.DataFrame(out)


def end_to_end(cases=(("a", "uwv", 0), ("d", "asv", 0)), log=print, settings: dict | None = None) -> pd.DataFrame:
    """Wall time of full NDP runs (Procedure 1 with CNO, default settings), one per vehicle; the
    steps, solve times and accepted fraction are the planning steps' (hold steps solve nothing)."""
    from ..config import case_seed
    from ..planners.procedure import run_procedure
    from ..results.io import PHASE_HOLD
    from ..solvers import make_solver_factory
    rows = []
    for terrain, vehicle, start in cases:
        resolved = _resolved_case(terrain, vehicle, start, planner="ndp", overrides=settings)
        t0 = time.perf_counter()
        out = run_procedure(resolved, make_solver_factory(resolved), np.random.default_rng(case_seed(resolved)))
        wall = time.perf_counter() - t0
        hold = (out.steps["phase"] == PHASE_HOLD).to_numpy()  # at the goal: nothing solved
        planning = out.steps[~hold]
        st = planning["solve_time_s"].to_numpy(float)
        sim_t = float(out.trajectory["t"].iloc[-1])
        rows.append({"run": f"{terrain}-{vehicle}-s{start}", "vehicle": vehicle, "steps": len(st),
                     "holds": int(hold.sum()), "wall_s": wall,
                     "simulated_s": sim_t, "real_time_factor": wall / sim_t if sim_t > 0 else float("nan"),
                     "median_solve_s": float(np.median(st)), "p95_solve_s": float(np.percentile(st, 95)),
                     "accepted": float(planning["accepted"].astype(bool).mean())})
        if log is not None:
            log(f"end-to-end: {rows[-1]['run']}: {wall:.1f} s wall for {sim_t:.1f} s simulated")
    return pd.DataFrame(rows)


def plot_scaling(tab: pd.DataFrame, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter, NullLocator
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    if "solver" not in tab:
        tab = tab.assign(solver="cno")
    fat = tab[tab.solver == "fatrop_warm"]
    tab = tab[tab.solver == "cno"]
    for (veh, g), col in zip(tab.groupby("vehicle"), ("tab:blue", "tab:green", "tab:purple", "tab:brown"), strict=False):
        gk = g[g.M == 10].sort_values("K")
        axes[0].plot(gk["K"], gk["median_s"], "o-", color=col, label=f"{veh} CNO median")
        axes[0].plot(gk["K"], gk["p95_s"], "o--", color=col, alpha=0.5, label=f"{veh} CNO p95")
        gf = fat[fat.vehicle == veh].sort_values("K")
        if len(gf):
            axes[0].plot(gf["K"], gf["median_s"], "s:", color=col, alpha=0.8, label=f"{veh} fatrop_warm median")
        gm = g[g.K == 20].sort_values("M")
        axes[1].plot(gm["M"], gm["median_s"], "o-", color=col, label=f"{veh} median")
        axes[1].plot(gm["M"], gm["p95_s"], "o--", color=col, alpha=0.5, label=f"{veh} p95")
    Ks = sorted(set(tab.K[tab.M == 10])) or [10, 20, 40]
    Ms = sorted(set(tab.M[tab.K == 20])) or [5, 10, 20]
    for ax, xl, xs in ((axes[0], "horizon length K (M = 10)", Ks), (axes[1], "population M (K = 20)", Ms)):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(xs)
        ax.set_xticklabels([str(x) for x in xs])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.set_xlabel(xl)
        ax.set_ylabel("solve time [s]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("CNO cost against horizon length and population (FATROP, warm, beside it)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def growth_exponent(tab: pd.DataFrame, vehicle: str, axis: str, solver: str = "cno") -> float:
    """Least-squares slope of log(median time) against log(K) (CNO at M = 10, FATROP's one
    solve) or log(M) (K = 20)."""
    if "solver" in tab:
        tab = tab[tab.solver == solver]
    M_k = 10 if solver == "cno" else 1
    g = tab[(tab.vehicle == vehicle) & ((tab.M == M_k) if axis == "K" else (tab.K == 20))].sort_values(axis)
    if len(g) < 2:
        return float("nan")
    return float(np.polyfit(np.log(g[axis].to_numpy(float)), np.log(g["median_s"].to_numpy()), 1)[0])
