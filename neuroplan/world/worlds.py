"""Generated worlds (issue 18): cluttered terrains by the hundred, each with a start, a goal
and a difficulty score, for success rates at scale (``neuroplan worlds``).

The family
==========

Every world is an ordinary terrain YAML (SPEC §9): a box of W x H m, ``inflation: 0`` (so
each vehicle's own inflation e = c + m_s + inflation_extra applies, SPEC §2 step 1),
obstacles as rectangles or simple polygons, one start and one goal. Two kinds, chosen by
``--family`` (``mixed``, the default, alternates: even indices clutter, odd indices rooms):

* **clutter** -- a cellular automaton in the spirit of BARN (Perille et al., "Benchmarking
  Metric Ground Navigation", 2020): a coarse grid of ``clutter.cell`` = 0.5 m cells over the
  box, each occupied with probability ``fill`` (the automaton's initial fill ratio), then
  ``clutter.iterations`` smoothing passes (a free cell becomes occupied with at least
  ``birth`` = 5 occupied neighbours of its 8, an occupied one stays with at least
  ``survive`` = 2). The start lies in a strip of ``endpoint_strip`` m at one end of the
  box's longer side, ``endpoint_margin`` m in from the edge, the goal in the strip at the
  other end (random across the side); the cells within ``clear_radius`` of them are cleared.
  The occupied cells become simple polygons exactly as occupancy-grid maps do
  (:func:`neuroplan.config.maps.polygonise`, here without the outward simplification: the
  outlines are the cells' own edges), and free pockets that neither the start nor the goal
  can reach are filled. ``--fill`` is the initial fill ratio (0.2-0.35 by default); the
  obstacle fraction it leads to after smoothing is recorded in ``worlds.csv``.
* **rooms** -- rooms and doors: the box is cut into a grid of rooms of about
  ``rooms.room_size`` (2.5-4 m; the walls moved by up to ``jitter`` of a room), walls of
  ``wall`` = 0.15 m. Each wall between two rooms that a random spanning tree of the rooms
  needs gets a door of ``door`` = 1.0-1.4 m (at least ``door_end`` from the wall's ends),
  every other wall one with probability ``extra_door_prob``. Furniture (axis-aligned boxes of
  ``furniture_size`` edges, not overlapping, ``door_clearance`` away from every door's
  centre and ``clutter.clear_radius`` from the start and goal) covers the fraction ``fill``
  of each room's floor (``--fill``, 0-0.15 by default). The start lies in a random room, the
  goal in the room farthest from it through the doors, each at least e_max +
  ``endpoint_extra`` from the walls and ``endpoint_margin`` from the box edge.

Sizes are drawn per world from ``--width`` and ``--height`` (7-10 m and 6-10 m by default,
rounded to ``size_step`` = 0.5 m, comparable to the paper's terrains), the fill from
``--fill``. Start and goal headings both point from the start to the goal (the YAML does not
depend on the planner's routes, only its acceptance does).

Acceptance, determinism
=======================

A layout is accepted when its start and goal lie at least ``min_distance`` = 2 m apart and
its YAML text, read back through the project's own terrain loading
(:func:`~neuroplan.config.terrain_from_dict`), routes for every vehicle of
``vehicles`` (default UWV and ASV, from ``configs/vehicles/``) with the planner's geometry
settings (``configs/defaults.yaml``): the start and goal are clear of the inflated
obstacles, the grid shortest path joins them at that vehicle's inflation (so at the larger
one, 0.42 m for the ASV), and the waypoints and their convex corridor cells (SPEC §2.1) are
built and validated -- exactly :func:`~neuroplan.world.gridpath.plan_routes`, what
``neuroplan run`` checks before a case runs. A rejected layout is drawn again; ``attempts``
in ``worlds.csv`` counts the draws. All randomness comes from one generator per world,
``numpy.random.default_rng(SeedSequence([seed, index]))``: the size and fill are its first
three draws (always drawn, whatever the options), then the layouts. World i is therefore the
same whatever N, and the same seed gives byte-identical YAMLs (on the same numpy/shapely).

Difficulty (:func:`difficulty`)
===============================

For a vehicle of inflation e: ``tortuosity`` = length of the grid shortest path at e / the
straight distance from start to goal; ``bottleneck_m`` = the narrowest gap on the widest
route: twice the largest clearance r such that cells of clearance >= r (distance of the
cell centre to the nearest obstacle or the box edge, on the planner's 0.05 m grid) still
join start and goal; ``constriction`` = 2 e / bottleneck_m (near 1: some passage is only
just wide enough for the vehicle; the start and goal's own clearance, at least e_max +
``endpoint_extra``, bounds it from below); ``difficulty`` = tortuosity x constriction.
``worlds.csv`` gives the world's difficulty at the larger inflation (``difficulty``, the
score) and per vehicle (``difficulty_<vehicle>``), which ``neuroplan worlds-summary``
recomputes from the run folders.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from scipy import ndimage

from ..config import (
    MAX_SEED,
    ConfigError,
    Terrain,
    VehicleSpec,
    as_float,
    as_int,
    as_mapping,
    check_keys,
    data_root,
    load_defaults,
    load_vehicle,
    parse_yaml_text,
    read_yaml,
    terrain_from_dict,
)
from ..config.atomic import atomic_write_text
from ..config.maps import polygonise
from .geometry import inflation_radius
from .gridpath import Route, grid_shape, plan_routes

WORLDGEN_FILE = "configs/worldgen.yaml"
WORLDS_CSV = "worlds.csv"
FAMILIES = ("clutter", "rooms")
FAMILY_CHOICES = ("clutter", "rooms", "mixed")
#: most worlds one command writes
MAX_WORLDS = 10_000
#: the "file" of an error in a command-line option
CLI = "<command line>"
#: names of generated worlds: w<index, 3 digits or more>-<family>
NAME_RE = re.compile(r"^w(\d{3,})-(clutter|rooms)$")
CSV_COLUMNS = ("index", "name", "file", "family", "seed", "attempts", "width_m", "height_m", "fill",
               "obstacle_fraction", "n_obstacles", "start_x", "start_y", "start_psi", "goal_x", "goal_y",
               "goal_psi", "inflation_m", "straight_m", "path_length_m", "tortuosity", "bottleneck_m",
               "constriction", "difficulty")
#: per-vehicle columns, after CSV_COLUMNS: <column>_<vehicle name>
VEHICLE_COLUMNS = ("inflation_m", "path_length_m", "n_waypoints", "difficulty")
#: digits kept in coordinates (m) and headings (rad) of the YAML
_DIGITS = 6


def world_name(index: int, family: str) -> str:
    return f"w{int(index):03d}-{family}"


def family_of(name: str) -> str:
    """The family of a generated world's name (``w007-rooms`` -> ``rooms``); '' otherwise."""
    m = NAME_RE.match(str(name))
    return m.group(2) if m else ""


