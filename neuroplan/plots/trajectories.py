"""Figs. 5 and 10: NDP trajectories with heading marks in terrains (a)-(e), both starts."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from .common import (
    HEADING_EVERY_S,
    PAPER_TERRAINS,
    START_COLORS,
    VEHICLE_LABEL,
    ExperimentRuns,
    _arrival_short,
    _missing_note,
    _new_figure,
    _split,
    _starts_of,
)
from .tables import routes_for_config
from .terrains import GOAL_COLOR, INFLATED_COLOR, OBSTACLE_COLOR, draw_terrain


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
    fig.missing = [f"{veh} NDP terrain {m}" for m in missing]
    fig.suptitle(f"Fig. {fig_no} — {veh} planned trajectories and heading directions in terrains "
                 f"(a)–(e), two initial states, NDP{_missing_note(missing)}")
    return fig
