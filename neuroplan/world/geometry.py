"""Polygons, inflation, visibility and the corridor cells of constraint (4d) (SPEC §2, §2.1).

Positions are metres in the terrain frame; batches of points are arrays of shape (n, 2)
(points along axis 0). Polygon work is done by shapely 2 (vectorised where it matters).

What lives here:

* :func:`smoothing_margin` m_s = (ln 4 + ln 3)/β and :func:`inflation_radius`
  e = max(terrain inflation, c + m_s + extra) (SPEC §2 step 1);
* :func:`inflate`: Minkowski sum of each obstacle with the disc B(0, e). shapely's
  ``buffer`` puts the vertices of its round arcs *on* the circle, so the polygon it returns
  lies slightly inside the true Minkowski sum; we buffer by e / cos(π / (4·quad_segs)) so
  that the polygon *contains* the true sum and "outside the inflated polygon" really means
  "at distance >= e from the obstacle" (the extra is below 0.1 % of e);
* :func:`segment_visible` / :func:`visible_from`: the relation a ⇌ b of the SPEC, with
  exact segment–polygon geometry. A segment that only *touches* an inflated obstacle (meets
  its boundary but not its interior) counts as visible: the inflated boundary is at
  distance e >= c + m_s from the real obstacle, so grazing it is still safe;
* :class:`Cell`: a convex cell {p : A p <= b} with unit-length facet normals (SPEC §2.1);
* :func:`corridors`: one rectangle per waypoint segment, grown side by side (SPEC §2.1);
* :func:`cells_for_waypoint` and :func:`G_numpy`: the cells in use for waypoint i and the
  smooth conservative constraint G(p) <= 0 of (4d).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import shapely
from scipy.special import logsumexp
from shapely.geometry import Polygon

from ..config import ConfigError

#: shapely's default number of segments per quarter circle in ``buffer``
QUAD_SEGS = 16
#: geometric tolerance (m) for containment and clearance checks
GEOM_TOL = 1e-9


# ----------------------------------------------------------------------------- margins
def smoothing_margin(beta: float) -> float:
    """m_s = (ln 4 + ln 3)/β in metres (SPEC §2.1), β in 1/m.

    smax_β over at most 4 facets overestimates the max by at most ln 4/β, and
    smin_β over at most 3 cells plus the ln(n_c)/β shift adds at most ln 3/β; a point
    inside a cell with margin m_s therefore has G <= 0.
    """
    if not beta > 0:
        raise ValueError(f"beta must be > 0, got {beta}")
    return (math.log(4.0) + math.log(3.0)) / float(beta)


def vehicle_clearance(vehicle) -> float:
    """Cell clearance c in metres: ``vehicle.clearance`` (a Vehicle) or footprint + sway (a VehicleSpec)."""
    c = getattr(vehicle, "clearance", None)
    if c is None:
        c = float(vehicle.footprint) + float(getattr(vehicle, "sway_clearance", 0.0))
    return float(c)


def inflation_radius(terrain, vehicle, geom_cfg: dict) -> float:
    """e = max(terrain inflation, c + m_s + inflation_extra), metres (SPEC §2 step 1)."""
    m_s = smoothing_margin(geom_cfg["beta"])
    return max(float(terrain.inflation), vehicle_clearance(vehicle) + m_s + float(geom_cfg["inflation_extra"]))


# ----------------------------------------------------------------------------- polygons
def to_polygon(obstacle) -> Polygon:
    """A shapely Polygon from an (n, 2) vertex array (or a Polygon, returned as is)."""
    if isinstance(obstacle, shapely.Geometry):
        return obstacle
    return Polygon(np.asarray(obstacle, dtype=float))


def inflate(obstacles: Iterable, e: float, quad_segs: int = QUAD_SEGS) -> list[Polygon]:
    """Minkowski sums of the obstacles with the disc B(0, e) (SPEC §2 step 1), as polygons.

    The returned polygons contain the exact Minkowski sums (see the module docstring), so a
    point outside all of them is at distance >= e from every obstacle.
    """
    if e < 0:
        raise ValueError(f"inflation radius must be >= 0, got {e}")
    polys = [to_polygon(o) for o in obstacles]
    if e == 0:
        return polys
    r = e / math.cos(math.pi / (4 * quad_segs))  # circumscribe the round arcs
    return [p.buffer(r, quad_segs=quad_segs) for p in polys]


def obstacle_union(inflated) -> shapely.Geometry:
    """The prepared union of (inflated) obstacles, for fast repeated visibility queries.

    Accepts a list of polygons / vertex arrays, or an already built geometry (prepared in place).
    """
    if isinstance(inflated, shapely.Geometry):
        geom = inflated
    else:
        polys = [to_polygon(o) for o in inflated]
        geom = shapely.union_all(polys) if polys else shapely.GeometryCollection()
    if not shapely.is_prepared(geom):
        shapely.prepare(geom)
    return geom


def box_polygon(box: Sequence[float]) -> Polygon:
    xmin, xmax, ymin, ymax = map(float, box)
    return shapely.box(xmin, ymin, xmax, ymax)


def _in_box(points: np.ndarray, box, margin: float) -> np.ndarray:
    xmin, xmax, ymin, ymax = map(float, box)
    x, y = points[..., 0], points[..., 1]
    t = GEOM_TOL
    return (x >= xmin + margin - t) & (x <= xmax - margin + t) & (y >= ymin + margin - t) & (y <= ymax - margin + t)


# ----------------------------------------------------------------------------- visibility
def _segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shapely geometries for segments a[k]-b[k] (points where a segment has zero length)."""
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    a, b = np.broadcast_arrays(a, b)
    geoms = shapely.linestrings(np.stack([a, b], axis=1))
    zero = np.all(a == b, axis=1)
    if zero.any():
        geoms[zero] = shapely.points(a[zero])
    return geoms