def world_rng(seed: int, index: int) -> np.random.Generator:
    """World ``index``'s one random stream: default_rng(SeedSequence([seed, index]))."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


# ----------------------------------------------------------------------------- settings
_RANGE, _POS, _NONNEG, _PROB, _INT = "range", "positive", "nonneg", "prob", "int"
_TOP = {"width": _RANGE, "height": _RANGE, "size_step": _POS, "max_attempts": _INT, "endpoint_margin": _POS,
        "endpoint_extra": _NONNEG, "endpoint_strip": _POS, "min_distance": _NONNEG}
_CLUTTER = {"fill": _RANGE, "cell": _POS, "iterations": _INT, "birth": _INT, "survive": _INT, "clear_radius": _POS}
_ROOMS = {"fill": _RANGE, "room_size": _RANGE, "jitter": _PROB, "wall": _POS, "door": _RANGE, "door_end": _NONNEG,
          "extra_door_prob": _PROB, "furniture_size": _RANGE, "door_clearance": _NONNEG, "furniture_tries": _INT}


def _check_value(v: Any, kind: str, file, key: str) -> Any:
    if kind == _RANGE:
        if not isinstance(v, list) or len(v) != 2:
            raise ConfigError(file, key, "expected [low, high]")
        lo, hi = (as_float(x, file, f"{key}[{i}]", nonneg=True, limit=1e4) for i, x in enumerate(v))
        if hi < lo:
            raise ConfigError(file, key, f"low {lo:g} above high {hi:g}")
        return (lo, hi)
    if kind == _INT:
        return as_int(v, file, key, minimum=0, maximum=100_000)
    x = as_float(v, file, key, positive=kind == _POS, nonneg=kind != _POS, limit=1e4)
    if kind == _PROB and x > 1:
        raise ConfigError(file, key, f"expected a number from 0 to 1, got {x:g}")
    return x


def worldgen_defaults(path: str | os.PathLike | None = None) -> dict:
    """``configs/worldgen.yaml``, checked: ranges as (low, high) tuples."""
    path = Path(path) if path is not None else data_root() / WORLDGEN_FILE
    d = as_mapping(read_yaml(path), path, "(top level)")
    check_keys(d, {*_TOP, "vehicles", "family", "clutter", "rooms"}, path,
               required=(*_TOP, "vehicles", "family", "clutter", "rooms"))
    out: dict[str, Any] = {k: _check_value(d[k], kind, path, k) for k, kind in _TOP.items()}
    if d["family"] not in FAMILY_CHOICES:
        raise ConfigError(path, "family", f"expected one of {', '.join(FAMILY_CHOICES)}")
    out["family"] = d["family"]
    if not isinstance(d["vehicles"], list) or not d["vehicles"] or not all(isinstance(v, str) for v in d["vehicles"]):
        raise ConfigError(path, "vehicles", "expected a non-empty list of vehicle names")
    out["vehicles"] = list(d["vehicles"])
    for section, schema in (("clutter", _CLUTTER), ("rooms", _ROOMS)):
        sec = as_mapping(d[section], path, section)
        check_keys(sec, set(schema), path, section, required=tuple(schema))
        out[section] = {k: _check_value(sec[k], kind, path, f"{section}.{k}") for k, kind in schema.items()}
    ratio = out["size_step"] / out["clutter"]["cell"]
    if abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(path, "size_step", "must be a multiple of clutter.cell")
    return out


# ----------------------------------------------------------------------------- options
@dataclass(frozen=True)
class WorldOptions:
    """What the command line chose (None: the default of configs/worldgen.yaml)."""

    family: str = "mixed"
    width: tuple[float, float] | None = None
    height: tuple[float, float] | None = None
    fill: tuple[float, float] | None = None


def parse_count(text: Any, key: str, minimum: int, maximum: int) -> int:
    """An integer option given as text; ConfigError(<command line>, key) otherwise."""
    s = str(text).strip()
    if not re.fullmatch(r"[+]?\d{1,20}", s) or not minimum <= int(s) <= maximum:
        raise ConfigError(CLI, key, f"expected an integer from {minimum} to {maximum}, got {str(text)[:40]!r}")
    return int(s)


def parse_range(text: Any, key: str, minimum: float, maximum: float) -> tuple[float, float]:
    """``X`` or ``LOW:HIGH`` (numbers within [minimum, maximum]) -> (low, high)."""
    s = str(text).strip()
    parts = s.split(":")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(parts) not in (1, 2) or len(vals) != len(parts) or not all(math.isfinite(v) for v in vals):
        raise ConfigError(CLI, key, f"expected a number or LOW:HIGH, got {str(text)[:40]!r}")
    lo, hi = vals[0], vals[-1]
    if not (minimum <= lo <= hi <= maximum):
        raise ConfigError(CLI, key, f"expected numbers from {minimum:g} to {maximum:g} with LOW <= HIGH, "
                                    f"got {str(text)[:40]!r}")
    return (lo, hi)


# ----------------------------------------------------------------------------- geometry helpers
def _r(v: float, digits: int = _DIGITS) -> float:
    x = round(float(v), digits)
    return 0.0 if x == 0 else x


def _snap(v: float, step: float) -> float:
    return _r(round(v / step) * step)


def _draw(u: float, lo: float, hi: float) -> float:
    return lo + u * (hi - lo)


class _Reject(Exception):
    """A layout that cannot be completed (then drawn again)."""


@dataclass
class _Layout:
    obstacles: list  # ("rect", [xmin, xmax, ymin, ymax]) or ("polygon", [[x, y], ...])
    start: np.ndarray  # (2,)
    goal: np.ndarray  # (2,)


def _endpoints_on_long_side(rng, W: float, H: float, cfg: dict) -> tuple[np.ndarray, np.ndarray]:
    """Start in the strip at one end of the longer side, goal in the strip at the other."""
    m, strip = cfg["endpoint_margin"], cfg["endpoint_strip"]
    long_, short = (W, H) if W >= H else (H, W)
    if short < 2 * m or long_ < 2 * m:
        raise _Reject("box smaller than twice the endpoint margin")
    a = rng.uniform(m, min(m + strip, long_ / 2))
    b = rng.uniform(max(long_ - m - strip, long_ / 2), long_ - m)
    ca, cb = rng.uniform(m, short - m), rng.uniform(m, short - m)
    s, g = np.array([a, ca]), np.array([b, cb])
    if W < H:
        s, g = s[::-1], g[::-1]
    return np.round(s, 2), np.round(g, 2)


def _clutter(rng, W: float, H: float, fill: float, cfg: dict) -> _Layout:
    c = cfg["clutter"]
    cell = c["cell"]
    nx, ny = int(round(W / cell)), int(round(H / cell))
    occ = rng.random((ny, nx)) < fill
    kernel = np.ones((3, 3), int)
    for _ in range(c["iterations"]):
        n = ndimage.convolve(occ.astype(int), kernel, mode="constant", cval=0) - occ
        occ = np.where(occ, n >= c["survive"], n >= c["birth"])
    start, goal = _endpoints_on_long_side(rng, W, H, cfg)
    yy, xx = np.mgrid[0:ny, 0:nx]
    cx, cy = (xx + 0.5) * cell, (yy + 0.5) * cell
    for p in (start, goal):
        occ[(cx - p[0]) ** 2 + (cy - p[1]) ** 2 <= c["clear_radius"] ** 2] = False
    keep = [(min(ny - 1, int(p[1] / cell)), min(nx - 1, int(p[0] / cell))) for p in (start, goal)]
    polys = polygonise(occ, keep, cell, (0.0, 0.0), buffer_cells=0.0, tol_cells=0.0, tile_cells=0)
    obstacles = []
    for P in polys:
        poly = shapely.simplify(shapely.Polygon(P), 0.0)  # drop collinear vertices
        ring = np.asarray(poly.exterior.coords, float)[:-1]
        if len(ring) == 4 and np.all(np.isin(ring[:, 0], [ring[:, 0].min(), ring[:, 0].max()])) \
                and np.all(np.isin(ring[:, 1], [ring[:, 1].min(), ring[:, 1].max()])):
            xmin, ymin, xmax, ymax = poly.bounds
            obstacles.append(("rect", [_r(xmin), _r(xmax), _r(ymin), _r(ymax)]))
        else:
            obstacles.append(("polygon", [[_r(x), _r(y)] for x, y in ring]))
    return _Layout(obstacles, start, goal)


def _boundaries(rng, length: float, n: int, jitter: float) -> list[float]:
    step = length / n
    inner = [_snap(k * step + rng.uniform(-jitter, jitter) * step, 0.05) for k in range(1, n)]
    return [0.0, *inner, _r(length)]


def _rooms(rng, W: float, H: float, fill: float, cfg: dict, e_max: float) -> _Layout:
    c = cfg["rooms"]
    lo, hi = c["room_size"]
    ncol = max(1, int(round(W / rng.uniform(lo, hi))))
    nrow = max(1, int(round(H / rng.uniform(lo, hi))))
    if ncol * nrow < 2:
        ncol, nrow = (2, 1) if W >= H else (1, 2)
    xs = _boundaries(rng, W, ncol, c["jitter"])
    ys = _boundaries(rng, H, nrow, c["jitter"])
    half = c["wall"] / 2
    room = {(i, j): k for k, (i, j) in enumerate((i, j) for j in range(nrow) for i in range(ncol))}
    # walls between neighbouring rooms: (room a, room b, axis, position, from, to)
    walls = []
    for i in range(1, ncol):
        for j in range(nrow):
            walls.append((room[(i - 1, j)], room[(i, j)], "x", xs[i], ys[j], ys[j + 1]))
    for j in range(1, nrow):
        for i in range(ncol):
            walls.append((room[(i, j - 1)], room[(i, j)], "y", ys[j], xs[i], xs[i + 1]))
    # doors: a random spanning tree of the rooms (Kruskal on a random order), then extras
    parent = list(range(len(room)))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    order = rng.permutation(len(walls))
    extra = rng.random(len(walls)) < c["extra_door_prob"]
    doors: dict[int, tuple[float, float]] = {}  # wall index -> (centre along the wall, width)
    for k in order:
        a, b, _, _, w0, w1 = walls[k]
        ra, rb = find(a), find(b)
        needed = ra != rb
        if needed:
            parent[ra] = rb
        width = _snap(rng.uniform(*c["door"]), 0.05)
        if not (needed or extra[k]):
            continue
        room_lo, room_hi = w0 + half + c["door_end"] + width / 2, w1 - half - c["door_end"] - width / 2
        if room_hi < room_lo:
            if needed:
                raise _Reject("a wall too short for a door")
            continue
        doors[int(k)] = (_snap(rng.uniform(room_lo, room_hi), 0.05), width)
    obstacles = []
    door_points = {r: [] for r in room.values()}
    for k, (a, b, axis, pos, w0, w1) in enumerate(walls):
        pieces = [(w0, w1)]
        if k in doors:
            centre, width = doors[k]
            pieces = [(w0, centre - width / 2), (centre + width / 2, w1)]
            pt = np.array([pos, centre] if axis == "x" else [centre, pos])
            door_points[a].append(pt)
            door_points[b].append(pt)
        for p0, p1 in pieces:
            if p1 - p0 <= 1e-9:
                continue
            if axis == "x":
                rect = [pos - half, pos + half, p0, p1]
            else:
                rect = [p0, p1, pos - half, pos + half]
            obstacles.append(("rect", [_r(v) for v in rect]))
    # rooms' floors and the door graph
    floors = {room[(i, j)]: (xs[i] + (half if i > 0 else 0.0), xs[i + 1] - (half if i < ncol - 1 else 0.0),
                             ys[j] + (half if j > 0 else 0.0), ys[j + 1] - (half if j < nrow - 1 else 0.0))
              for (i, j) in room}
    adj = {r: [] for r in room.values()}
    for k in doors:
        a, b = walls[k][:2]
        adj[a].append(b)
        adj[b].append(a)
    s_room = int(rng.integers(len(room)))
    dist = {s_room: 0}
    queue = [s_room]
    while queue:
        r = queue.pop(0)
        for q in adj[r]:
            if q not in dist:
                dist[q] = dist[r] + 1
                queue.append(q)

    def centre(r):
        f = floors[r]
        return np.array([(f[0] + f[1]) / 2, (f[2] + f[3]) / 2])

    g_room = max(dist, key=lambda r: (dist[r], float(np.linalg.norm(centre(r) - centre(s_room))), -r))
    if g_room == s_room:
        raise _Reject("one room only")
    m = e_max + cfg["endpoint_extra"]

    edge = cfg["endpoint_margin"]

    def place(r):
        x0, x1, y0, y1 = floors[r]
        x0, x1 = max(x0 + m, edge), min(x1 - m, W - edge)
        y0, y1 = max(y0 + m, edge), min(y1 - m, H - edge)
        if x1 < x0 or y1 < y0:
            raise _Reject("a room too small for the start or the goal")
        return np.round([rng.uniform(x0, x1), rng.uniform(y0, y1)], 2)

    start, goal = place(s_room), place(g_room)
    # furniture, room by room
    clear = cfg["clutter"]["clear_radius"]
    fs_lo, fs_hi = c["furniture_size"]
    ends = shapely.points(np.array([start, goal]))
    for r in sorted(room.values()):
        x0, x1, y0, y1 = floors[r]
        target = fill * (x1 - x0) * (y1 - y0)
        placed: list = []
        area = 0.0
        doors_here = shapely.points(np.array(door_points[r])) if door_points[r] else None
        for _ in range(int(c["furniture_tries"])):
            if area >= target or target <= 0:
                break
            a, b = _snap(rng.uniform(fs_lo, fs_hi), 0.05), _snap(rng.uniform(fs_lo, fs_hi), 0.05)
            if a <= 0 or b <= 0 or a > x1 - x0 or b > y1 - y0:
                continue
            px, py = _snap(rng.uniform(x0, x1 - a), 0.05), _snap(rng.uniform(y0, y1 - b), 0.05)
            px, py = min(max(px, x0), x1 - a), min(max(py, y0), y1 - b)
            box = shapely.box(px, py, px + a, py + b)
            if doors_here is not None and float(np.min(shapely.distance(box, doors_here))) < c["door_clearance"]:
                continue
            if float(np.min(shapely.distance(box, ends))) < clear:
                continue
            if any(shapely.intersects(box, q) for q in placed):
                continue
            placed.append(box)
            area += a * b
            obstacles.append(("rect", [_r(px), _r(px + a), _r(py), _r(py + b)]))
    return _Layout(obstacles, start, goal)


# ----------------------------------------------------------------------------- YAML
def _num(v: float) -> str:
    x = _r(v)
    s = repr(x)
    return s[:-2] if s.endswith(".0") else s


def _pair(p) -> str:
    return f"[{_num(p[0])}, {_num(p[1])}]"


def world_yaml(name: str, description: str, box, obstacles: list, start, goal) -> str:
    """The terrain YAML text of a world (one obstacle a line, flow style)."""
    lines = [f"# {description}", "# Generated by `neuroplan worlds` (neuroplan/world/worlds.py); regenerate, do not edit.",
             f"name: {name}", f"description: \"{description}\"",
             f"box: [{', '.join(_num(v) for v in box)}]", "inflation: 0.0", "obstacles:"]
    if not obstacles:
        lines[-1] = "obstacles: []"
    for kind, val in obstacles:
        if kind == "rect":
            lines.append(f"  - rect: [{', '.join(_num(v) for v in val)}]")
        else:
            lines.append(f"  - polygon: [{', '.join(_pair(p) for p in val)}]")
    lines.append(f"starts: [[{_num(start[0])}, {_num(start[1])}, {_num(start[2])}]]")
    lines.append(f"goal: [{_num(goal[0])}, {_num(goal[1])}, {_num(goal[2])}]")
    lines.append("free_space: []")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- difficulty
def clearance_field(terrain: Terrain, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, Y, d) on the planner's grid (cell centres, shape (ny, nx)): d = distance of each
    centre to the nearest (uninflated) obstacle or the box edge, 0 inside an obstacle (m)."""
    nx, ny = grid_shape(terrain.box, cell)
    xmin, xmax, ymin, ymax = terrain.box
    X, Y = np.meshgrid(xmin + (np.arange(nx) + 0.5) * cell, ymin + (np.arange(ny) + 0.5) * cell)
    d = np.minimum.reduce([X - xmin, xmax - X, Y - ymin, ymax - Y])
    if terrain.obstacles:
        union = shapely.union_all([shapely.Polygon(o) for o in terrain.obstacles])
        shapely.prepare(union)
        d = np.minimum(d, shapely.distance(union, shapely.points(X.ravel(), Y.ravel())).reshape(X.shape))
    return X, Y, np.maximum(d, 0.0)


