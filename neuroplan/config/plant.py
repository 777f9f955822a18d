"""The experiment's ``plant:`` section (SPEC §11, revision 3): how the simulated vehicle
differs from the model the planner uses. Checked and completed here; simulated by
:mod:`neuroplan.sim.plant`.

Keys (physical units; every sub-section optional, a missing one is absent, not zero)::

    plant:
      current:  {speed: 0.05, direction: 1.5708, sigma: 0.0, tau: 10.0}  # ASV only
                # m/s; rad in the world frame, the way the water flows; Gauss-Markov part:
                # standard deviation (m/s, each world axis) and time constant (s)
      mismatch: {m11: 1.2, d11: 0.8}   # factors on the vehicle YAML's own parameter names
      force:    {surge: 0.0, sway: 0.0, yaw: 0.0, sigma: 0.0, tau: 10.0}   # ASV: N, N, N m
                {right: 0.0, left: 0.0, sigma: 0.0, tau: 10.0}             # UWV: wheel torques, N m
                # constant plus a Gauss-Markov part of standard deviation sigma (each component)
      slip:     {ratio: 0.1, sigma: 0.0, tau: 5.0}                         # UWV only
                # effective wheel radius r (1 - s), s = clip(ratio + Gauss-Markov, 0, 0.95) per wheel
      noise:    {position: 0.02, heading: 0.01, velocity: 0.0}
                # standard deviations of the measured state: m (each axis), rad, and the
                # velocities' own units (rad/s for wheel speeds, m/s and rad/s for the ASV)
      delay: 0.3   # s, a whole number of sub-steps h: the executed input lags the planned one

Sweeps and overrides reach it by dotted keys, ``plant.current.speed: [0, 0.1, 0.2]``.
"""

from __future__ import annotations

import copy
import math
from typing import Any

from .checks import as_float, as_mapping
from .errors import ConfigError
from .errors import show as _show

#: keys of each sub-section and their defaults (a sub-section given fills the rest from these)
CURRENT_KEYS = {"speed": 0.0, "direction": 0.0, "sigma": 0.0, "tau": 10.0}
FORCE_KEYS = {"asv": {"surge": 0.0, "sway": 0.0, "yaw": 0.0}, "uwv": {"right": 0.0, "left": 0.0}}
PROCESS_KEYS = {"sigma": 0.0, "tau": 10.0}
SLIP_KEYS = {"ratio": 0.0, "sigma": 0.0, "tau": 5.0}
NOISE_KEYS = {"position": 0.0, "heading": 0.0, "velocity": 0.0}
PLANT_KEYS = ("current", "mismatch", "force", "slip", "noise", "delay")
#: largest slip ratio (s = 1 would stop the vehicle whatever the wheels do)
SLIP_MAX = 0.95
#: a mismatch factor must lie in [1 / MISMATCH_MAX, MISMATCH_MAX]
MISMATCH_MAX = 100.0


def set_dotted(plant: dict, key: str, value: Any, file) -> None:
    """Set ``plant.<a>.<b>`` (an override or grid key) in the plant section."""
    parts = key.split(".")[1:]
    if not parts or not all(parts):
        raise ConfigError(file, key, "expected plant.<section>[.<key>]")
    d = plant
    for p in parts[:-1]:
        cur = d.get(p)
        if cur is None:
            cur = d[p] = {}
        if not isinstance(cur, dict):
            raise ConfigError(file, key, f"plant.{p} is not a mapping")
        d = cur
    d[parts[-1]] = copy.deepcopy(value)


def _section(raw: Any, allowed: dict, file, key: str, vehicle_model: str) -> dict:
    m = as_mapping(raw, file, key)
    out = {}
    for k in m:
        if k not in allowed:
            raise ConfigError(file, f"{key}.{k}", f"unknown key for the {vehicle_model} (known: {', '.join(allowed)})")
    for k, default in allowed.items():
        out[k] = as_float(m.get(k, default), file, f"{key}.{k}", limit=1e6)
    return out


def _nonneg(sec: dict, names, file, key: str) -> None:
    for n in names:
        if sec[n] < 0:
            raise ConfigError(file, f"{key}.{n}", f"must be >= 0, got {sec[n]:g}")


def _positive(sec: dict, names, file, key: str) -> None:
    for n in names:
        if sec[n] <= 0:
            raise ConfigError(file, f"{key}.{n}", f"must be > 0, got {sec[n]:g}")


