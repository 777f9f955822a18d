"""Unmanned wheeled vehicle: differential drive with wheel-torque inputs (SPEC §1.1).

State z = [x, y, psi, omega_r, omega_l] (m, m, rad, rad/s, rad/s); input tau = [tau_r, tau_l]
(N m)::

    x' = (r/2)(w_R + w_L) cos psi,  y' = (r/2)(w_R + w_L) sin psi,  psi' = (r/(2b))(w_R - w_L)
    M [w_R', w_L']^T + c psi' [w_L, -w_R]^T = tau,   M = [[m11, m12], [m12, m11]]

    m = m_c + 2 m_w,  I = m_c d^2 + 2 m_w b^2 + I_c + 2 I_m
    m11 = (r^2/(4b^2))(m b^2 + I) + I_w,  m12 = (r^2/(4b^2))(m b^2 - I),  c = (r^2/(2b)) m_c d

Motions of the auxiliary control (SPEC §4.3): turning in place is w_R = -w_L = sign * w, with
(m11 - m12) w' = tau_R = -tau_L and psi' = (r/b) * sign * w; straight motion is w_R = w_L = w,
with (m11 + m12) w' = tau_R = tau_L and speed r * w. With d = 0 (c = 0, the default) both are
linear, so piecewise-constant inputs give exact trapezoid velocity profiles and the turn
leaves the centre exactly in place. With d != 0 turning needs the common-mode torque
-c (r/b) w^2 on both wheels; it varies inside a sub-step while the input is constant, so the
centre drifts slightly during a turn (observed about 1e-4 m for d = 0.03 m).
"""

from __future__ import annotations

import numpy as np

from .base import MotionMode, Vehicle


def _no_damping(w: float) -> float:
    return 0.0


class UWV(Vehicle):
    model = "uwv"
    state_names = ("x", "y", "psi", "omega_r", "omega_l")
    input_names = ("tau_r", "tau_l")
    tracked = (0, 1)

    def __init__(self, spec):
        super().__init__(spec)
        p = self.params
        r, b, d = p["r"], p["b"], p["d"]
        m = p["m_c"] + 2 * p["m_w"]
        inertia = p["m_c"] * d**2 + 2 * p["m_w"] * b**2 + p["I_c"] + 2 * p["I_m"]
        self.r_wheel, self.b_half = float(r), float(b)
        self.m11 = float((r**2 / (4 * b**2)) * (m * b**2 + inertia) + p["I_w"])
        self.m12 = float((r**2 / (4 * b**2)) * (m * b**2 - inertia))
        self.c = float((r**2 / (2 * b)) * p["m_c"] * d)
        det = self.m11**2 - self.m12**2
        self.Minv = np.array([[self.m11, -self.m12], [-self.m12, self.m11]]) / det
        # plain floats: rhs also runs on Python floats (math) inside the auxiliary control
        self._minv = tuple(tuple(float(v) for v in row) for row in self.Minv)

    def rhs(self, z, tau, ops):
        x, y, psi, wr, wl = z
        tr, tl = tau
        r, b = self.r_wheel, self.b_half
        v = 0.5 * r * (wr + wl)
        psid = (r / (2 * b)) * (wr - wl)
        # M w' = tau - c psi' [w_L, -w_R]   (SPEC §1.1)
        ar = tr - self.c * psid * wl
        al = tl + self.c * psid * wr
        (i11, i12), (i21, i22) = self._minv
        return [v * ops.cos(psi), v * ops.sin(psi), psid, i11 * ar + i12 * al, i21 * ar + i22 * al]

    def inverse_dynamics(self, nu, nu_dot):
        """tau = M [w_R', w_L'] + c psi' [w_L, -w_R] (SPEC §1.1); batched, unclipped (N m)."""
        nu, nu_dot = np.asarray(nu, float), np.asarray(nu_dot, float)
        wr, wl = nu[..., 0], nu[..., 1]
        ar, al = nu_dot[..., 0], nu_dot[..., 1]
        psid = (self.r_wheel / (2 * self.b_half)) * (wr - wl)
        tau_r = self.m11 * ar + self.m12 * al + self.c * psid * wl
        tau_l = self.m12 * ar + self.m11 * al - self.c * psid * wr
        return np.stack(np.broadcast_arrays(tau_r, tau_l), axis=-1)

    def motion_mode(self, kind, sign=1, tau_margin=0.9, nu_margin=0.99):
        """Scalar models of turning in place and of straight motion (module docstring)."""
        r, b = self.r_wheel, self.b_half
        A = tau_margin * float(min(self.tau_max))
        if kind == "turn":
            s = 1 if sign >= 0 else -1
            # w_R = s w within [nu_min0, nu_max0] and w_L = -s w within [nu_min1, nu_max1]
            if s > 0:
                w_max = min(self.nu_max[0], -self.nu_min[1])
            else:
                w_max = min(-self.nu_min[0], self.nu_max[1])
            w_max = nu_margin * float(w_max)
            # with d != 0 the common-mode torque -c (r/b) w^2 (both wheels) eats the budget
            coupling = abs(self.c) * r / b
            if coupling > 0.0:
                w_max = min(w_max, float(np.sqrt(0.5 * A / coupling)))
                A -= coupling * w_max**2
            return MotionMode("turn", s, self.m11 - self.m12, _no_damping, r / b, A, w_max,
                              (float(s), float(-s)), (float(s), float(-s)))
        if kind == "straight":
            w_max = nu_margin * float(min(self.nu_max))
            return MotionMode("straight", 1, self.m11 + self.m12, _no_damping, r, A, w_max,
                              (1.0, 1.0), (1.0, 1.0))
        raise ValueError(f"unknown motion {kind!r} (turn | straight)")