def bottleneck_m(terrain: Terrain, cell: float, start=None, goal=None) -> float:
    """The narrowest gap on the widest route from start to goal (m): 2 r*, r* the largest
    clearance such that the grid cells of clearance >= r* join the start's and the goal's
    cells (8-connected). 0 when they are not joined at all."""
    X, Y, d = clearance_field(terrain, cell)
    ny, nx = d.shape
    start = np.asarray(terrain.starts[0] if start is None else start, float)[:2]
    goal = np.asarray(terrain.goal if goal is None else goal, float)[:2]

    def idx(p):
        ix = min(nx - 1, max(0, int((p[0] - terrain.box[0]) / cell)))
        iy = min(ny - 1, max(0, int((p[1] - terrain.box[2]) / cell)))
        return iy, ix

    si, gi = idx(start), idx(goal)
    top = min(d[si], d[gi])
    vals = np.unique(d[(d > 0) & (d <= top)])
    structure = np.ones((3, 3), bool)

    def joined(r: float) -> bool:
        lab, _ = ndimage.label(d >= r, structure=structure)
        return lab[si] != 0 and lab[si] == lab[gi]

    if vals.size == 0 or not joined(vals[0]):
        return 0.0
    lo, hi = 0, vals.size - 1  # joined(vals[lo]) holds; find the largest such index
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if joined(vals[mid]):
            lo = mid
        else:
            hi = mid - 1
    return 2.0 * float(vals[lo])


