"""Pure pursuit along the route's waypoints, as a neuroplan planner plugin (it runs its own loop).

Every Tc the runner gives the measured state; per sub-step h of the executed part the planner

1. finds the carrot: the point ``pursuit.lookahead`` metres ahead, along the polyline start ->
   waypoints -> goal, of the vehicle's projection on the segment it heads for (in the terminal
   phase the goal itself);
2. picks a speed and a yaw rate: pure pursuit's curvature 2 sin(alpha) / L to the carrot at
   ``pursuit.speed`` of the vehicle's top speed (less near the goal), or a turn in place when the
   carrot is more than ``pursuit.turn_in_place`` rad off the heading; at the goal it turns to the
   goal heading and stops;
3. turns them into the tracked velocities with the vehicle's own motion modes (straight and
   turn: wheel speeds for the UWV, surge and yaw rate for the ASV), scaled into
   ``pursuit.margin`` of the velocity bounds, and into inputs by the vehicle's inverse
   dynamics (reach the command within one sub-step), clipped to the input bounds;
4. predicts the next sub-step with the vehicle's RK4 and goes on from there.

A measurement that is not finite (NaN from a sensor or the model) is replaced by its own
prediction of the state (the step is recorded not accepted, reason "measurement not finite").

It keeps the velocity and input bounds; it does not look at obstacles (it trusts the route's
corridors, which keep the footprint's clearance). It is deterministic and draws no random numbers.
"""

from __future__ import annotations

import math
import time

import numpy as np

from neuroplan.api import PHASE_TERMINAL, Planner, PlanStep, StepRecord, wrap_angle


