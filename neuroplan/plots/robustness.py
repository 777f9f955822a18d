"""Robustness sweeps' picture (issue 37 item 5): ``neuroplan robustness RESULTS_DIR...``.

Each RESULTS_DIR is an experiment or sweep folder whose runs differ in one disturbance of the
plant (SPEC §11) and its magnitude: the current's speed (m/s), a mismatch factor (the mean
of the factors a run's plant gives; 1 for the model), the position noise (m) or the slip
ratio. A run without a plant section met the model, magnitude 0 (mismatch: 1). Per vehicle,
planner and magnitude, over the runs (terrains, starts, seeds):

* ``success_rate`` with its Wilson 95 % interval (``success_lo``, ``success_hi``);
* ``collisions``: runs whose footprint touched an obstacle or left the box (metrics.json
  ``collided``, min clearance < 0);
* ``clearance_mean_m`` and ``clearance_cvar10_m``: the smallest clearance's mean and its CVaR
  over the worst 10 % of runs (the mean of the ceil(n / 10) smallest values);
* ``arrival_median_s`` with a seeded bootstrap 95 % interval, a failed run counting as
  arriving at Tp (failures are never dropped, SPEC §12).

Writes ``RESULTS_DIR/robustness.csv`` and ``RESULTS_DIR/figures/robustness.png`` (so that
``neuroplan report RESULTS_DIR`` shows it): four panels against magnitude, one line per
planner (and vehicle), with intervals.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from ..config import ConfigError
from ..results import atomic_write_text, complete_run_dirs, format_float
from .compare import _rng, bootstrap_median_ci, wilson_interval

#: disturbance -> (plant sub-section, key, unit, the model's value)
KINDS = {
    "current": ("current", "speed", "m/s", 0.0),
    "mismatch": ("mismatch", None, "factor", 1.0),
    "noise": ("noise", "position", "m", 0.0),
    "slip": ("slip", "ratio", "", 0.0),
}
CVAR_SHARE = 0.10
ROBUSTNESS_CSV = "robustness.csv"
ROBUSTNESS_PNG = "robustness.png"
COLUMNS = ("disturbance", "magnitude", "vehicle", "planner", "runs", "successes", "success_rate", "success_lo",
           "success_hi", "collisions", "clearance_mean_m", "clearance_cvar10_m", "arrival_median_s", "arrival_lo_s",
           "arrival_hi_s")


def run_kinds(plant: dict | None) -> dict[str, float]:
    """The disturbances a run's plant section gives, with their magnitudes."""
    out = {}
    for kind, (sec, key, _, _) in KINDS.items():
        v = (plant or {}).get(sec)
        if v is None:
            continue
        out[kind] = float(np.mean(list(v.values()))) if key is None else float(v[key])
    return out


def robustness_frame(exp_dir: Path) -> tuple[str, pd.DataFrame]:
    """(disturbance, one row per complete run: vehicle, planner, magnitude and its outcome)."""
    rows = []
    for d in complete_run_dirs(exp_dir):
        try:
            cfg = yaml.safe_load((d / "config.yaml").read_text())
            met = json.loads((d / "metrics.json").read_text())
        except (OSError, ValueError, yaml.YAMLError) as exc:
            raise ConfigError(d, "-", f"unreadable run folder: {exc}") from None
        tp = float(cfg["horizon"]["Tp"])
        ok = bool(met.get("success")) and met.get("status", "ok") != "unreachable"
        arr = met.get("arrival_time_s")
        clear = met.get("min_clearance_m")
        rows.append({"run_id": d.name, "vehicle": cfg["run"]["vehicle"], "planner": cfg["run"]["planner"],
                     "kinds": run_kinds(cfg.get("plant")), "success": ok,
                     "collided": bool(met.get("collided", clear is not None and clear < 0)),
                     "clearance": float("nan") if clear is None else float(clear),
                     "arrival": float(arr) if ok and arr is not None else tp})
    kinds = sorted({k for r in rows for k in r["kinds"]})
    if len(kinds) != 1:
        raise ConfigError(exp_dir, "plant", "expected runs that differ in exactly one disturbance "
                          f"(current, mismatch, noise or slip), found {', '.join(kinds) or 'none'}")
    kind = kinds[0]
    for r in rows:
        r["magnitude"] = r.pop("kinds").get(kind, KINDS[kind][3])
    return kind, pd.DataFrame(rows)


def cvar_low(values: np.ndarray, share: float = CVAR_SHARE) -> float:
    """Mean of the ceil(share n) smallest finite values (the lower tail's CVaR)."""
    v = np.sort(np.asarray(values, float)[np.isfinite(values)])
    if v.size == 0:
        return float("nan")
    return float(np.mean(v[:max(1, math.ceil(share * v.size))]))


