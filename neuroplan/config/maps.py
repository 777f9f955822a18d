"""Occupancy-grid terrains: the ROS map_server format read as map_server reads it (SPEC §9).

A terrain YAML with ``map: maps/depot.yaml`` names a map_server YAML beside an image (PGM or
PNG, read with Pillow). This module reads both, classifies every pixel as map_server does,
and turns the blocked cells into simple polygons, so that the rest of the pipeline sees an
ordinary terrain. Defaults live in ``configs/maps.yaml``.

Reading (nav2 ``nav2_map_server/src/map_io.cpp``, ROS 1 ``map_server/src/image_loader.cpp``):

* map YAML keys ``image`` (relative to the YAML unless absolute), ``resolution`` (m/pixel),
  ``origin`` [x, y, yaw] (the lower-left pixel's lower-left corner; yaw must be 0 here),
  ``negate`` (0/1 or a boolean), ``occupied_thresh`` and ``free_thresh`` (in [0, 1],
  free <= occupied), ``mode`` (trinary | scale | raw, default trinary). Other keys are
  ignored, as map_server ignores them;
* per pixel, ``shade`` = the mean of its colour channels / the channel maximum; in trinary
  mode an alpha channel is averaged in with the colour channels (map_server "preserves
  existing behaviour" that way); ``occ = shade`` if negate else ``1 - shade``;
* trinary and scale: occupied if ``occ > occupied_thresh``, free if ``occ < free_thresh``,
  else unknown; in scale mode a pixel that is not fully opaque is unknown, and the grey
  levels map_server would keep as 1..99 are "neither free nor occupied" here;
* raw: the cell value is ``round(shade * 255)``, unknown unless in 0..100; a value v is
  then occupied if ``v / 100 > occupied_thresh``, free if ``v / 100 < free_thresh``, else
  neither (map_server passes raw values through; the thresholds decide what a planner
  treats as an obstacle, as for the other modes);
* image row 0 is the top of the map: grid row ``iy`` (y upward) is image row ``H - 1 - iy``.

Cells that are neither free nor occupied count as ``unknown: occupied | free`` (terrain key).

Polygons (:func:`polygonise`), in cell units (exact integer geometry) then metres:

1. *enclosed regions filled*: the free cells form 4-connected components; only those that
   hold a start or the goal are free space, every other component (a shelf's interior, a
   closed room nobody starts in, the outside of the building) is filled;
2. optional specks: blocked 8-connected components smaller than ``speck_area`` m² are not
   turned into polygons (default 0: no occupied cell is dropped; the verifier still checks
   every occupied cell, see :mod:`neuroplan.verify`);
3. the blocked cells become the union of their row runs (vectorised shapely boxes);
4. each region is simplified *outward*: buffered by ``simplify_buffer`` cells (round joins),
   then Douglas-Peucker simplified with ``simplify_tolerance`` cells, topology preserved.
   The simplified outline stays within the tolerance of the buffered one (both ways), so it
   lies between 0 and buffer + tolerance <= 0.5 cell outside the cells: no occupied cell is
   uncovered (checked with ``covers``; a region that fails keeps its buffered outline);
5. a region with holes (the walls around the free space) is cut by vertical lines through
   its holes until every piece is a simple polygon: obstacles are simple polygons, convex or
   not, which may touch each other along the cuts;
6. pieces larger than ``tile_cells`` are cut along a lattice of that many cells, so that an
   STRtree over the obstacles (corridor growth) skips the far parts of a long wall.
"""

from __future__ import annotations

import base64
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from scipy import ndimage

#: cell states of :attr:`OccupancyMap.state`
FREE, OCCUPIED, UNKNOWN = 0, 1, 2
MODES = ("trinary", "scale", "raw")
UNKNOWN_AS = ("occupied", "free")
MAP_YAML_KEYS_REQUIRED = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")


