"""The vehicle interface (SPEC §1).

Arrays are batched along axis 0 (candidates) and time runs along axis 1. A state is
z = [x, y, psi, nu...] (metres, radians, body velocities); an input is tau (SI units).

The continuous dynamics are written once, component by component, in :meth:`Vehicle.rhs`,
against an ``ops`` namespace (``numpy`` or ``casadi``) that provides ``sin``, ``cos`` and
``sqrt``; the same code therefore evaluates batched numpy arrays and builds the CasADi
expressions from which the horizon problems take exact derivatives.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Sequence

import numpy as np

from ..config import VehicleSpec


class Vehicle(ABC):
    model: str = ""
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()

    def __init__(self, spec: VehicleSpec):
        self.spec = spec
        self.name = spec.name
        self.params = dict(spec.params)
        self.nx = len(self.state_names)
        self.m = len(self.input_names)
        self.nv = self.nx - 3
        self.vel_names = self.state_names[3:]
        self.tau_max = np.asarray(spec.tau_max, float)
        self.nu_min = np.asarray(spec.nu_min, float)
        self.nu_max = np.asarray(spec.nu_max, float)
        #: velocities are normalised by the larger magnitude of their two bounds (SPEC §1.2)
        self.nu_scale = np.maximum(np.abs(self.nu_min), np.abs(self.nu_max))
        self.footprint = float(spec.footprint)
        #: cell clearance c: footprint radius plus allowed drift (SPEC §2 step 1)
        self.clearance = float(spec.footprint + spec.sway_clearance)
        hz = spec.horizon
        self.h, self.T, self.Tc, self.Tp = float(hz["h"]), float(hz["T"]), float(hz["Tc"]), float(hz["Tp"])
        self.K = int(round(self.T / self.h))
        self.n_exec = int(round(self.Tc / self.h))
        #: terminal inequalities |nu_j| <= tol (4e); every other velocity must be 0 (equality)
        self.terminal_tol = tuple((int(i), float(t)) for i, t in spec.terminal_tol)
        tol_idx = {i for i, _ in self.terminal_tol}
        self.rest_equal = tuple(j for j in range(self.nv) if j not in tol_idx)

    # ------------------------------------------------------------------ dynamics
    @abstractmethod
    def rhs(self, z: Sequence, tau: Sequence, ops) -> list:
        """Continuous dynamics dz/dt, component by component (paper eq. (1))."""

    def f(self, z: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Batched dz/dt: z (..., nx), tau (..., m) -> (..., nx)."""
        zs = [z[..., i] for i in range(self.nx)]
        ts = [tau[..., i] for i in range(self.m)]
        return np.stack(np.broadcast_arrays(*self.rhs(zs, ts, np)), axis=-1)

    def rk4_step(self, z: np.ndarray, tau: np.ndarray, h: float | None = None) -> np.ndarray:
        """One classical RK4 step with tau held constant (batched over leading axes)."""
        h = self.h if h is None else h
        k1 = self.f(z, tau)
        k2 = self.f(z + 0.5 * h * k1, tau)
        k3 = self.f(z + 0.5 * h * k2, tau)
        k4 = self.f(z + h * k3, tau)
        return z + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)

    def rollout(self, z0: np.ndarray, taus: np.ndarray, h: float | None = None) -> np.ndarray:
        """States under piecewise-constant inputs.

        z0 (N, nx) or (nx,), taus (N, K, m) or (K, m) -> states (N, K+1, nx) (or (K+1, nx)).
        """
        single = taus.ndim == 2
        taus = taus[None] if single else taus
        z = np.broadcast_to(np.asarray(z0, float), (taus.shape[0], self.nx)).copy()
        out = np.empty((taus.shape[0], taus.shape[1] + 1, self.nx))
        out[:, 0] = z
        for k in range(taus.shape[1]):
            z = self.rk4_step(z, taus[:, k], h)
            out[:, k + 1] = z
        return out[0] if single else out

    def rk4_step_sym(self, z, tau, h: float, ops):
        """RK4 step on CasADi (or any ops) column vectors; returns a list of components."""
        def F(zz):
            return self.rhs([zz[i] for i in range(self.nx)], [tau[i] for i in range(self.m)], ops)
        zl = [z[i] for i in range(self.nx)]
        k1 = F(zl)
        k2 = F([a + 0.5 * h * b for a, b in zip(zl, k1)])
        k3 = F([a + 0.5 * h * b for a, b in zip(zl, k2)])
        k4 = F([a + h * b for a, b in zip(zl, k3)])
        return [a + (h / 6.0) * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(zl, k1, k2, k3, k4)]

    # ------------------------------------------------------------------ helpers
    def velocities(self, z: np.ndarray) -> np.ndarray:
        return z[..., 3:]

    def at_rest(self, z: np.ndarray, frac: float = 0.01) -> bool:
        """Every velocity within ``frac`` of its bound's magnitude (SPEC §3 success test)."""
        return bool(np.all(np.abs(z[..., 3:]) <= frac * self.nu_scale))

    def rest_state(self, x: float, y: float, psi: float) -> np.ndarray:
        z = np.zeros(self.nx)
        z[:3] = (x, y, psi)
        return z

    # ------------------------------------------------------------------ model-specific
    @abstractmethod
    def inverse_dynamics(self, nu: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
        """Inputs that realise body accelerations nu_dot at velocities nu (batched, unclipped)."""

    @abstractmethod
    def auxiliary_control(self, z_a: np.ndarray, p_target: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
        """Auxiliary control tau~ (SPEC §4.3) from the (near-)rest state z_a.

        Turn in place to face ``p_target`` with a bounded bang-bang yaw profile, then
        accelerate and brake along the segment [p_a, p_target], ending at rest, covering as
        much of the segment as fits in ``duration`` (a whole number of sub-steps h).
        Returns (taus (n, m), states (n+1, nx)) with n = round(duration / h); inputs within
        bounds; states from :meth:`rollout`, so they obey the dynamics exactly.
        """
