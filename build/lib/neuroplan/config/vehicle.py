"""Vehicle YAML (``configs/vehicles/*.yaml``, SPEC §1) -> :class:`VehicleSpec`: model name,
physical parameters, bounds, footprint, horizon defaults."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .checks import (
    PHYS_MAX,
    PHYS_MIN,
    as_float,
    as_int,
    as_mapping,
    as_vector,
    check_keys,
    check_plain_name,
)
from .errors import ConfigError
from .errors import show as _show
from .resources import resolve_ref
from .yamlio import read_yaml

VEHICLE_MODELS = ("uwv", "asv")
VEHICLE_KEYS = {"name", "model", "params", "bounds", "footprint", "sway_clearance", "terminal_tol", "horizon", "description"}
PARAM_KEYS = {
    "uwv": {"r", "b", "d", "m_c", "m_w", "I_c", "I_w", "I_m"},
    "asv": {"m11", "m22", "m33", "d11", "d22", "d33", "delta"},
}
#: parameters given as [constant, |.|-coefficient] pairs; every other parameter is a number
LIST_PARAMS = {"d11", "d22", "d33"}
N_INPUT = {"uwv": 2, "asv": 2}
N_VEL = {"uwv": 2, "asv": 3}


@dataclass(frozen=True, eq=False)
class VehicleSpec:
    """Vehicle parameters, bounds, footprint and horizon defaults (SPEC §1)."""

    name: str
    model: str
    params: dict
    tau_max: np.ndarray
    nu_min: np.ndarray
    nu_max: np.ndarray
    footprint: float
    sway_clearance: float
    terminal_tol: tuple[tuple[int, float], ...]
    horizon: dict  # h, T, Tc, Tp
    source: str = "<vehicle>"

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "model": self.model,
            "params": copy.deepcopy(self.params),
            "bounds": {"tau_max": self.tau_max.tolist(), "nu_min": self.nu_min.tolist(), "nu_max": self.nu_max.tolist()},
            "footprint": self.footprint,
            "sway_clearance": self.sway_clearance,
            "terminal_tol": [[int(i), float(t)] for i, t in self.terminal_tol],
            "horizon": dict(self.horizon),
        }


def vehicle_from_dict(d: Any, file) -> VehicleSpec:
    d = as_mapping(d, file, "(top level)")
    check_keys(d, VEHICLE_KEYS, file, required=("model", "params", "bounds", "footprint", "horizon"))
    model = d["model"]
    if model not in VEHICLE_MODELS:
        raise ConfigError(file, "model", f"unknown vehicle model {_show(model)} (known: {', '.join(VEHICLE_MODELS)})")
    name = check_plain_name(d.get("name", model), file, "name", "vehicle")
    params_in = as_mapping(d["params"], file, "params")
    check_keys(params_in, PARAM_KEYS[model], file, "params", required=tuple(sorted(PARAM_KEYS[model])))
    params: dict = {}
    for k, v in params_in.items():
        if k in LIST_PARAMS:
            params[k] = as_vector(v, file, f"params.{k}", 2, limit=PHYS_MAX).tolist()
            if any(x < 0 for x in params[k]):
                raise ConfigError(file, f"params.{k}", "damping coefficients must be >= 0")
        else:
            nonneg = k in ("d",)
            params[k] = as_float(v, file, f"params.{k}", positive=not nonneg, nonneg=nonneg, limit=PHYS_MAX)
            if not nonneg and params[k] < PHYS_MIN:
                raise ConfigError(file, f"params.{k}", f"must be >= {PHYS_MIN:g}, got {v:g}")
    m, nv = N_INPUT[model], N_VEL[model]
    bounds = as_mapping(d["bounds"], file, "bounds")
    check_keys(bounds, {"tau_max", "nu_min", "nu_max"}, file, "bounds", required=("tau_max", "nu_min", "nu_max"))
    tau_max = as_vector(bounds["tau_max"], file, "bounds.tau_max", m, limit=PHYS_MAX)
    if np.any(tau_max <= 0):
        raise ConfigError(file, "bounds.tau_max", "input bounds must be > 0")
    nu_min = as_vector(bounds["nu_min"], file, "bounds.nu_min", nv, limit=PHYS_MAX)
    nu_max = as_vector(bounds["nu_max"], file, "bounds.nu_max", nv, limit=PHYS_MAX)
    if np.any(nu_max <= 0) or np.any(nu_min > 0):
        raise ConfigError(file, "bounds", "velocity bounds must satisfy nu_min <= 0 < nu_max (rest must be admissible)")
    footprint = as_float(d["footprint"], file, "footprint", positive=True, limit=PHYS_MAX)
    sway = as_float(d.get("sway_clearance", 0.0), file, "sway_clearance", nonneg=True, limit=PHYS_MAX)
    tt_in = d.get("terminal_tol") or []
    if not isinstance(tt_in, list):
        raise ConfigError(file, "terminal_tol", "expected a list of [velocity index, tolerance]")
    terminal_tol = []
    for i, e in enumerate(tt_in):
        if not isinstance(e, list) or len(e) != 2:
            raise ConfigError(file, f"terminal_tol[{i}]", "expected [velocity index, tolerance]")
        idx = as_int(e[0], file, f"terminal_tol[{i}][0]", minimum=0)
        if idx >= nv:
            raise ConfigError(file, f"terminal_tol[{i}][0]", f"velocity index must be < {nv}")
        terminal_tol.append((idx, as_float(e[1], file, f"terminal_tol[{i}][1]", positive=True)))
    horizon = check_horizon(as_mapping(d["horizon"], file, "horizon"), file, "horizon", complete=True)
    return VehicleSpec(name, model, params, tau_max, nu_min, nu_max, footprint, sway, tuple(terminal_tol), horizon, str(file))


def check_horizon(hz: dict, file, prefix: str, complete: bool) -> dict:
    check_keys(hz, {"h", "T", "Tc", "Tp"}, file, prefix, required=("h", "T", "Tc", "Tp") if complete else ())
    out = {k: as_float(v, file, f"{prefix}.{k}", positive=True) for k, v in hz.items()}
    if complete:
        h, T, Tc = out["h"], out["T"], out["Tc"]
        K = T / h
        if not math.isfinite(K) or K > 400.5:  # before round(): T / h may overflow to inf
            raise ConfigError(file, f"{prefix}.T", f"horizon T / h = {K:.6g} sub-steps is too long (at most 400)")
        if abs(K - round(K)) > 1e-9 * max(1.0, K):
            raise ConfigError(file, f"{prefix}.T", f"T = {T:g} must be a whole number of sub-steps h = {h:g}")
        if Tc > T + 1e-12:
            raise ConfigError(file, f"{prefix}.Tc", f"Tc = {Tc:g} must not exceed T = {T:g}")
        if Tc >= T - 1e-12:
            raise ConfigError(file, f"{prefix}.Tc", f"Tc = {Tc:g} must be shorter than T = {T:g} (the backup needs T - Tc > 0)")
        nc = Tc / h
        if abs(nc - round(nc)) > 1e-9 * max(1.0, nc):
            raise ConfigError(file, f"{prefix}.Tc", f"Tc = {Tc:g} must be a whole number of sub-steps h = {h:g}")
    return out


def load_vehicle(ref: str, base_dir=None, referrer=None, key="vehicles") -> VehicleSpec:
    path = resolve_ref(ref, "configs/vehicles", base_dir, referrer, key)
    return vehicle_from_dict(read_yaml(path), path)


def vehicle_from_resolved(resolved: dict) -> VehicleSpec:
    d = dict(resolved["vehicle"])
    d["horizon"] = resolved["horizon"]
    return vehicle_from_dict(d, "<resolved>")