def summarise(kind: str, runs: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    out = []
    for (veh, planner, mag), g in runs.groupby(["vehicle", "planner", "magnitude"], sort=True):
        n, k = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(k, n)
        arr = g["arrival"].to_numpy(float)
        alo, ahi = bootstrap_median_ci(arr, _rng(seed, kind, veh, planner, f"{mag:.6g}"))
        clear = g["clearance"].to_numpy(float)
        out.append({"disturbance": kind, "magnitude": float(mag), "vehicle": veh, "planner": planner, "runs": n,
                    "successes": k, "success_rate": k / n, "success_lo": lo, "success_hi": hi,
                    "collisions": int(g["collided"].sum()),
                    "clearance_mean_m": float(np.nanmean(clear)) if np.isfinite(clear).any() else float("nan"),
                    "clearance_cvar10_m": cvar_low(clear), "arrival_median_s": float(np.median(arr)),
                    "arrival_lo_s": alo, "arrival_hi_s": ahi})
    return pd.DataFrame(out, columns=list(COLUMNS))


def figure(kind: str, table: pd.DataFrame):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .common import PLANNER_LABELS

    unit = KINDS[kind][2]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8), constrained_layout=True)
    styles = ["-", "--", ":", "-."]
    vehicles = sorted(table["vehicle"].unique())
    groups = list(table.groupby(["vehicle", "planner"], sort=True))
    mags = table["magnitude"].to_numpy(float)
    span = float(np.ptp(mags)) if mags.size else 0.0
    for idx, ((veh, planner), g) in enumerate(groups):
        g = g.sort_values("magnitude")
        # lines that coincide (every planner at success 1) stay apart: a small offset in x
        x = g["magnitude"].to_numpy(float) + (idx - (len(groups) - 1) / 2) * 0.012 * (span or 1.0)
        label = f"{PLANNER_LABELS.get(planner, planner.upper())}" + (f" ({veh})" if len(vehicles) > 1 else "")
        ls = styles[vehicles.index(veh) % len(styles)]
        line = axes[0].plot(x, g["success_rate"], ls, marker="o", label=label)[0]
        c = line.get_color()
        axes[0].fill_between(x, g["success_lo"], g["success_hi"], color=c, alpha=0.15)
        axes[1].plot(x, g["collisions"] / g["runs"], ls, marker="o", color=c, label=label)
        axes[2].plot(x, g["clearance_mean_m"], ls, marker="o", color=c, label=f"{label} mean")
        axes[2].plot(x, g["clearance_cvar10_m"], ls, marker="v", color=c, alpha=0.6, label=f"{label} CVaR10")
        axes[3].plot(x, g["arrival_median_s"], ls, marker="o", color=c, label=label)
        axes[3].fill_between(x, g["arrival_lo_s"], g["arrival_hi_s"], color=c, alpha=0.15)
    xl = f"{kind} ({unit})" if unit else kind
    for ax, title in zip(axes, ("success rate (Wilson 95 %)", "share of runs that collided",
                                "smallest clearance (m): mean, CVaR 10 %", "arrival (s), median, failures at Tp"),
                         strict=True):
        ax.set_xlabel(xl + " (planners offset slightly in x)" if ax is axes[0] else xl)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.02, 1.02)
    axes[1].set_ylim(-0.02, 1.02)
    axes[2].axhline(0.0, color="k", lw=0.8)
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=6)
    fig.suptitle(f"robustness to the plant's {kind} (SPEC §11)", fontsize=10)
    return fig


def robustness_command(dirs: list[Path], seed: int = 0) -> list[pd.DataFrame]:
    """Write robustness.csv and figures/robustness.png into every folder; returns the tables."""
    tables = []
    for d in dirs:
        d = Path(d)
        if not d.is_dir() or not complete_run_dirs(d):
            raise ConfigError(d, "-", "not an experiment or sweep folder with complete runs")
    frames = [(Path(d), *robustness_frame(Path(d))) for d in dirs]  # every folder read before anything is written
    for d, kind, runs in frames:
        table = summarise(kind, runs, seed)
        atomic_write_text(d / ROBUSTNESS_CSV, table.to_csv(index=False, float_format=format_float))
        (d / "figures").mkdir(exist_ok=True)
        fig = figure(kind, table)
        fig.savefig(d / "figures" / ROBUSTNESS_PNG, dpi=110)
        import matplotlib.pyplot as plt

        plt.close(fig)
        tables.append(table)
    return tables


__all__ = ["robustness_command", "robustness_frame", "summarise", "cvar_low", "run_kinds", "KINDS"]
