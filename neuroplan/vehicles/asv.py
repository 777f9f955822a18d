"""Autonomous surface vehicle: 3-DOF, surge force and yaw moment only (SPEC §1.2).

State z = [x, y, psi, u, v, r]; input tau = [tau_u, tau_r] (N, N m); no sway actuator::

    x' = u cos psi - v sin psi,   y' = u sin psi + v cos psi,   psi' = r
    m11 u' = m22 v r - d11(u) u + tau_u
    m22 v' = -m11 u r - d22(v) v
    m33 r' = (m11 - m22) u v - d33(r) r + tau_r

with d_ii(a) = d0 + d1 |a| and |a| made smooth as sqrt(a^2 + delta^2) - delta.
"""

from __future__ import annotations

import numpy as np

from .base import Vehicle


class ASV(Vehicle):
    model = "asv"
    state_names = ("x", "y", "psi", "u", "v", "r")
    input_names = ("tau_u", "tau_r")

    def __init__(self, spec):
        super().__init__(spec)
        p = self.params
        self.m11, self.m22, self.m33 = p["m11"], p["m22"], p["m33"]
        self.d11, self.d22, self.d33 = tuple(p["d11"]), tuple(p["d22"]), tuple(p["d33"])
        self.delta = p["delta"]

    def sabs(self, a, ops=np):
        """Smooth |a|: sqrt(a^2 + delta^2) - delta."""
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
