"""The summary of a sweep over many worlds (issue 18): ``neuroplan worlds-summary DIR``.

Reads the run folders of an experiment or sweep folder (``results/worlds-sweep``, from
``configs/worlds-sweep.yaml``; any experiment folder works) and writes, in
``DIR/worlds-summary/`` (each file atomically):

* ``runs.csv`` -- one row per case (world x vehicle x planner x start x seed): ``status``
  (reached | failed | crashed | missing), ``reached_goal``, ``failure_reason`` and
  ``failure_detail`` (below), ``arrival_time_s``, ``arrival_ratio_ipopt`` (arrival over the
  IPOPT planner's on the same world, vehicle, start and seed, where both reached the goal),
  ``fallback_rate``, ``fallbacks``, ``n_steps``, ``solve_time_median_s``/``p95``, the final
  errors, ``route_left_m`` (grid distance phi to the goal at the end) and the world's
  difficulty for that vehicle (``tortuosity``, ``bottleneck_m``, ``constriction``,
  ``difficulty``; :mod:`neuroplan.world.worlds`, recomputed from the run's resolved terrain,
  so it equals ``difficulty_<vehicle>`` of the generator's worlds.csv);
* ``planners.csv`` -- per vehicle and planner: cases, complete, reached, success rate,
  median arrival ratio, mean fallback rate, step solve-time median and p95 (all steps of
  all runs), and the count of each failure reason;
* ``failures.csv`` and ``failures.md`` -- every case that did not reach its goal, with its
  reason and detail (the markdown file starts with the counts);
* ``summary.png`` -- one row per vehicle: success rate against difficulty (equal-count bins
  of the worlds) per planner; arrival-time ratio to IPOPT; fallback rate per run;
  solve-time distribution of the steps (ECDF); failures by reason.

Failure reasons (the run folders only: ``metrics.json``, ``steps.csv``, ``trajectory.csv``,
the resolved config; settings in ``configs/plots.yaml``, section ``worlds_summary``). A run
that missed its goal ran until its planning time Tp (Procedure 1 and DSP stop early only at
the goal); it is judged on its last ``window_s`` seconds, in this order:

1. ``solver failures`` -- at least ``failure_fraction`` of the window's steps were rejected
   (Procedure 1 executed the backup: the solver returned nothing feasible, or its point
   failed the acceptance test; DSP found no admissible rollout); the detail names the most
   frequent reason from steps.csv;
2. ``unreachable corridor`` -- at least ``failure_fraction`` of the window's steps were
   recovering: the backup had lost sight of its waypoint and headed back to the previous
   one (SPEC §4.3), so the corridor ahead was not reached;
3. ``stalled`` -- otherwise, when the route left to the goal (phi, the grid geodesic
   distance of SPEC §2 step 3, at the vehicle's inflation) shrank by less than
   ``stall_progress_m`` over the window: plans were accepted but led nowhere (at rest
   beside a waypoint, circling, or in the terminal phase short of the success test);
4. ``timed out`` -- still making progress when Tp ran out.

A case of status ``unreachable`` in its metrics.json (its start had no route to the goal for
the vehicle, so nothing ran; experiments.driver) is ``failed`` for the reason ``no route``,
its detail the routing error, its difficulty empty.
A case whose run folder holds ``traceback.txt`` (the case raised) is ``crashed``, its detail
the exception's last line; a case that ``sweep.csv`` lists without a run folder is
``missing``. Nothing is re-planned: phi and the difficulty come from the routes that
:func:`neuroplan.world.gridpath.plan_routes` rebuilds from the resolved config.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConfigError, read_yaml, terrain_from_resolved, vehicle_from_resolved
from ..config.registry import PLANNER_LABELS
from ..results import (
    CONFIG_FILE,
    atomic_write_text,
    format_float,
    is_complete,
    read_run,
)
from ..results.io import PHASE_HOLD, PHASE_TERMINAL
from ..world.worlds import bottleneck_m, difficulty, family_of

SUMMARY_DIR = "worlds-summary"
RUNS_CSV = "runs.csv"
PLANNERS_CSV = "planners.csv"
FAILURES_CSV = "failures.csv"
FAILURES_MD = "failures.md"
SUMMARY_PNG = "summary.png"
TRACEBACK_FILE = "traceback.txt"  # experiments.driver.TRACEBACK_FILE (plots may not import experiments)
SWEEP_CSV = "sweep.csv"  # experiments.sweep.SWEEP_CSV
#: failure reasons, in the order they are tested and drawn
REASONS = ("solver failures", "unreachable corridor", "stalled", "timed out", "no route", "crashed", "missing")
PLANNER_ORDER = ("ndp", "ipopt", "dsp")
PLANNER_LABEL = PLANNER_LABELS  # the registry's
PLANNER_COLOR = {"ndp": "tab:blue", "ipopt": "tab:green", "dsp": "tab:orange"}
PLANNER_STYLE = {"ndp": "o-", "ipopt": "s--", "dsp": "^:"}
VEHICLE_LABEL = {"uwv": "UWV", "asv": "ASV"}
REASON_COLOR = {"solver failures": "tab:red", "unreachable corridor": "tab:purple", "stalled": "tab:brown",
                "timed out": "tab:olive", "no route": "tab:pink", "crashed": "black", "missing": "0.7"}
RUN_COLUMNS = ("world", "family", "vehicle", "planner", "start", "seed", "run_id", "status", "reached_goal",
               "failure_reason", "failure_detail", "arrival_time_s", "arrival_ratio_ipopt", "fallback_rate",
               "fallbacks", "n_steps", "solve_time_median_s", "solve_time_p95_s", "final_position_error_m",
               "final_heading_error_rad", "t_final_s", "route_left_m", "tortuosity", "bottleneck_m",
               "constriction", "difficulty")


def summary_settings() -> dict:
    """``configs/plots.yaml``, section ``worlds_summary``, checked."""
    from ..config import as_float, as_int, data_root

    path = data_root() / "configs" / "plots.yaml"
    cfg = read_yaml(path)
    sec = cfg.get("worlds_summary") if isinstance(cfg, dict) else None
    if not isinstance(sec, dict):
        raise ConfigError(path, "worlds_summary", "missing section")
    key = "worlds_summary."
    out = {
        "window_s": as_float(sec.get("window_s"), path, key + "window_s", positive=True, limit=1e6),
        "stall_progress_m": as_float(sec.get("stall_progress_m"), path, key + "stall_progress_m", nonneg=True,
                                     limit=1e6),
        "failure_fraction": as_float(sec.get("failure_fraction"), path, key + "failure_fraction", positive=True,
                                     limit=1.0),
        "difficulty_bins": as_int(sec.get("difficulty_bins"), path, key + "difficulty_bins", minimum=1, maximum=100),
        "dpi": as_int(sec.get("dpi"), path, key + "dpi", minimum=20, maximum=600),
    }
    fs = sec.get("figsize")
    if not isinstance(fs, list) or len(fs) != 2:
        raise ConfigError(path, key + "figsize", "expected [width, height] in inches")
    out["figsize"] = tuple(as_float(v, path, f"{key}figsize[{i}]", positive=True, limit=100) for i, v in enumerate(fs))
    return out


# ----------------------------------------------------------------------------- routes
_ROUTES: dict[str, tuple] = {}


def _route_and_difficulty(config: dict):
    """(route of the run's start, its difficulty dict), cached per terrain, vehicle, geometry."""
    from ..world.gridpath import plan_routes

    key = json.dumps({k: config[k] for k in ("terrain", "vehicle", "geometry")}, sort_keys=True, default=float)
    start = int(config["run"]["start"])
    if key not in _ROUTES:
        terrain = terrain_from_resolved(config)
        vehicle = vehicle_from_resolved(config)
        routes = plan_routes(terrain, vehicle, config["geometry"])
        cell = float(config["geometry"]["grid_cell"])
        diffs = [difficulty(r, bottleneck_m(terrain, cell, r.start, r.goal)) for r in routes]
        if len(_ROUTES) > 256:
            _ROUTES.clear()
        _ROUTES[key] = (routes, diffs)
    routes, diffs = _ROUTES[key]
    return routes[start], diffs[start]


# ----------------------------------------------------------------------------- classification
def _bools(s: pd.Series) -> np.ndarray:
    return np.array([str(v).strip().lower() in ("true", "1", "yes") for v in s], dtype=bool)


@dataclass
class Verdict:
    reason: str
    detail: str
    route_left_m: float


def classify_run(config: dict, trajectory: pd.DataFrame, steps: pd.DataFrame, metrics: dict,
                 settings: dict, route) -> Verdict:
    """Why a complete run missed its goal (module docstring); reason '' when it reached it."""
    xy = trajectory[["x", "y"]].to_numpy(float)
    t = trajectory["t"].to_numpy(float)
    phi_end = float(route.phi(xy[-1]))
    if bool(metrics.get("success")):
        return Verdict("", "", phi_end)
    W = float(settings["window_s"])
    t_end = float(t[-1])
    k0 = int(np.searchsorted(t, t_end - W - 1e-9))
    phi_0 = float(route.phi(xy[k0]))
    progress = phi_0 - phi_end
    moved = float(np.sum(np.hypot(*np.diff(xy[k0:], axis=0).T))) if len(xy) - k0 > 1 else 0.0
    st = steps[pd.to_numeric(steps["t"], errors="coerce") >= t_end - W - 1e-9] if len(steps) else steps
    n = int(len(st))
    rejected = ~_bools(st["accepted"]) if n else np.zeros(0, bool)
    recovering = _bools(st["recovering"]) if n and "recovering" in st.columns else np.zeros(n, bool)
    wp_last = int(pd.to_numeric(steps["waypoint"], errors="coerce").iloc[-1]) if len(steps) else 0
    n_wp = int(route.n_waypoints)
    phase = str(steps["phase"].iloc[-1]) if len(steps) else ""
    where = (f"in the terminal phase {float(metrics.get('final_position_error_m', math.nan)):.3f} m and "
             f"{float(metrics.get('final_heading_error_rad', math.nan)):.2f} rad from the goal"
             if phase in (PHASE_TERMINAL, PHASE_HOLD) else f"waypoint {wp_last} of {n_wp}, {phi_end:.2f} m of route left")
    win = f"in the last {min(W, t_end - float(t[0])):g} s ({n} steps)"
    frac = float(settings["failure_fraction"])
    if n and rejected.mean() >= frac:
        reasons = st["reason"].fillna("").astype(str).to_numpy()[rejected] if "reason" in st.columns else []
        common = Counter(r if r else "unknown" for r in reasons).most_common(1)
        top = f", mostly '{common[0][0]}' ({common[0][1]})" if common else ""
        return Verdict("solver failures", f"{int(rejected.sum())} of {n} steps rejected {win}{top}; {where}",
                       phi_end)
    if n and recovering.mean() >= frac:
        return Verdict("unreachable corridor", f"recovering on {int(recovering.sum())} of {n} steps {win}: "
                                               f"the backup lost sight of waypoint {wp_last}; {where}", phi_end)
    if progress < float(settings["stall_progress_m"]):
        return Verdict("stalled", f"route left shrank by {progress:.3f} m (moved {moved:.2f} m) {win}; {where}",
                       phi_end)
    tp = float(config["horizon"]["Tp"])
    return Verdict("timed out", f"still progressing at Tp = {tp:g} s: route left shrank by {progress:.2f} m {win}; "
                                f"{where}", phi_end)


def _traceback_line(run_dir: Path) -> str:
    try:
        lines = [ln.strip() for ln in (run_dir / TRACEBACK_FILE).read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "traceback.txt unreadable"
    return (lines[-1] if lines else "empty traceback.txt")[:200]


# ----------------------------------------------------------------------------- collection
def _case_list(exp_dir: Path) -> list[dict]:
    """The cases: sweep.csv's rows when there is one (so missing cases show), else every run
    folder (complete, or holding a traceback)."""
    cases: dict[str, dict] = {}
    sweep = exp_dir / SWEEP_CSV
    if sweep.is_file():
        try:
            df = pd.read_csv(sweep)
        except (OSError, ValueError, pd.errors.ParserError) as exc:
            raise ConfigError(sweep, None, f"cannot read CSV: {exc}") from None
        for col in ("run_id", "terrain", "vehicle", "planner", "start", "seed"):
            if col not in df.columns:
                raise ConfigError(sweep, col, "missing column")
        for r in df.itertuples(index=False):
            cases[str(r.run_id)] = {"run_id": str(r.run_id), "world": str(r.terrain), "vehicle": str(r.vehicle),
                                    "planner": str(r.planner), "start": int(r.start), "seed": int(r.seed)}
    for p in sorted(exp_dir.iterdir()):
        if not p.is_dir() or p.name.startswith(".") or p.name in cases or p.name == SUMMARY_DIR:
            continue
        if is_complete(p) or (p / TRACEBACK_FILE).is_file():
            cases[p.name] = {"run_id": p.name}
    return list(cases.values())


def _empty_row(case: dict) -> dict:
    row = {c: math.nan for c in RUN_COLUMNS}
    row.update({"world": "", "family": "", "vehicle": "", "planner": "", "start": -1, "seed": -1, "status": "",
                "reached_goal": False, "failure_reason": "", "failure_detail": ""})
    row.update(case)
    return row


def collect(exp_dir: Path, settings: dict) -> tuple[pd.DataFrame, dict[tuple[str, str], np.ndarray]]:
    """(runs frame with RUN_COLUMNS, step solve times per (vehicle, planner))."""
    rows = []
    times: dict[tuple[str, str], list] = {}
    for case in _case_list(exp_dir):
        row = _empty_row(case)
        rd = exp_dir / case["run_id"]
        if rd.is_dir() and is_complete(rd):
            try:
                run = read_run(rd)
            except ConfigError:
                row.update(status="crashed", failure_reason="crashed", failure_detail="unreadable run folder")
                rows.append(row)
                continue
            cfg, m = run.config, run.metrics
            r = cfg["run"]
            if m.get("status") == "unreachable":  # no route for this vehicle: a failure, nothing ran (issue 38)
                row.update(world=str(r["terrain"]), vehicle=str(r["vehicle"]), planner=str(r["planner"]),
                           start=int(r["start"]), seed=int(r["seed"]), status="failed", reached_goal=False,
                           failure_reason="no route", failure_detail=str(m.get("reason", "")))
                row["family"] = family_of(row["world"])
                rows.append(row)
                continue
            route, diff = _route_and_difficulty(cfg)
            verdict = classify_run(cfg, run.trajectory, run.steps, m, settings, route)
            row.update(world=str(r["terrain"]), vehicle=str(r["vehicle"]), planner=str(r["planner"]),
                       start=int(r["start"]), seed=int(r["seed"]), status="reached" if m.get("success") else "failed",
                       reached_goal=bool(m.get("success")), failure_reason=verdict.reason,
                       failure_detail=verdict.detail, route_left_m=verdict.route_left_m,
                       **{k: m.get(k, math.nan) for k in ("arrival_time_s", "fallback_rate", "fallbacks", "n_steps",
                                                          "solve_time_median_s", "solve_time_p95_s",
                                                          "final_position_error_m", "final_heading_error_rad",
                                                          "t_final_s")},
                       **{k: diff[k] for k in ("tortuosity", "bottleneck_m", "constriction", "difficulty")})
            st = pd.to_numeric(run.steps["solve_time_s"], errors="coerce").to_numpy(float)
            times.setdefault((row["vehicle"], row["planner"]), []).append(st[np.isfinite(st)])
        elif rd.is_dir() and (rd / TRACEBACK_FILE).is_file():
            row.update(status="crashed", failure_reason="crashed", failure_detail=_traceback_line(rd))
            try:
                cfg = read_yaml(rd / CONFIG_FILE)
                r = cfg["run"]
                row.update(world=str(r["terrain"]), vehicle=str(r["vehicle"]), planner=str(r["planner"]),
                           start=int(r["start"]), seed=int(r["seed"]))
                diff = _route_and_difficulty(cfg)[1]
                row.update({k: diff[k] for k in ("tortuosity", "bottleneck_m", "constriction", "difficulty")})
            except (ConfigError, KeyError, TypeError, ValueError):
                pass
        else:
            row.update(status="missing", failure_reason="missing", failure_detail="no complete run folder")
        row["family"] = family_of(row["world"])
        rows.append(row)
    df = pd.DataFrame(rows, columns=list(RUN_COLUMNS))
    df = df.sort_values(["world", "vehicle", "planner", "start", "seed"], kind="stable").reset_index(drop=True)
    # arrival time over the IPOPT planner's on the same world, vehicle, start and seed
    ref = df[(df["planner"] == "ipopt") & df["reached_goal"].astype(bool)]
    ref = {(w, v, s, sd): a for w, v, s, sd, a in
           zip(ref["world"], ref["vehicle"], ref["start"], ref["seed"], ref["arrival_time_s"], strict=True)}
    df["arrival_ratio_ipopt"] = [
        float(a) / ref[(w, v, s, sd)] if ok and (w, v, s, sd) in ref and ref[(w, v, s, sd)] > 0 else math.nan
        for w, v, s, sd, a, ok in zip(df["world"], df["vehicle"], df["start"], df["seed"], df["arrival_time_s"],
                                      df["reached_goal"].astype(bool), strict=True)]
    return df, {k: np.concatenate(v) if v else np.zeros(0) for k, v in times.items()}


def _ordered(values) -> list[str]:
    vals = [v for v in dict.fromkeys(values) if v]
    return sorted(vals, key=lambda v: (PLANNER_ORDER.index(v) if v in PLANNER_ORDER else 99, v))


def _vehicles(df: pd.DataFrame) -> list[str]:
    vals = [v for v in dict.fromkeys(df["vehicle"]) if v]
    return sorted(vals, key=lambda v: (("uwv", "asv").index(v) if v in ("uwv", "asv") else 9, v))


def planner_table(df: pd.DataFrame, times: dict) -> pd.DataFrame:
    rows = []
    for v in _vehicles(df):
        for p in _ordered(df.loc[df["vehicle"] == v, "planner"]):
            sub = df[(df["vehicle"] == v) & (df["planner"] == p)]
            done = sub[sub["status"].isin(["reached", "failed"])]
            st = times.get((v, p), np.zeros(0))
            row = {"vehicle": v, "planner": p, "cases": len(sub), "complete": len(done),
                   "reached": int(done["reached_goal"].astype(bool).sum()),
                   "success_rate": float(done["reached_goal"].astype(bool).mean()) if len(done) else math.nan,
                   "arrival_ratio_ipopt_median": float(np.nanmedian(sub["arrival_ratio_ipopt"]))
                   if sub["arrival_ratio_ipopt"].notna().any() else math.nan,
                   "fallback_rate_mean": float(pd.to_numeric(done["fallback_rate"]).mean()) if len(done) else math.nan,
                   "solve_time_median_s": float(np.median(st)) if st.size else math.nan,
                   "solve_time_p95_s": float(np.percentile(st, 95)) if st.size else math.nan}
            for reason in REASONS:
                row[reason] = int((sub["failure_reason"] == reason).sum())
            rows.append(row)
    return pd.DataFrame(rows, columns=["vehicle", "planner", "cases", "complete", "reached", "success_rate",
                                       "arrival_ratio_ipopt_median", "fallback_rate_mean", "solve_time_median_s",
                                       "solve_time_p95_s", *REASONS])


def failures_markdown(df: pd.DataFrame, planners: pd.DataFrame, title: str) -> str:
    fail = df[df["failure_reason"] != ""]
    lines = [f"# Failures of {title}", "",
             f"{len(fail)} of {len(df)} cases did not reach the goal "
             "(reasons: neuroplan/plots/worlds.py; settings: configs/plots.yaml, worlds_summary).", "",
             "| vehicle | planner | cases | reached | " + " | ".join(REASONS) + " |",
             "|---|---|---|---|" + "---|" * len(REASONS)]
    for r in planners.itertuples(index=False):
        rr = planners.loc[(planners["vehicle"] == r.vehicle) & (planners["planner"] == r.planner)].iloc[0]
        counts = " | ".join(str(int(rr[c])) for c in REASONS)
        lines.append(f"| {VEHICLE_LABEL.get(r.vehicle, r.vehicle)} | {PLANNER_LABEL.get(r.planner, r.planner)} | "
                     f"{r.cases} | {r.reached} | {counts} |")
    lines += ["", "| world | vehicle | planner | difficulty | reason | detail | run |", "|---|---|---|---|---|---|---|"]
    for r in fail.itertuples(index=False):
        d = f"{r.difficulty:.3f}" if isinstance(r.difficulty, float) and math.isfinite(r.difficulty) else ""
        detail = str(r.failure_detail).replace("|", "\\|")
        lines.append(f"| {r.world} | {r.vehicle} | {r.planner} | {d} | {r.failure_reason} | {detail} | {r.run_id} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- figure
def _difficulty_bins(d: np.ndarray, n_bins: int) -> np.ndarray:
    """Edges of equal-count bins of the (unique) difficulties ``d``."""
    d = np.unique(d[np.isfinite(d)])
    k = max(1, min(n_bins, d.size))
    edges = np.quantile(d, np.linspace(0, 1, k + 1)) if d.size else np.array([0.0, 1.0])
    edges[0], edges[-1] = -np.inf, np.inf
    return np.unique(edges)


def figure_summary(df: pd.DataFrame, times: dict, settings: dict, title: str):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    vehicles = _vehicles(df) or ["-"]
    fig = Figure(figsize=settings["figsize"], layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(vehicles), 5, squeeze=False)
    for i, v in enumerate(vehicles):
        sub = df[df["vehicle"] == v]
        planners = _ordered(sub["planner"])
        vl = VEHICLE_LABEL.get(v, v)
        ax_s, ax_a, ax_f, ax_t, ax_r = axes[i]
        # (a) success rate against difficulty
        tasks = sub.drop_duplicates(["world", "start"])
        n_worlds = tasks["world"].nunique()
        edges = _difficulty_bins(tasks["difficulty"].to_numpy(float), settings["difficulty_bins"])
        for p in planners:
            ps = sub[(sub["planner"] == p) & sub["status"].isin(["reached", "failed"])]
            d = ps["difficulty"].to_numpy(float)
            ok = ps["reached_goal"].astype(bool).to_numpy()
            xs, ys, ns = [], [], []
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                sel = (d > lo) & (d <= hi) if np.isfinite(lo) else (d <= hi)
                if sel.any():
                    xs.append(float(np.median(d[sel])))
                    ys.append(float(ok[sel].mean()))
                    ns.append(int(sel.sum()))
            ax_s.plot(xs, ys, PLANNER_STYLE.get(p, "o-"), color=PLANNER_COLOR.get(p), label=f"{PLANNER_LABEL.get(p, p)} "
                      f"({int(ok.sum())}/{len(ok)})")
            for x, y, nn in zip(xs, ys, ns, strict=True):
                ax_s.annotate(str(nn), (x, y), textcoords="offset points", xytext=(0, 5), fontsize=7,
                              color=PLANNER_COLOR.get(p), ha="center")
        ax_s.set_ylim(-0.05, 1.1)
        ax_s.set_xlabel("difficulty (tortuosity x constriction), bin median")
        ax_s.set_ylabel(f"{vl}: success rate")
        what = f"{n_worlds} worlds" + (f", {len(tasks)} starts" if len(tasks) != n_worlds else "")
        ax_s.set_title(f"{vl}: success against difficulty ({what})")
        ax_s.legend(fontsize=8, loc="lower left")
        # (b) arrival-time ratio to IPOPT
        others = [p for p in planners if p != "ipopt"]
        data = [sub.loc[sub["planner"] == p, "arrival_ratio_ipopt"].dropna().to_numpy(float) for p in others]
        if "ipopt" in planners and any(len(x) for x in data):
            _boxes(ax_a, data, others)
            ax_a.axhline(1.0, color="0.3", ls="--", lw=1)
        else:
            ax_a.text(0.5, 0.5, "no runs that both IPOPT and\nanother planner brought to the goal",
                      ha="center", va="center", transform=ax_a.transAxes, fontsize=9)
        ax_a.set_title(f"{vl}: arrival time / IPOPT's (both reached)")
        # (c) fallback rates
        data = [pd.to_numeric(sub.loc[(sub["planner"] == p) & sub["status"].isin(["reached", "failed"]),
                                      "fallback_rate"]).dropna().to_numpy(float) for p in planners]
        _boxes(ax_f, data, planners)
        top = max((float(np.max(x)) for x in data if len(x)), default=0.0)
        ax_f.set_ylim(-0.02, max(0.1, 1.1 * top))
        ax_f.set_title(f"{vl}: fallback rate per run (rejected steps)")
        # (d) solve times
        for p in planners:
            st = np.sort(times.get((v, p), np.zeros(0)))
            if st.size:
                ax_t.step(np.maximum(st, 1e-6), np.arange(1, st.size + 1) / st.size, where="post",
                          color=PLANNER_COLOR.get(p), label=f"{PLANNER_LABEL.get(p, p)} (median {np.median(st) * 1e3:.0f} ms)")
        ax_t.set_xscale("log")
        ax_t.set_xlabel("step solve time (s)")
        ax_t.set_ylabel("fraction of steps")
        ax_t.set_title(f"{vl}: solve-time distribution")
        if ax_t.lines:
            ax_t.legend(fontsize=8, loc="lower right")
        # (e) failures by reason
        left = np.zeros(len(planners))
        for reason in REASONS:
            counts = np.array([int(((sub["planner"] == p) & (sub["failure_reason"] == reason)).sum()) for p in planners])
            if counts.any():
                ax_r.barh(range(len(planners)), counts, left=left, color=REASON_COLOR[reason], label=reason)
                left += counts
        ax_r.set_yticks(range(len(planners)), [PLANNER_LABEL.get(p, p) for p in planners])
        ax_r.set_xlabel("cases that missed the goal")
        ax_r.set_title(f"{vl}: failures by reason")
        if left.any():
            ax_r.legend(fontsize=8, loc="lower right")
        else:
            ax_r.text(0.5, 0.5, "none", ha="center", va="center", transform=ax_r.transAxes)
        for ax in axes[i]:
            ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def _boxes(ax, data: list[np.ndarray], planners: list[str]) -> None:
    pos = list(range(1, len(planners) + 1))
    keep = [(x, d, p) for x, d, p in zip(pos, data, planners, strict=True) if len(d)]
    if keep:
        bp = ax.boxplot([d for _, d, _ in keep], positions=[x for x, _, _ in keep], widths=0.5, showfliers=False)
        for k in ("medians",):
            for line in bp[k]:
                line.set_color("0.2")
        rng = np.random.default_rng(0)  # jitter of the dots only
        for x, d, p in keep:
            ax.plot(x + rng.uniform(-0.15, 0.15, len(d)), d, ".", color=PLANNER_COLOR.get(p), alpha=0.6, ms=4)
    ax.set_xticks(pos, [PLANNER_LABEL.get(p, p) for p in planners])
    ax.set_xlim(0.4, len(planners) + 0.6)


# ----------------------------------------------------------------------------- command
def write_worlds_summary(exp_dir: str | os.PathLike) -> list[Path]:
    """Write DIR/worlds-summary/ (module docstring); returns the paths written.
    ConfigError when DIR is not a folder or holds no case."""
    from .terrains import save_figure_atomic

    exp_dir = Path(exp_dir)
    if not exp_dir.is_dir():
        raise ConfigError(exp_dir, "exp_dir", "does not exist or is not a folder")
    settings = summary_settings()
    if not _case_list(exp_dir):
        raise ConfigError(exp_dir, "exp_dir", "no run folder and no sweep.csv inside (expected e.g. results/worlds-sweep)")
    out = exp_dir / SUMMARY_DIR
    if out.exists() and not out.is_dir():
        raise ConfigError(out, None, "exists and is not a folder")
    if not os.access(exp_dir, os.W_OK | os.X_OK) or (out.is_dir() and not os.access(out, os.W_OK | os.X_OK)):
        raise ConfigError(out, None, "folder is not writable")
    df, times = collect(exp_dir, settings)
    planners = planner_table(df, times)
    out.mkdir(exist_ok=True)
    paths = []
    for name, frame in ((RUNS_CSV, df), (PLANNERS_CSV, planners),
                        (FAILURES_CSV, df.loc[df["failure_reason"] != "", ["world", "family", "vehicle", "planner",
                                                                            "start", "seed", "difficulty",
                                                                            "failure_reason", "failure_detail",
                                                                            "run_id"]])):
        atomic_write_text(out / name, frame.to_csv(index=False, float_format=format_float))
        paths.append(out / name)
    title = f"{exp_dir.name}: {int(df['reached_goal'].astype(bool).sum())} of {len(df)} cases reached the goal"
    atomic_write_text(out / FAILURES_MD, failures_markdown(df, planners, exp_dir.name))
    paths.append(out / FAILURES_MD)
    fig = figure_summary(df, times, settings, title)
    save_figure_atomic(fig, out / SUMMARY_PNG, dpi=settings["dpi"])
    paths.append(out / SUMMARY_PNG)
    return paths

