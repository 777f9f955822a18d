"""The paper's Figs. 1–10 and Table I redrawn from saved run folders (SPEC §8).

:func:`plot_experiment` reads every complete run folder of an experiment folder and writes
``figures/fig01.png`` … ``fig10.png`` and ``figures/table1.csv``:

======  =====================================================================  =========
figure  content                                                                 data
======  =====================================================================  =========
1 / 6   transient neuronal states of model (3) in the first recorded solve:     NDP, s0
        normalised inputs x, multipliers λ (inequalities) and μ (equalities),
        and the size of their change per neuronal time step (log scale)
2 / 7   executed inputs against time, one subplot per input × start            NDP, DSP
3 / 8   velocities (UWV ω_R, ω_L; ASV u, v, r)                                 NDP, DSP
4 / 9   positions x, y and heading ψ                                           NDP, DSP
5 / 10  NDP trajectories with heading marks in every terrain, both starts,     NDP
        obstacles, inflated obstacles, waypoints and discs
======  =====================================================================  =========

Figs. 1–5 are the UWV (Figs. 2–4 on terrain (a)), Figs. 6–10 the ASV (Figs. 7–9 on terrain
(d)). Nothing is re-planned: the waypoints, discs and inflated obstacles are recomputed from
each run's resolved config by :func:`neuroplan.gridpath.plan_routes` (deterministic), the
rest is read from the run folders. A missing run (no DSP runs, a terrain not yet run, no
recorded neurons) is said so in the figure's title and the figure shows what exists; no
data are made up. Bounds are dashed lines; NDP is always :data:`PLANNER_COLOR` ``['ndp']``,
DSP ``['dsp']``. PNGs are written atomically (:func:`~neuroplan.plots.terrains.save_figure_atomic`)
from ``matplotlib.figure.Figure`` objects on an Agg canvas (no pyplot state).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from ..config import ConfigError
from ..results import (
    COMPLETE_MARKER,
    TRAJECTORY_COLUMNS,
    Run,
    complete_run_dirs,
    input_ratios,
    read_run,
    velocity_ratios,
)
from .tables import routes_for_config, write_table1
from .terrains import GOAL_COLOR, INFLATED_COLOR, OBSTACLE_COLOR, draw_terrain, save_figure_atomic

FIGURES_DIR = "figures"
DPI = 130
FIGSIZE = (10.0, 6.0)
#: the paper's terrains, always given a panel in Figs. 5 / 10
PAPER_TERRAINS = ("a", "b", "c", "d", "e")
PLANNERS = ("ndp", "dsp")
PLANNER_LABEL = {"ndp": "NDP", "dsp": "DSP"}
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


# ============================================================================ data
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
    """Read every complete run folder of ``exp_dir`` (unreadable ones are listed, not fatal)."""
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


def _arrival_text(run: Run) -> str:
    m = run.metrics
    t_arr = m.get("arrival_time_s", float("nan"))
    if m.get("success") and t_arr == t_arr:
        return f"arrived {t_arr:.1f} s"
    ep, eh = m.get("final_position_error_m", float("nan")), m.get("final_heading_error_rad", float("nan"))
    return (f"goal not reached by {float(run.trajectory['t'].iloc[-1]):.0f} s "
            f"(final error {ep:.2f} m, {eh:.2f} rad)")


def _arrival_short(run: Run) -> str:
    m = run.metrics
    t_arr = m.get("arrival_time_s", float("nan"))
    if m.get("success") and t_arr == t_arr:
        return f"arrived {t_arr:.1f} s"
    ep, eh = m.get("final_position_error_m", float("nan")), m.get("final_heading_error_rad", float("nan"))
    return f"NOT at goal (off {ep:.2f} m, {eh:.2f} rad)"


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


# ============================================================================ Figs. 1 / 6
def _first_recorded_solve(neurons: dict[str, np.ndarray]) -> str | None:
    idx = sorted(int(k[len("solve"):-2]) for k in neurons
                 if k.startswith("solve") and k.endswith("_x") and k[len("solve"):-2].isdigit())
    for k in idx:
        if f"solve{k}_t" in neurons:
            return f"solve{k}"
    return "terminal" if "terminal_x" in neurons and "terminal_t" in neurons else None


def _solve_step(run: Run, key: str) -> str:
    """Where in the receding-horizon procedure the recorded solve happened (from steps.csv)."""
    st = run.steps
    if key.startswith("solve"):
        k = int(key[len("solve"):])
        if k < len(st):
            row = st.iloc[k]
            return f"{row['phase']} step at t = {float(row['t']):.1f} s, waypoint {int(row['waypoint'])}"
        return f"solve {k}"
    term = st[st["phase"].astype(str) == "terminal"]
    if len(term):
        return f"first terminal step at t = {float(term['t'].iloc[0]):.1f} s"
    return "terminal problem (5)"


def figure_neurons(data: ExperimentRuns, model: str, terrain: str, fig_no: int) -> Figure:
    """Fig. 1 / 6: transient neuronal states of the best model in the first recorded solve."""
    veh = VEHICLE_LABEL.get(model, model.upper())
    fig = _new_figure()
    note = ""
    run = data.get(model, terrain, "ndp", 0)
    if run is None or _first_recorded_solve(run.neurons) is None:
        wanted = (f"NDP terrain ({terrain}) start 0 has no recorded neurons" if run is not None
                  else f"no NDP run of terrain ({terrain}) start 0")
        # any other NDP run of the vehicle with recorded neurons, same terrain first
        cands = sorted(data.of(model, planner="ndp"),
                       key=lambda r: (r.config["run"]["terrain"] != terrain, int(r.config["run"]["start"])))
        run = next((r for r in cands if _first_recorded_solve(r.neurons) is not None), None)
        note = f"\n({wanted}; " + ("showing " + _run_label(run) + ")" if run is not None else "no NDP run has neurons)")
    title = f"Fig. {fig_no} — {veh} transient neuronal states of model (3)"
    if run is None:
        fig.suptitle(title + note)
        ax = fig.subplots()
        ax.text(0.5, 0.5, "no NDP run with recorded neuronal states", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    key = _first_recorded_solve(run.neurons)
    nz = run.neurons
    t = np.asarray(nz[f"{key}_t"], float).ravel()
    x = np.asarray(nz[f"{key}_x"], float)
    lam = np.asarray(nz.get(f"{key}_lam", np.zeros((len(t), 0))), float).reshape(len(t), -1)
    mu = np.asarray(nz.get(f"{key}_mu", np.zeros((len(t), 0))), float).reshape(len(t), -1)
    cols = TRAJECTORY_COLUMNS[model]
    inputs = cols[-2:]
    m = len(inputs)
    K = x.shape[1] // m if x.shape[1] % m == 0 else None
    fig.suptitle(f"{title}, terrain ({run.config['run']['terrain']}), start {run.config['run']['start']}: "
                 f"{_solve_step(run, key)}{note}")
    gs = fig.add_gridspec(2, 2, height_ratios=[1.15, 1.0])
    ax_x = fig.add_subplot(gs[0, :])
    ax_m = fig.add_subplot(gs[1, 0], sharex=ax_x)
    ax_r = fig.add_subplot(gs[1, 1], sharex=ax_x)
    # (a) normalised inputs x[k*m + j] = tau_{k,j} / tau_max_j, shaded by k
    cmaps = ("Blues", "Purples")
    from matplotlib import colormaps
    handles = []
    if K is not None:
        for j in range(m):
            cm = colormaps[cmaps[j % len(cmaps)]]
            for k in range(K):
                ax_x.plot(t, x[:, k * m + j], color=cm(0.35 + 0.6 * k / max(K - 1, 1)), lw=0.7)
            base, sub = _symbol_parts(SYMBOLS[model][inputs[j]][0])
            handles.append(Line2D([], [], color=cm(0.75), lw=1.5,
                                  label=rf"${base}_{{{sub}k}} / {base}_{{{sub}\max}}$, k = 1…{K} (light → dark)"))
    else:
        for i in range(x.shape[1]):
            ax_x.plot(t, x[:, i], lw=0.7)
    ax_x.set_ylabel("normalised input x (–)")
    ax_x.set_ylim(-1.08, 1.08)
    ax_x.axhline(1.0, **BOUND_STYLE)
    ax_x.axhline(-1.0, **BOUND_STYLE)
    handles.append(Line2D([], [], label=r"$\Omega = [-1, 1]$", **BOUND_STYLE))
    ax_x.legend(handles=handles, loc="upper right", fontsize=8, ncol=3)
    ax_x.set_title(f"(a) {x.shape[1]} neurons of the primal layer (best of the CNO models)", fontsize=10)
    ax_x.grid(alpha=0.3)
    # (b) multipliers
    mh = []
    if lam.shape[1]:
        for i in range(lam.shape[1]):
            ax_m.plot(t, lam[:, i], color="tab:red", lw=0.6, alpha=0.7)
        nact = int(np.sum(np.abs(lam).max(axis=0) > 0))
        mh.append(Line2D([], [], color="tab:red", lw=1.2, label=rf"$\lambda$ ({lam.shape[1]}, {nact} ever > 0)"))
    if mu.shape[1]:
        for i in range(mu.shape[1]):
            ax_m.plot(t, mu[:, i], color="k", lw=1.4, ls="-.")
        mh.append(Line2D([], [], color="k", lw=1.4, ls="-.", label=rf"$\mu$ ({mu.shape[1]})"))
    ax_m.legend(handles=mh, fontsize=8, loc="best")
    ax_m.set_ylabel(r"multipliers $\lambda$, $\mu$ (–)")
    ax_m.set_xlabel("neuronal time t (s)")
    ax_m.set_title(r"(b) dual layer: $\lambda$ (inequalities), $\mu$ (equalities)", fontsize=10)
    ax_m.grid(alpha=0.3)
    # (c) convergence: size of the change per neuronal time step
    if len(t) > 1:
        dt = np.where(np.diff(t) > 0, np.diff(t), 1.0)
        dx = np.abs(np.diff(x, axis=0)).max(axis=1) / dt
        ax_r.semilogy(t[1:], np.where(dx > 0, dx, np.nan), color="tab:blue", lw=1.4,
                      label=r"primal: $\max_i |\Delta x_i| / \Delta t$")
        for arr, lab, col, mk in ((lam, r"\lambda", "tab:red", "o"), (mu, r"\mu", "k", "x")):
            if arr.shape[1]:
                d = np.abs(np.diff(arr, axis=0)).max(axis=1) / dt
                ax_r.semilogy(t[1:], np.where(d > 0, d, np.nan), ls="none", marker=mk, ms=4.5, color=col, mfc="none",
                              label=rf"dual update: $\max_i |\Delta {lab}_i| / \Delta t$")
        tol = run.config.get("neuro", {}).get("tol")
        if tol:
            ax_r.axhline(float(tol), color="0.4", ls=":", lw=1.0, label=f"stopping tolerance {float(tol):g}")
        lo, hi = ax_r.get_ylim()
        ax_r.set_ylim(lo, hi * 3e3)  # head room for the legend
        ax_r.legend(fontsize=7.5, loc="upper right", ncol=2)
    ax_r.set_xlabel("neuronal time t (s)")
    ax_r.set_ylabel("rate of change (1/s)")
    ax_r.set_title("(c) convergence: change per neuronal time step (log)", fontsize=10)
    ax_r.grid(alpha=0.3, which="both")
    return fig


def _symbol_parts(sym: str) -> tuple[str, str]:
    """r"\\tau_R" -> (r"\\tau", "R,"); a symbol without subscript -> (sym, "")."""
    if "_" in sym:
        base, sub = sym.split("_", 1)
        return base, sub + ","
    return sym, ""


def _run_label(run: Run) -> str:
    rk = run.config["run"]
    return f"{PLANNER_LABEL.get(rk['planner'], rk['planner'])} terrain ({rk['terrain']}) start {rk['start']}"


# ============================================================================ Figs. 2–4 / 7–9
KINDS = {
    "inputs": "planned inputs",
    "velocities": "planned velocities",
    "positions": "planned positions and heading",
}


def _kind_columns(model: str, kind: str) -> list[str]:
    cols = list(TRAJECTORY_COLUMNS[model])
    if kind == "inputs":
        return cols[-2:]
    if kind == "velocities":
        return cols[4:-2]
    return ["x", "y", "psi"]


def figure_timeseries(data: ExperimentRuns, model: str, terrain: str, kind: str, fig_no: int) -> Figure:
    """Figs. 2–4 / 7–9: ``kind`` ('inputs', 'velocities', 'positions') against time, one
    subplot per component × start, NDP and DSP on the same axes, bounds dashed.

    Inputs are drawn as held (steps) on [t_k, t_{k+1}); the last trajectory row's input is
    never executed and not drawn. Each input / velocity panel states max |value| / bound of
    every planner (> 1: the bound is exceeded); each column's title states the outcome of
    every run. A long tail in which every shown run is at rest is cut from the time axis and
    the title says so."""
    veh = VEHICLE_LABEL.get(model, model.upper())
    cols = _kind_columns(model, kind)
    starts = _starts_of(data, model, terrain)
    missing = []
    for p in PLANNERS:
        lacking = [s for s in starts if data.get(model, terrain, p, s) is None]
        if len(lacking) == len(starts):
            missing.append(f"{PLANNER_LABEL[p]} (any start)")
        else:
            missing += [f"{PLANNER_LABEL[p]} start {s}" for s in lacking]
    fig = _new_figure((FIGSIZE[0], max(FIGSIZE[1], 2.2 * len(cols))))
    fig.suptitle(f"Fig. {fig_no} — {veh} {KINDS[kind]}, terrain ({terrain}): NDP vs DSP{_missing_note(missing)}")
    axes = fig.subplots(len(cols), len(starts), sharex="col", squeeze=False)
    legend: dict[str, object] = {}
    for c, s in enumerate(starts):
        runs = {p: data.get(model, terrain, p, s) for p in PLANNERS}
        present = {p: r for p, r in runs.items() if r is not None}
        ref = next(iter(present.values()), None)
        t_cut, cut_note = _time_window(list(present.values()))
        if ref is not None:
            st = np.asarray(ref.config["terrain"]["starts"][s], float)
            lines = [f"start {s}: ({st[0]:g} m, {st[1]:g} m, {st[2]:.2f} rad)"]
            lines += [f"{PLANNER_LABEL[p]}: {_arrival_text(r)}" for p, r in present.items()]
            if cut_note:
                lines.append(cut_note)
            axes[0, c].set_title("\n".join(lines), fontsize=8.5)
        else:
            axes[0, c].set_title(f"start {s}: no run", fontsize=9)
        for i, col in enumerate(cols):
            ax = axes[i, c]
            j = cols.index(col)
            lo_hi: list[float] = []
            ratios: list[str] = []
            for p, run in present.items():
                t, v = _split(run)
                y = v[col]
                style = dict(color=PLANNER_COLOR[p], lw=PLANNER_LW[p], zorder=3 if p == "ndp" else 2)
                shown = t <= t_cut + 1e-9
                if kind == "inputs":
                    tau_max = _bounds(run)[0]
                    ratio = float(np.max(input_ratios(y[:-1], tau_max[j]))) if len(y) > 1 else float("nan")
                    t, y = _held(t, y)
                    (h,) = ax.step(t, y, where="post", **style)
                    ratios.append(f"{PLANNER_LABEL[p]} {ratio:.2f}")
                elif kind == "velocities":
                    _, nu_min, nu_max = _bounds(run)
                    ratio = float(np.max(velocity_ratios(y, nu_min[j], nu_max[j])))
                    (h,) = ax.plot(t, y, **style)
                    ratios.append(f"{PLANNER_LABEL[p]} {ratio:.2f}")
                else:
                    if col == "psi":
                        y = np.unwrap(y)
                    (h,) = ax.plot(t, y, **style)
                legend.setdefault(PLANNER_LABEL[p], h)
                lo_hi += [float(np.min(y[shown])), float(np.max(y[shown]))]
            top_room = 0.08
            if ref is not None:
                tau_max, nu_min, nu_max = _bounds(ref)
                bounds = ((-tau_max[j], tau_max[j]) if kind == "inputs" else
                          (nu_min[j], nu_max[j]) if kind == "velocities" else ())
                for b in bounds:
                    legend.setdefault("bounds", ax.axhline(b, **BOUND_STYLE))
                lo_hi += [float(b) for b in bounds]
                if kind == "positions":
                    g = np.asarray(ref.config["terrain"]["goal"], float)
                    gv = g[{"x": 0, "y": 1, "psi": 2}[col]]
                    if col == "psi":
                        # the goal heading on the branch nearest the unwrapped final headings
                        finals = [np.unwrap(r.trajectory["psi"].to_numpy(float))[-1] for r in present.values()]
                        gv = g[2] + 2 * math.pi * round((float(np.mean(finals)) - g[2]) / (2 * math.pi))
                    legend.setdefault("goal", ax.axhline(gv, **GOAL_STYLE))
                    lo_hi.append(float(gv))
                if ratios:
                    ax.text(0.99, 0.97, "max |·|/bound: " + ", ".join(ratios), transform=ax.transAxes, ha="right",
                            va="top", fontsize=7.5, bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.7", alpha=0.9),
                            zorder=5)
                    top_room = 0.3
            if lo_hi:
                lo, hi = min(lo_hi), max(lo_hi)
                span = hi - lo if hi > lo else max(abs(hi), 1e-3)
                ax.set_ylim(lo - 0.08 * span, hi + top_room * span)
            else:
                ax.text(0.5, 0.5, "no run", ha="center", va="center", transform=ax.transAxes, color="0.4")
            ax.set_ylabel(_ylabel(model, col))
            ax.grid(alpha=0.3)
            if t_cut == t_cut:
                ax.set_xlim(-0.01 * t_cut, t_cut)
        axes[-1, c].set_xlabel("time t (s)")
    order = [PLANNER_LABEL[p] for p in PLANNERS] + ["bounds", "goal"]
    legend = {k: legend[k] for k in order if k in legend}
    if legend:
        fig.legend(list(legend.values()), list(legend.keys()), loc="outside lower center", ncol=len(legend),
                   fontsize=9, frameon=False)
    return fig


# ============================================================================ Figs. 5 / 10
def _heading_marks(ax, t: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray, length: float, color) -> None:
    """Small arrows along the trajectory every HEADING_EVERY_S seconds (plus the last state)."""
    if len(t) == 0:
        return
    marks = np.floor((t - t[0]) / HEADING_EVERY_S + 1e-9)
    cand = np.unique(np.append(np.flatnonzero(np.diff(marks, prepend=-1) > 0), len(t) - 1))
    # a mark where the vehicle has neither moved half an arrow nor turned 0.5 rad since the
    # previous one adds only clutter (slow vehicles, waiting at rest)
    idx = [int(cand[0])]
    for k in cand[1:]:
        j = idx[-1]
        moved = math.hypot(x[k] - x[j], y[k] - y[j]) >= 0.5 * length
        turned = abs(math.remainder(psi[k] - psi[j], 2 * math.pi)) >= 0.5
        if moved or turned or k == cand[-1]:
            idx.append(int(k))
    idx = np.asarray(idx)
    ax.quiver(x[idx], y[idx], length * np.cos(psi[idx]), length * np.sin(psi[idx]), angles="xy", scale_units="xy",
              scale=1.0, color=color, width=0.006, headwidth=3.5, headlength=4.0, headaxislength=3.5, zorder=7)


def figure_trajectories(data: ExperimentRuns, model: str, fig_no: int) -> Figure:
    """Fig. 5 / 10: NDP trajectories in every terrain, both starts, with heading marks,
    obstacles, inflated obstacles, waypoints and discs."""
    veh = VEHICLE_LABEL.get(model, model.upper())
    terrains = sorted(set(PAPER_TERRAINS) | set(data.terrains(model)),
                      key=lambda n: (n not in PAPER_TERRAINS, n))
    n = len(terrains)
    ncols = 3 if n + 1 <= 6 else 4
    nrows = math.ceil((n + 1) / ncols)
    fig = _new_figure((12.0, 4.0 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    missing: list[str] = []
    n_ok = n_runs = 0
    min_clear = math.inf
    for ax, name in zip(axes, terrains, strict=False):
        ndp = {s: data.get(model, name, "ndp", s) for s in _starts_of(data, model, name)}
        any_run = next(iter(r for r in ndp.values() if r is not None), None)
        if any_run is None:
            any_run = next(iter(data.of(model, terrain=name)), None)
        if any_run is None:
            missing.append(f"({name})")
            ax.text(0.5, 0.5, f"terrain ({name}):\nno {veh} run", ha="center", va="center", transform=ax.transAxes,
                    color="0.4")
            ax.set_axis_off()
            continue
        routes = routes_for_config(any_run.config)
        draw_terrain(ax, routes[0], show=("box", "inflated", "obstacles", "goal"))
        terrain_box = routes[0].terrain.box
        span = max(terrain_box[1] - terrain_box[0], terrain_box[3] - terrain_box[2])
        lines = []
        for s, run in ndp.items():
            if s >= len(routes):
                continue
            color = START_COLORS[s % len(START_COLORS)]
            if run is None:
                if s < 2:
                    missing.append(f"({name}) start {s}")
                    lines.append(f"s{s}: no NDP run")
                continue
            route = routes_for_config(run.config)[s]
            for p, r in zip(route.waypoints, route.radii, strict=True):
                ax.add_patch(Circle(p, r, facecolor=color, alpha=0.22, edgecolor=color, lw=0.8, zorder=4))
            ax.plot(route.waypoints[:, 0], route.waypoints[:, 1], "o", color=color, ms=3.0, mec="k", mew=0.4, zorder=5)
            t, v = _split(run)
            ax.plot(v["x"], v["y"], color=color, lw=1.4, zorder=6)
            _heading_marks(ax, t, v["x"], v["y"], v["psi"], 0.035 * span, color)
            st = route.start
            ax.plot(st[0], st[1], "s", color=color, mec="k", mew=0.6, ms=6, zorder=8)
            mclr = float(run.metrics.get("min_clearance_m", float("nan")))
            n_runs += 1
            n_ok += bool(run.metrics.get("success"))
            if mclr == mclr:
                min_clear = min(min_clear, mclr)
            lines.append(f"s{s}: {_arrival_short(run)}, clearance {mclr:.2f} m")
        ax.set_title(f"terrain ({name})\n" + "\n".join(lines), fontsize=8.5)
        ax.tick_params(labelsize=8)
        ax.xaxis.label.set_size(9)
        ax.yaxis.label.set_size(9)
    for ax in axes[n:]:
        ax.set_axis_off()
    leg_ax = axes[n]
    handles = [
        Patch(facecolor=OBSTACLE_COLOR, edgecolor="k", label="obstacle"),
        Patch(facecolor=INFLATED_COLOR, edgecolor="0.55", ls="--", label="inflated obstacle"),
    ]
    for s in (0, 1):
        c = START_COLORS[s]
        handles += [
            Line2D([], [], color=c, lw=1.4, label=f"NDP trajectory, start {s}"),
            Line2D([], [], color=c, marker="o", ls="none", mec="k", mew=0.4, ms=4,
                   label=f"waypoints and discs, start {s}"),
        ]
    handles += [
        Line2D([], [], color="0.3", marker=r"$\rightarrow$", ls="none", ms=12,
               label=f"heading, every {HEADING_EVERY_S:g} s while moving"),
        Line2D([], [], color="0.5", marker="s", ls="none", mec="k", ms=6, label="start position"),
        Line2D([], [], color=GOAL_COLOR, marker="*", ls="none", ms=10, label="goal"),
    ]
    leg_ax.legend(handles=handles, loc="upper left", fontsize=9, frameon=False)
    summary = f"NDP runs shown: {n_runs}, reached the goal: {n_ok}"
    if n_runs:
        summary += f"\nsmallest clearance to obstacles\nand walls: {min_clear:.3f} m" + (
            " (collision-free)" if min_clear > 0 else " (COLLISION)")
    leg_ax.text(0.0, 0.02, summary, transform=leg_ax.transAxes, fontsize=9, va="bottom")
    fig.suptitle(f"Fig. {fig_no} — {veh} planned trajectories and heading directions in terrains "
                 f"(a)–(e), two initial states, NDP{_missing_note(missing)}")
    return fig


# ============================================================================ all
def plot_experiment(exp_dir: Path) -> list[Path]:
    """Redraw Figs. 1–10 and Table I of an experiment from its saved run folders.

    Writes ``exp_dir/figures/fig01.png`` … ``fig10.png`` and ``exp_dir/figures/table1.csv``
    (each atomically) and returns their paths in that order. Raises
    :class:`~neuroplan.config.ConfigError` when ``exp_dir`` holds no readable complete run folder.
    """
    exp_dir = Path(exp_dir)
    if not exp_dir.is_dir():
        raise ConfigError(exp_dir, None, "experiment folder does not exist")
    data = load_experiment_runs(exp_dir)
    if not data.all_runs:
        raise ConfigError(exp_dir, None, "no complete run folder to plot")
    out_dir = exp_dir / FIGURES_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for model in ("uwv", "asv"):
        first, terrain = FIGURE_PLAN[model]
        figs = [
            figure_neurons(data, model, terrain, first),
            figure_timeseries(data, model, terrain, "inputs", first + 1),
            figure_timeseries(data, model, terrain, "velocities", first + 2),
            figure_timeseries(data, model, terrain, "positions", first + 3),
            figure_trajectories(data, model, first + 4),
        ]
        for k, fig in enumerate(figs):
            out = out_dir / f"fig{first + k:02d}.png"
            save_figure_atomic(fig, out, dpi=DPI)
            written.append(out)
    written.append(write_table1(out_dir, data.all_runs))
    return written
