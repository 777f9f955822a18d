"""Acceptance inside the horizon problem: (4f), (4g), recovery and waypoint switching
(SPEC §3 "Acceptance inside the problem (revision 2)", §4.3).

The functions here are shared by Procedure 1 (``procedure.py``, NDP and the IPOPT planner)
and the DSP baseline (``solvers/sampling.py``); they are candidates for a
``planners/common`` module.

Per receding-horizon step of problem (4) toward waypoint p_i (0-based ``i`` here):

* the *anchor* of (4f)/(4g) is p_i; the cells of (4f) are those of the problem's cell set
  (segments i-1, i, i+1) that contain the anchor with the smoothing margin m_s
  (:func:`anchor_mask`), for a waypoint the two corridors that end and start there;
* (4f): G_f(p_K) <= f_rhs, G_f the smooth conservative cell-membership function of (4d)
  over those cells only (:func:`G_f`); G_f(p) <= tol implies p lies in a convex cell that
  contains the anchor (up to tol), so p sees the anchor through free space;
* (4g): V_s(z_K) <= v_ref, V_s the smooth progress measure (:func:`progress_value`) and
  v_ref its value at the end of the extended backup;
* the extended backup is built toward the anchor by the auxiliary control. G_f is
  star-shaped about the anchor (along a segment toward a point that lies in every cell of
  the mask with margin ln 2/beta, G_f never rises above the larger of its end values:
  sum_k exp(-beta g_k) is bounded below by a product of powers of its end values, g_k the
  convex smax of cell k), so a backup whose end satisfies (4f) keeps satisfying it after
  the extension, up to the ASV's unactuated sway drift. If the extension toward p_i does not
  end inside the cells of p_i (the backup has lost sight of p_i) the step is *recovering*:
  the anchor becomes p_{i-1} (the start for i = 0), the auxiliary control heads there, and
  (4f)/(4g) refer to that anchor (what the recovery branch of §4.3 accepts: progress toward a
  point that sees p_i);
* f_rhs = max(-delta, G_f(end of the extended backup)), delta = :func:`f_margin_m` (the
  ASV's sway drift after "rest" plus the smoothing gap between (4d) and (4f)): the plan's
  end is asked to lie delta inside the anchor's cells, or no worse than the extended
  backup's end (so that the extended backup stays a feasible point in every case).

Hence the rule of SPEC §3: the extended backup satisfies (4a)-(4g), and a plan that
satisfies them to the feasibility tolerance passes :func:`acceptance_reason` (dense
check, (4f) and (4g) re-evaluated in numpy to the same tolerance).

Waypoint switching (:func:`switch_ready`): move on from p_i to p_{i+1} when the vehicle
or the backup's end is within r_i of p_i and the backup (every node after the present) is
a feasible point of the next waypoint's constraints (4d) and (4f): its nodes lie in the
cells of segments i..i+2 and its end in a cell that contains p_{i+1}. A vehicle beside its
waypoint whose backup already sees the next waypoint therefore moves on, and a switch
never leaves the backup infeasible (no recovery is needed after a switch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..world.geometry import cells_for_waypoint
from ..world.switching import G_TOL_M, G_f, anchor_mask, backup_fits, switch_ready, terminal_ready


def rest_drift_m(V) -> float:
    """Bound (m) on how far an unactuated velocity still moves the vehicle after a plan ends
    "at rest": the ASV's sway |v_K| <= tol decays through damping alone while u, r stay 0
    (the auxiliary control turns with u = 0 or drives with r = 0), m22 v' = -(d0 + d1|v|) v,
    so the drift is at most m22 tol / d0 (0.0099 m for the defaults). 0 for the UWV."""
    if getattr(V, "model", "") != "asv":
        return 0.0
    tol = max((t for j, t in V.terminal_tol), default=0.0)
    return float(V.m22 * tol / V.d22[0])


def f_margin_m(V, n_cells: int, mask: np.ndarray, beta: float) -> float:
    """How far inside the anchor's cells (4f) asks the plan's end to be (m): the rest drift
    plus ln(n_c / n_f)/beta (G of (4d) over n_c cells exceeds G_f over n_f of them by at
    most that). Then the extended backup (the segment toward the anchor plus the drift,
    G being 1-Lipschitz) satisfies (4d) at its new nodes and (4f) at its end."""
    n_f = int(np.sum(mask > 0))
    return rest_drift_m(V) + float(np.log(n_cells / n_f)) / beta


def progress_value(z: np.ndarray, kind: str, anchor, target, kappa: float, eps: float) -> float:
    """Smooth progress measure V_s (m) of (4g) (same formula as ``HorizonProblem._V``).

    Problem (4): D + kappa (D - d.[cos psi, sin psi]), d = anchor - p, D = sqrt(|d|^2 + eps^2).
    Problem (5): D + 2 kappa (1 - cos(psi - psi_d)), d = p_d - p.
    """
    z = np.asarray(z, float)
    if kind == "terminal":
        d = np.asarray(target, float)[:2] - z[:2]
        D = float(np.sqrt(d @ d + eps**2))
        return D + 2.0 * kappa * (1.0 - float(np.cos(z[2] - float(target[2]))))
    d = np.asarray(anchor, float)[:2] - z[:2]
    D = float(np.sqrt(d @ d + eps**2))
    return D + kappa * (D - float(d[0] * np.cos(z[2]) + d[1] * np.sin(z[2])))


@dataclass
class StepContext:
    """What (4f)/(4g) and the acceptance test need for one step."""

    kind: str  # navigate | terminal
    target: np.ndarray  # (3,) waypoint (x, y, 0) or goal (x, y, psi_d)
    anchor: np.ndarray  # (2,)
    cells: list  # the problem's cells
    mask: np.ndarray  # (len(cells),) cells of (4f)
    f_rhs: float  # m
    v_ref: float  # m
    kappa: float
    recovering: bool
    ext_tau: np.ndarray  # (K, m) the extended backup
    ext_z: np.ndarray  # (K+1, nx)


def extend_backup(V, backup_tau: np.ndarray, backup_z: np.ndarray, aux_to, goal_psi: float | None):
    """The backup extended on (t+dT, t+T] by the auxiliary control toward ``aux_to``
    (or, with ``aux_to`` None, by the turn in place to ``goal_psi``): (taus (K, m), states (K+1, nx))."""
    if aux_to is None:
        ext_tau, ext_z = V.auxiliary_turn(backup_z[-1], float(goal_psi), V.Tc)
    else:
        ext_tau, ext_z = V.auxiliary_control(backup_z[-1], np.asarray(aux_to, float), V.Tc)
    return np.vstack([backup_tau, ext_tau]), np.vstack([backup_z, ext_z[1:]])


def navigation_context(V, route, i: int, backup_tau, backup_z, pcfg: dict, prc: dict, beta: float,
                       tol_m: float = 0.0) -> StepContext:
    """Extended backup, anchor, (4f) cells and right-hand sides for problem (4) toward waypoint i.

    ``tol_m`` (m): an extended backup whose end is outside the anchor's cells by at most this
    (the feasibility tolerance of the plan it comes from) is not recovering; f_rhs is then its
    own value, so it stays exactly feasible.
    """
    cells = cells_for_waypoint(route.cells, i)
    wp = np.asarray(route.waypoints[i], float)
    kappa, eps = float(prc["kappa"]), float(pcfg["eps_h"])
    target = np.array([wp[0], wp[1], 0.0])
    recovering = False
    anchor = wp
    mask = anchor_mask(cells, anchor, beta)
    bk_tau, bk_z = extend_backup(V, backup_tau, backup_z, anchor, None)
    gf = float(G_f(bk_z[-1, :2], cells, mask, beta))
    if gf > G_TOL_M + tol_m:
        recovering = True
        anchor = np.asarray(route.waypoints[i - 1] if i > 0 else route.start[:2], float)
        mask = anchor_mask(cells, anchor, beta)
        bk_tau, bk_z = extend_backup(V, backup_tau, backup_z, anchor, None)
        gf = float(G_f(bk_z[-1, :2], cells, mask, beta))
    v_ref = progress_value(bk_z[-1], "navigate", anchor, target, kappa, eps)
    f_rhs = max(-f_margin_m(V, len(cells), mask, beta), gf)
    return StepContext("navigate", target, anchor, cells, mask, f_rhs, v_ref, kappa, recovering, bk_tau, bk_z)


def terminal_context(V, route, backup_tau, backup_z, pcfg: dict, prc: dict, beta: float,
                     reaching: bool = False) -> StepContext:
    """The same for problem (5): anchor the goal; the terminal auxiliary control drives to the
    goal position, then turns in place to the target heading (``procedure.terminal_reach``).
    The target is the goal configuration, or while ``reaching`` (Procedure 1's "reach"
    stage) the goal position with the bearing from the backup's rest point to it."""
    N = route.n_waypoints
    cells = cells_for_waypoint(route.cells, N - 1)
    goal = np.asarray(route.goal, float).copy()
    if reaching:
        d = goal[:2] - backup_z[-1][:2]
        goal[2] = float(np.arctan2(d[1], d[0]))
    kappa, eps = float(prc["kappa_terminal"]), float(pcfg["eps_h"])
    aux_to = goal[:2] if np.hypot(*(backup_z[-1][:2] - goal[:2])) > prc["terminal_reach"] else None
    bk_tau, bk_z = extend_backup(V, backup_tau, backup_z, aux_to, float(goal[2]))
    mask = anchor_mask(cells, goal[:2], beta)
    gf = float(G_f(bk_z[-1, :2], cells, mask, beta))
    v_ref = progress_value(bk_z[-1], "terminal", goal[:2], goal, kappa, eps)
    f_rhs = max(-f_margin_m(V, len(cells), mask, beta), gf)
    return StepContext("terminal", goal.copy(), goal[:2].copy(), cells, mask, f_rhs, v_ref, kappa, False,
                       bk_tau, bk_z)


