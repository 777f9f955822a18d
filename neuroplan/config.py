"""YAML -> validated, frozen configuration objects.

Every bad input raises :class:`ConfigError`, whose text is one line ``FILE: KEY: problem``;
the CLI prints it on stderr and exits with code 2 before anything is written.

Objects built here:

* :class:`Terrain` (SPEC §9 terrain YAML): box, obstacles as convex CCW vertex arrays,
  starts, goal, optional hand-made free-space cells.
* :class:`VehicleSpec` (``configs/vehicles/*.yaml``): model name, physical parameters,
  bounds, footprint, horizon defaults (SPEC §1).
* :class:`Experiment` (SPEC §9 experiment YAML): the grid axes and dotted overrides.
* :func:`resolve_case` merges defaults (``configs/defaults.yaml``), vehicle, terrain and
  overrides into one plain nested dict, the *resolved run config*, which is all a worker
  needs (plain data, never solver objects) and whose hash names the run folder.

Names (``a``, ``uwv``) are looked up under the project's ``terrains/`` and
``configs/vehicles/`` folders; anything containing a path separator or ending in ``.yaml``
is a path, resolved against the folder of the file that names it.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: Project root (the checkout; the package is installed editable).
PROJECT_ROOT = Path(os.environ.get("NEUROPLAN_HOME", Path(__file__).resolve().parents[1]))
MAX_YAML_BYTES = 1_000_000
MAX_YAML_ALIASES = 100


class ConfigError(Exception):
    """A bad input: one line naming the file, the key and the problem."""

    def __init__(self, file: str | os.PathLike | None, key: str | None, problem: str):
        self.file = str(file) if file is not None else "<input>"
        self.key = key or "-"
        self.problem = " ".join(str(problem).split())
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.problem}"


# ----------------------------------------------------------------------------- YAML
def read_yaml(path: str | os.PathLike) -> Any:
    """Read a YAML file safely (``yaml.safe_load``), refusing huge files and alias bombs."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(p, None, "file not found")
    if p.is_dir():
        raise ConfigError(p, None, "is a directory, expected a YAML file")
    try:
        size = p.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(p, None, f"file too large ({size} bytes > {MAX_YAML_BYTES})")
        text = p.read_text(encoding="utf-8")
    except ConfigError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(p, None, f"cannot read: {exc}") from None
    return parse_yaml_text(text, p)


def parse_yaml_text(text: str, source: str | os.PathLike = "<input>") -> Any:
    try:
        aliases = 0
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent):
                aliases += 1
                if aliases > MAX_YAML_ALIASES:
                    raise ConfigError(source, None, f"more than {MAX_YAML_ALIASES} YAML aliases (alias bomb?)")
        return yaml.safe_load(text)
    except ConfigError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(source, None, f"invalid YAML: {where}{what}") from None
    except (RecursionError, ValueError, TypeError) as exc:
        raise ConfigError(source, None, f"invalid YAML: {exc}") from None