def difficulty(route: Route, bottleneck: float) -> dict:
    """The difficulty of a route (module docstring): straight_m, path_length_m, tortuosity,
    constriction, difficulty, n_waypoints, inflation_m."""
    straight = float(np.linalg.norm(np.asarray(route.goal[:2]) - np.asarray(route.start[:2])))
    tort = route.path_length / straight if straight > 0 else math.inf
    constriction = 2.0 * route.e / bottleneck if bottleneck > 0 else math.inf
    return {"inflation_m": float(route.e), "straight_m": straight, "path_length_m": float(route.path_length),
            "tortuosity": tort, "bottleneck_m": float(bottleneck), "constriction": constriction,
            "difficulty": tort * constriction, "n_waypoints": int(route.n_waypoints)}


def terrain_difficulty(terrain: Terrain, vehicle, geom: dict, start_index: int = 0) -> dict:
    """:func:`difficulty` of a terrain's start for one vehicle (a VehicleSpec or Vehicle)."""
    route = plan_routes(terrain, vehicle, geom)[start_index]
    start = terrain.starts[start_index]
    return difficulty(route, bottleneck_m(terrain, float(geom["grid_cell"]), start, terrain.goal))


# ----------------------------------------------------------------------------- generation
@dataclass(frozen=True, eq=False)
class World:
    index: int
    name: str
    family: str
    text: str  # the terrain YAML
    row: dict  # its worlds.csv row

    @property
    def file(self) -> str:
        return f"{self.name}.yaml"


