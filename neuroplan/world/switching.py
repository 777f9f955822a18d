"""Waypoint and phase switching on a route (SPEC §4.3), shared by the closed-loop runner
(:mod:`neuroplan.sim.runner`), Procedure 1 and DSP.

Waypoint switching (:func:`switch_ready`): move on from p_i to p_{i+1} when the vehicle
or the committed trajectory's end (Procedure 1: the backup's) is within r_i of p_i and
that trajectory (every node after the present) is a feasible point of the next waypoint's
constraints (4d) and (4f): its nodes lie in the cells of segments i..i+2 and its end in a
cell that contains p_{i+1}. A planner that commits to nothing (DSP) gives its present
position as the only node. :func:`terminal_ready`: the terminal phase starts at the last
waypoint, the vehicle in its disc and the committed end in a cell that contains the goal.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .geometry import Cell, G_numpy, cells_for_waypoint, smoothing_margin

#: tolerance (m) of "G <= 0" in the switching and recovery decisions: rounding only
G_TOL_M = 1e-12


def anchor_mask(cells: Sequence[Cell], anchor, beta: float) -> np.ndarray:
    """0/1 mask of the cells that contain ``anchor`` with the smoothing margin m_s."""
    m_s = smoothing_margin(beta)
    a = np.asarray(anchor, float)[:2]
    mask = np.array([1.0 if c.contains(a, m_s) else 0.0 for c in cells])
    if not mask.any():  # cannot happen for waypoints and the start (corridors hold them with margin)
        k = int(np.argmax([c.slack(a) for c in cells]))
        mask[k] = 1.0
    return mask


def G_f(p, cells: Sequence[Cell], mask: np.ndarray, beta: float):
    """(4f)'s smooth membership function over the masked cells (m); <= 0 inside one of them."""
    sel = [c for c, w in zip(cells, mask, strict=True) if w > 0]
    return G_numpy(p, sel, beta)


def backup_fits(route, j: int, nodes_xy: np.ndarray, beta: float, tol_m: float = 0.0) -> bool:
    """The backup (node positions after the present, (k, 2)) is feasible for waypoint j's
    (4d) and its end for (4f), to ``tol_m`` metres (the feasibility tolerance of the plan it
    comes from): the cells of segments j-1..j+1 hold every node, and a cell that contains
    p_j holds the end."""
    cells = cells_for_waypoint(route.cells, j)
    if nodes_xy.shape[0] and np.max(G_numpy(nodes_xy, cells, beta)) > G_TOL_M + tol_m:
        return False
    mask = anchor_mask(cells, route.waypoints[j], beta)
    end = nodes_xy[-1] if nodes_xy.shape[0] else None
    return end is not None and float(G_f(end, cells, mask, beta)) <= G_TOL_M + tol_m


def switch_ready(route, i: int, p_now, nodes_xy: np.ndarray, beta: float, tol_m: float = 0.0) -> bool:
    """Move on from waypoint i (0-based, i <= N - 2) to i + 1 (see the module docstring)."""
    wp, r = np.asarray(route.waypoints[i], float), float(route.radii[i])
    near = min(float(np.hypot(*(np.asarray(p_now, float)[:2] - wp))),
               float(np.hypot(*(nodes_xy[-1] - wp))) if nodes_xy.shape[0] else np.inf) <= r
    return near and backup_fits(route, i + 1, nodes_xy, beta, tol_m)


def terminal_ready(route, i: int, p_now, end_xy, beta: float, tol_m: float = 0.0) -> bool:
    """Enter the terminal phase: at the last waypoint (the goal), p(t) in its disc, and the
    backup's end in a cell that contains the goal."""
    N = route.n_waypoints
    if i != N - 1:
        return False
    goal = np.asarray(route.goal, float)[:2]
    if float(np.hypot(*(np.asarray(p_now, float)[:2] - goal))) > float(route.radii[-1]):
        return False
    cells = cells_for_waypoint(route.cells, N - 1)
    return float(G_f(np.asarray(end_xy, float)[:2], cells, anchor_mask(cells, goal, beta), beta)) <= G_TOL_M + tol_m


__all__ = ["G_TOL_M", "anchor_mask", "G_f", "backup_fits", "switch_ready", "terminal_ready"]
