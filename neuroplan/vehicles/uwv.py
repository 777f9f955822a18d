"""Unmanned wheeled vehicle: differential drive with wheel-torque inputs (SPEC §1.1).

State z = [x, y, psi, omega_r, omega_l]; input tau = [tau_r, tau_l] (N m)::

    x' = (r/2)(w_R + w_L) cos psi,  y' = (r/2)(w_R + w_L) sin psi,  psi' = (r/(2b))(w_R - w_L)
    M [w_R', w_L']^T + c psi' [w_L, -w_R]^T = tau,   M = [[m11, m12], [m12, m11]]
"""

from __future__ import annotations

import numpy as np

from .base import Vehicle


class UWV(Vehicle):
    model = "uwv"
    state_names = ("x", "y", "psi", "omega_r", "omega_l")
    input_names = ("tau_r", "tau_l")

    def __init__(self, spec):
        super().__init__(spec)
        p = self.params
        r, b, d = p["r"], p["b"], p["d"]
        m = p["m_c"] + 2 * p["m_w"]
        inertia = p["m_c"] * d**2 + 2 * p["m_w"] * b**2 + p["I_c"] + 2 * p["I_m"]
        self.r_wheel, self.b_half = r, b
        self.m11 = (r**2 / (4 * b**2)) * (m * b**2 + inertia) + p["I_w"]
        self.m12 = (r**2 / (4 * b**2)) * (m * b**2 - inertia)
        self.c = (r**2 / (2 * b)) * p["m_c"] * d
        det = self.m11**2 - self.m12**2
        self.Minv = np.array([[self.m11, -self.m12], [-self.m12, self.m11]]) / det

    def rhs(self, z, tau, ops):
        x, y, psi, wr, wl = z
        tr, tl = tau
        r, b = self.r_wheel, self.b_half
        v = 0.5 * r * (wr + wl)
        psid = (r / (2 * b)) * (wr - wl)
        # M w' = tau - c psi' [w_L, -w_R]
        ar = tr - self.c * psid * wl
        al = tl + self.c * psid * wr
        (i11, i12), (i21, i22) = self.Minv
        return [v * ops.cos(psi), v * ops.sin(psi), psid, i11 * ar + i12 * al, i21 * ar + i22 * al]