def map_defaults() -> dict:
    """``configs/maps.yaml`` (the defaults of map terrains)."""
    from .resources import data_root
    from .yamlio import read_yaml

    return read_yaml(data_root() / "configs" / "maps.yaml")


@dataclass(frozen=True)
class MapMeta:
    """The map_server YAML, checked: image path, resolution (m/cell), origin (x, y) m, ..."""

    image: Path
    resolution: float
    origin: tuple[float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str
    source: str


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """A classified occupancy grid (metres; grid row 0 at the lowest y, column 0 at the lowest x).

    ``state`` (ny, nx) uint8 holds FREE / OCCUPIED / UNKNOWN per cell; cell (iy, ix) covers
    [x0 + ix·res, x0 + (ix+1)·res] × [y0 + iy·res, y0 + (iy+1)·res]. ``obstacles`` are the
    polygons made from it (filled by :func:`build_map_obstacles`).
    """

    state: np.ndarray
    resolution: float
    origin: tuple[float, float]
    unknown: str
    speck_area: float
    source: str
    obstacles: tuple[np.ndarray, ...] = field(default=())

    @property
    def ny(self) -> int:
        return int(self.state.shape[0])

    @property
    def nx(self) -> int:
        return int(self.state.shape[1])

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the map in metres."""
        x0, y0 = self.origin
        return (x0, x0 + self.nx * self.resolution, y0, y0 + self.ny * self.resolution)

    @property
    def blocked(self) -> np.ndarray:
        """(ny, nx) bool: occupied cells, and unknown ones when ``unknown: occupied``."""
        b = self.state == OCCUPIED
        if self.unknown == "occupied":
            b |= self.state == UNKNOWN
        return b

    def cell_index(self, xy) -> tuple[int, int] | None:
        """(iy, ix) of the cell holding point xy (m), None outside the map."""
        x0, y0 = self.origin
        ix = int(math.floor((float(xy[0]) - x0) / self.resolution))
        iy = int(math.floor((float(xy[1]) - y0) / self.resolution))
        if 0 <= ix < self.nx and 0 <= iy < self.ny:
            return iy, ix
        return None

    def blocked_cells_near(self, xy, radius: float) -> list[tuple[int, int]]:
        """(iy, ix) of blocked cells whose square comes within ``radius`` m of xy."""
        idx = self.cell_index(xy)
        if idx is None:
            return []
        iy, ix = idx
        k = int(math.ceil(radius / self.resolution)) + 1
        b = self.blocked[max(0, iy - k):iy + k + 1, max(0, ix - k):ix + k + 1]
        ys, xs = np.nonzero(b)
        return [(int(y) + max(0, iy - k), int(x) + max(0, ix - k)) for y, x in zip(ys, xs, strict=True)]

    def to_dict(self) -> dict:
        """The embedded form written into a resolved config (round-trips through
        :func:`map_from_embedded`): geometry, options and the cell states (:func:`encode_state`)."""
        return {
            "source": Path(self.source).name,  # the file name only: the checkout's location is no content
            "resolution": float(self.resolution),
            "origin": [float(self.origin[0]), float(self.origin[1]), 0.0],
            "shape": [self.ny, self.nx],
            "unknown": self.unknown,
            "speck_area": float(self.speck_area),
            "cells": encode_state(self.state),
        }


# ----------------------------------------------------------------------------- encoding
# The embedded cells: the row-major states (rows from the lowest y) as runs, each run one
# unsigned LEB128 varint of (length << 2 | state), the bytes in base64. Deterministic
# (unlike a compressor's output, which may change with the zlib build), so the text, which
# enters the run config's hash, depends on the cells alone.
def encode_state(state: np.ndarray) -> str:
    """Cell states (uint8, values 0..2) as base64 of run-length varints (see above)."""
    f = np.ascontiguousarray(state, dtype=np.uint8).ravel()
    if f.size == 0:
        return ""
    starts = np.concatenate([[0], np.flatnonzero(np.diff(f)) + 1])
    lens = np.diff(np.concatenate([starts, [f.size]])).astype(np.uint64)
    x = (lens << np.uint64(2)) | f[starts].astype(np.uint64)
    k = np.arange(10, dtype=np.uint64)
    groups = (x[:, None] >> (np.uint64(7) * k[None, :])) & np.uint64(0x7F)
    nbytes = 1 + np.sum((x[:, None] >> (np.uint64(7) * k[None, 1:])) > 0, axis=1)  # groups up to the top set bit
    used = np.arange(10)[None, :] < nbytes[:, None]
    cont = np.arange(10)[None, :] < (nbytes - 1)[:, None]
    out = (groups | np.where(cont, np.uint64(0x80), np.uint64(0))).astype(np.uint8)[used]
    return base64.b64encode(out.tobytes()).decode("ascii")


def decode_state(text: Any, shape, file, key: str) -> np.ndarray:
    """Inverse of :func:`encode_state`; ConfigError(file, key) for anything malformed."""
    from .errors import ConfigError

    ny, nx = shape
    try:
        raw = np.frombuffer(base64.b64decode(str(text), validate=True), dtype=np.uint8)
    except (ValueError, TypeError) as exc:
        raise ConfigError(file, key, f"not base64: {exc}") from None
    last = (raw & 0x80) == 0
    if raw.size == 0 or not last[-1]:
        raise ConfigError(file, key, "truncated run-length data")
    ends = np.flatnonzero(last)
    starts = np.concatenate([[0], ends[:-1] + 1])
    pos = np.arange(raw.size) - np.repeat(starts, ends - starts + 1)
    if pos.max(initial=0) > 9:
        raise ConfigError(file, key, "a run length does not fit 64 bits")
    vals = (raw & 0x7F).astype(np.uint64) << (np.uint64(7) * pos.astype(np.uint64))
    x = np.add.reduceat(vals, starts)
    lens, states = (x >> np.uint64(2)).astype(np.int64), (x & np.uint64(3)).astype(np.uint8)
    if np.any(lens < 1) or np.any(states > UNKNOWN):
        raise ConfigError(file, key, "cell states must be 0 (free), 1 (occupied) or 2 (unknown) in runs of >= 1 cell")
    if int(lens.sum()) != ny * nx:
        raise ConfigError(file, key, f"holds {int(lens.sum())} cells, expected {ny} x {nx} = {ny * nx}")
    return np.repeat(states, lens).reshape(ny, nx)


# ----------------------------------------------------------------------------- map YAML
def read_map_yaml(path: Path, referrer, key: str) -> MapMeta:
    """The map_server YAML at ``path``, checked (ConfigError naming the map YAML and key)."""
    from .checks import MAX_COORD, as_float, as_mapping, as_vector
    from .errors import ConfigError
    from .yamlio import read_yaml

    if not path.exists():
        raise ConfigError(referrer, key, f"file not found: {path}")
    if path.is_dir():
        raise ConfigError(referrer, key, f"{path} is a directory, expected a map_server YAML file")
    d = as_mapping(read_yaml(path), path, "(top level)")
    for k in MAP_YAML_KEYS_REQUIRED:
        if k not in d:
            raise ConfigError(path, k, "missing required key (map_server YAML)")
    image = d["image"]
    if not isinstance(image, str) or not image or "\0" in image:
        raise ConfigError(path, "image", f"expected an image file name, got {image!r:.40}")
    img = Path(image)
    if not img.is_absolute():
        img = path.parent / img
    resolution = as_float(d["resolution"], path, "resolution", positive=True, limit=MAX_COORD)
    if resolution < 1e-6:
        raise ConfigError(path, "resolution", f"must be >= 1e-06 m per cell, got {resolution:g}")
    origin = as_vector(d["origin"], path, "origin", 3, limit=MAX_COORD)
    if origin[2] != 0.0:
        raise ConfigError(path, "origin[2]", f"origin yaw = {origin[2]:g} rad; only maps with yaw 0 are supported "
                                             "(rotate the image instead)")
    negate = d.get("negate", 0)
    if isinstance(negate, bool):
        negate = bool(negate)
    elif isinstance(negate, int) and negate in (0, 1):
        negate = bool(negate)
    else:
        raise ConfigError(path, "negate", f"expected 0, 1, true or false, got {negate!r:.40}")
    thr = {}
    for k in ("occupied_thresh", "free_thresh"):
        v = as_float(d[k], path, k)
        if not 0.0 <= v <= 1.0:
            raise ConfigError(path, k, f"must be within [0, 1], got {v:g}")
        thr[k] = v
    if thr["free_thresh"] > thr["occupied_thresh"]:
        raise ConfigError(path, "free_thresh", f"free_thresh = {thr['free_thresh']:g} exceeds occupied_thresh = "
                                               f"{thr['occupied_thresh']:g}")
    mode = d.get("mode", "trinary")
    if mode not in MODES:
        raise ConfigError(path, "mode", f"must be one of {', '.join(MODES)}, got {mode!r:.40}")
    return MapMeta(img, resolution, (float(origin[0]), float(origin[1])), negate, thr["occupied_thresh"],
                   thr["free_thresh"], mode, str(path))


# ----------------------------------------------------------------------------- image
def read_image(meta: MapMeta, max_cells: int) -> tuple[np.ndarray, np.ndarray | None]:
    """(colour channels (H, W, c) as shade in [0, 1], alpha (H, W) in [0, 1] or None), image row 0 on top."""
    from PIL import Image, UnidentifiedImageError

    from .errors import ConfigError

    p = meta.image
    src = meta.source
    try:
        if not p.is_file():
            raise ConfigError(src, "image", f"image file not found: {p}")
        with Image.open(p) as im:
            w, h = im.size
            if w * h > max_cells:
                raise ConfigError(src, "image", f"{p.name} has {w} x {h} = {w * h} pixels, more than "
                                                f"max_cells = {max_cells} (configs/maps.yaml)")
            if w == 0 or h == 0:
                raise ConfigError(src, "image", f"{p.name} is empty ({w} x {h} pixels)")
            im.load()
            mode = im.mode
            if mode.startswith("I;16") or mode == "I":
                a = np.asarray(im, dtype=np.float64)
                top = 65535.0 if mode.startswith("I;16") or a.max(initial=0) > 255 else 255.0
                if a.min(initial=0) < 0 or a.max(initial=0) > 65535:
                    raise ConfigError(src, "image", f"{p.name}: pixel values outside 0..65535")
                return (a / top)[..., None], None
            if mode == "F":
                raise ConfigError(src, "image", f"{p.name}: floating-point images are not map images")
            if mode == "P":
                im2 = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "1":
                im2 = im.convert("L")
            elif mode in ("L", "LA", "RGB", "RGBA"):
                im2 = im
            elif "A" in mode or "a" in mode:
                im2 = im.convert("RGBA")
            else:
                im2 = im.convert("RGB")
            a = np.asarray(im2, dtype=np.float64) / 255.0
    except ConfigError:
        raise
    except Image.DecompressionBombError as exc:  # Pillow refuses before our size check can see the size
        raise ConfigError(src, "image", f"{p.name} is too large to decode (more than max_cells = {max_cells} pixels; "
                                        f"Pillow: {' '.join(str(exc).split())})") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise ConfigError(src, "image", f"cannot read image {p.name}: {' '.join(str(exc).split())}") from None
    if a.ndim == 2:
        return a[..., None], None
    m = im2.mode
    if m == "LA":
        return a[..., :1], a[..., 1]
    if m == "RGBA":
        return a[..., :3], a[..., 3]
    return a[..., :3], None


def classify(meta: MapMeta, colour: np.ndarray, alpha: np.ndarray | None) -> np.ndarray:
    """map_server's per-pixel rule (module docstring): (H, W) image -> (ny, nx) states, y upward."""
    if meta.mode == "trinary" and alpha is not None:
        chans = colour.shape[2]
        shade = (colour.sum(axis=2) * (3.0 / chans) + alpha) / 4.0 if chans in (1, 3) else colour.mean(axis=2)
    else:
        shade = colour.mean(axis=2)
    occ = shade if meta.negate else 1.0 - shade
    state = np.full(shade.shape, UNKNOWN, dtype=np.uint8)
    if meta.mode in ("trinary", "scale"):
        state[occ > meta.occupied_thresh] = OCCUPIED
        state[(occ < meta.free_thresh) & (state != OCCUPIED)] = FREE
        if meta.mode == "scale" and alpha is not None:
            state[alpha < 1.0] = UNKNOWN
    else:  # raw
        v = np.rint(shade * 255.0)
        known = (v >= 0) & (v <= 100)
        state[known & (v / 100.0 > meta.occupied_thresh)] = OCCUPIED
        state[known & (v / 100.0 < meta.free_thresh) & (state != OCCUPIED)] = FREE
    return state[::-1].copy()  # image row 0 is the top; grid row 0 the lowest y


def load_map(path: Path, referrer, key: str, unknown: str, speck_area: float, max_cells: int) -> OccupancyMap:
    """Read and classify the map named by a terrain (no polygons yet)."""
    meta = read_map_yaml(path, referrer, key)
    colour, alpha = read_image(meta, max_cells)
    state = classify(meta, colour, alpha)
    return OccupancyMap(state, meta.resolution, meta.origin, unknown, speck_area, str(path))


def map_from_embedded(d: dict, file, key: str, max_cells: int) -> OccupancyMap:
    """The embedded form of :meth:`OccupancyMap.to_dict` (a resolved config's terrain.map)."""
    from .checks import MAX_COORD, as_float, as_int, as_vector, check_keys
    from .errors import ConfigError

    check_keys(d, {"source", "resolution", "origin", "shape", "unknown", "speck_area", "cells"}, file, key,
               required=("resolution", "origin", "shape", "cells"))
    res = as_float(d["resolution"], file, f"{key}.resolution", positive=True, limit=MAX_COORD)
    origin = as_vector(d["origin"], file, f"{key}.origin", 3, limit=MAX_COORD)
    if origin[2] != 0.0:
        raise ConfigError(file, f"{key}.origin[2]", "only maps with yaw 0 are supported")
    shape = d["shape"]
    if not isinstance(shape, list) or len(shape) != 2:
        raise ConfigError(file, f"{key}.shape", "expected [rows, columns]")
    ny = as_int(shape[0], file, f"{key}.shape[0]", minimum=1)
    nx = as_int(shape[1], file, f"{key}.shape[1]", minimum=1)
    if ny * nx > max_cells:
        raise ConfigError(file, f"{key}.shape", f"{ny} x {nx} cells, more than max_cells = {max_cells}")
    unknown = d.get("unknown", "occupied")
    if unknown not in UNKNOWN_AS:
        raise ConfigError(file, f"{key}.unknown", f"must be occupied or free, got {unknown!r:.40}")
    speck = as_float(d.get("speck_area", 0.0), file, f"{key}.speck_area", nonneg=True, limit=MAX_COORD)
    state = decode_state(d["cells"], (ny, nx), file, f"{key}.cells")
    return OccupancyMap(state, res, (float(origin[0]), float(origin[1])), unknown, speck, str(d.get("source", file)))


def crop(m: OccupancyMap, box) -> OccupancyMap:
    """The cells of ``m`` that meet the box (xmin, xmax, ymin, ymax) m; the box must lie in the map."""
    x0, y0 = m.origin
    r = m.resolution
    ix0 = max(0, int(math.floor((box[0] - x0) / r + 1e-9)))
    ix1 = min(m.nx, int(math.ceil((box[1] - x0) / r - 1e-9)))
    iy0 = max(0, int(math.floor((box[2] - y0) / r + 1e-9)))
    iy1 = min(m.ny, int(math.ceil((box[3] - y0) / r - 1e-9)))
    if (ix0, ix1, iy0, iy1) == (0, m.nx, 0, m.ny):
        return m
    return OccupancyMap(m.state[iy0:iy1, ix0:ix1].copy(), r, (x0 + ix0 * r, y0 + iy0 * r), m.unknown, m.speck_area,
                        m.source)


# ----------------------------------------------------------------------------- polygons
def _run_boxes(mask: np.ndarray) -> np.ndarray:
    """Shapely boxes (cell units) of the row runs of True in ``mask`` (ny, nx)."""
    ny, nx = mask.shape
    pad = np.zeros((ny, nx + 2), dtype=np.int8)
    pad[:, 1:-1] = mask
    d = np.diff(pad, axis=1)
    ys, xs = np.nonzero(d == 1)
    _, xe = np.nonzero(d == -1)  # row-major: the k-th end belongs to the k-th start
    return shapely.box(xs.astype(float), ys.astype(float), xe.astype(float), ys + 1.0)


def _cut_holes(poly) -> list:
    """Simple polygons whose union is ``poly``: vertical cuts through holes until none is left."""
    out, todo = [], [poly]
    while todo:
        p = todo.pop()
        if p.is_empty or p.area <= 0:
            continue
        if p.geom_type == "MultiPolygon" or p.geom_type == "GeometryCollection":
            todo.extend(g for g in p.geoms if g.geom_type in ("Polygon", "MultiPolygon"))
            continue
        if not p.interiors:
            out.append(p)
            continue
        xc = shapely.Polygon(p.interiors[0]).representative_point().x
        xmin, ymin, xmax, ymax = p.bounds
        for half in (shapely.box(xmin - 1, ymin - 1, xc, ymax + 1), shapely.box(xc, ymin - 1, xmax + 1, ymax + 1)):
            todo.append(shapely.intersection(p, half))
    return out


def _simplify_outward(region, buffer_cells: float, tol_cells: float):
    """``region`` (cell units) simplified outward by at most buffer + tolerance cells."""
    if buffer_cells <= 0 and tol_cells <= 0:
        return region
    grown = shapely.buffer(region, buffer_cells, quad_segs=2) if buffer_cells > 0 else region
    simple = shapely.simplify(grown, tol_cells, preserve_topology=True) if tol_cells > 0 else grown
    if not shapely.covers(simple, region):
        simple = grown if shapely.covers(grown, region) else region
    return simple


def _tile(pieces: list, tile: int) -> list:
    """Pieces wider or taller than ``tile`` cells cut along the lines of a ``tile``-cell lattice."""
    out = []
    for p in pieces:
        xmin, ymin, xmax, ymax = p.bounds
        if xmax - xmin <= tile and ymax - ymin <= tile:
            out.append(p)
            continue
        kx = np.arange(math.floor(xmin / tile), math.ceil(xmax / tile)) * tile
        ky = np.arange(math.floor(ymin / tile), math.ceil(ymax / tile)) * tile
        gx, gy = np.meshgrid(kx, ky)
        boxes = shapely.box(gx.ravel(), gy.ravel(), gx.ravel() + tile, gy.ravel() + tile)
        for q in shapely.intersection(p, boxes):
            for g in getattr(q, "geoms", [q]):
                if g.geom_type == "Polygon" and g.area > 0:
                    out.append(g)
    return out


def polygonise(blocked: np.ndarray, keep_cells, resolution: float, origin, *, speck_area: float = 0.0,
               buffer_cells: float = 0.25, tol_cells: float = 0.24, tile_cells: int = 0) -> list[np.ndarray]:
    """Blocked cells -> simple CCW polygons (n, 2) in metres (module docstring, steps 1-5).

    ``keep_cells``: (iy, ix) of the free cells whose 4-connected components are free space
    (those of the starts and the goal); every other free component is filled.
    """
    blocked = np.asarray(blocked, bool)
    ny, nx = blocked.shape
    free = ~blocked
    labels, _ = ndimage.label(free)  # 4-connectivity
    keep = {int(labels[iy, ix]) for iy, ix in keep_cells if labels[iy, ix] > 0}
    solid = ~np.isin(labels, sorted(keep)) if keep else np.ones_like(blocked)
    if speck_area > 0:
        lab8, n8 = ndimage.label(solid, structure=np.ones((3, 3), bool))
        if n8:
            counts = np.bincount(lab8.ravel())
            small = counts * resolution * resolution < speck_area
            small[0] = False
            solid &= ~small[lab8]
    if not solid.any():
        return []
    regions = shapely.union_all(_run_boxes(solid))
    parts = list(getattr(regions, "geoms", [regions]))
    frame = shapely.box(0.0, 0.0, float(nx), float(ny))
    pieces = []
    for part in parts:
        s = shapely.intersection(_simplify_outward(part, buffer_cells, tol_cells), frame)
        pieces.extend(_cut_holes(s))
    if tile_cells > 0:
        pieces = _tile(pieces, int(tile_cells))
    x0, y0 = origin
    out = []
    for p in pieces:
        p = shapely.orient_polygons(p) if hasattr(shapely, "orient_polygons") else shapely.geometry.polygon.orient(p)
        ring = np.asarray(p.exterior.coords, dtype=float)[:-1]
        if len(ring) < 3:
            continue
        pts = np.column_stack([x0 + ring[:, 0] * resolution, y0 + ring[:, 1] * resolution])
        out.append(pts)
    return out


def build_map_obstacles(m: OccupancyMap, positions: dict[str, np.ndarray], file, defaults: dict) -> OccupancyMap:
    """Check the starts / goal against the map's cells and polygonise it.

    ``positions``: key ('starts[0]', 'goal') -> (x, y). ConfigError(file, key) for a position
    outside the map or in a blocked cell (occupied, or unknown when ``unknown: occupied``).
    """
    from .errors import ConfigError

    blocked = m.blocked
    keep = []
    for key, p in positions.items():
        idx = m.cell_index(p)
        if idx is None:
            raise ConfigError(file, key, f"position ({p[0]:g}, {p[1]:g}) is outside the map "
                                         f"({m.extent[0]:g}..{m.extent[1]:g} x {m.extent[2]:g}..{m.extent[3]:g} m)")
        if blocked[idx]:
            what = "an occupied" if m.state[idx] == OCCUPIED else "an unknown (unknown: occupied)"
            raise ConfigError(file, key, f"position ({p[0]:g}, {p[1]:g}) is in {what} map cell "
                                         f"(row {idx[0]}, column {idx[1]} from the lower left)")
        keep.append(idx)
    polys = polygonise(blocked, keep, m.resolution, m.origin, speck_area=m.speck_area,
                       buffer_cells=float(defaults["simplify_buffer"]), tol_cells=float(defaults["simplify_tolerance"]),
                       tile_cells=int(defaults["tile_cells"]))
    for a in polys:
        a.setflags(write=False)
    return OccupancyMap(m.state, m.resolution, m.origin, m.unknown, m.speck_area, m.source, tuple(polys))


def resolve_map_path(ref: Any, terrain_file, key: str = "map") -> Path:
    """The map YAML named by a terrain's ``map:`` key, relative to the terrain file."""
    from .errors import ConfigError

    if not isinstance(ref, str) or not ref or "\0" in ref:
        raise ConfigError(terrain_file, key, f"expected a map_server YAML path, got {ref!r:.40}")
    p = Path(ref)
    if not p.is_absolute():
        p = Path(os.path.dirname(str(terrain_file)) or ".") / p
    return p