# ----------------------------------------------------------------------------- checks
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def as_float(v: Any, file, key: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if not _is_number(v):
        raise ConfigError(file, key, f"expected a number, got {_show(v)}")
    f = float(v)
    if not math.isfinite(f):
        raise ConfigError(file, key, f"must be finite, got {v}")
    if positive and f <= 0:
        raise ConfigError(file, key, f"must be > 0, got {v}")
    if nonneg and f < 0:
        raise ConfigError(file, key, f"must be >= 0, got {v}")
    return f


def as_int(v: Any, file, key: str, *, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        else:
            raise ConfigError(file, key, f"expected an integer, got {_show(v)}")
    if minimum is not None and v < minimum:
        raise ConfigError(file, key, f"must be >= {minimum}, got {v}")
    return int(v)


def as_vector(v: Any, file, key: str, n: int | None = None) -> np.ndarray:
    if not isinstance(v, (list, tuple)):
        raise ConfigError(file, key, f"expected a list of numbers, got {_show(v)}")
    if n is not None and len(v) != n:
        raise ConfigError(file, key, f"expected {n} numbers, got {len(v)}")
    return np.array([as_float(x, file, f"{key}[{i}]") for i, x in enumerate(v)], dtype=float)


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


def _show(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


# ----------------------------------------------------------------------------- polygons
def polygon_from_entry(entry: Any, file, key: str) -> np.ndarray:
    """``{rect: [xmin, xmax, ymin, ymax]}`` or ``{polygon: [[x, y], ...]}`` -> CCW (n, 2).

    Refuses degenerate (zero area, repeated or collinear vertices) and non-convex polygons.
    """
    entry = as_mapping(entry, file, key)
    if len(entry) != 1 or next(iter(entry)) not in ("rect", "polygon"):
        raise ConfigError(file, key, "expected exactly one of 'rect' or 'polygon'")
    kind, val = next(iter(entry.items()))
    if kind == "rect":
        xmin, xmax, ymin, ymax = as_vector(val, file, f"{key}.rect", 4)
        if not (xmax > xmin and ymax > ymin):
            raise ConfigError(file, f"{key}.rect", "degenerate rectangle (need xmin < xmax and ymin < ymax)")
        return np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    if not isinstance(val, (list, tuple)) or len(val) < 3:
        raise ConfigError(file, f"{key}.polygon", "expected a list of at least 3 [x, y] vertices")
    pts = np.array([as_vector(p, file, f"{key}.polygon[{i}]", 2) for i, p in enumerate(val)])
    return convex_ccw(pts, file, f"{key}.polygon")


def convex_ccw(pts: np.ndarray, file, key: str) -> np.ndarray:
    area2 = float(np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1]))
    scale = max(1.0, float(np.ptp(pts, axis=0).max()))
    if abs(area2) <= 1e-9 * scale * scale:
        raise ConfigError(file, key, "degenerate polygon (zero area)")
    if area2 < 0:
        pts = pts[::-1].copy()
    n = len(pts)
    for i in range(n):
        a, b, c = pts[i], pts[(i + 1) % n], pts[(i + 2) % n]
        if np.linalg.norm(b - a) <= 1e-9 * scale:
            raise ConfigError(file, key, f"degenerate polygon (repeated vertex {i})")
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if cross < -1e-9 * scale * scale:
            raise ConfigError(file, key, "non-convex polygon (split it into convex pieces)")
        if abs(cross) <= 1e-9 * scale * scale:
            raise ConfigError(file, key, f"degenerate polygon (collinear vertices at {(i + 1) % n})")
    # A convex polygon turns once: reject self-intersecting "stars" whose turns all agree.
    ang = np.arctan2(np.diff(np.vstack([pts, pts[:1]]), axis=0)[:, 1], np.diff(np.vstack([pts, pts[:1]]), axis=0)[:, 0])
    turn = np.mod(np.diff(np.append(ang, ang[0])), 2 * np.pi)
    if abs(turn.sum() - 2 * np.pi) > 1e-6:
        raise ConfigError(file, key, "non-convex polygon (self-intersecting)")
    return pts


# ----------------------------------------------------------------------------- terrain
@dataclass(frozen=True, eq=False)
class Terrain:
    """A bounding box and convex polygon obstacles (SPEC §7, §9). Metres and radians."""

    name: str
    box: tuple[float, float, float, float]
    inflation: float
    obstacles: tuple[np.ndarray, ...]
    starts: np.ndarray  # (n_starts, 3): x, y, psi
    goal: np.ndarray  # (3,)
    free_space: tuple[np.ndarray, ...] = ()
    source: str = "<terrain>"

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "box": [float(v) for v in self.box],
            "inflation": float(self.inflation),
            "obstacles": [{"polygon": o.tolist()} for o in self.obstacles],
            "starts": self.starts.tolist(),
            "goal": self.goal.tolist(),
            "free_space": [{"polygon": c.tolist()} for c in self.free_space],
        }


