"""``.npz`` bytes without pickles, for the run folder's array files (neurons.npz, plans.npz,
plant.npz).

A leaf module: :mod:`neuroplan.results.io` (which writes the run folder) and
:mod:`neuroplan.results.plans` (plans.npz) both use it and it imports neither, so they form
no import circle (issue #39). ``neuroplan.results.io.npz_bytes`` re-exports it.
"""

from __future__ import annotations

import io

import numpy as np


def npz_bytes(arrays: dict[str, np.ndarray], what: str) -> bytes:
    """``np.savez_compressed`` bytes of ``arrays``, refusing object arrays (no pickles)."""
    out = {}
    for k, v in (arrays or {}).items():
        a = np.asarray(v)
        if a.dtype == object:
            raise ValueError(f"{what}[{k!r}] has dtype object (would need pickles)")
        out[str(k)] = a
    buf = io.BytesIO()
    np.savez_compressed(buf, **out)
    return buf.getvalue()