def _heading(a, b) -> float:
    d = np.asarray(b, float)[:2] - np.asarray(a, float)[:2]
    return _r(math.atan2(d[1], d[0]), 4)


def generate_world(seed: int, index: int, opts: WorldOptions, cfg: dict, vehicles: list[VehicleSpec],
                   geom: dict) -> World:
    """World ``index`` of ``seed`` (module docstring); ConfigError(<command line>, '--fill')
    when no layout of ``max_attempts`` routes for every vehicle."""
    rng = world_rng(seed, index)
    family = FAMILIES[index % 2] if opts.family == "mixed" else opts.family
    u = rng.random(3)  # size and fill: always the first three draws
    W = max(cfg["size_step"], _snap(_draw(u[0], *(opts.width or cfg["width"])), cfg["size_step"]))
    H = max(cfg["size_step"], _snap(_draw(u[1], *(opts.height or cfg["height"])), cfg["size_step"]))
    fill = _r(_draw(u[2], *(opts.fill or cfg[family]["fill"])), 3)
    name = world_name(index, family)
    probe = Terrain(name, (0.0, W, 0.0, H), 0.0, (), np.zeros((1, 3)), np.zeros(3))
    e = {v.name: inflation_radius(probe, v, geom) for v in vehicles}
    order = sorted(vehicles, key=lambda v: -e[v.name])  # the widest first: most layouts fail there, fast
    e_max = e[order[0].name]
    last = ""
    for attempt in range(1, int(cfg["max_attempts"]) + 1):
        try:
            lay = _clutter(rng, W, H, fill, cfg) if family == "clutter" else _rooms(rng, W, H, fill, cfg, e_max)
            if float(np.linalg.norm(lay.goal - lay.start)) < cfg["min_distance"]:
                raise _Reject(f"start and goal closer than min_distance = {cfg['min_distance']:g} m")
            desc = (f"world {index} of seed {seed}: {family}, {W:g} x {H:g} m, fill {fill:g}, "
                    f"attempt {attempt}")
            psi = _heading(lay.start, lay.goal)
            start, goal = [*lay.start, psi], [*lay.goal, psi]
            text = world_yaml(name, desc, (0.0, W, 0.0, H), lay.obstacles, start, goal)
            # the text as written, read back as any terrain file is, must route for every vehicle
            terrain = terrain_from_dict(parse_yaml_text(text, f"{name}.yaml"), f"{name}.yaml")
            routes = {v.name: plan_routes(terrain, v, geom)[0] for v in order}
        except (_Reject, ConfigError) as exc:
            last = str(exc.problem if isinstance(exc, ConfigError) else exc)
            continue
        bn = bottleneck_m(terrain, float(geom["grid_cell"]))
        diffs = {v.name: difficulty(routes[v.name], bn) for v in vehicles}
        world = diffs[order[0].name]
        area = shapely.union_all([shapely.Polygon(o) for o in terrain.obstacles]).area if terrain.obstacles else 0.0
        row = {"index": index, "name": name, "file": f"{name}.yaml", "family": family, "seed": seed,
               "attempts": attempt, "width_m": W, "height_m": H, "fill": fill,
               "obstacle_fraction": _r(area / (W * H), 4), "n_obstacles": len(terrain.obstacles),
               "start_x": start[0], "start_y": start[1], "start_psi": start[2],
               "goal_x": goal[0], "goal_y": goal[1], "goal_psi": goal[2],
               **{k: world[k] for k in ("inflation_m", "straight_m", "path_length_m", "tortuosity", "bottleneck_m",
                                        "constriction", "difficulty")}}
        for v in vehicles:
            row.update({f"{k}_{v.name}": diffs[v.name][k] for k in VEHICLE_COLUMNS})
        return World(index, name, family, text, row)
    raise ConfigError(CLI, "--fill", f"world {index} ({family}, {W:g} x {H:g} m, fill {fill:g}): none of "
                                     f"{cfg['max_attempts']} layouts routes every vehicle (last: {last}); "
                                     "lower --fill or widen --width / --height")