TERRAIN_KEYS = {"name", "box", "inflation", "obstacles", "starts", "goal", "free_space", "description"}


def terrain_from_dict(d: Any, file) -> Terrain:
    d = as_mapping(d, file, "(top level)")
    check_keys(d, TERRAIN_KEYS, file, required=("box", "obstacles", "starts", "goal"))
    name = d.get("name", Path(str(file)).stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(file, "name", f"expected a non-empty string, got {_show(name)}")
    box = as_vector(d["box"], file, "box", 4)
    if not (box[1] > box[0] and box[3] > box[2]):
        raise ConfigError(file, "box", "degenerate box (need xmin < xmax and ymin < ymax)")
    inflation = as_float(d.get("inflation", 0.0), file, "inflation", nonneg=True)
    if not isinstance(d["obstacles"], list):
        raise ConfigError(file, "obstacles", "expected a list of {rect: ...} or {polygon: ...}")
    obstacles = tuple(polygon_from_entry(o, file, f"obstacles[{i}]") for i, o in enumerate(d["obstacles"]))
    fs = d.get("free_space") or []
    if not isinstance(fs, list):
        raise ConfigError(file, "free_space", "expected a list of {rect: ...} or {polygon: ...}")
    free_space = tuple(polygon_from_entry(o, file, f"free_space[{i}]") for i, o in enumerate(fs))
    if not isinstance(d["starts"], list) or not d["starts"]:
        raise ConfigError(file, "starts", "expected a non-empty list of [x, y, psi]")
    starts = np.array([as_vector(s, file, f"starts[{i}]", 3) for i, s in enumerate(d["starts"])])
    goal = as_vector(d["goal"], file, "goal", 3)
    for key, pt in [(f"starts[{i}]", s) for i, s in enumerate(starts)] + [("goal", goal)]:
        if not (box[0] < pt[0] < box[1] and box[2] < pt[1] < box[3]):
            raise ConfigError(file, key, f"position ({pt[0]:g}, {pt[1]:g}) is outside the box")
    return Terrain(name, tuple(float(v) for v in box), inflation, obstacles, starts, goal, free_space, str(file))


def load_terrain(ref: str, base_dir: str | os.PathLike | None = None, referrer=None, key="terrains") -> Terrain:
    path = resolve_ref(ref, "terrains", base_dir, referrer, key)
    return terrain_from_dict(read_yaml(path), path)


# ----------------------------------------------------------------------------- vehicle
VEHICLE_MODELS = ("uwv", "asv")
VEHICLE_KEYS = {"name", "model", "params", "bounds", "footprint", "sway_clearance", "terminal_tol", "horizon", "description"}
PARAM_KEYS = {
    "uwv": {"r", "b", "d", "m_c", "m_w", "I_c", "I_w", "I_m"},
    "asv": {"m11", "m22", "m33", "d11", "d22", "d33", "delta"},
}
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
    name = d.get("name", model)
    if not isinstance(name, str) or not name:
        raise ConfigError(file, "name", "expected a non-empty string")
    params_in = as_mapping(d["params"], file, "params")
    check_keys(params_in, PARAM_KEYS[model], file, "params", required=tuple(sorted(PARAM_KEYS[model])))
    params: dict = {}
    for k, v in params_in.items():
        if isinstance(v, list):
            params[k] = as_vector(v, file, f"params.{k}", 2).tolist()
            if any(x < 0 for x in params[k]):
                raise ConfigError(file, f"params.{k}", "damping coefficients must be >= 0")
        else:
            nonneg = k in ("d",)
            params[k] = as_float(v, file, f"params.{k}", positive=not nonneg, nonneg=nonneg)
    m, nv = N_INPUT[model], N_VEL[model]
    bounds = as_mapping(d["bounds"], file, "bounds")
    check_keys(bounds, {"tau_max", "nu_min", "nu_max"}, file, "bounds", required=("tau_max", "nu_min", "nu_max"))
    tau_max = as_vector(bounds["tau_max"], file, "bounds.tau_max", m)
    if np.any(tau_max <= 0):
        raise ConfigError(file, "bounds.tau_max", "input bounds must be > 0")
    nu_min = as_vector(bounds["nu_min"], file, "bounds.nu_min", nv)
    nu_max = as_vector(bounds["nu_max"], file, "bounds.nu_max", nv)
    if np.any(nu_max <= 0) or np.any(nu_min > 0):
        raise ConfigError(file, "bounds", "velocity bounds must satisfy nu_min <= 0 < nu_max (rest must be admissible)")
    footprint = as_float(d["footprint"], file, "footprint", positive=True)
    sway = as_float(d.get("sway_clearance", 0.0), file, "sway_clearance", nonneg=True)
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
        if abs(K - round(K)) > 1e-9 * max(1.0, K):
            raise ConfigError(file, f"{prefix}.T", f"T = {T:g} must be a whole number of sub-steps h = {h:g}")
        nc = Tc / h
        if abs(nc - round(nc)) > 1e-9 * max(1.0, nc):
            raise ConfigError(file, f"{prefix}.Tc", f"Tc = {Tc:g} must be a whole number of sub-steps h = {h:g}")
        if Tc > T + 1e-12:
            raise ConfigError(file, f"{prefix}.Tc", f"Tc = {Tc:g} must not exceed T = {T:g}")
        if Tc >= T - 1e-12:
            raise ConfigError(file, f"{prefix}.Tc", f"Tc = {Tc:g} must be shorter than T = {T:g} (the backup needs T - Tc > 0)")
        if round(K) > 400:
            raise ConfigError(file, f"{prefix}.T", f"horizon of {round(K)} sub-steps is too long (at most 400)")
    return out


def load_vehicle(ref: str, base_dir=None, referrer=None, key="vehicles") -> VehicleSpec:
    path = resolve_ref(ref, "configs/vehicles", base_dir, referrer, key)
    return vehicle_from_dict(read_yaml(path), path)


# ----------------------------------------------------------------------------- names
def resolve_ref(ref: Any, folder: str, base_dir, referrer, key: str) -> Path:
    """A name under PROJECT_ROOT/<folder>/ or a path relative to ``base_dir``."""
    if not isinstance(ref, str) or not ref:
        raise ConfigError(referrer, key, f"expected a name or a path, got {_show(ref)}")
    if ref.endswith((".yaml", ".yml")) or "/" in ref or os.sep in ref:
        p = Path(ref)
        if not p.is_absolute():
            p = Path(base_dir or ".") / p
        if not p.exists():
            raise ConfigError(referrer, key, f"file not found: {p}")
        return p
    candidates = [Path(base_dir) / folder / f"{ref}.yaml"] if base_dir else []
    candidates.append(PROJECT_ROOT / folder / f"{ref}.yaml")
    for c in candidates:
        if c.is_file():
            return c
    known = sorted(p.stem for p in (PROJECT_ROOT / folder).glob("*.yaml"))
    what = folder.split("/")[-1].rstrip("s")
    raise ConfigError(referrer, key, f"unknown {what} name {ref!r} (known: {', '.join(known)})")


# ----------------------------------------------------------------------------- defaults
def load_defaults() -> dict:
    return read_yaml(PROJECT_ROOT / "configs" / "defaults.yaml")


#: keys whose values must be strictly positive numbers
_POSITIVE = {
    "geometry.grid_cell", "geometry.beta", "geometry.waypoint_radius_max", "geometry.waypoint_radius_factor",
    "geometry.max_grid_cells", "problem.obstacle_scale", "problem.eps_h", "neuro.rho", "neuro.eps", "neuro.alpha",
    "neuro.max_steps", "neuro.tol", "neuro.dual_rate", "cno.particles", "cno.max_iterations", "cno.stall_iterations",
    "cno.feas_tol", "cno.wavelet_g", "cno.wavelet_zeta", "cno.budget_s", "procedure.success_pos",
    "procedure.success_psi", "procedure.rest_frac", "procedure.dense_samples", "dsp.n", "dsp.accel_factor",
    "ipopt.max_iter", "ipopt.tol", "ipopt.budget_s",
}
_CHOICES = {"neuro.metric": ("newton", "gauss_newton", "identity")}


def check_against_default(value: Any, default: Any, file, key: str) -> Any:
    """Type-check an override against the default it replaces."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(file, key, f"expected true or false, got {_show(value)}")
        return value
    if isinstance(default, int):
        v = as_int(value, file, key, minimum=1 if key in _POSITIVE else None)
        return v
    if isinstance(default, float):
        return as_float(value, file, key, positive=key in _POSITIVE, nonneg=True if key not in _POSITIVE and not key.startswith("problem.") else False)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(file, key, f"expected a string, got {_show(value)}")
        if key in _CHOICES and value not in _CHOICES[key]:
            raise ConfigError(file, key, f"must be one of {', '.join(_CHOICES[key])}, got {value!r}")
        return value
    if isinstance(default, list):
        if not isinstance(value, list) or len(value) != len(default):
            raise ConfigError(file, key, f"expected a list of {len(default)} values, got {_show(value)}")
        return [check_against_default(v, d0, file, f"{key}[{i}]") for i, (v, d0) in enumerate(zip(value, default, strict=True))]
    if default is None:
        return value
    raise ConfigError(file, key, "cannot be overridden")


def apply_overrides(resolved: dict, overrides: dict, file) -> dict:
    """Apply dotted-key overrides to a resolved config, refusing unknown keys and bad types."""
    out = copy.deepcopy(resolved)
    for dotted, value in overrides.items():
        if not isinstance(dotted, str) or "." not in dotted:
            raise ConfigError(file, f"overrides.{dotted}", "expected a dotted key such as cno.particles")
        parts = dotted.split(".")
        node = out
        for p in parts[:-1]:
            if not isinstance(node, dict) or p not in node or not isinstance(node[p], dict):
                raise ConfigError(file, f"overrides.{dotted}", "unknown key")
            node = node[p]
        leaf = parts[-1]
        if leaf not in node or parts[0] in ("run", "terrain", "versions"):
            raise ConfigError(file, f"overrides.{dotted}", "unknown key")
        node[leaf] = check_against_default(value, node[leaf], file, f"overrides.{dotted}")
    return out


# ----------------------------------------------------------------------------- experiment
PLANNERS = ("ndp", "dsp", "ipopt")
EXPERIMENT_KEYS = {"experiment", "terrains", "vehicles", "planners", "starts", "seeds", "output", "overrides", "description"}


@dataclass(frozen=True, eq=False)
class Experiment:
    """An experiment grid (SPEC §9): terrains x vehicles x planners x starts x seeds."""

    name: str
    terrains: tuple[Terrain, ...]
    terrain_refs: tuple[str, ...]
    vehicles: tuple[VehicleSpec, ...]
    planners: tuple[str, ...]
    starts: tuple[int, ...] | None
    seeds: tuple[int, ...]
    output: Path
    overrides: dict = field(default_factory=dict)
    source: str = "<experiment>"


def _as_list(v: Any, file, key: str) -> list:
    if isinstance(v, (str, int)) and not isinstance(v, bool):
        return [v]
    if not isinstance(v, list) or not v:
        raise ConfigError(file, key, f"expected a non-empty list, got {_show(v)}")
    return v


def experiment_from_dict(d: Any, file) -> Experiment:
    d = as_mapping(d, file, "(top level)")
    check_keys(d, EXPERIMENT_KEYS, file, required=("terrains", "vehicles"))
    base = Path(str(file)).parent
    name = d.get("experiment", Path(str(file)).stem)
    if not isinstance(name, str) or not name or "/" in name or name in (".", "..") or os.sep in name:
        raise ConfigError(file, "experiment", f"expected a plain folder name, got {_show(name)}")
    trefs = [str(t) if not isinstance(t, str) else t for t in _as_list(d["terrains"], file, "terrains")]
    terrains = tuple(load_terrain(t, base, file, f"terrains[{i}]") for i, t in enumerate(trefs))
    vehicles = tuple(load_vehicle(v, base, file, f"vehicles[{i}]") for i, v in enumerate(_as_list(d["vehicles"], file, "vehicles")))
    planners = _as_list(d.get("planners", ["ndp"]), file, "planners")
    for i, p in enumerate(planners):
        if p not in PLANNERS:
            raise ConfigError(file, f"planners[{i}]", f"unknown planner {_show(p)} (known: {', '.join(PLANNERS)})")
    starts = d.get("starts")
    if starts is not None:
        starts = tuple(as_int(s, file, f"starts[{i}]", minimum=0) for i, s in enumerate(_as_list(starts, file, "starts")))
        for t in terrains:
            for s in starts:
                if s >= len(t.starts):
                    raise ConfigError(file, "starts", f"start index {s} out of range for terrain {t.name} ({len(t.starts)} starts)")
    seeds = tuple(as_int(s, file, f"seeds[{i}]", minimum=0) for i, s in enumerate(_as_list(d.get("seeds", [0]), file, "seeds")))
    out = d.get("output", "results")
    if not isinstance(out, str) or not out:
        raise ConfigError(file, "output", "expected a folder path")
    output = Path(out) if Path(out).is_absolute() else base / out
    if output.exists() and not output.is_dir():
        raise ConfigError(file, "output", f"{output} exists and is not a folder")
    overrides = as_mapping(d.get("overrides") or {}, file, "overrides")
    exp = Experiment(name, terrains, tuple(trefs), vehicles, tuple(planners), starts, seeds, output, dict(overrides), str(file))
    # validate overrides once against a resolved case
    for v in vehicles:
        resolve_case(exp, terrains[0], v, planners[0], 0, seeds[0])
    return exp


def load_experiment(path: str | os.PathLike) -> Experiment:
    return experiment_from_dict(read_yaml(path), Path(path))


def resolve_case(exp: Experiment, terrain: Terrain, vehicle: VehicleSpec, planner: str, start: int, seed: int,
                 extra_overrides: dict | None = None, defaults: dict | None = None) -> dict:
    """The resolved run config: plain nested data, everything a run needs."""
    defaults = copy.deepcopy(defaults if defaults is not None else load_defaults())
    vd = vehicle.to_dict()
    resolved = {
        "experiment": exp.name,
        "run": {"terrain": terrain.name, "vehicle": vehicle.name, "planner": planner, "start": int(start), "seed": int(seed)},
        "terrain": terrain.to_dict(),
        "vehicle": {k: v for k, v in vd.items() if k != "horizon"},
        "horizon": vd["horizon"],
        **defaults,
    }
    ov = dict(exp.overrides)
    ov.update(extra_overrides or {})
    resolved = apply_overrides(resolved, ov, exp.source)
    check_horizon(resolved["horizon"], exp.source, "horizon", complete=True)
    return resolved


def config_hash(resolved: dict) -> str:
    """Stable hash of a resolved config (what names its run folder)."""
    blob = json.dumps(resolved, sort_keys=True, separators=(",", ":"), default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


def run_id(resolved: dict) -> str:
    r = resolved["run"]
    return f"{r['terrain']}-{r['vehicle']}-{r['planner']}-s{r['start']}-seed{r['seed']}-{config_hash(resolved)}"


def terrain_from_resolved(resolved: dict) -> Terrain:
    return terrain_from_dict(resolved["terrain"], "<resolved>")


def vehicle_from_resolved(resolved: dict) -> VehicleSpec:
    d = dict(resolved["vehicle"])
    d["horizon"] = resolved["horizon"]
    return vehicle_from_dict(d, "<resolved>")
