"""Terrain YAML (SPEC §7, §9) -> :class:`Terrain`: box, obstacles as simple (convex or not)
CCW vertex arrays, optionally from an occupancy-grid map (``map:``, :mod:`.maps`), starts,
goal, optional hand-made free-space cells."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .checks import MAX_COORD, as_float, as_mapping, as_vector, check_keys, check_plain_name
from .errors import ConfigError
from .errors import show as _show
from .resources import resolve_ref
from .yamlio import read_yaml


def polygon_from_entry(entry: Any, file, key: str, convex: bool = True) -> np.ndarray:
    """``{rect: [xmin, xmax, ymin, ymax]}`` or ``{polygon: [[x, y], ...]}`` -> CCW (n, 2).

    Refuses degenerate polygons (zero area, repeated vertices). With ``convex`` (free-space
    cells) also collinear vertices and non-convex polygons; without (obstacles) any simple
    polygon is accepted (:func:`simple_ccw`).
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
    return convex_ccw(pts, file, f"{key}.polygon") if convex else simple_ccw(pts, file, f"{key}.polygon")


def simple_ccw(pts: np.ndarray, file, key: str) -> np.ndarray:
    """A simple polygon (convex or not; no self-intersection, no zero area, no repeated
    vertex) as CCW (n, 2) vertices; ConfigError otherwise. Obstacles only (SPEC §9 rev. 2)."""
    import shapely

    area2 = float(np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1]))
    scale = max(1.0, float(np.ptp(pts, axis=0).max()))
    if abs(area2) <= 1e-9 * scale * scale:
        raise ConfigError(file, key, "degenerate polygon (zero area)")
    step = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    if np.any(step <= 1e-9 * scale):
        raise ConfigError(file, key, f"degenerate polygon (repeated vertex {int(np.argmax(step <= 1e-9 * scale))})")
    poly = shapely.Polygon(pts)
    if not poly.is_valid:
        why = shapely.is_valid_reason(poly)
        raise ConfigError(file, key, f"self-intersecting polygon, not a simple polygon ({why})")
    if area2 < 0:
        pts = pts[::-1].copy()
    return pts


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
    """A bounding box and simple polygon obstacles (SPEC §7, §9). Metres and radians.

    ``occupancy`` is the terrain's occupancy-grid map (:class:`neuroplan.maps.OccupancyMap`)
    when it has one: its polygons are the last ``len(occupancy.obstacles)`` obstacles, the
    listed ones come first. :meth:`to_dict` writes the map embedded (cells and options), so
    a resolved config rebuilds the same terrain without the map files.
    """

    name: str
    box: tuple[float, float, float, float]
    inflation: float
    obstacles: tuple[np.ndarray, ...]
    starts: np.ndarray  # (n_starts, 3): x, y, psi
    goal: np.ndarray  # (3,)
    free_space: tuple[np.ndarray, ...] = ()
    source: str = "<terrain>"
    occupancy: Any = None  # neuroplan.maps.OccupancyMap or None

    @property
    def listed_obstacles(self) -> tuple[np.ndarray, ...]:
        """The obstacles written in the terrain (not made from its map)."""
        n_map = len(self.occupancy.obstacles) if self.occupancy is not None else 0
        return self.obstacles[:len(self.obstacles) - n_map]

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "box": [float(v) for v in self.box],
            "inflation": float(self.inflation),
            "obstacles": [{"polygon": o.tolist()} for o in self.listed_obstacles],
            "starts": self.starts.tolist(),
            "goal": self.goal.tolist(),
            "free_space": [{"polygon": c.tolist()} for c in self.free_space],
        }
        if self.occupancy is not None:
            d["map"] = self.occupancy.to_dict()
        return d


TERRAIN_KEYS = {"name", "box", "inflation", "obstacles", "starts", "goal", "free_space", "description",
                "map", "unknown", "speck_area"}


def terrain_from_dict(d: Any, file) -> Terrain:
    d = as_mapping(d, file, "(top level)")
    has_map = "map" in d
    check_keys(d, TERRAIN_KEYS, file, required=("starts", "goal") if has_map else ("box", "obstacles", "starts", "goal"))
    name = check_plain_name(d.get("name", Path(str(file)).stem), file, "name", "terrain")
    occupancy = _load_terrain_map(d, file) if has_map else None
    if "box" in d:
        box = as_vector(d["box"], file, "box", 4, limit=MAX_COORD)
    else:  # a map's extent
        box = np.array(occupancy.extent, dtype=float)
    if not (box[1] > box[0] and box[3] > box[2]):
        raise ConfigError(file, "box", "degenerate box (need xmin < xmax and ymin < ymax)")
    inflation = as_float(d.get("inflation", 0.0), file, "inflation", nonneg=True, limit=MAX_COORD)
    if not isinstance(d.get("obstacles", []), list):
        raise ConfigError(file, "obstacles", "expected a list of {rect: ...} or {polygon: ...}")
    obstacles = tuple(polygon_from_entry(o, file, f"obstacles[{i}]", convex=False)
                      for i, o in enumerate(d.get("obstacles", [])))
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
    if occupancy is not None:
        from .maps import build_map_obstacles, crop, map_defaults

        ext = occupancy.extent
        tol = 1e-9 * max(1.0, float(np.abs(box).max()))
        if box[0] < ext[0] - tol or box[1] > ext[1] + tol or box[2] < ext[2] - tol or box[3] > ext[3] + tol:
            raise ConfigError(file, "box", f"box [{box[0]:g}, {box[1]:g}, {box[2]:g}, {box[3]:g}] extends beyond the "
                                           f"map's extent [{ext[0]:g}, {ext[1]:g}, {ext[2]:g}, {ext[3]:g}]")
        positions = {f"starts[{i}]": s[:2] for i, s in enumerate(starts)}
        positions["goal"] = goal[:2]
        occupancy = build_map_obstacles(crop(occupancy, box), positions, file, map_defaults())
        obstacles = obstacles + occupancy.obstacles
    return Terrain(name, tuple(float(v) for v in box), inflation, obstacles, starts, goal, free_space, str(file),
                   occupancy)


def _load_terrain_map(d: dict, file):
    """The terrain's map: a map_server YAML path (relative to the terrain file) or the
    embedded form of a resolved config (:meth:`neuroplan.maps.OccupancyMap.to_dict`)."""
    from .maps import UNKNOWN_AS, load_map, map_defaults, map_from_embedded, resolve_map_path

    defaults = map_defaults()
    max_cells = int(defaults["max_cells"])
    ref = d["map"]
    if isinstance(ref, dict):
        for k in ("unknown", "speck_area"):
            if k in d:
                raise ConfigError(file, k, "give it inside the embedded map, not beside it")
        return map_from_embedded(as_mapping(ref, file, "map"), file, "map", max_cells)
    unknown = d.get("unknown", defaults["unknown"])
    if unknown not in UNKNOWN_AS:
        raise ConfigError(file, "unknown", f"must be one of {', '.join(UNKNOWN_AS)}, got {_show(unknown)}")
    speck = as_float(d.get("speck_area", defaults["speck_area"]), file, "speck_area", nonneg=True, limit=MAX_COORD)
    return load_map(resolve_map_path(ref, file), file, "map", unknown, speck, max_cells)


def load_terrain(ref: str, base_dir: str | os.PathLike | None = None, referrer=None, key="terrains") -> Terrain:
    path = resolve_ref(ref, "terrains", base_dir, referrer, key)
    return terrain_from_dict(read_yaml(path), path)


def terrain_from_resolved(resolved: dict) -> Terrain:
    return terrain_from_dict(resolved["terrain"], "<resolved>")

