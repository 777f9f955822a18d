"""Discrete sampling planner (DSP), the paper's baseline (SPEC §4.4).

Dynamic-window sampling as in the receding-horizon planners the paper compares with.
Every Tc, from the executed state z(t):

1. *Commands.* An n x n grid (``dsp.n``) of constant commands c = (c1, c2):
   UWV (v, omega) in {|v| <= v_max, |omega| <= omega_max}, v_max = r omega_wmax,
   omega_max = r omega_wmax / b (wheel radius r, half track b, wheel-speed bound
   omega_wmax); ASV (u, r) in {0 <= u <= u_max, |r| <= r_max}. The box is intersected with
   the window reachable in one sub-step h from the current command at the nominal
   accelerations ``dsp.accel_factor`` x (UWV: linear r tau_max / (m11 + m12), angular
   (r / b) tau_max / (m11 - m12), the wheel accelerations of pure straight / pure turning
   motion at full torque; ASV: tau_u_max / m11, tau_r_max / m33). If the current command
   lies outside the box the window is clamped to the nearest box edge.
2. *Velocity profile.* Velocities jump from the current to the commanded values within the
   first sub-step (linearly in time: nu_dot = (nu_cmd - nu) / h there) and stay at the
   command afterwards (UWV: both wheel speeds; ASV: u and r). ASV sway has no actuator: it
   follows the sway equation m22 v' = -m11 u r - d22(v) v along that profile (RK4 at the
   dense step). DSP does not look at the velocity or input bounds: box corners exceed the
   wheel-speed diamond, ASV turns at speed exceed the sway bound, velocity jumps exceed
   the torque bounds (SPEC §4.4, paper Figs. 2, 3, 7, 8).
3. *Kinematic rollout* of every candidate over the horizon T, vectorised over all n^2
   candidates (no Python loop over candidates): heading and position integrated from the
   body velocities of the profile (x' = U cos psi - V sin psi, y' = U sin psi + V cos psi,
   psi' = W; UWV U = r (w_R + w_L) / 2, V = 0, W = r (w_R - w_L) / (2 b); ASV U = u, V = v,
   W = r) by the trapezoidal rule at ``procedure.dense_samples`` points per sub-step
   (exact for the heading, whose rate is piecewise linear).
4. *Admissibility.* A rollout is rejected when a dense sample (the sub-step samples are
   among them; the present position itself is not re-tested) leaves the free space: it is
   outside the union of the current corridor cells (``cells_for_waypoint``, containment
   relaxed by :data:`CELL_TOL_M`, far below the cells' clearance margin) or its footprint
   disc comes closer than :data:`CLEAR_MARGIN_M` to an uninflated obstacle or the box edge.
   Recovery: if the vehicle is already outside the cells (the ASV's unactuated sway keeps
   drifting while it brakes, by up to ~0.07 m), samples may be outside by as much as the
   present position but not more, so that the vehicle can always stay put or move back.
   The small strict margin absorbs the difference between the kinematic rollout and the
   true dynamics that are executed (well below 1e-3 m over Tc). With ``dsp.safe_stop`` (off
   by default: SPEC §4.4's baseline has no such test) a navigation command is admissible
   only if, held for Tc and then braked at the nominal accelerations (the stop of item 7),
   its rollout is free too: the dynamic window's "admissible velocities" (Fox, Burgard &
   Thrun 1997), so that the brake of a step that finds no admissible rollout starts from a
   state from which stopping was checked.
5. *Selection.* The least cost J among the admissible rollouts, J being the objective of
   problem (4) toward the current waypoint (weights of ``problem``: position, normalised
   velocity, normalised input, terminal position and the heading part of the navigation
   function), or of problem (5) (position and heading of the goal) once the vehicle is in
   the last waypoint's disc and sees the goal. Ties go to the first candidate (the
   planner is deterministic; ``rng`` is unused).
6. *Inputs.* Those inverse dynamics needs to realise the chosen profile, per sub-step
   ``vehicle.inverse_dynamics(nu_mid, nu_dot)`` at the sub-step midpoint velocities
   (exact for the linear UWV model with d = 0; to second order in h for the ASV),
   never clipped. The executed rows come from simulating the true dynamics
   (``vehicle.rollout``) under those inputs for Tc, so ``trajectory.csv`` obeys the dynamics
   exactly and ``neuroplan verify`` reports bound ratios above 1, not dynamics errors.
7. *No admissible rollout*: the vehicle brakes to rest, every command component moving
   toward 0 by at most its nominal acceleration times h per sub-step (inputs again from
   inverse dynamics); the step is recorded with ``accepted = False``.

Waypoints switch as in Procedure 1: when p(t) is in the disc of waypoint i and sees it
(and, so that the new corridor set still contains the vehicle, p(t) lies in the cells of
waypoint i + 1); the terminal phase starts when p(t) is in the last disc and sees the goal.
"Sees" is the SPEC's a ⇌ b against the inflated obstacles, or both points lying in one
(convex) corridor cell in use, so that the segment is in the free space anyway: DSP's
rollouts may cut through the inflated margin (cells keep only the clearance c), and from
there a waypoint on the inflated boundary is never "visible" although it is reachable
(observed: terrain c, ASV, parked 0.04 m from waypoint 2 for 250 s). The run stops when the SPEC §3 success test holds at two consecutive
steps of the terminal phase, or at Tp. steps.csv rows: phase navigation/terminal,
``accepted`` (an admissible rollout existed), ``objective`` J of the chosen rollout,
``solve_time_s`` (sampling, rollout, checks and selection), ``iterations = 1``,
``evaluations = n^2`` (n^2 x Tc/h in the terminal phase, every command held for 1..Tc sub-steps) and ``max_violation`` = the largest bound excess of the planned
inputs and velocities (scaled like the constraints of problem (2); DSP does not enforce
them).
"""

