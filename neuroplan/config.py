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

Numbers are checked for type, finiteness and range before anything uses them: terrain
coordinates within +-MAX_COORD, vehicle numbers within +-PHYS_MAX (positive parameters at
least PHYS_MIN), counts at most MAX_COUNT, seeds at most MAX_SEED, geometry overrides within
_RANGES, so that nothing downstream overflows or divides by zero. Names
that become folder names (experiment, terrain, vehicle) must be plain folder names.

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
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: Project root (the checkout; the package is installed editable).
PROJECT_ROOT = Path(os.environ.get("NEUROPLAN_HOME", Path(__file__).resolve().parents[1]))
MAX_YAML_BYTES = 1_000_000
MAX_YAML_ALIASES = 100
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


class ConfigError(Exception):
    """A bad input: one line naming the file, the key and the problem."""

    def __init__(self, file: str | os.PathLike | None, key: str | None, problem: str):
        self.file = _one_line(str(file)) if file is not None else "<input>"
        self.key = _one_line(str(key), 120) if key else "-"
        self.problem = " ".join(str(problem).split())
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.problem}"


def _one_line(s: str, limit: int | None = None) -> str:
    """``s`` with control characters escaped (a key or file name never breaks the line)."""
    if any(ord(c) < 32 or ord(c) == 127 for c in s):
        s = "".join(c.encode("unicode_escape").decode("ascii") if ord(c) < 32 or ord(c) == 127 else c for c in s)
    if limit is not None and len(s) > limit:
        s = s[: limit - 3] + "..."
    return s


# ----------------------------------------------------------------------------- YAML
def read_yaml(path: str | os.PathLike) -> Any:
    """Read a YAML file safely (``yaml.safe_load``), refusing huge files and alias bombs."""
    p = Path(path)
    try:
        if "\0" in str(p) or not p.exists():
            raise ConfigError(p, None, "file not found")
        if p.is_dir():
            raise ConfigError(p, None, "is a directory, expected a YAML file")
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
    except RecursionError:
        raise ConfigError(source, None, "invalid YAML: nested too deeply") from None
    except (ValueError, TypeError, OverflowError, MemoryError) as exc:
        raise ConfigError(source, None, f"invalid YAML: {exc}") from None


# ----------------------------------------------------------------------------- checks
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


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxtuple, _REPR.maxset = 3, 4, 4, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 40, 40, 40


def _show(v: Any) -> str:
    """A short repr: bounded in time and length even for huge or aliased (bomb) data."""
    try:
        s = _REPR.repr(v)
    except Exception:  # a repr that fails must not hide the real problem
        s = f"<{type(v).__name__}>"
    return s if len(s) <= 40 else s[:37] + "..."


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
        xmin, xmax, ymin, ymax = as_vector(val, file, f"{key}.rect", 4, limit=MAX_COORD)
        if not (xmax > xmin and ymax > ymin):
            raise ConfigError(file, f"{key}.rect", "degenerate rectangle (need xmin < xmax and ymin < ymax)")
        # the polygon rules too: what loads here must load again from its to_dict() polygon
        return convex_ccw(np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]]), file, f"{key}.rect")
    if not isinstance(val, (list, tuple)) or len(val) < 3:
        raise ConfigError(file, f"{key}.polygon", "expected a list of at least 3 [x, y] vertices")
    pts = np.array([as_vector(p, file, f"{key}.polygon[{i}]", 2, limit=MAX_COORD) for i, p in enumerate(val)])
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
    name = check_plain_name(d.get("name", Path(str(file)).stem), file, "name", "terrain")
    box = as_vector(d["box"], file, "box", 4, limit=MAX_COORD)
    if not (box[1] > box[0] and box[3] > box[2]):
        raise ConfigError(file, "box", "degenerate box (need xmin < xmax and ymin < ymax)")
    inflation = as_float(d.get("inflation", 0.0), file, "inflation", nonneg=True, limit=MAX_COORD)
    if not isinstance(d["obstacles"], list):
        raise ConfigError(file, "obstacles", "expected a list of {rect: ...} or {polygon: ...}")
    obstacles = tuple(polygon_from_entry(o, file, f"obstacles[{i}]") for i, o in enumerate(d["obstacles"]))
    fs = d.get("free_space") or []
    if not isinstance(fs, list):
        raise ConfigError(file, "free_space", "expected a list of {rect: ...} or {polygon: ...}")
    free_space = tuple(polygon_from_entry(o, file, f"free_space[{i}]") for i, o in enumerate(fs))
    if not isinstance(d["starts"], list) or not d["starts"]:
        raise ConfigError(file, "starts", "expected a non-empty list of [x, y, psi]")
    starts = np.array([as_vector(s, file, f"starts[{i}]", 3, limit=MAX_COORD) for i, s in enumerate(d["starts"])])
    goal = as_vector(d["goal"], file, "goal", 3, limit=MAX_COORD)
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


