"""The vehicle interface (SPEC §1) and the auxiliary control τ̃ (SPEC §4.3).

Arrays are batched along axis 0 (candidates) and time runs along axis 1. A state is
z = [x, y, psi, nu...] (metres, radians, body velocities); an input is tau (SI units).

The continuous dynamics are written once, component by component, in :meth:`Vehicle.rhs`,
against an ``ops`` namespace (``numpy``, ``casadi`` or ``math``) that provides ``sin``,
``cos`` and ``sqrt``; the same code therefore evaluates batched numpy arrays, builds the
CasADi expressions from which the horizon problems take exact derivatives, and runs fast
scalar (pure Python float) steps inside the auxiliary control.

Auxiliary control (SPEC §4.3, used to extend the backup so that it stays a feasible,
at-rest-ending candidate of problem (4), constraint (4e)). Both vehicles reduce to a scalar
ODE in each of two motions (SPEC §1.2, last paragraph):

* *turn in place*: UWV ω_R = −ω_L, ASV u = v = 0 under a pure yaw moment;
* *straight*: UWV ω_R = ω_L, ASV r = v = 0 under a pure surge force.

Each motion is described by a :class:`MotionMode`, the scalar model
``mu w' = tau_s − damp(w)`` with displacement rate ``gain · w`` (rad/s or m/s), an input
budget ``|tau_s| <= tau_budget`` and a speed bound ``0 <= w <= w_max``.
:meth:`Vehicle.auxiliary_control` then

1. builds the discrete time-optimal *envelope* of velocity samples for N sub-steps,
   W_k = min(F_k, B_{N−k}), where F accelerates from rest with +tau_budget (capped at
   w_max) and B is the backward sequence that brakes to rest with −tau_budget (this is the
   bang-bang profile: accelerate, coast at the bound, decelerate);
2. picks the smallest N whose envelope covers the required displacement X (the heading
   error, or the remaining segment length), and scales the samples by s ∈ (0, 1] so that
   the displacement of the scalar RK4 model equals X exactly (``brentq`` on s); when N
   would exceed the sub-steps left it uses all of them with s = 1 ("as far as fits");
3. *tracks* the samples on the full model: per sub-step a small Newton solve on the RK4
   map of the full state finds the input for which the actuated velocities (UWV both
   wheels, ASV u and r) hit the next samples exactly. In the pure cases (exact rest, d = 0
   for the UWV) the first guess, the scalar model's input, is already exact; with residual
   velocities (ASV sway up to 0.005 m/s at "rest") Newton adds the small compensating
   inputs (τ_u against m22 v r during a turn, τ_r against (m11 − m22) u v when straight).

Observed (tests/test_vehicles.py and a 400-case stress run): from exact rest the distance to
the segment stays below 1e-13 m (UWV) and 1e-11 m (ASV, from the u >= 0 bias
:data:`ZERO_BIAS`), inputs reach at most ``tau_margin`` of their bounds, final tracked
velocities are below 1e-14 (UWV) and exactly :data:`ZERO_BIAS` / 1e-17 (ASV u / r). With
residual ASV sway v0 the unactuated drift ∫ v dt ≤ |v0| m22/d22 ≈ 0.01 m (for |v0| = 0.005)
moves the vessel off the segment in the direction of its body y-axis; no input can prevent
it, so for segments shorter than that drift "never passes p_target" holds only up to it.

The returned states come from :meth:`Vehicle.rollout` of the returned inputs, so they obey
the RK4 dynamics exactly. Velocity samples are piecewise linear in time only for linear
models; for the UWV with d = 0 the inputs are exactly ±budget (times s) and the profile is
an exact trapezoid.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import brentq

from ..config import VehicleSpec

#: a tracked velocity whose lower bound is exactly 0 (ASV u >= 0) is aimed at this value
#: instead of 0, so that rounding never puts a sample at -1e-17 (m/s)
ZERO_BIAS = 1e-12
#: the straight run stops this far (m) before the foot point of p_target
SHORT_M = 1e-9


def wrap_angle(a: float) -> float:
    """Wrap an angle (rad) to [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class MotionMode:
    """A motion (turn in place or straight) reduced to ``mu w' = tau_s − damp(w)`` (SPEC §1).

    ``w >= 0`` is the scalar speed (UWV: wheel speed, rad/s; ASV: r in rad/s or u in m/s);
    the displacement (heading in rad or distance in m) grows at ``gain * w``. The full
    input is ``tau_s * input_dir`` (plus the small compensation found by tracking) and the
    tracked velocities are ``w * nu_dir`` (over :attr:`Vehicle.tracked`).
    """

    name: str
    sign: int
    mu: float
    damp: Callable[[float], float]
    gain: float
    tau_budget: float
    w_max: float
    input_dir: tuple[float, ...]
    nu_dir: tuple[float, ...]


class Vehicle(ABC):
    model: str = ""
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    #: indices into nu of the velocities the inputs control directly (one per input); the
    #: auxiliary control tracks these, the others (ASV sway) follow the dynamics
    tracked: tuple[int, ...] = ()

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
        self._envelopes: dict = {}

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
        k2 = F([a + 0.5 * h * b for a, b in zip(zl, k1, strict=True)])
        k3 = F([a + 0.5 * h * b for a, b in zip(zl, k2, strict=True)])
        k4 = F([a + h * b for a, b in zip(zl, k3, strict=True)])
        return [a + (h / 6.0) * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(zl, k1, k2, k3, k4, strict=True)]

    def rk4_step_py(self, z: Sequence[float], tau: Sequence[float], h: float | None = None) -> list[float]:
        """One RK4 step of a single state on Python floats (fast for one state; same maths)."""
        h = self.h if h is None else h
        rhs = self.rhs
        k1 = rhs(z, tau, math)
        k2 = rhs([a + 0.5 * h * b for a, b in zip(z, k1, strict=True)], tau, math)
        k3 = rhs([a + 0.5 * h * b for a, b in zip(z, k2, strict=True)], tau, math)
        k4 = rhs([a + h * b for a, b in zip(z, k3, strict=True)], tau, math)
        c = h / 6.0
        return [a + c * (b + 2.0 * d + 2.0 * e + g) for a, b, d, e, g in zip(z, k1, k2, k3, k4, strict=True)]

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
    def motion_mode(self, kind: str, sign: int = 1, tau_margin: float = 0.9,
                    nu_margin: float = 0.99) -> MotionMode:
        """The scalar model of ``kind`` = ``"turn"`` (direction ``sign`` = ±1) or ``"straight"``.

        ``tau_margin`` and ``nu_margin`` are the fractions of the input and velocity bounds the
        profile may use.
        """

    # ------------------------------------------------------------------ auxiliary control
    def auxiliary_control(self, z_a: np.ndarray, p_target: np.ndarray, duration: float, *,
                          tau_margin: float = 0.9, nu_margin: float = 0.99,
                          reach_tol_m: float = 1e-3, lateral_tol_m: float = 1e-5,
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Auxiliary control tau~ (SPEC §4.3) from the (near-)rest state z_a.

        Turn in place to face ``p_target`` (bearing atan2(p_target − p_a), shortest way)
        with a bounded bang-bang yaw profile, then accelerate and brake along the segment
        [p_a, p_target], ending at rest, covering as much of the segment as fits in
        ``duration`` (n = round(duration / h) sub-steps) and never passing p_target
        (the projection of the position on the segment stays <= its length). Remaining
        sub-steps hold the vehicle at rest.

        * within ``reach_tol_m`` of p_target: no motion (only holding at rest);
        * heading error whose straight run would leave the segment by at most
          ``lateral_tol_m`` (m): no turn, drive straight to the foot of the perpendicular;
        * not enough sub-steps to finish the turn: turn as far as fits, ending at rest.

        Inputs use at most ``tau_margin`` of their bounds (plus the small compensation of
        residual velocities), velocities at most ``nu_margin`` of theirs. From exact rest the
        final tracked velocities (UWV ω_R, ω_L; ASV u, r) are 0 to rounding (ASV u ends at
        :data:`ZERO_BIAS`); the ASV's unactuated sway decays through damping. The turn leaves
        p_a only through residual sway (drift ≤ ∫|v| dt ≈ v0 · m22/d22, ≈ 0.01 m for
        v0 = 0.005 m/s); from exact rest the lateral deviation is at rounding level.

        Returns (taus (n, m), states (n+1, nx)); states = :meth:`rollout` (z_a, taus).
        """
        h = self.h
        n = int(round(float(duration) / h))
        z0 = np.asarray(z_a, float).reshape(self.nx)
        pt = np.asarray(p_target, float).reshape(2)
        if n <= 0:
            return np.zeros((0, self.m)), z0[None].copy()
        z = [float(v) for v in z0]
        taus: list[list[float]] = []
        dx, dy = float(pt[0] - z[0]), float(pt[1] - z[1])
        dist = math.hypot(dx, dy)
        if dist > reach_tol_m:
            ex, ey = dx / dist, dy / dist
            bearing = math.atan2(ey, ex)
            err = wrap_angle(bearing - z[2])
            turn_complete = True
            if not (math.cos(err) > 0.0 and dist * abs(math.sin(err)) <= lateral_tol_m):
                mode = self.motion_mode("turn", 1 if err >= 0 else -1, tau_margin, nu_margin)
                w, ts, turn_complete = self._plan_profile(mode, abs(err), n)
                z = self._track(z, mode, w, ts, taus)
            left = n - len(taus)
            if turn_complete and left >= 2:
                rx, ry = float(pt[0] - z[0]), float(pt[1] - z[1])
                remaining = rx * ex + ry * ey              # along-segment distance still to go
                herr = wrap_angle(z[2] - bearing)
                # along the heading, to the foot of the perpendicular from p_target, minus
                # SHORT_M so that rounding and the ZERO_BIAS creep never pass p_target
                run = remaining * math.cos(herr) - SHORT_M
                if math.hypot(rx, ry) > reach_tol_m and run > 0.0 and math.cos(herr) > 0.0:
                    mode = self.motion_mode("straight", 1, tau_margin, nu_margin)
                    w, ts, _ = self._plan_profile(mode, run, left)
                    z = self._track(z, mode, w, ts, taus)
        while len(taus) < n:                              # hold at rest
            z = self._track(z, None, [0.0, 0.0], [0.0], taus)
        tau_arr = np.array(taus, float).reshape(n, self.m)
        # safety net (never active from near-rest states): the bounds are hard (4b)
        tau_arr = np.clip(tau_arr, -self.tau_max, self.tau_max)
        return tau_arr, self.rollout(z0, tau_arr)

    def auxiliary_turn(self, z_a: np.ndarray, psi_target: float, duration: float, *,
                       tau_margin: float = 0.9, nu_margin: float = 0.99) -> tuple[np.ndarray, np.ndarray]:
        """Turn in place toward heading ``psi_target`` (rad) with the bang-bang yaw profile of
        :meth:`auxiliary_control`, as far as fits in ``duration``, ending at rest.

        Used in the terminal phase once the position is reached: the remaining heading
        error is removed without leaving the goal (turning in place does not move p).
        Returns (taus (n, m), states (n+1, nx)).
        """
        n = int(round(float(duration) / self.h))
        z0 = np.asarray(z_a, float).reshape(self.nx)
        if n <= 0:
            return np.zeros((0, self.m)), z0[None].copy()
        z = [float(v) for v in z0]
        taus: list[list[float]] = []
        err = wrap_angle(float(psi_target) - z[2])
        if abs(err) > 1e-9:
            mode = self.motion_mode("turn", 1 if err >= 0 else -1, tau_margin, nu_margin)
            w, ts, _ = self._plan_profile(mode, abs(err), n)
            z = self._track(z, mode, w, ts, taus)
        while len(taus) < n:                              # hold at rest
            z = self._track(z, None, [0.0, 0.0], [0.0], taus)
        tau_arr = np.clip(np.array(taus, float).reshape(n, self.m), -self.tau_max, self.tau_max)
        return tau_arr, self.rollout(z0, tau_arr)

    # -- scalar model -------------------------------------------------------------------
    def _scalar_step(self, mode: MotionMode, w: float, tau_s: float) -> tuple[float, float]:
        """RK4 of ``mu w' = tau_s − damp(w)``, ``pos' = gain w``: (w_next, displacement)."""
        h, mu, damp = self.h, mode.mu, mode.damp
        k1 = (tau_s - damp(w)) / mu
        w2 = w + 0.5 * h * k1
        k2 = (tau_s - damp(w2)) / mu
        w3 = w + 0.5 * h * k2
        k3 = (tau_s - damp(w3)) / mu
        w4 = w + h * k3
        k4 = (tau_s - damp(w4)) / mu
        return (w + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4),
                mode.gain * (h / 6.0) * (w + 2.0 * w2 + 2.0 * w3 + w4))

    def _scalar_input(self, mode: MotionMode, w0: float, w1: float) -> tuple[float, float]:
        """The scalar input that takes w0 to w1 in one sub-step, and the displacement."""
        h, mu = self.h, mode.mu
        tau = mu * (w1 - w0) / h + mode.damp(0.5 * (w0 + w1))  # inverse dynamics at midpoint
        wn, dp = self._scalar_step(mode, w0, tau)
        tol = 1e-15 * max(mode.w_max, abs(w1))
        slope = None
        for _ in range(8):
            r = wn - w1
            if abs(r) <= tol:
                break
            if slope is None:
                eps = 1e-7 * mode.tau_budget
                slope = (self._scalar_step(mode, w0, tau + eps)[0] - wn) / eps
            tau -= r / slope
            wn, dp = self._scalar_step(mode, w0, tau)
        return tau, dp

    def _brake_from(self, mode: MotionMode, w1: float) -> float:
        """The speed w from which braking with −tau_budget for one sub-step ends at w1."""
        A = mode.tau_budget
        w = w1 + self.h * (A + mode.damp(w1)) / mode.mu
        for _ in range(12):
            wn = self._scalar_step(mode, w, -A)[0]
            r = wn - w1
            if abs(r) <= 1e-15 * mode.w_max:
                break
            eps = 1e-7 * mode.w_max
            slope = (self._scalar_step(mode, w + eps, -A)[0] - wn) / eps
            w -= r / slope
        return w

    def _envelope(self, mode: MotionMode, N: int) -> np.ndarray:
        """Time-optimal velocity samples for N sub-steps from rest to rest (bang-bang)."""
        key = (mode.name, mode.sign, mode.tau_budget, mode.w_max)
        F, B = self._envelopes.setdefault(key, ([0.0], [0.0]))
        while len(F) <= N:
            F.append(F[-1] if F[-1] >= mode.w_max else
                     min(self._scalar_step(mode, F[-1], mode.tau_budget)[0], mode.w_max))
            B.append(B[-1] if B[-1] >= mode.w_max else min(self._brake_from(mode, B[-1]), mode.w_max))
        return np.minimum(np.asarray(F[:N + 1]), np.asarray(B[N::-1]))

    def _displacement(self, mode: MotionMode, w: np.ndarray, s: float) -> tuple[float, list[float]]:
        total, ts = 0.0, []
        for k in range(len(w) - 1):
            tau, dp = self._scalar_input(mode, s * float(w[k]), s * float(w[k + 1]))
            total += dp
            ts.append(tau)
        return total, ts

    def _plan_profile(self, mode: MotionMode, X: float, n_avail: int) -> tuple[list[float], list[float], bool]:
        """Velocity samples (N+1), scalar inputs (N) and whether displacement X is reached.

        N is the smallest number of sub-steps whose envelope covers X (at most n_avail);
        the samples are the envelope scaled so that the scalar RK4 displacement equals X.
        """
        if n_avail < 2 or X <= 0.0:
            return [], [], X <= 0.0

        def est(N):  # trapezoid estimate of the envelope's displacement
            return mode.gain * self.h * float(np.sum(self._envelope(mode, N)))

        if est(n_avail) < X:
            N = n_avail
        else:
            lo, hi = 1, n_avail                  # est(lo) = 0 < X <= est(hi)
            while hi - lo > 1:
                mid = (lo + hi) // 2
                lo, hi = (lo, mid) if est(mid) >= X else (mid, hi)
            N = hi
        W = self._envelope(mode, N)
        D1, ts = self._displacement(mode, W, 1.0)
        while N > 2:                              # the estimate may be one step off
            Wm = self._envelope(mode, N - 1)
            Dm, tm = self._displacement(mode, Wm, 1.0)
            if Dm < X:
                break
            N, W, D1, ts = N - 1, Wm, Dm, tm
        while D1 < X and N < n_avail:
            N += 1
            W = self._envelope(mode, N)
            D1, ts = self._displacement(mode, W, 1.0)
        if D1 <= X:
            return [float(v) for v in W], ts, D1 >= X
        s = brentq(lambda s: self._displacement(mode, W, s)[0] - X, 0.0, 1.0,
                   xtol=1e-16, rtol=4 * np.finfo(float).eps, maxiter=100)
        _, ts = self._displacement(mode, W, s)
        return [s * float(v) for v in W], ts, True

    # -- tracking on the full model -------------------------------------------------------
    def _track(self, z: list[float], mode: MotionMode | None, w: list[float], ts: list[float],
               taus: list[list[float]]) -> list[float]:
        """Follow the samples w[1:] on the full RK4 model; appends inputs, returns the state."""
        idx = self.tracked
        for k in range(len(w) - 1):
            if mode is None:
                target = [0.0] * len(idx)
                tau0 = [0.0] * self.m
            else:
                target = [w[k + 1] * c for c in mode.nu_dir]
                tau0 = [ts[k] * c for c in mode.input_dir]
            for i, j in enumerate(idx):
                if self.nu_min[j] == 0.0 and target[i] < ZERO_BIAS:
                    target[i] = ZERO_BIAS
            tau, z = self._track_step(z, tau0, target)
            taus.append(tau)
        return z

    def _track_step(self, z: list[float], tau: list[float], target: list[float]) -> tuple[list[float], list[float]]:
        """Newton on the RK4 map: tau such that the tracked velocities of the next state hit target."""
        idx = [3 + j for j in self.tracked]
        scale = [float(self.nu_scale[j]) for j in self.tracked]
        zn = self.rk4_step_py(z, tau)
        res = np.array([zn[i] - t for i, t in zip(idx, target, strict=True)])
        J = None
        for _ in range(8):
            if all(abs(r) <= 1e-14 * s for r, s in zip(res, scale, strict=True)):
                break
            if J is None:
                J = np.empty((len(idx), self.m))
                for j in range(self.m):
                    eps = 1e-6 * float(self.tau_max[j])
                    tp = list(tau)
                    tp[j] += eps
                    zp = self.rk4_step_py(z, tp)
                    J[:, j] = [(zp[i] - zn[i]) / eps for i in idx]
            tau = [a - b for a, b in zip(tau, np.linalg.solve(J, res), strict=True)]
            zn = self.rk4_step_py(z, tau)
            res = np.array([zn[i] - t for i, t in zip(idx, target, strict=True)])
        return [float(t) for t in tau], zn
