"""What the paper's figures share: the runs of an experiment folder, styles, labels and
small helpers of the figure modules. Figures are drawn on ``matplotlib.figure.Figure``
objects on an Agg canvas (no pyplot state)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..config import ConfigError
from ..config.registry import PLANNER_LABELS
from ..results import (
    COMPLETE_MARKER,
    TRAJECTORY_COLUMNS,
    Run,
    complete_run_dirs,
    read_run,
)
from .terrains import GOAL_COLOR

FIGURES_DIR = "figures"


DPI = 130


FIGSIZE = (10.0, 6.0)


#: the paper's terrains, always given a panel in Figs. 5 / 10
PAPER_TERRAINS = ("a", "b", "c", "d", "e")


PLANNERS = ("ndp", "dsp")


PLANNER_LABEL = PLANNER_LABELS  # the registry's (NDP, DSP, IPOPT, a plugin's)


PLANNER_COLOR = {"ndp": "tab:blue", "dsp": "tab:orange"}


PLANNER_LW = {"ndp": 1.6, "dsp": 1.1}


#: trajectory colours of the two starts in Figs. 5 / 10 (all NDP)
START_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple")


BOUND_STYLE = dict(color="0.2", ls="--", lw=1.0)


GOAL_STYLE = dict(color=GOAL_COLOR, ls=":", lw=1.2)


VEHICLE_LABEL = {"uwv": "UWV", "asv": "ASV"}


#: (Fig. 1-4 numbers, terrain of Figs. 2-4) per vehicle model; Figs. 6-10 for the ASV
FIGURE_PLAN = {"uwv": (1, "a"), "asv": (6, "d")}


HEADING_EVERY_S = 2.0


#: mathtext symbol and unit of every trajectory column, per vehicle model
SYMBOLS: dict[str, dict[str, tuple[str, str]]] = {
    "uwv": {"x": ("x", "m"), "y": ("y", "m"), "psi": (r"\psi", "rad"),
            "omega_r": (r"\omega_R", "rad/s"), "omega_l": (r"\omega_L", "rad/s"),
            "tau_r": (r"\tau_R", "N m"), "tau_l": (r"\tau_L", "N m")},
    "asv": {"x": ("x", "m"), "y": ("y", "m"), "psi": (r"\psi", "rad"),
            "u": ("u", "m/s"), "v": ("v", "m/s"), "r": ("r", "rad/s"),
            "tau_u": (r"\tau_u", "N"), "tau_r": (r"\tau_r", "N m")},
}


def _ylabel(model: str, col: str) -> str:
    sym, unit = SYMBOLS[model][col]
    return f"${sym}$ ({unit})"


@dataclass
class ExperimentRuns:
    """The complete run folders of an experiment, indexed by (model, terrain, planner, start).

    When a key has several runs (seeds, or reruns with another config), the lowest seed wins,
    then the most recently completed folder."""

    exp_dir: Path
    runs: dict[tuple[str, str, str, int], Run] = field(default_factory=dict)
    all_runs: list[Run] = field(default_factory=list)
    unreadable: list[Path] = field(default_factory=list)

    def get(self, model: str, terrain: str, planner: str, start: int) -> Run | None:
        return self.runs.get((model, terrain, planner, int(start)))

    def of(self, model: str | None = None, terrain: str | None = None, planner: str | None = None) -> list[Run]:
        return [r for (m, t, p, _), r in sorted(self.runs.items())
                if (model is None or m == model) and (terrain is None or t == terrain)
                and (planner is None or p == planner)]

    def terrains(self, model: str) -> list[str]:
        return sorted({t for (m, t, _, _) in self.runs if m == model})


def _run_key(run: Run) -> tuple[str, str, str, int]:
    rk = run.config["run"]
    return (str(run.config["vehicle"]["model"]), str(rk["terrain"]), str(rk["planner"]), int(rk["start"]))


def load_experiment_runs(exp_dir: str | os.PathLike) -> ExperimentRuns:
    """Read every complete run folder of ``exp_dir`` (unreadable ones are listed, not fatal).
    A case of status ``unreachable`` (no route, nothing ran: experiments.driver) has nothing
    to draw and is left out."""
    exp_dir = Path(exp_dir)
    data = ExperimentRuns(exp_dir)
    ranked: dict[tuple, tuple] = {}
    for rd in complete_run_dirs(exp_dir):
        try:
            run = read_run(rd)
            key = _run_key(run)
            seed = int(run.config["run"]["seed"])
        except (ConfigError, KeyError, TypeError, ValueError):
            data.unreadable.append(rd)
            continue
        if run.metrics.get("status") == "unreachable":
            continue
        data.all_runs.append(run)
        try:
            mtime = (rd / COMPLETE_MARKER).stat().st_mtime
        except OSError:
            mtime = 0.0
        rank = (seed, -mtime, rd.name)
        if key not in ranked or rank < ranked[key][0]:
            ranked[key] = (rank, run)
    data.runs = {k: v[1] for k, v in ranked.items()}
    return data


def _new_figure(figsize=FIGSIZE) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _starts_of(data: ExperimentRuns, model: str, terrain: str) -> list[int]:
    """Starts to show: 0 and 1 (the paper's two initial states) plus any other start run."""
    have = {s for (m, t, _, s) in data.runs if m == model and t == terrain}
    return sorted(have | {0, 1})


def _missing_note(missing: list[str]) -> str:
    return f"\n(no run found for: {', '.join(missing)})" if missing else ""


def _arrival_parts(run: Run) -> tuple[str | None, float, float]:
    """('arrived T s' or None, final position error, final heading error) of a run."""
    m = run.metrics
    t_arr = m.get("arrival_time_s", float("nan"))
    arrived = f"arrived {t_arr:.1f} s" if m.get("success") and t_arr == t_arr else None
    return arrived, m.get("final_position_error_m", float("nan")), m.get("final_heading_error_rad", float("nan"))


def _arrival_text(run: Run) -> str:
    arrived, ep, eh = _arrival_parts(run)
    return arrived or (f"goal not reached by {float(run.trajectory['t'].iloc[-1]):.0f} s "
                       f"(final error {ep:.2f} m, {eh:.2f} rad)")


def _arrival_short(run: Run) -> str:
    arrived, ep, eh = _arrival_parts(run)
    return arrived or f"NOT at goal (off {ep:.2f} m, {eh:.2f} rad)"


def _split(run: Run) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    tr = run.trajectory
    return tr["t"].to_numpy(float), {c: tr[c].to_numpy(float) for c in tr.columns if c != "t"}


def _held(t: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A piecewise-constant input (row k held on [t_k, t_{k+1}); the last row never executed)
    as 'steps-post' data ending at the last time."""
    if len(t) < 2:
        return t, u
    return t, np.concatenate([u[:-1], u[-2:-1]])


def _rest_from(run: Run) -> float:
    """Time from which the run's vehicle stays at rest with zero input to the end (its last
    time if it never does): every velocity within 0.1 % of its bound scale, every executed
    input within 1e-6 of its bound."""
    t, v = _split(run)
    tau_max, nu_min, nu_max = _bounds(run)
    cols = TRAJECTORY_COLUMNS[run.config["vehicle"]["model"]]
    nu = np.column_stack([v[c] for c in cols[4:-2]])
    tau = np.column_stack([v[c] for c in cols[-2:]])
    scale = np.maximum(np.abs(nu_min), np.abs(nu_max))
    busy = np.any(np.abs(nu) > 1e-3 * scale, axis=1)
    busy[:-1] |= np.any(np.abs(tau[:-1]) > 1e-6 * tau_max, axis=1)
    idx = np.flatnonzero(busy)
    if idx.size == 0:
        return float(t[0])
    return float(t[min(int(idx[-1]) + 1, len(t) - 1)])


def _time_window(runs: list[Run]) -> tuple[float, str]:
    """Right end of a time axis: every run to its end, except a long idle tail at rest
    (more than 15 % of the axis), which is cut and described in the returned note."""
    if not runs:
        return float("nan"), ""
    ends = [float(r.trajectory["t"].iloc[-1]) for r in runs]
    rest = [_rest_from(r) for r in runs]
    t_end = max(ends)
    busy_end = max(rest)
    cut = min(t_end, max(1.08 * busy_end, busy_end + 2.0))
    if cut >= 0.85 * t_end:
        return t_end, ""
    idle = [f"{PLANNER_LABEL.get(r.config['run']['planner'], r.config['run']['planner'])} at rest "
            f"{rs:.0f}–{e:.0f} s" for r, rs, e in zip(runs, rest, ends, strict=True) if e > cut]
    return cut, "; ".join(idle) + " (not shown)"


def _bounds(run: Run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    b = run.config["vehicle"]["bounds"]
    return np.asarray(b["tau_max"], float), np.asarray(b["nu_min"], float), np.asarray(b["nu_max"], float)


def _symbol_parts(sym: str) -> tuple[str, str]:
    """r"\\tau_R" -> (r"\\tau", "R,"); a symbol without subscript -> (sym, "")."""
    if "_" in sym:
        base, sub = sym.split("_", 1)
        return base, sub + ","
    return sym, ""


def _run_label(run: Run) -> str:
    rk = run.config["run"]
    return f"{PLANNER_LABEL.get(rk['planner'], rk['planner'])} terrain ({rk['terrain']}) start {rk['start']}"
