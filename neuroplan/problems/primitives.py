"""The RK4 step with its interior samples, and the buffered call of mapped CasADi functions.

A leaf module: :mod:`neuroplan.problems.horizon` (the horizon problems) and
:mod:`neuroplan.problems.shooting_derivatives` (their stage-wise derivatives) both use these and it
imports neither, so the two form no import circle (issue #39). ``neuroplan.problems.horizon``
re-exports both names.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..vehicles.base import Vehicle


def buffered_call(maps: dict, key, make, N: int, args: list[np.ndarray], shapes: list[tuple]) -> list[np.ndarray]:
    """Evaluate the mapped function ``make()`` (built once per ``key`` and kept in ``maps``) through
    a zero-copy buffer: ``args`` in the memory layout of its inputs (C-order (N, k) arrays for
    mapped ones), outputs (N, *shape) in CasADi's column-major order (callers transpose matrices)."""
    if key not in maps:
        maps[key] = make().buffer()
    buf, trigger = maps[key]
    ins = [np.ascontiguousarray(a, dtype=float) for a in args]
    outs = [np.empty((N, *sh)) for sh in shapes]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for j, o in enumerate(outs):
        buf.set_res(j, memoryview(o))
    trigger()
    return outs


def _rk4_and_samples(V: Vehicle, z: list, tau: list, h: float, samples: int):
    """The RK4 step of h from z with input tau, and the states at the ``samples - 1`` interior
    sample instants of the sub-step, by successive RK4 steps of h / samples from z (as the
    Procedure's dense check integrates them; the first shares the full step's first stage):
    (state after h, [states at h j / samples, j = 1..samples-1]), lists of components."""
    F = lambda zz: V.rhs(zz, tau, ca)  # noqa: E731
    k1 = F(z)
    k2 = F([a + 0.5 * h * b for a, b in zip(z, k1, strict=True)])
    k3 = F([a + 0.5 * h * b for a, b in zip(z, k2, strict=True)])
    k4 = F([a + h * b for a, b in zip(z, k3, strict=True)])
    full = [a + (h / 6.0) * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(z, k1, k2, k3, k4, strict=True)]
    out, zq, q = [], z, h / max(1, samples)
    for j in range(1, samples):
        j1 = k1 if j == 1 else F(zq)
        j2 = F([a + 0.5 * q * b for a, b in zip(zq, j1, strict=True)])
        j3 = F([a + 0.5 * q * b for a, b in zip(zq, j2, strict=True)])
        j4 = F([a + q * b for a, b in zip(zq, j3, strict=True)])
        zq = [a + (q / 6.0) * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(zq, j1, j2, j3, j4, strict=True)]
        out.append(zq)
    return full, out