def check_plant(raw: Any, vehicle: dict, horizon: dict, file, key: str = "plant") -> dict:
    """The checked, completed plant section of one case (a plain dict; ``{}`` = the model).

    ``vehicle`` is the resolved vehicle section (model, params), ``horizon`` its h, Tc, Tp.
    Bad values raise :class:`ConfigError` naming ``file`` and the key.
    """
    if raw is None:
        return {}
    d = as_mapping(raw, file, key)
    model = str(vehicle["model"])
    for k in d:
        if k not in PLANT_KEYS:
            raise ConfigError(file, f"{key}.{k}", f"unknown key (known: {', '.join(PLANT_KEYS)})")
    out: dict = {}
    if d.get("current") is not None:
        if model != "asv":
            raise ConfigError(file, f"{key}.current", f"a water current acts on the ASV only, not the {model}")
        sec = _section(d["current"], CURRENT_KEYS, file, f"{key}.current", model)
        _nonneg(sec, ("speed", "sigma"), file, f"{key}.current")
        _positive(sec, ("tau",), file, f"{key}.current")
        out["current"] = sec
    if d.get("mismatch") is not None:
        m = as_mapping(d["mismatch"], file, f"{key}.mismatch")
        params = vehicle["params"]
        sec = {}
        for name, f in m.items():
            if name not in params:
                raise ConfigError(file, f"{key}.mismatch.{name}",
                                  f"unknown parameter of the {model} (known: {', '.join(params)})")
            f = as_float(f, file, f"{key}.mismatch.{name}")
            if not (1.0 / MISMATCH_MAX <= f <= MISMATCH_MAX):
                raise ConfigError(file, f"{key}.mismatch.{name}",
                                  f"a factor must lie in [{1 / MISMATCH_MAX:g}, {MISMATCH_MAX:g}], got {f:g}")
            sec[str(name)] = f
        out["mismatch"] = dict(sorted(sec.items()))
    if d.get("force") is not None:
        if model not in FORCE_KEYS:
            raise ConfigError(file, f"{key}.force", f"no disturbance force model for the {model}")
        sec = _section(d["force"], {**FORCE_KEYS[model], **PROCESS_KEYS}, file, f"{key}.force", model)
        _nonneg(sec, ("sigma",), file, f"{key}.force")
        _positive(sec, ("tau",), file, f"{key}.force")
        out["force"] = sec
    if d.get("slip") is not None:
        if model != "uwv":
            raise ConfigError(file, f"{key}.slip", f"wheel slip acts on the UWV only, not the {model}")
        sec = _section(d["slip"], SLIP_KEYS, file, f"{key}.slip", model)
        _nonneg(sec, ("ratio", "sigma"), file, f"{key}.slip")
        _positive(sec, ("tau",), file, f"{key}.slip")
        if sec["ratio"] > SLIP_MAX:
            raise ConfigError(file, f"{key}.slip.ratio", f"must be at most {SLIP_MAX:g}, got {sec['ratio']:g}")
        out["slip"] = sec
    if d.get("noise") is not None:
        sec = _section(d["noise"], NOISE_KEYS, file, f"{key}.noise", model)
        _nonneg(sec, tuple(NOISE_KEYS), file, f"{key}.noise")
        out["noise"] = sec
    if d.get("delay") is not None:
        delay = as_float(d["delay"], file, f"{key}.delay")
        h, Tc = float(horizon["h"]), float(horizon["Tc"])
        n = delay / h
        if delay < 0 or abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(file, f"{key}.delay",
                              f"must be a whole number of sub-steps h = {h:g} s (>= 0), got {_show(d['delay'])}")
        if round(n) * h > Tc + 1e-12:
            raise ConfigError(file, f"{key}.delay", f"must be at most Tc = {Tc:g} s, got {delay:g}")
        out["delay"] = float(round(n) * h)
    return out


def delay_steps(plant: dict, h: float) -> int:
    """The input delay in whole sub-steps."""
    return int(round(float(plant.get("delay", 0.0)) / h)) if plant else 0


def is_nominal(plant: dict | None) -> bool:
    """True if the plant is the planner's model exactly (no section, or nothing in it acts)."""
    if not plant:
        return True
    c, f, s, n = (plant.get(k) for k in ("current", "force", "slip", "noise"))
    acts = [
        c is not None and (c["speed"] > 0 or c["sigma"] > 0),
        any(not math.isclose(v, 1.0, rel_tol=0, abs_tol=0) for v in (plant.get("mismatch") or {}).values()),
        f is not None and any(v != 0 for k, v in f.items() if k != "tau"),
        s is not None and (s["ratio"] > 0 or s["sigma"] > 0),
        n is not None and any(v > 0 for v in n.values()),
        float(plant.get("delay", 0.0)) > 0,
    ]
    return not any(acts)
