"""Bench reports: per-solver summaries, the goals of issues 14 and 17, the time-against-gap figure.

Every judgement here uses the columns of bench.csv (SPEC §9 rev. 2) and works for any
subset of solvers: a goal that needs a solver that did not run is not evaluated (and
:func:`goals` says nothing of it), it never raises.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .harness import GAP_FLOOR, SOLVERS

#: a result within this fair gap of the best counts as the best (and beating warm IPOPT by
#: more than this counts as beating it)
GAP_TOL = 1e-3
#: a returned point is a KKT point when its violation and its KKT residual are within this
KKT_TOL = 1e-6


def _kkt_ok(g: pd.DataFrame) -> np.ndarray:
    """Rows whose point has violation <= KKT_TOL and KKT residual <= KKT_TOL (NaN: no)."""
    v = g["violation"].to_numpy(float)
    k = g["kkt"].to_numpy(float)
    return (np.nan_to_num(v, nan=np.inf) <= KKT_TOL) & (np.nan_to_num(k, nan=np.inf) <= KKT_TOL)


def summarise(df: pd.DataFrame) -> pd.DataFrame:
    out = []
    for (veh, s), g in df.groupby(["vehicle", "solver"], sort=False):
        t = g["solve_time_s"].to_numpy()
        gap = g["gap"].to_numpy(float)
        kkt = g["kkt"].to_numpy(float)
        out.append({"vehicle": veh, "solver": s, "problems": len(g),
                    "median_s": float(np.median(t)), "p95_s": float(np.percentile(t, 95)), "max_s": float(t.max()),
                    "feasible": float(g["feasible"].mean()),
                    "within_1e-3": float(np.mean(np.nan_to_num(gap, nan=np.inf) <= GAP_TOL)),
                    "median_gap": float(np.nanmedian(gap)) if np.isfinite(gap).any() else float("nan"),
                    "kkt_1e-6": float(np.mean(_kkt_ok(g))) if np.isfinite(kkt).any() else float("nan"),
                    "median_kkt": float(np.nanmedian(kkt)) if np.isfinite(kkt).any() else float("nan")})
    return pd.DataFrame(out)


def beats_warm_ipopt(df: pd.DataFrame) -> dict[str, list[str]]:
    """Problems on which some solver beats warm IPOPT by more than GAP_TOL: its fair gap is
    below warm IPOPT's by more than GAP_TOL, i.e. (J_ipopt - J) / max(|J_best|, 1) > 1e-3
    (a feasible result beats an infeasible warm IPOPT). problem -> those solvers."""
    if "ipopt_warm" not in set(df["solver"]):
        return {}
    ip = df[df.solver == "ipopt_warm"].drop_duplicates("problem").set_index("problem")
    beat: dict[str, list[str]] = {}
    for _, r in df[(df.solver != "ipopt_warm") & df["feasible"].astype(bool)].iterrows():
        if r["problem"] not in ip.index:
            continue
        g_ip = ip.at[r["problem"], "gap"]
        g_ip = np.inf if not bool(ip.at[r["problem"], "feasible"]) or not np.isfinite(g_ip) else float(g_ip)
        if g_ip - float(r["gap"]) > GAP_TOL:
            beat.setdefault(r["problem"], []).append(r["solver"])
    return dict(sorted(beat.items()))


def goals(df: pd.DataFrame) -> list[tuple[str, bool, str]]:
    """The goals of issues 14 and 17, each as (goal, met, measured), for whichever solvers ran:

    * per vehicle, CNO's point has violation <= 1e-6 and KKT residual <= 1e-6 on >= 95% of
      the problems;
    * CNO within 1e-3 (fair gap) of the best on >= 99% of the problems;
    * per vehicle, CNO's median solve time <= warm IPOPT's median, and CNO's p95 <= 2x warm
      IPOPT's p95;
    * per vehicle (issue 17), CNO's median <= fatrop_multi10's, with CNO's median set against
      every local solver's, ratio by ratio;
    * informational (always met): on how many problems, and which, any solver beats warm
      IPOPT by more than 1e-3 (:func:`beats_warm_ipopt`).
    """
    res: list[tuple[str, bool, str]] = []
    solvers = set(df["solver"])
    vehicles = list(dict.fromkeys(df["vehicle"]))
    if "cno" in solvers:
        c = df[df.solver == "cno"]
        for veh in vehicles:
            g = c[c.vehicle == veh]
            if not len(g):
                continue
            ok = _kkt_ok(g)
            res.append((f"{veh}: CNO violation <= 1e-6 and KKT residual <= 1e-6 on >= 95%", bool(ok.mean() >= 0.95),
                        f"{100 * ok.mean():.1f}% ({int(ok.sum())}/{len(g)})"))
        within = np.nan_to_num(c["gap"].to_numpy(float), nan=np.inf) <= GAP_TOL
        res.append(("CNO within 1e-3 of the best on >= 99% of the problems", bool(within.mean() >= 0.99),
                    f"{100 * within.mean():.1f}% ({int(within.sum())}/{len(c)})"))
    if {"cno", "ipopt_warm"} <= solvers:
        for veh in vehicles:
            g = df[df.vehicle == veh]
            ct = g[g.solver == "cno"]["solve_time_s"].to_numpy(float)
            it = g[g.solver == "ipopt_warm"]["solve_time_s"].to_numpy(float)
            if not len(ct) or not len(it):
                continue
            r_med = float(np.median(ct) / np.median(it))
            r_p95 = float(np.percentile(ct, 95) / np.percentile(it, 95))
            res.append((f"{veh}: CNO median <= warm IPOPT median", r_med <= 1.0,
                        f"{np.median(ct) * 1e3:.0f} ms against {np.median(it) * 1e3:.0f} ms (ratio {r_med:.2f})"))
            res.append((f"{veh}: CNO p95 <= 2 x warm IPOPT p95", r_p95 <= 2.0,
                        f"{np.percentile(ct, 95) * 1e3:.0f} ms against {np.percentile(it, 95) * 1e3:.0f} ms "
                        f"(ratio {r_p95:.2f})"))
    if {"cno", "fatrop_multi10"} <= solvers:
        for veh in vehicles:
            g = df[df.vehicle == veh]
            med = {s: float(np.median(g[g.solver == s]["solve_time_s"])) for s in SOLVERS
                   if s in solvers and (g.solver == s).any()}
            if "cno" not in med or "fatrop_multi10" not in med:
                continue
            ratios = ", ".join(f"{s} {med['cno'] / med[s]:.2f}" for s in ("fatrop_warm", "fatrop_multi10", "ipopt_warm",
                                                                           "ipopt_multi10") if s in med)
            r = med["cno"] / med["fatrop_multi10"]
            res.append((f"{veh}: CNO median <= fatrop_multi10 median (ten models against ten local solves)", r <= 1.0,
                        f"{med['cno'] * 1e3:.0f} ms against {med['fatrop_multi10'] * 1e3:.0f} ms; CNO's median over "
                        f"each solver's: {ratios}"))
    if "ipopt_warm" in solvers and len(solvers) > 1:
        beat = beats_warm_ipopt(df)
        detail = "; ".join(f"{p} ({', '.join(v)})" for p, v in beat.items()) or "none"
        res.append(("problems where any solver beats warm IPOPT by more than 1e-3 (informational)", True,
                    f"{len(beat)} of {df['problem'].nunique()}: {detail}"))
    return res


def plot_bench(df: pd.DataFrame, path: Path, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    vehicles = list(dict.fromkeys(df["vehicle"]))
    fig, axes = plt.subplots(1, max(len(vehicles), 1), figsize=(6 * max(len(vehicles), 1), 4.5), squeeze=False)
    colours = dict(zip(SOLVERS, ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown"], strict=True))
    for ax, veh in zip(axes[0], vehicles, strict=False):
        g = df[df.vehicle == veh]
        for s in SOLVERS:
            gs = g[g.solver == s]
            if not len(gs):
                continue
            gap = gs["gap"].to_numpy(float)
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
        ax.set_ylabel(f"gap (J - J_best) / max(|J_best|, {GAP_FLOOR:g}) (1e-9 floor; x = infeasible)", fontsize=8)
        ax.set_title(f"{title}{veh.upper()}: {g['problem'].nunique()} horizon problems")
        ax.legend(fontsize=8, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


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