from __future__ import annotations

import time

import numpy as np
import shapely

from ..sim import Planner, PlanStep, RunOutput, StepRecord, run_closed_loop
from ..vehicles import Vehicle
from ..world.geometry import GEOM_TOL, cells_for_waypoint

#: relaxation (m) of corridor-cell containment; cells keep the clearance c >= footprint from
#: obstacles, and the footprint test below stays strict
CELL_TOL_M = 1e-3
#: the footprint disc must clear the uninflated obstacles and the box edge by this much (m)
CLEAR_MARGIN_M = 1e-3


# ============================================================================ command models
class CommandModel:
    """Command space of one vehicle: box, nominal accelerations, velocity profiles."""

    def __init__(self, V: Vehicle, accel_factor: float):
        self.V = V
        if V.model == "uwv":
            r, b = V.r_wheel, V.b_half
            w_max = float(min(np.min(V.nu_max), np.min(-V.nu_min)))  # wheel-speed bound
            v_max, om_max = r * w_max, r * w_max / b
            self.lo = np.array([-v_max, -om_max])
            self.hi = np.array([v_max, om_max])
            tau = float(np.min(V.tau_max))
            self.acc = accel_factor * np.array([r * tau / (V.m11 + V.m12), (r / b) * tau / (V.m11 - V.m12)])
        elif V.model == "asv":
            # SPEC §4.4: 0 <= u <= u_max (the planner's small creep allowance below 0 is not sampled)
            self.lo = np.array([max(V.nu_min[0], 0.0), V.nu_min[2]], float)
            self.hi = np.array([V.nu_max[0], V.nu_max[2]], float)
            self.acc = accel_factor * np.array([V.tau_max[0] / V.m11, V.tau_max[1] / V.m33])
        else:  # pragma: no cover - only the two SPEC vehicles exist
            raise ValueError(f"DSP has no command model for vehicle {V.model!r}")

    # -- conversions ---------------------------------------------------------------------
    def command_of(self, nu: np.ndarray) -> np.ndarray:
        """Current command (c1, c2) of body velocities nu (..., nv)."""
        V = self.V
        if V.model == "uwv":
            r, b = V.r_wheel, V.b_half
            return np.stack([0.5 * r * (nu[..., 0] + nu[..., 1]), (r / (2 * b)) * (nu[..., 0] - nu[..., 1])], axis=-1)
        return np.stack([nu[..., 0], nu[..., 2]], axis=-1)

    def actuated(self, c: np.ndarray) -> np.ndarray:
        """Actuated velocities (UWV w_R, w_L; ASV u, r) of commands c (..., 2)."""
        V = self.V
        if V.model == "uwv":
            r, b = V.r_wheel, V.b_half
            return np.stack([(c[..., 0] + b * c[..., 1]) / r, (c[..., 0] - b * c[..., 1]) / r], axis=-1)
        return c

    def body_rates(self, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward U, lateral V, yaw W) of body velocities nu (..., nv)."""
        V = self.V
        if V.model == "uwv":
            r, b = V.r_wheel, V.b_half
            return 0.5 * r * (nu[..., 0] + nu[..., 1]), np.zeros(nu.shape[:-1]), (r / (2 * b)) * (nu[..., 0] - nu[..., 1])
        return nu[..., 0], nu[..., 1], nu[..., 2]

    # -- sampling ------------------------------------------------------------------------
    def window(self, c0: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        lo = np.maximum(self.lo, c0 - self.acc * h)
        hi = np.minimum(self.hi, c0 + self.acc * h)
        bad = lo > hi  # current command outside the box: clamp to the nearest edge
        edge = np.clip(c0, self.lo, self.hi)
        return np.where(bad, edge, lo), np.where(bad, edge, hi)

    def grid(self, c0: np.ndarray, h: float, n: int) -> np.ndarray:
        """The n x n command grid over the window, (n^2, 2) (c1 major)."""
        lo, hi = self.window(c0, h)
        a, b = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n), indexing="ij")
        return np.column_stack([a.ravel(), b.ravel()])

    def hold_then_brake(self, cmds: np.ndarray, n_hold: int, h: float, K: int) -> np.ndarray:
        """Command samples (N, K+1, 2): each command held for ``n_hold`` sub-steps, then braked
        to rest at the nominal accelerations (the terminal rollouts end at rest, like (4e))."""
        k = np.maximum(np.arange(K + 1) - n_hold, 0)[None, :, None]
        mag = np.maximum(np.abs(cmds)[:, None, :] - k * self.acc[None, None, :] * h, 0.0)
        return np.sign(cmds)[:, None, :] * mag

    def brake(self, c0: np.ndarray, h: float, K: int) -> np.ndarray:
        """Command samples (K+1, 2) braking to rest at the nominal accelerations."""
        k = np.arange(K + 1)[:, None]
        mag = np.maximum(np.abs(c0)[None, :] - k * self.acc[None, :] * h, 0.0)
        return np.sign(c0)[None, :] * mag

    # -- profiles ------------------------------------------------------------------------
    def profile(self, nu0: np.ndarray, csamp: np.ndarray, h: float, S: int) -> np.ndarray:
        """Dense velocity profile (N, K*S+1, nv) of command samples csamp (N, K+1, 2).

        Actuated velocities are linear in time between the sub-step samples (sample 0 is the
        current velocity nu0, not the current command, so nothing jumps at t); ASV sway
        follows the sway equation (RK4 at the dense step).
        """
        V = self.V
        N, K1, _ = csamp.shape
        K = K1 - 1
        act = self.actuated(csamp)  # (N, K+1, 2)
        idx = np.array(V.tracked)
        act[:, 0] = nu0[idx]
        frac = np.arange(S) / S
        dense = act[:, :-1, None, :] + frac[None, None, :, None] * (act[:, 1:, None, :] - act[:, :-1, None, :])
        dense = np.concatenate([dense.reshape(N, K * S, 2), act[:, -1:]], axis=1)  # (N, K*S+1, 2)
        nu = np.zeros((N, K * S + 1, V.nv))
        nu[..., idx] = dense
        if V.model == "asv":
            d = h / S
            m11, m22 = V.m11, V.m22
            d0, d1 = V.d22

            def vdot(v, ur):
                return (-m11 * ur - (d0 + d1 * V.sabs(v)) * v) / m22

            ur = dense[..., 0] * dense[..., 1]  # u r at the dense points
            ur_mid = 0.25 * (dense[:, 1:, 0] + dense[:, :-1, 0]) * (dense[:, 1:, 1] + dense[:, :-1, 1])
            v = np.full(N, float(nu0[1]))
            nu[:, 0, 1] = v
            for j in range(K * S):
                k1 = vdot(v, ur[:, j])
                k2 = vdot(v + 0.5 * d * k1, ur_mid[:, j])
                k3 = vdot(v + 0.5 * d * k2, ur_mid[:, j])
                k4 = vdot(v + d * k3, ur[:, j + 1])
                v = v + (d / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
                nu[:, j + 1, 1] = v
        return nu

    def inputs(self, nu: np.ndarray, h: float, S: int) -> np.ndarray:
        """Inverse-dynamics inputs (N, K, m) realising the dense profile nu (N, K*S+1, nv)."""
        sub = nu[:, ::S]  # sub-step samples (N, K+1, nv)
        lo, hi = S // 2, (S + 1) // 2
        mid = 0.5 * (nu[:, lo:-1:S][:, :sub.shape[1] - 1] + nu[:, hi::S][:, :sub.shape[1] - 1])
        nu_dot = (sub[:, 1:] - sub[:, :-1]) / h
        return self.V.inverse_dynamics(mid, nu_dot)


def kinematic_rollout(cm: CommandModel, z0: np.ndarray, nu: np.ndarray, h: float, S: int) -> tuple[np.ndarray, np.ndarray]:
    """Dense positions (N, K*S+1, 2) and headings (N, K*S+1) from the profile nu (trapezoid)."""
    d = h / S
    U, Vl, W = cm.body_rates(nu)
    psi = z0[2] + np.concatenate([np.zeros((nu.shape[0], 1)), np.cumsum(0.5 * d * (W[:, 1:] + W[:, :-1]), axis=1)], axis=1)
    c, s = np.cos(psi), np.sin(psi)
    vx, vy = U * c - Vl * s, U * s + Vl * c
    zero = np.zeros((nu.shape[0], 1))
    x = z0[0] + np.concatenate([zero, np.cumsum(0.5 * d * (vx[:, 1:] + vx[:, :-1]), axis=1)], axis=1)
    y = z0[1] + np.concatenate([zero, np.cumsum(0.5 * d * (vy[:, 1:] + vy[:, :-1]), axis=1)], axis=1)
    return np.stack([x, y], axis=-1), psi


# ============================================================================ cost
def horizon_cost(V: Vehicle, pcfg: dict, kind: str, target: np.ndarray, pos: np.ndarray, psi: np.ndarray,
                 nu: np.ndarray, x: np.ndarray, x_prev: np.ndarray | None = None) -> np.ndarray:
    """J of problem (4) (``kind='navigate'``) or (5) (``'terminal'``) for candidates.

    pos (N, K, 2), psi (N, K), nu (N, K, nv) are the samples after sub-steps 1..K; x (N, K, m)
    the normalised inputs tau / tau_max; target (x, y[, psi_d]); x_prev (m,) the normalised
    input executed last (input-rate term ``problem.S``, ``problem.S_terminal`` for (5); None = 0). The same sums as
    :class:`~neuroplan.problems.HorizonProblem` (unscaled).
    """
    h = V.h
    Q, R, P, xi = float(pcfg["Q"]), float(pcfg["R"]), float(pcfg["P"]), float(pcfg["xi"])
    dp = pos - np.asarray(target[:2], float)
    run = Q * np.sum(dp**2, axis=-1) + R * np.sum((nu / V.nu_scale) ** 2, axis=-1) + P * np.sum(x**2, axis=-1)
    endp = Q * np.sum(dp[:, -1] ** 2, axis=-1)
    S = float(pcfg.get("S_terminal" if kind == "terminal" else "S", 0.0))
    if S > 0:
        xp = np.zeros(x.shape[-1]) if x_prev is None else np.asarray(x_prev, float)
        xs = np.concatenate([np.broadcast_to(xp, (x.shape[0], 1, x.shape[-1])), x], axis=1)
        run = run + S * np.sum(np.diff(xs, axis=1) ** 2, axis=-1)
    if kind == "terminal":
        qpsi = float(pcfg["q_psi"])
        head = qpsi * 2.0 * (1.0 - np.cos(psi - float(target[2])))
        return h * np.sum(run + head, axis=1) + xi * (endp + head[:, -1])
    dK = -dp[:, -1]
    nav = float(pcfg["xi_h"]) * (np.sqrt(np.sum(dK**2, axis=-1) + float(pcfg["eps_h"]) ** 2)
                                 - (dK[:, 0] * np.cos(psi[:, -1]) + dK[:, 1] * np.sin(psi[:, -1])))
    return h * np.sum(run, axis=1) + xi * endp + nav


# ============================================================================ free space
class FreeSpace:
    """Admissibility of dense rollouts: corridor cells and footprint clearance (uninflated)."""

    def __init__(self, terrain, footprint: float):
        polys = [shapely.Polygon(o) for o in terrain.obstacles]
        self.union = shapely.union_all(polys) if polys else None
        if self.union is not None:
            shapely.prepare(self.union)
        self.box = np.asarray(terrain.box, float)
        self.fp = float(footprint)

    @staticmethod
    def cell_excess(pts: np.ndarray, cells) -> np.ndarray:
        """How far (m) points (..., 2) lie outside the union of the cells (<= 0 inside)."""
        return np.min(np.stack([np.max(pts @ c.A.T - c.b, axis=-1) for c in cells]), axis=0)

    @classmethod
    def in_cells(cls, pts: np.ndarray, cells) -> np.ndarray:
        return cls.cell_excess(pts, cells) <= CELL_TOL_M + GEOM_TOL

    def clear(self, pts: np.ndarray) -> np.ndarray:
        need = self.fp + CLEAR_MARGIN_M
        b = self.box
        x, y = pts[..., 0], pts[..., 1]
        ok = (x >= b[0] + need) & (x <= b[1] - need) & (y >= b[2] + need) & (y <= b[3] - need)
        if self.union is not None:
            flat = pts.reshape(-1, 2)
            idx = np.flatnonzero(ok.ravel())
            if idx.size:
                d = shapely.distance(shapely.points(flat[idx]), self.union)
                okf = ok.ravel().copy()
                okf[idx] = d >= need
                ok = okf.reshape(ok.shape)
        return ok

    def admissible(self, pts: np.ndarray, cells) -> np.ndarray:
        """(N,) rollouts whose dense samples (excluding sample 0, the present position) are free.

        Recovery: when the vehicle itself is already outside the cells (ASV sway drift while
        braking), samples may lie outside them too, but never farther out than it is now;
        the footprint clearance stays strict.
        """
        P = pts[:, 1:]
        allowed = max(CELL_TOL_M, float(self.cell_excess(pts[0, 0], cells))) + GEOM_TOL
        ok = np.all(self.cell_excess(P, cells) <= allowed, axis=1)
        if ok.any():
            sub = np.flatnonzero(ok)
            ok[sub] = np.all(self.clear(P[sub]), axis=1)
        return ok


def _bound_excess(V: Vehicle, nu: np.ndarray, x: np.ndarray) -> float:
    """Largest scaled bound excess of planned velocities nu (K, nv) and inputs x (K, m)."""
    s = V.nu_scale
    e = max(float(np.max((nu - V.nu_max) / s)), float(np.max((V.nu_min - nu) / s)), float(np.max(np.abs(x))) - 1.0)
    return max(0.0, e)


# ============================================================================ the planner
class DSPPlanner(Planner):
    """DSP (SPEC §4.4) as a closed-loop planner; see the module doc. Deterministic: the
    random stream is unused. Switching as the runner's default (the present position)."""

    name = "dsp"

    def __init__(self, resolved: dict):
        self.resolved = resolved

    def reset(self, world) -> None:
        super().reset(world)
        resolved = self.resolved
        V, route = world.vehicle, world.route
        self.V, self.route = V, route
        self.pcfg, self.prc, dcfg = resolved["problem"], resolved["procedure"], resolved["dsp"]
        self.n = int(dcfg["n"])
        self.S = max(1, int(self.prc["dense_samples"]))
        self.cm = CommandModel(V, float(dcfg["accel_factor"]))
        self.free = FreeSpace(world.terrain, V.footprint)
        self.rotate_within = float(dcfg["rotate_within"])
        self.safe_stop = bool(dcfg["safe_stop"])
        # DSP's J is problem (4)/(5)'s without the input-rate term: its commands jump the
        # velocities within one sub-step, so every departure from rest would cost S (jump
        # torque)^2 and the sampler would rather stay put (measured: terrain a, UWV, start 1,
        # parked 0.78 m from the goal for 90 s with S = 5; it moves with S = 0)
        self.pcfg_dsp = dict(self.pcfg, S=0.0, S_terminal=0.0)
        self.n_stop = 0
        self.n_steps = 0
        self.extra = {"planner": "dsp", "stops": 0, "steps": 0}

    def plan(self, obs) -> PlanStep:
        V, route, cm, free = self.V, self.route, self.cm, self.free
        n, S = self.n, self.S
        K, ne, h = V.K, V.n_exec, V.h
        wps, goal = route.waypoints, route.goal
        N = len(wps)
        z, t, i, phase = np.asarray(obs.z, float), obs.t, obs.waypoint, obs.phase
        if phase == "terminal":
            kind, target = "terminal", goal.copy()
            cells = cells_for_waypoint(route.cells, N - 1)
        else:
            kind, target = "navigate", np.array([wps[i][0], wps[i][1], 0.0])
            cells = cells_for_waypoint(route.cells, i)
        t0 = time.perf_counter()
        nu0 = z[3:]
        c0 = cm.command_of(nu0)
        cmds = cm.grid(c0, h, n)
        cost_kind = kind
        if kind == "terminal":
            # Procedure 1's terminal logic: plans end at rest (command for Tc, then brake), and
            # once in position the vehicle turns in place to the goal heading (nav2 DWB's
            # rotate-to-goal): only pure rotations are sampled then
            if np.hypot(*(z[:2] - goal[:2])) <= self.rotate_within:
                lo, hi = cm.window(c0, h)
                first = 0.0 if lo[0] <= 0.0 <= hi[0] else float(np.clip(0.0, lo[0], hi[0]))
                cmds = np.column_stack([np.full(n * n, first), np.linspace(lo[1], hi[1], n * n)])
            else:
                # first reach the goal position (J of (4) toward p_d: its heading term turns
                # the vehicle toward p_d), as Procedure 1's terminal auxiliary control does; J
                # of (5) would keep the goal heading and leave a lateral offset it cannot remove
                cost_kind = "navigate"
            # every command held for 1..Tc sub-steps, then braked: a vehicle that enters the
            # terminal phase at speed can stop at the goal instead of overshooting it
            cmds = np.vstack([cmds] * ne)
            csamp = np.concatenate([cm.hold_then_brake(cmds[k * n * n:(k + 1) * n * n], k + 1, h, K) for k in range(ne)])
        else:
            csamp = np.repeat(cmds[:, None, :], K + 1, axis=1)
        nu = cm.profile(nu0, csamp, h, S)
        pts, psi = kinematic_rollout(cm, z, nu, h, S)
        taus = cm.inputs(nu, h, S)
        x = taus / V.tau_max
        J = horizon_cost(V, self.pcfg_dsp, cost_kind, target, pts[:, S::S], psi[:, S::S], nu[:, S::S], x)
        ok = free.admissible(pts, cells) & np.isfinite(J)
        if self.safe_stop and kind == "navigate" and ok.any():
            # the dynamic window's admissible velocities (Fox, Burgard & Thrun 1997): a command
            # is kept only if the vehicle can still stop after executing it for Tc, since
            # braking is what the next step does when it finds no admissible rollout
            # (measured: world w005, ASV, the unchecked brake slid 0.054 m into a wall on
            # unactuated sway). The terminal rollouts end at rest already.
            sub = np.flatnonzero(ok)
            nu_s = cm.profile(nu0, cm.hold_then_brake(cmds[sub], ne, h, K), h, S)
            pts_s, _ = kinematic_rollout(cm, z, nu_s, h, S)
            ok[sub] = free.admissible(pts_s, cells)
        if ok.any():
            best = int(np.flatnonzero(ok)[np.argmin(J[ok])])
            tau_plan, nu_plan, x_plan, obj = taus[best], nu[best, S::S], x[best], float(J[best])
            reason = ""
        else:  # no admissible rollout: brake to rest at the nominal accelerations
            nu_b = cm.profile(nu0, cm.brake(c0, h, K)[None], h, S)
            tau_plan = cm.inputs(nu_b, h, S)[0]
            nu_plan, x_plan, obj = nu_b[0, S::S], tau_plan / V.tau_max, float("nan")
            reason = "no admissible rollout"
            self.n_stop += 1
        solve_time = time.perf_counter() - t0
        rec = StepRecord(round(t, 9), phase, i + 1 if phase == "navigation" else N, not reason, obj, solve_time,
                         1, int(len(cmds)), _bound_excess(V, nu_plan, x_plan), False, reason, False)
        # plans.npz: the chosen rollout, or (none admissible) the braking profile executed instead
        if not reason:
            plan = (np.column_stack([pts[best, ::S], psi[best, ::S], nu[best, ::S]]), tau_plan, None, None, cells)
        else:
            pb, sb = kinematic_rollout(cm, z, nu_b, h, S)
            plan = (None, None, np.column_stack([pb[0, ::S], sb[0, ::S], nu_b[0, ::S]]), tau_plan, cells)
        self.n_steps += 1
        self.extra = {"planner": "dsp", "stops": self.n_stop, "steps": self.n_steps}
        # the runner executes Tc on the plant under the planned (unclipped) inputs
        return PlanStep(tau_plan, rec, plan)


def run_dsp(resolved: dict, rng: np.random.Generator | None = None, progress=None) -> RunOutput:
    """DSP for one resolved run config (SPEC §4.4) in closed loop with the case's plant; same
    outputs as ``run_procedure``. ``progress(t, waypoint, solve_time_s)`` is called after
    every step. ``rng`` is accepted for interface compatibility; DSP is deterministic."""
    return run_closed_loop(resolved, DSPPlanner(resolved), rng if rng is not None else np.random.default_rng(0), progress)


__all__ = ["run_dsp", "DSPPlanner", "CommandModel", "kinematic_rollout", "horizon_cost", "FreeSpace", "CELL_TOL_M", "CLEAR_MARGIN_M"]
