"""Autonomous surface vehicle: 3-DOF, surge force and yaw moment only (SPEC §1.2).

State z = [x, y, psi, u, v, r] (m, m, rad, m/s, m/s, rad/s); input tau = [tau_u, tau_r]
(N, N m); no sway actuator::

    x' = u cos psi - v sin psi,   y' = u sin psi + v cos psi,   psi' = r
    m11 u' = m22 v r - d11(u) u + tau_u
    m22 v' = -m11 u r - d22(v) v
    m33 r' = (m11 - m22) u v - d33(r) r + tau_r

with d_ii(a) = d0 + d1 |a| and |a| made smooth as sqrt(a^2 + delta^2) - delta.

Motions of the auxiliary control (SPEC §1.2 last paragraph, §4.3): from rest a pure yaw
moment keeps u = v = 0 and m33 r' = tau_r - d33(r) r (turn in place); with r = 0 a pure surge
force keeps v = r = 0 and m11 u' = tau_u - d11(u) u (straight). Residual sway (|v| up to
0.005 m/s at "rest", (4e)) couples them weakly; the tracking step of the auxiliary control
compensates it.
"""

from __future__ import annotations

import math

import numpy as np

from .base import MotionMode, Vehicle


class ASV(Vehicle):
    model = "asv"
    state_names = ("x", "y", "psi", "u", "v", "r")
    input_names = ("tau_u", "tau_r")
    tracked = (0, 2)

    def __init__(self, spec):
        super().__init__(spec)
        p = self.params
        self.m11, self.m22, self.m33 = float(p["m11"]), float(p["m22"]), float(p["m33"])
        self.d11 = tuple(float(v) for v in p["d11"])
        self.d22 = tuple(float(v) for v in p["d22"])
        self.d33 = tuple(float(v) for v in p["d33"])
        self.delta = float(p["delta"])

    def sabs(self, a, ops=np):
        """Smooth |a|: sqrt(a^2 + delta^2) - delta (SPEC §1.2)."""
        return ops.sqrt(a * a + self.delta**2) - self.delta

    def rhs(self, z, tau, ops):
        x, y, psi, u, v, r = z
        tu, tr = tau
        d11 = self.d11[0] + self.d11[1] * self.sabs(u, ops)
        d22 = self.d22[0] + self.d22[1] * self.sabs(v, ops)
        d33 = self.d33[0] + self.d33[1] * self.sabs(r, ops)
        c, s = ops.cos(psi), ops.sin(psi)
        return [
            u * c - v * s,
            u * s + v * c,
            r,
            (self.m22 * v * r - d11 * u + tu) / self.m11,
            (-self.m11 * u * r - d22 * v) / self.m22,
            ((self.m11 - self.m22) * u * v - d33 * r + tr) / self.m33,
        ]

    def inverse_dynamics(self, nu, nu_dot):
        """(tau_u, tau_r) realising (u', r') at (u, v, r) (SPEC §1.2); batched, unclipped.

        tau_u = m11 u' - m22 v r + d11(u) u,  tau_r = m33 r' - (m11 - m22) u v + d33(r) r.
        The sway equation has no input: v' is whatever it gives (nu_dot[..., 1] is ignored).
        """
        nu, nu_dot = np.asarray(nu, float), np.asarray(nu_dot, float)
        u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
        ud, rd = nu_dot[..., 0], nu_dot[..., 2]
        d11 = self.d11[0] + self.d11[1] * self.sabs(u)
        d33 = self.d33[0] + self.d33[1] * self.sabs(r)
        tau_u = self.m11 * ud - self.m22 * v * r + d11 * u
        tau_r = self.m33 * rd - (self.m11 - self.m22) * u * v + d33 * r
        return np.stack(np.broadcast_arrays(tau_u, tau_r), axis=-1)

    def _damping(self, d):
        d0, d1, delta = d[0], d[1], self.delta

        def damp(w: float) -> float:  # d(w) w with the smooth |w|
            return (d0 + d1 * (math.sqrt(w * w + delta * delta) - delta)) * w

        return damp

    def motion_mode(self, kind, sign=1, tau_margin=0.9, nu_margin=0.99):
        """Scalar models of turning in place and of straight (forward) motion."""
        if kind == "turn":
            s = 1 if sign >= 0 else -1
            w_max = nu_margin * float(self.nu_max[2] if s > 0 else -self.nu_min[2])
            return MotionMode("turn", s, self.m33, self._damping(self.d33), 1.0,
                              tau_margin * float(self.tau_max[1]), w_max, (0.0, float(s)), (0.0, float(s)))
        if kind == "straight":
            w_max = nu_margin * float(self.nu_max[0])
            return MotionMode("straight", 1, self.m11, self._damping(self.d11), 1.0,
                              tau_margin * float(self.tau_max[0]), w_max, (1.0, 0.0), (1.0, 0.0))
        raise ValueError(f"unknown motion {kind!r} (turn | straight)")