def _meets_interior(geoms: np.ndarray, union: shapely.Geometry) -> np.ndarray:
    """True where a geometry meets the *interior* of ``union`` (touching the boundary is not).

    The prepared ``union`` goes first: shapely uses the preparation of the first argument
    only (100x faster on a map's few thousand vertices; both predicates are symmetric).
    """
    hit = shapely.intersects(union, geoms)
    idx = np.flatnonzero(hit)
    if idx.size:
        hit[idx] = ~shapely.touches(union, geoms[idx])
    return hit


def visible_from(a, points, inflated, box=None, margin: float = 0.0) -> np.ndarray:
    """a ⇌ points[k] for every k: bool array (n,) (SPEC §2 step 4 visibility).

    ``inflated``: list of inflated polygons, or the geometry from :func:`obstacle_union`
    (faster when called repeatedly). A segment is visible when it does not meet the interior
    of any inflated obstacle (touching the boundary is allowed) and, if ``box`` is given,
    both end points (hence the whole segment, the box being convex) lie in the box shrunk
    by ``margin`` metres.
    """
    pts = np.atleast_2d(np.asarray(points, float))
    a = np.asarray(a, float)[:2]
    union = obstacle_union(inflated)
    ok = ~_meets_interior(_segments(a[None, :], pts), union)
    if box is not None:
        ok &= _in_box(pts, box, margin) & bool(_in_box(a, box, margin))
    return ok


def segment_visible(a, b, inflated, box=None, margin: float = 0.0) -> bool:
    """True when the closed segment a-b sees no inflated obstacle's interior and stays in the box.

    Touching an inflated obstacle's boundary counts as visible (see the module docstring).
    """
    return bool(visible_from(a, np.asarray(b, float)[None, :2], inflated, box, margin)[0])


