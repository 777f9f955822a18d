"""Bench reports: gaps, per-solver summaries, goals, the time-against-gap figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .harness import SOLVERS

GAP_TOL = 1e-3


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
