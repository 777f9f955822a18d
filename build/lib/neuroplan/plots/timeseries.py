"""Figs. 2-4 and 7-9: planned inputs, velocities, positions and heading against time, NDP
and DSP, both starts, bounds drawn."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from ..results import (
    TRAJECTORY_COLUMNS,
    input_ratios,
    velocity_ratios,
)
from .common import (
    BOUND_STYLE,
    FIGSIZE,
    GOAL_STYLE,
    PLANNER_COLOR,
    PLANNER_LABEL,
    PLANNER_LW,
    PLANNERS,
    VEHICLE_LABEL,
    ExperimentRuns,
    _arrival_text,
    _bounds,
    _held,
    _missing_note,
    _new_figure,
    _split,
    _starts_of,
    _time_window,
    _ylabel,
)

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