# ----------------------------------------------------------------------------- cells
@dataclass(frozen=True, eq=False)
class Cell:
    """A convex cell C = {p : A p <= b} (SPEC §2.1), metres.

    ``A`` (n_f, 2) has unit-length rows (outward facet normals), ``b`` (n_f,) offsets, and
    ``vertices`` (n_f, 2) are CCW; facet j runs from vertex j to vertex j+1, so
    a_jᵀp − b_j is the signed distance of p beyond facet j.
    """

    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray

    @classmethod
    def from_vertices(cls, vertices) -> Cell:
        """A cell from the vertices of a convex polygon (either orientation; made CCW)."""
        v = np.asarray(vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
            raise ValueError("a cell needs at least 3 vertices of shape (n, 2)")
        area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        if abs(area2) <= 1e-12:
            raise ValueError("degenerate cell (zero area)")
        if area2 < 0:
            v = v[::-1].copy()
        d = np.roll(v, -1, axis=0) - v
        length = np.linalg.norm(d, axis=1)
        if np.any(length <= 1e-12):
            raise ValueError("degenerate cell (repeated vertex)")
        A = np.column_stack([d[:, 1], -d[:, 0]]) / length[:, None]  # outward normal of a CCW edge
        b = np.einsum("ij,ij->i", A, v)
        # convexity: every vertex on the inner side of every facet
        if np.any(v @ A.T - b[None, :] > 1e-9 * max(1.0, float(np.abs(v).max()))):
            raise ValueError("non-convex cell")
        A.setflags(write=False)
        b.setflags(write=False)
        v.setflags(write=False)
        return cls(A, b, v)

    @property
    def polygon(self) -> Polygon:
        return Polygon(self.vertices)

    @property
    def n_facets(self) -> int:
        return len(self.b)

    def slack(self, p) -> np.ndarray:
        """−max_j(a_jᵀp − b_j): how far p lies inside the cell (m, negative outside); (n,) or scalar."""
        p = np.asarray(p, float)
        return -np.max(p @ self.A.T - self.b, axis=-1)

    def contains(self, p, margin: float = 0.0) -> bool | np.ndarray:
        """p inside the cell with ``margin`` metres to spare on every facet (A p <= b − margin).

        p of shape (2,) gives a bool, (n, 2) a bool array.
        """
        s = self.slack(p)
        res = s >= margin - GEOM_TOL
        return bool(res) if np.ndim(res) == 0 else res


def _facet_count_ok(cell: Cell) -> bool:
    return cell.n_facets <= 4  # m_s assumes smax over at most 4 facets (SPEC §2.1)


def validate_cell(cell: Cell, obstacles: Sequence[Polygon], box, clearance: float, source: str, key: str,
                  what: str) -> None:
    """Raise ConfigError unless the cell is non-degenerate, >= clearance from every obstacle
    and inside the box shrunk by clearance (SPEC §2.1 "every cell is validated")."""
    poly = cell.polygon
    if not poly.is_valid or poly.area <= 1e-9:
        raise ConfigError(source, key, f"{what} is degenerate (area {poly.area:.3g} m^2)")
    if not _facet_count_ok(cell):
        raise ConfigError(source, key, f"{what} has {cell.n_facets} facets; at most 4 (rectangles, parallelograms, triangles) are allowed")
    if not np.all(_in_box(cell.vertices, box, clearance)):
        raise ConfigError(source, key, f"{what} is not inside the box shrunk by the clearance c = {clearance:.3f} m")
    if len(obstacles):
        d = shapely.distance(poly, np.asarray(obstacles, dtype=object))
        k = int(np.argmin(d))
        if d[k] < clearance - GEOM_TOL:
            raise ConfigError(source, key, f"{what} comes within {d[k]:.4f} m of obstacles[{k}] "
                                           f"(clearance c = {clearance:.3f} m required)")


def _rect_vertices(a: np.ndarray, u: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """CCW vertices of the rectangle {a + s u + t n : −back <= s <= front, −right <= t <= left}.

    ext = [front, left, back, right] (m); n = u rotated by +90°.
    """
    n = np.array([-u[1], u[0]])
    front, left, back, right = ext
    st = np.array([[-back, -right], [front, -right], [front, left], [-back, left]])
    return a[None, :] + st[:, :1] * u[None, :] + st[:, 1:] * n[None, :]


def grow_rectangle(a, b, obstacles: Sequence[Polygon], box, clearance: float, margin: float,
                   step: float = 0.01, source: str = "<terrain>", key: str = "free_space",
                   what: str = "corridor") -> Cell:
    """The corridor of segment a-b (SPEC §2.1).

    The rectangle aligned with a-b is first grown by ``margin`` on all four sides (so a, b
    and the segment lie inside with that margin); that rectangle must already keep
    ``clearance`` from every obstacle and from the box edge, else ConfigError (the
    waypoints are too close to an obstacle). It is then grown outward round-robin over the
    four sides in steps of ``step`` metres; a side stops for good when one more step would
    bring the rectangle within ``clearance`` of an obstacle (exact polygon distance) or of
    the box edge; growth ends when no side can grow.
    """
    a = np.asarray(a, float)[:2]
    b = np.asarray(b, float)[:2]
    L = float(np.linalg.norm(b - a))
    u = (b - a) / L if L > 1e-12 else np.array([1.0, 0.0])
    obs = np.asarray(list(obstacles), dtype=object)
    # an STRtree picks the obstacles within the clearance (GEOS dwithin, exact); the exact
    # distance test below then runs on those only: the same answer, fast on map terrains
    tree = shapely.STRtree(obs) if obs.size else None

    def feasible(ext: np.ndarray) -> bool:
        v = _rect_vertices(a, u, ext)
        if not np.all(_in_box(v, box, clearance)):
            return False
        if obs.size == 0:
            return True
        rect = Polygon(v)
        near = tree.query(rect, predicate="dwithin", distance=clearance)
        if near.size == 0:
            return True
        return bool(np.min(shapely.distance(rect, obs[near])) >= clearance - GEOM_TOL)

    ext = np.array([L + margin, margin, margin, margin])
    cell0 = Cell.from_vertices(_rect_vertices(a, u, ext))
    validate_cell(cell0, obs, box, clearance, source, key,
                  f"{what} around segment ({a[0]:.3f}, {a[1]:.3f})-({b[0]:.3f}, {b[1]:.3f}) grown by the margin {margin:.4f} m "
                  "(the waypoints are too close to an obstacle or the box edge)")
    active = [True] * 4
    xmin, xmax, ymin, ymax = map(float, box)
    max_rounds = int(math.ceil(math.hypot(xmax - xmin, ymax - ymin) / step)) + 2
    for _ in range(max_rounds):
        if not any(active):
            break
        for side in range(4):
            if not active[side]:
                continue
            trial = ext.copy()
            trial[side] += step
            if feasible(trial):
                ext = trial
            else:
                active[side] = False
    cell = Cell.from_vertices(_rect_vertices(a, u, ext))
    validate_cell(cell, obs, box, clearance, source, key, what)
    return cell


def corridors(start_xy, waypoints, obstacles, box, clearance: float, margin: float, *,
              step: float = 0.01, free_space: Sequence = (), source: str = "<terrain>") -> list[Cell]:
    """One free-space cell per waypoint segment [p_{j−1}, p_j], p_0 = start (SPEC §2.1).

    ``obstacles`` are the *uninflated* obstacles ((n, 2) vertex arrays or polygons); cells
    keep ``clearance`` c (m) from them and from the box edge. ``margin`` (m) is
    m_s + corridor_margin_extra. Cell j is the corridor of segment j (see
    :func:`grow_rectangle`).

    When the terrain lists ``free_space`` polygons they are used instead: each is validated
    like a corridor and segment j gets the listed cell that contains the whole segment with
    the largest slack (at least ``margin``); ConfigError(source, 'free_space', ...) if none does.
    """
    obs = [to_polygon(o) for o in obstacles]
    pts = np.vstack([np.asarray(start_xy, float)[:2][None, :], np.asarray(waypoints, float).reshape(-1, 2)])
    if len(free_space):
        cells = []
        for k, poly in enumerate(free_space):
            try:
                c = Cell.from_vertices(np.asarray(poly.exterior.coords[:-1] if isinstance(poly, Polygon) else poly, float))
            except ValueError as exc:
                raise ConfigError(source, f"free_space[{k}]", str(exc)) from None
            validate_cell(c, obs, box, clearance, source, f"free_space[{k}]", "free-space cell")
            cells.append(c)
        out = []
        for j in range(len(pts) - 1):
            seg = pts[j:j + 2]
            slack = np.array([float(np.min(c.slack(seg))) for c in cells])
            k = int(np.argmax(slack))
            if slack[k] < margin - GEOM_TOL:
                raise ConfigError(source, "free_space",
                                  f"no free_space cell contains segment {j} ({seg[0][0]:.3f}, {seg[0][1]:.3f})-"
                                  f"({seg[1][0]:.3f}, {seg[1][1]:.3f}) with the margin {margin:.4f} m")
            out.append(cells[k])
        return out
    return [grow_rectangle(pts[j], pts[j + 1], obs, box, clearance, margin, step, source, "free_space",
                           f"corridor {j}") for j in range(len(pts) - 1)]


def cells_for_waypoint(cells: Sequence[Cell], i: int) -> list[Cell]:
    """Cells of segments i−1, i, i+1 for 0-based waypoint i (SPEC §2.1), at most 3.

    Waypoint i is the end of segment i (segment 0 starts at the start position).
    """
    n = len(cells)
    if not 0 <= i < n:
        raise IndexError(f"waypoint index {i} out of range for {n} segments")
    return list(cells[max(0, i - 1):min(n, i + 2)])


def G_numpy(p, cells: Sequence[Cell], beta: float) -> np.ndarray:
    """Smooth conservative free-space constraint of (4d) (SPEC §2.1), for points p (n, 2).

    G(p) = smin_β_k( smax_β_j( a_kjᵀp − b_kj ) ) + ln(n_c)/β (metres); G(p) <= 0 implies
    that p lies in one of the cells. Returns (n,) (or a float for p of shape (2,)).
    """
    p = np.asarray(p, float)
    single = p.ndim == 1
    P = np.atleast_2d(p)
    if not cells:
        raise ValueError("G needs at least one cell")
    smax = np.column_stack([logsumexp(beta * (P @ c.A.T - c.b[None, :]), axis=1) / beta for c in cells])
    G = -logsumexp(-beta * smax, axis=1) / beta + math.log(len(cells)) / beta
    return float(G[0]) if single else G