# ----------------------------------------------------------------------------- names
def resolve_ref(ref: Any, folder: str, base_dir, referrer, key: str) -> Path:
    """A name under PROJECT_ROOT/<folder>/ or a path relative to ``base_dir``."""
    if not isinstance(ref, str) or not ref:
        raise ConfigError(referrer, key, f"expected a name or a path, got {_show(ref)}")
    if "\0" in ref:
        raise ConfigError(referrer, key, f"a name or a path may not contain a NUL character, got {_show(ref)}")
    try:
        if ref.endswith((".yaml", ".yml")) or "/" in ref or os.sep in ref:
            p = Path(ref)
            if not p.is_absolute():
                p = Path(base_dir or ".") / p
            if not p.exists():
                raise ConfigError(referrer, key, f"file not found: {p}")
            if p.is_dir():
                raise ConfigError(referrer, key, f"{p} is a directory, expected a YAML file")
            return p
        candidates = [Path(base_dir) / folder / f"{ref}.yaml"] if base_dir else []
        candidates.append(PROJECT_ROOT / folder / f"{ref}.yaml")
        for c in candidates:
            if c.is_file():
                return c
    except OSError as exc:  # e.g. a name too long for the file system
        raise ConfigError(referrer, key, f"cannot look up {_show(ref)}: {exc.strerror or exc}") from None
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
    "neuro.max_steps", "neuro.tol", "neuro.dual_rate", "neuro.qp_iters", "cno.particles", "cno.max_iterations", "cno.stall_iterations",
    "cno.feas_tol", "cno.wavelet_g", "cno.wavelet_zeta", "cno.budget_s", "procedure.success_pos",
    "procedure.success_psi", "procedure.rest_frac", "procedure.dense_samples", "dsp.n", "dsp.accel_factor",
    "ipopt.max_iter", "ipopt.tol", "ipopt.budget_s",
}
_CHOICES = {"neuro.metric": ("newton", "gauss_newton", "identity")}
#: (min, max) of geometry overrides: beyond these the grid size or the smoothing margin
#: ln(12)/beta overflows (the box is at most 2 MAX_COORD wide)
_RANGES = {
    "geometry.grid_cell": (1e-6, MAX_COORD), "geometry.beta": (1e-6, 1e12),
    "geometry.inflation_extra": (0.0, MAX_COORD), "geometry.corridor_margin_extra": (0.0, MAX_COORD),
    "geometry.waypoint_radius_max": (0.0, MAX_COORD), "geometry.waypoint_radius_factor": (0.0, MAX_COORD),
    "neuro.nu_up": (1.0, 1e6), "problem.S": (0.0, 1e6),
}


def check_against_default(value: Any, default: Any, file, key: str) -> Any:
    """Type-check an override against the default it replaces.

    ``key`` is what errors name (``overrides.cno.particles``); the rules (_POSITIVE, _CHOICES,
    _RANGES) are looked up without the ``overrides.`` prefix and without list indices.
    """
    rule = key.removeprefix("overrides.").split("[", 1)[0]
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(file, key, f"expected true or false, got {_show(value)}")
        return value
    if isinstance(default, int):
        return as_int(value, file, key, minimum=1 if rule in _POSITIVE else 0, maximum=MAX_COUNT)
    if isinstance(default, float):
        f = as_float(value, file, key, positive=rule in _POSITIVE,
                     nonneg=rule not in _POSITIVE and not rule.startswith("problem."))
        if rule in _RANGES and not _RANGES[rule][0] <= f <= _RANGES[rule][1]:
            lo, hi = _RANGES[rule]
            raise ConfigError(file, key, f"must be between {lo:g} and {hi:g}, got {f:g}")
        return f
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(file, key, f"expected a string, got {_show(value)}")
        if rule in _CHOICES and value not in _CHOICES[rule]:
            raise ConfigError(file, key, f"must be one of {', '.join(_CHOICES[rule])}, got {_show(value)}")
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