def generate_worlds(n: int, seed: int, opts: WorldOptions, cfg: dict | None = None,
                    progress=None) -> list[World]:
    """Worlds 0..n-1 of ``seed``; ``progress(world)`` after each."""
    cfg = cfg if cfg is not None else worldgen_defaults()
    geom = load_defaults()["geometry"]
    vehicles = [load_vehicle(v, None, data_root() / WORLDGEN_FILE, f"vehicles[{i}]")
                for i, v in enumerate(cfg["vehicles"])]
    out = []
    for i in range(n):
        w = generate_world(seed, i, opts, cfg, vehicles, geom)
        out.append(w)
        if progress is not None:
            progress(w)
    return out


def _cell_text(v: Any) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "inf" if v > 0 else ("nan" if math.isnan(v) else "-inf")
        return repr(_r(v))
    return str(v)


def worlds_csv_text(worlds: list[World]) -> str:
    if not worlds:
        return ",".join(CSV_COLUMNS) + "\n"
    cols = list(worlds[0].row)
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(cols)
    for w in worlds:
        wr.writerow([_cell_text(w.row[c]) for c in cols])
    return buf.getvalue()


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# ----------------------------------------------------------------------------- writing
def check_out_dir(out: Path, force: bool) -> None:
    """Refuse (ConfigError(out, '--out')) a folder that cannot be written, or that holds
    files already and ``force`` is not given. Only looks."""
    try:
        if out.exists():
            if not out.is_dir():
                raise ConfigError(out, "--out", "exists and is not a folder")
            if not os.access(out, os.W_OK | os.X_OK):
                raise ConfigError(out, "--out", "folder is not writable")
            if not force and any(out.iterdir()):
                raise ConfigError(out, "--out", "folder is not empty (--force replaces the worlds in it)")
            return
        anchor = out.parent
        while not anchor.exists() and anchor != anchor.parent:
            anchor = anchor.parent
        if not anchor.is_dir():
            raise ConfigError(out, "--out", f"cannot create it: {anchor} is not a folder")
        if not os.access(anchor, os.W_OK | os.X_OK):
            raise ConfigError(out, "--out", f"cannot create it: {anchor} is not writable")
    except OSError as exc:
        raise ConfigError(out, "--out", f"cannot use it: {exc.strerror or exc}") from None