def problem_vectors(prob, z: np.ndarray, ctx: StepContext, x_last: np.ndarray):
    """(pvec with f_scale 1, pvec scaled so that the extended backup has |J| <= 1, x of the
    extended backup) of the step's problem (the CasADi parameters, SPEC §3)."""
    from ..problems import ProblemData
    cells = ctx.cells
    A, b, nc = [c.A for c in cells], [c.b for c in cells], len(cells)
    extra = dict(x_prev=x_last, f_mask=ctx.mask, f_rhs=ctx.f_rhs, anchor=ctx.anchor, v_ref=ctx.v_ref, kappa=ctx.kappa)
    p1 = prob.pack(ProblemData(z, ctx.target, A, b, nc, 1.0, **extra))
    x_bk = prob.to_x(ctx.ext_tau)
    f_scale = max(1.0, prob.objective(x_bk, p1))
    return p1, prob.pack(ProblemData(z, ctx.target, A, b, nc, f_scale, **extra)), x_bk


def acceptance_reason(ctx: StepContext, checker, z0: np.ndarray, taus: np.ndarray, zs: np.ndarray,
                      pcfg: dict, beta: float, tol: float) -> str:
    """Procedure 1's acceptance test of a plan (taus, zs): '' if accepted, else the reason.

    The dense check (``SafetyChecker.check``), then (4f) and (4g) at the plan's end to the
    feasibility tolerance ``tol`` (scaled like the constraints, by ``problem.obstacle_scale``).
    """
    reason = checker.check(z0, taus, zs)
    if reason:
        return reason
    sc = float(pcfg["obstacle_scale"])
    end = zs[-1]
    if (float(G_f(end[:2], ctx.cells, ctx.mask, beta)) - ctx.f_rhs) / sc > tol:
        return "end does not see goal" if ctx.kind == "terminal" else "end does not see waypoint"
    v = progress_value(end, ctx.kind, ctx.anchor, ctx.target, ctx.kappa, float(pcfg["eps_h"]))
    if (v - ctx.v_ref) / sc > tol:
        return "no progress"
    return ""


__all__ = ["rest_drift_m", "f_margin_m", "anchor_mask", "G_f", "progress_value", "StepContext", "extend_backup", "navigation_context",
           "terminal_context", "problem_vectors", "acceptance_reason", "backup_fits", "switch_ready", "terminal_ready", "G_TOL_M"]