def _number_ref(t: Any) -> Any:
    """A number may name a terrain (terrains/1.yaml); anything else that is not a string is
    left for resolve_ref to refuse (never str() it: aliased YAML data can expand to gigabytes)."""
    if _is_number(t):
        try:
            return str(t)
        except ValueError:  # an int of more than sys.get_int_max_str_digits() digits
            return t
    return t


def experiment_from_dict(d: Any, file) -> Experiment:
    d = as_mapping(d, file, "(top level)")
    check_keys(d, EXPERIMENT_KEYS, file, required=("terrains", "vehicles"))
    base = Path(str(file)).parent
    name = check_plain_name(d.get("experiment", Path(str(file)).stem), file, "experiment", "experiment")
    trefs = [_number_ref(t) for t in _as_list(d["terrains"], file, "terrains")]
    terrains = tuple(load_terrain(t, base, file, f"terrains[{i}]") for i, t in enumerate(trefs))
    vehicles = tuple(load_vehicle(v, base, file, f"vehicles[{i}]") for i, v in enumerate(_as_list(d["vehicles"], file, "vehicles")))
    planners = _as_list(d.get("planners", ["ndp"]), file, "planners")
    for i, p in enumerate(planners):
        if p not in PLANNERS:
            raise ConfigError(file, f"planners[{i}]", f"unknown planner {_show(p)} (known: {', '.join(PLANNERS)})")
    starts = d.get("starts")
    if starts is not None:
        starts = tuple(as_int(s, file, f"starts[{i}]", minimum=0, maximum=MAX_COUNT)
                       for i, s in enumerate(_as_list(starts, file, "starts")))
        for t in terrains:
            for s in starts:
                if s >= len(t.starts):
                    raise ConfigError(file, "starts", f"start index {s} out of range for terrain {t.name} ({len(t.starts)} starts)")
    seeds = tuple(as_int(s, file, f"seeds[{i}]", minimum=0, maximum=MAX_SEED)
                  for i, s in enumerate(_as_list(d.get("seeds", [0]), file, "seeds")))
    out = d.get("output", "results")
    if not isinstance(out, str) or not out:
        raise ConfigError(file, "output", f"expected a folder path, got {_show(out)}")
    if "\0" in out:
        raise ConfigError(file, "output", "a folder path may not contain a NUL character")
    output = Path(out) if Path(out).is_absolute() else base / out
    check_output_path(output, file)
    overrides = as_mapping(d.get("overrides") or {}, file, "overrides")
    exp = Experiment(name, terrains, tuple(trefs), vehicles, tuple(planners), starts, seeds, output, dict(overrides), str(file))
    # validate overrides once against a resolved case
    for v in vehicles:
        resolve_case(exp, terrains[0], v, planners[0], 0, seeds[0])
    return exp


def check_output_path(output: Path, file) -> None:
    """Refuse an output root that is, or lies below, something other than a folder.

    Only looks; creating the folders (and the write test) is the runner's job.
    """
    try:
        if output.exists() and not output.is_dir():
            raise ConfigError(file, "output", f"{output} exists and is not a folder")
        for parent in output.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise ConfigError(file, "output", f"cannot create {output}: {parent} is not a folder")
                break
    except OSError as exc:  # e.g. a name too long for the file system
        raise ConfigError(file, "output", f"cannot use {_show(str(output))}: {exc.strerror or exc}") from None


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
    if any(k.startswith("vehicle.") for k in ov if isinstance(k, str)):
        try:  # overrides of vehicle.* must leave a valid vehicle
            vehicle_from_resolved(resolved)
        except ConfigError as exc:
            raise ConfigError(exp.source, f"overrides.vehicle.{exc.key}", exc.problem) from None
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