def _old_world_files(out: Path) -> set[str]:
    """Files listed by an existing worlds.csv in ``out`` (plain names of generated worlds only)."""
    p = out / WORLDS_CSV
    if not p.is_file():
        return set()
    try:
        rows = list(csv.DictReader(p.read_text(encoding="utf-8").splitlines()))
    except (OSError, ValueError, csv.Error):
        return set()
    names = {str(r.get("file", "")) for r in rows}
    return {n for n in names if n.endswith(".yaml") and NAME_RE.match(n[:-5])}


def write_worlds(out: Path, worlds: list[World]) -> list[Path]:
    """Write every world's YAML and worlds.csv (each atomically, the CSV last); remove the
    worlds a previous worlds.csv of ``out`` listed that are not among them."""
    out.mkdir(parents=True, exist_ok=True)
    stale = _old_world_files(out) - {w.file for w in worlds}
    paths = []
    for w in worlds:
        p = out / w.file
        atomic_write_text(p, w.text)
        paths.append(p)
    atomic_write_text(out / WORLDS_CSV, worlds_csv_text(worlds))
    for name in sorted(stale):
        try:
            (out / name).unlink()
        except FileNotFoundError:
            pass
    return paths


def worlds_command(n: Any, seed: Any, out: Path, family: str | None = None, width: Any = None,
                   height: Any = None, fill: Any = None, force: bool = False, quiet: bool = False) -> int:
    """``neuroplan worlds``: validate the options, generate every world in memory, then write
    them; ConfigError (exit 2, nothing written) on bad options. One line per world on stdout
    (stderr is kept for the error line)."""
    cfg = worldgen_defaults()
    count = parse_count(n, "--n", 1, MAX_WORLDS)
    s = parse_count(seed, "--seed", 0, MAX_SEED)
    fam = cfg["family"] if family is None else str(family)
    if fam not in FAMILY_CHOICES:
        raise ConfigError(CLI, "--family", f"expected one of {', '.join(FAMILY_CHOICES)}, got {fam[:40]!r}")
    opts = WorldOptions(fam,
                        None if width is None else parse_range(width, "--width", 2.0, 100.0),
                        None if height is None else parse_range(height, "--height", 2.0, 100.0),
                        None if fill is None else parse_range(fill, "--fill", 0.0, 0.9))
    if "\0" in str(out) or not str(out):
        raise ConfigError(CLI, "--out", "expected a folder path")
    out = Path(out)
    check_out_dir(out, force)

    def say(w: World) -> None:
        if not quiet:
            r = w.row
            print(f"{w.file}: {w.family}, {r['width_m']:g} x {r['height_m']:g} m, {r['n_obstacles']} obstacles, "
                  f"attempt {r['attempts']}, difficulty {r['difficulty']:.3f}", flush=True)

    worlds = generate_worlds(count, s, opts, cfg, progress=say)
    write_worlds(out, worlds)
    if not quiet:
        print(f"{out / WORLDS_CSV} ({count} worlds)")
    return 0