class PurePursuit(Planner):
    """Pure pursuit of the route's waypoints (the entry point: ``factory(resolved)`` is the class)."""

    name = "pursuit"
    label = "Pure pursuit"
    #: its own settings (checked like neuroplan's; they enter the case identity)
    settings = {"pursuit": {"speed": 0.4, "lookahead": 0.2, "turn_in_place": 0.6, "yaw_gain": 2.0,
                            "slow_radius": 0.5, "margin": 0.8}}
    #: what it reads of neuroplan's settings (besides what the runner reads for every planner)
    reads = ("procedure.success_pos", "procedure.success_psi")

    def __init__(self, resolved: dict):
        s = resolved["pursuit"]
        self.speed, self.lookahead = float(s["speed"]), float(s["lookahead"])
        self.turn_limit, self.yaw_gain = float(s["turn_in_place"]), float(s["yaw_gain"])
        self.slow_radius, self.margin = float(s["slow_radius"]), float(s["margin"])
        self.success_pos = float(resolved["procedure"]["success_pos"])
        self.success_psi = float(resolved["procedure"]["success_psi"])
        if not (0 < self.speed <= 1 and self.lookahead > 0 and 0 < self.margin < 1):
            raise ValueError("pursuit: speed in (0, 1], lookahead > 0, margin in (0, 1)")

    def reset(self, world) -> None:
        super().reset(world)
        V, route = world.vehicle, world.route
        self.V = V
        self.poly = np.vstack([np.asarray(route.start[:2], float)[None], np.asarray(route.waypoints, float)])
        self.goal = np.asarray(route.goal, float)
        self.straight, self.turn = V.motion_mode("straight"), V.motion_mode("turn", 1)
        idx = list(V.tracked)
        self.idx = idx
        self.dir_s = np.asarray(self.straight.nu_dir, float)  # tracked velocities per unit of straight speed w
        self.dir_t = np.asarray(self.turn.nu_dir, float)
        self.v_max = self.straight.gain * self.straight.w_max  # m/s
        self.w_max = self.turn.gain * self.turn.w_max  # rad/s
        self.lo = V.nu_min[idx] * self.margin
        self.hi = V.nu_max[idx] * self.margin
        # a velocity whose lower bound is 0 (the ASV's surge) is held a hair above it, so that
        # rounding never crosses the bound
        self.floor = np.where(V.nu_min[idx] == 0.0, 1e-3 * V.nu_scale[idx], -np.inf)
        self.z_pred = V.rest_state(*route.start)  # the state its last inputs lead to, by the model (the runner starts at rest)

    # ------------------------------------------------------------------ geometry
    def carrot(self, p: np.ndarray, seg: int) -> np.ndarray:
        """The point ``lookahead`` ahead of p's projection on segment ``seg`` (poly[seg] -> poly[seg+1])."""
        P = self.poly
        a, b = P[seg], P[seg + 1]
        d = b - a
        L = float(np.hypot(*d))
        s = 0.0 if L == 0 else min(max(float(np.dot(p - a, d)) / L, 0.0), L)
        left = self.lookahead
        k = seg
        while k < len(P) - 1:
            a, b = P[k], P[k + 1]
            L = float(np.hypot(*(b - a)))
            if s + left <= L:
                return a + (b - a) * ((s + left) / L if L else 0.0)
            left -= L - s
            s, k = 0.0, k + 1
        return P[-1]

    def command(self, z: np.ndarray, seg: int, terminal: bool) -> tuple[float, float]:
        """(speed m/s, yaw rate rad/s) at state z."""
        p, psi = z[:2], float(z[2])
        to_goal = float(np.hypot(*(self.goal[:2] - p)))
        if terminal and to_goal <= 0.5 * self.success_pos:
            err = wrap_angle(float(self.goal[2]) - psi)  # at the goal: face psi_d, then stop
            return 0.0, 0.0 if abs(err) < 0.3 * self.success_psi else self.yaw_gain * err
        c = self.goal[:2] if terminal else self.carrot(p, seg)
        d = c - p
        Ld = max(float(np.hypot(*d)), 1e-9)
        alpha = wrap_angle(math.atan2(d[1], d[0]) - psi)
        if abs(alpha) > self.turn_limit:
            return 0.0, self.yaw_gain * alpha  # turn in place toward the carrot
        v = self.speed * self.v_max * min(1.0, to_goal / self.slow_radius) * math.cos(alpha)
        return v, v * 2.0 * math.sin(alpha) / Ld

    def tracked_command(self, v: float, w: float) -> np.ndarray:
        """Speed and yaw rate -> the tracked velocities, within ``margin`` of their bounds."""
        w = float(np.clip(w, -self.w_max, self.w_max))
        nu = self.dir_s * (v / self.straight.gain) + self.dir_t * (w / self.turn.gain)
        ratios = [1.0] + [nu[j] / self.hi[j] for j in range(len(nu)) if nu[j] > 0 and self.hi[j] > 0] \
            + [nu[j] / self.lo[j] for j in range(len(nu)) if nu[j] < 0 and self.lo[j] < 0]
        over = max(ratios)
        return np.maximum(nu / over, self.floor)

    # ------------------------------------------------------------------ the planner protocol
    def plan(self, obs) -> PlanStep:
        t0 = time.perf_counter()
        V, h = self.V, self.V.h
        terminal = obs.phase == PHASE_TERMINAL
        seg = min(int(obs.waypoint), len(self.poly) - 2)
        z = np.asarray(obs.z, float).copy()
        measured = bool(np.all(np.isfinite(z)))
        if not measured:  # NaN from the sensor or the model: go on from its own prediction
            z = self.z_pred.copy()
        taus = np.zeros((V.n_exec, V.m))
        for k in range(V.n_exec):
            target = z[3:].copy()
            target[self.idx] = self.tracked_command(*self.command(z, seg, terminal))
            tau = V.inverse_dynamics(z[3:], (target - z[3:]) / h)
            taus[k] = np.clip(tau, -V.tau_max, V.tau_max)
            z = V.rk4_step(z, taus[k])
        self.z_pred = z
        rec = StepRecord(round(obs.t, 9), obs.phase, seg + 1 if not terminal else len(self.poly) - 1, measured,
                         float("nan"), time.perf_counter() - t0, 1, V.n_exec, 0.0, False,
                         "" if measured else "measurement not finite")
        return PlanStep(taus, rec)
