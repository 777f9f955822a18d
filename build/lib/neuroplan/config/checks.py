"""Validators of YAML values: numbers, integers, vectors, mappings, keys, plain names.

Numbers are checked for type, finiteness and range before anything uses them: terrain
coordinates within +-MAX_COORD, vehicle numbers within +-PHYS_MAX (positive parameters at
least PHYS_MIN), counts at most MAX_COUNT, seeds at most MAX_SEED, so that nothing
downstream overflows or divides by zero. Names that become folder names (experiment,
terrain, vehicle) must be plain folder names.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .errors import ConfigError
from .errors import show as _show

#: largest coordinate (m) a terrain may use: beyond this box widths and grid sizes overflow
MAX_COORD = 1e6
#: range of a vehicle's physical numbers (parameters, bounds, footprint; SI units): outside
#: it the model's coefficients overflow or divide by zero
PHYS_MIN, PHYS_MAX = 1e-9, 1e6
#: largest seed (numpy SeedSequence entropy and run folder names stay reasonable)
MAX_SEED = 2**63 - 1
#: largest integer override (counts: particles, iterations, grid cells, ...)
MAX_COUNT = 10**9
#: longest experiment, terrain and vehicle names (they make up folder names of <= 255 bytes)
MAX_NAME_BYTES = {"experiment": 255, "terrain": 64, "vehicle": 64}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def as_float(v: Any, file, key: str, *, positive: bool = False, nonneg: bool = False,
             limit: float | None = None) -> float:
    if not _is_number(v):
        raise ConfigError(file, key, f"expected a number, got {_show(v)}")
    try:
        f = float(v)
    except OverflowError:  # an int beyond the float range
        f = math.inf
    if not math.isfinite(f):
        raise ConfigError(file, key, f"must be finite, got {_show(v)}")
    if limit is not None and abs(f) > limit:
        raise ConfigError(file, key, f"must be within +-{limit:g}, got {v:g}")
    if positive and f <= 0:
        raise ConfigError(file, key, f"must be > 0, got {v}")
    if nonneg and f < 0:
        raise ConfigError(file, key, f"must be >= 0, got {v}")
    return f


def as_int(v: Any, file, key: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        else:
            raise ConfigError(file, key, f"expected an integer, got {_show(v)}")
    if minimum is not None and v < minimum:
        raise ConfigError(file, key, f"must be >= {minimum}, got {_show(v)}")
    if maximum is not None and v > maximum:
        raise ConfigError(file, key, f"must be <= {maximum}, got {_show(v)}")
    return int(v)


def as_vector(v: Any, file, key: str, n: int | None = None, *, limit: float | None = None) -> np.ndarray:
    if not isinstance(v, (list, tuple)):
        raise ConfigError(file, key, f"expected a list of numbers, got {_show(v)}")
    if n is not None and len(v) != n:
        raise ConfigError(file, key, f"expected {n} numbers, got {len(v)}")
    return np.array([as_float(x, file, f"{key}[{i}]", limit=limit) for i, x in enumerate(v)], dtype=float)


def as_mapping(v: Any, file, key: str) -> dict:
    if not isinstance(v, dict):
        raise ConfigError(file, key, f"expected a mapping, got {_show(v)}")
    for k in v:
        if not isinstance(k, str):
            raise ConfigError(file, key, f"keys must be strings, got {_show(k)}")
    return v


def check_keys(d: dict, allowed, file, prefix: str = "", required=()) -> None:
    for k in d:
        if k not in allowed:
            raise ConfigError(file, _join(prefix, k), f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in required:
        if k not in d:
            raise ConfigError(file, _join(prefix, k), "missing required key")


def _join(prefix: str, k: str) -> str:
    return f"{prefix}.{k}" if prefix else str(k)




def check_plain_name(name: Any, file, key: str, what: str) -> str:
    """A name that is used as (part of) a folder name: no separators, no control characters."""
    if not isinstance(name, str) or not name:
        raise ConfigError(file, key, f"expected a non-empty string, got {_show(name)}")
    if ("/" in name or "\\" in name or os.sep in name or name in (".", "..")
            or any(ord(c) < 32 or ord(c) == 127 for c in name)):
        raise ConfigError(file, key, f"expected a plain folder name (no path separators or control characters), got {_show(name)}")
    limit = MAX_NAME_BYTES[what]
    if len(name.encode("utf-8", "surrogatepass")) > limit:
        raise ConfigError(file, key, f"{what} name longer than {limit} bytes")
    return name


