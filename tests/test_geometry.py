"""Tests of neuroplan.world.geometry: margins, inflation, visibility, cells, corridors, G (SPEC §2, §2.1)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import shapely
from hypothesis import example, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point

from neuroplan.config import ConfigError, load_defaults
from neuroplan.world.geometry import (
    Cell,
    G_numpy,
    cells_for_waypoint,
    corridors,
    inflate,
    inflation_radius,
    obstacle_union,
    segment_visible,
    smoothing_margin,
    vehicle_clearance,
    visible_from,
)

GEOM = load_defaults()["geometry"]


def square(x0, y0, s):
    return np.array([[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]], float)


def rect(xmin, xmax, ymin, ymax):
    return np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], float)


# ----------------------------------------------------------------------------- margins
def test_smoothing_margin_value():
    assert smoothing_margin(50.0) == pytest.approx((math.log(4) + math.log(3)) / 50.0)
    assert smoothing_margin(50.0) == pytest.approx(0.049698, abs=1e-6)
    with pytest.raises(ValueError):
        smoothing_margin(0.0)


@pytest.mark.parametrize("inflation, footprint, sway, expected", [
    (0.25, 0.2, 0.0, 0.2 + 0.049698 + 0.05),   # terrain a, UWV: vehicle term wins
    (0.25, 0.3, 0.02, 0.32 + 0.049698 + 0.05),  # terrain a, ASV
    (0.5, 0.3, 0.02, 0.5),                      # terrain c/d: terrain inflation wins
    (0.2, 0.2, 0.0, 0.299698),                  # terrain e, UWV
])
def test_inflation_radius_numbers(inflation, footprint, sway, expected):
    terrain = SimpleNamespace(inflation=inflation)
    spec = SimpleNamespace(footprint=footprint, sway_clearance=sway)
    veh = SimpleNamespace(clearance=footprint + sway)
    assert inflation_radius(terrain, spec, GEOM) == pytest.approx(expected, abs=1e-6)
    assert inflation_radius(terrain, veh, GEOM) == pytest.approx(expected, abs=1e-6)
    assert vehicle_clearance(spec) == pytest.approx(footprint + sway)


def test_inflate_contains_true_minkowski_sum():
    e = 0.3
    (poly,) = inflate([square(0, 0, 1)], e)
    # every point at distance exactly e from the square lies in (or on) the inflated polygon
    ang = np.linspace(0, 2 * np.pi, 721)
    for cx, cy in [(0, 0), (1, 0), (1, 1), (0, 1)]:
        pts = np.column_stack([cx + e * np.cos(ang), cy + e * np.sin(ang)])
        d = shapely.distance(shapely.points(pts), shapely.Polygon(square(0, 0, 1)))
        on = pts[np.abs(d - e) < 1e-9]
        assert np.all(shapely.intersects_xy(poly, on[:, 0], on[:, 1]))
    exact = 1 + 4 * e + math.pi * e * e
    assert exact <= poly.area <= exact * 1.002
    assert inflate([square(0, 0, 1)], 0.0)[0].area == pytest.approx(1.0)


# ----------------------------------------------------------------------------- visibility
def test_visibility_past_a_square():
    obs = [shapely.Polygon(square(2, 0, 1))]
    assert not segment_visible([0, 0.5], [5, 0.5], obs)          # straight through
    assert segment_visible([0, 1.0], [5, 1.0], obs)              # grazes the top edge: visible
    assert segment_visible([0, 1.1], [5, 1.1], obs)              # passes above
    assert not segment_visible([1.5, 0.0], [3.5, 1.5], obs)      # cuts the corner region
    assert segment_visible([1.0, 2.0], [4.0, 1.01], obs)          # passes just above the corner
    assert not segment_visible([2.5, 0.5], [2.5, 0.5], obs)      # a point inside
    assert segment_visible([0.5, 0.5], [0.5, 0.5], obs)          # a point outside
    vis = visible_from([0, 0.5], np.array([[1, 0.5], [5, 0.5], [0, 3]]), obs)
    assert vis.tolist() == [True, False, True]


def test_visibility_box_margin():
    box = (0, 10, 0, 8)
    assert segment_visible([1, 1], [9, 7], [], box=box, margin=0.5)
    assert not segment_visible([0.4, 1], [9, 7], [], box=box, margin=0.5)
    assert not segment_visible([1, 1], [9, 7.6], [], box=box, margin=0.5)
    assert segment_visible([1, 1], [9, 7.6], [], box=box, margin=0.0)


def test_visible_from_accepts_prepared_union():
    obs = [square(2, 0, 1), square(5, 5, 1)]
    u = obstacle_union(obs)
    pts = np.random.default_rng(0).uniform(0, 8, (200, 2))
    a = np.array([0.5, 0.5])
    assert np.array_equal(visible_from(a, pts, u), visible_from(a, pts, obs))
    assert np.array_equal(visible_from(a, pts, u), [segment_visible(a, p, obs) for p in pts])


coord = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)


@st.composite
def squares(draw, n_max=4):
    n = draw(st.integers(1, n_max))
    return [square(draw(coord), draw(coord), draw(st.floats(0.2, 2.0))) for _ in range(n)]


@settings(max_examples=150, deadline=None)
@given(a=point, b=point, obs=squares())
# two squares sharing an edge, the segment along it: inside their union, so not visible (found by
# hypothesis in CI against an older check that looked at each square on its own)
@example(a=(0.0, 1.0), b=(1.0, 1.0), obs=[square(0.0, 0.0, 1.0), square(0.0, 1.0, 1.0)])
def test_visibility_symmetric_and_exact(a, b, obs):
    inflated = [shapely.Polygon(o) for o in obs]
    v_ab = segment_visible(a, b, inflated)
    assert v_ab == segment_visible(b, a, inflated)
    # against an independent check: the segment meets no interior of the obstacles' union (the
    # obstacle region; touching obstacles share their common edge as interior)
    geom = LineString([a, b]) if a != b else Point(a)
    region = shapely.union_all(inflated)
    meets = geom.intersects(region) and not geom.touches(region)
    assert v_ab == (not meets)


@settings(max_examples=150, deadline=None)
@given(obs=squares(), q=st.tuples(st.floats(0.05, 0.95), st.floats(0.05, 0.95)),
       ang=st.floats(0, 2 * np.pi), t1=st.floats(0.0, 3.0), t2=st.floats(0.0, 3.0))
def test_segment_through_obstacle_interior_not_visible(obs, q, ang, t1, t2):
    o = obs[0]
    lo, hi = o.min(axis=0), o.max(axis=0)
    p = lo + np.array(q) * (hi - lo)  # strictly inside obstacle 0
    d = np.array([math.cos(ang), math.sin(ang)])
    assert not segment_visible(p - t1 * d, p + t2 * d, [shapely.Polygon(x) for x in obs])


@settings(max_examples=150, deadline=None)
@given(c=point, w=st.floats(0.2, 3), h=st.floats(0.2, 3), ang=st.floats(0, np.pi), obs=squares(6),
       s1=st.tuples(st.floats(-1, 1), st.floats(-1, 1)), s2=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_segment_inside_convex_free_cell_visible(c, w, h, ang, obs, s1, s2):
    u = np.array([math.cos(ang), math.sin(ang)])
    n = np.array([-u[1], u[0]])
    verts = np.array(c) + np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) @ np.vstack([u, n])
    cell = Cell.from_vertices(verts)
    free = [shapely.Polygon(o) for o in obs if not shapely.Polygon(o).intersects(cell.polygon)]
    a = np.array(c) + s1[0] * w * u + s1[1] * h * n
    b = np.array(c) + s2[0] * w * u + s2[1] * h * n
    assert cell.contains(a) and cell.contains(b)
    assert segment_visible(a, b, free)


# ----------------------------------------------------------------------------- cells
def test_cell_from_vertices_and_contains():
    cell = Cell.from_vertices(square(0, 0, 2)[::-1])  # clockwise input is made CCW
    assert np.allclose(np.linalg.norm(cell.A, axis=1), 1.0)
    area2 = np.sum(cell.vertices[:, 0] * np.roll(cell.vertices[:, 1], -1)
                   - np.roll(cell.vertices[:, 0], -1) * cell.vertices[:, 1])
    assert area2 > 0
    assert cell.contains([1, 1]) and cell.contains([1, 1], margin=1.0)
    assert not cell.contains([1, 1], margin=1.01)
    assert cell.contains([0, 0]) and not cell.contains([0, 0], margin=0.01)
    assert not cell.contains([2.1, 1])
    assert cell.contains(np.array([[1, 1], [3, 3], [0.5, 1.5]]), margin=0.5).tolist() == [True, False, True]
    # a parallelogram: unit normals and the right offsets
    par = Cell.from_vertices([[0, 0], [2, 0], [3, 1], [1, 1]])
    assert np.allclose(np.linalg.norm(par.A, axis=1), 1.0)
    assert par.contains([1.5, 0.5]) and not par.contains([0.2, 0.9])
    assert np.allclose(par.slack([1.5, 0.5]), 0.5)  # distances: 0.5 to top/bottom, 1/sqrt(2) to the slanted sides
    assert np.allclose(par.slack([1.8, 0.5]), 0.7 / math.sqrt(2))
    with pytest.raises(ValueError):
        Cell.from_vertices([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]])  # non-convex
    with pytest.raises(ValueError):
        Cell.from_vertices([[0, 0], [1, 1], [2, 2]])  # degenerate


def test_cells_for_waypoint():
    cells = [Cell.from_vertices(square(i, 0, 1)) for i in range(5)]
    assert cells_for_waypoint(cells, 0) == cells[0:2]
    assert cells_for_waypoint(cells, 2) == cells[1:4]
    assert cells_for_waypoint(cells, 4) == cells[3:5]
    assert cells_for_waypoint(cells[:1], 0) == cells[:1]
    with pytest.raises(IndexError):
        cells_for_waypoint(cells, 5)


def _random_cells(rng, n):
    out = []
    for _ in range(n):
        c = rng.uniform(-2, 2, 2)
        w, h = rng.uniform(0.3, 2, 2)
        ang = rng.uniform(0, np.pi)
        u = np.array([math.cos(ang), math.sin(ang)])
        nrm = np.array([-u[1], u[0]])
        skew = rng.uniform(-0.5, 0.5)  # parallelograms too
        out.append(Cell.from_vertices(c + np.array([[-w - skew * h, -h], [w - skew * h, -h], [w + skew * h, h],
                                                    [-w + skew * h, h]]) @ np.vstack([u, nrm])))
    return out


def test_G_conservative_on_random_points():
    rng = np.random.default_rng(1)
    beta = GEOM["beta"]
    m_s = smoothing_margin(beta)
    for _ in range(30):
        cells = _random_cells(rng, int(rng.integers(1, 4)))
        p = rng.uniform(-4, 4, (4000, 2))
        G = G_numpy(p, cells, beta)
        inside_any = np.any([c.contains(p) for c in cells], axis=0)
        assert np.all(inside_any[G <= 0]), "G <= 0 outside every cell"
        # and the margin m_s suffices: inside some cell with margin m_s -> G <= 0 (n_c <= 3, 4 facets)
        deep = np.any([c.contains(p, margin=m_s) for c in cells], axis=0)
        assert np.all(G[deep] <= 1e-12)
        # G >= min_k max_j (a_kj p - b_kj)
        hard = np.min([-c.slack(p) for c in cells], axis=0)
        assert np.all(G >= hard - 1e-12)
    assert isinstance(G_numpy(np.array([0.0, 0.0]), cells, beta), float)


# ----------------------------------------------------------------------------- corridors
def test_corridor_grows_to_the_box_in_free_space():
    box = (0, 10, 0, 8)
    c, m = 0.2, 0.07
    (cell,) = corridors([2, 4], [[8, 4]], [], box, c, m)
    lo, hi = cell.vertices.min(axis=0), cell.vertices.max(axis=0)
    assert np.all(lo >= np.array([c, c]) - 1e-9) and np.all(hi <= np.array([10 - c, 8 - c]) + 1e-9)
    assert np.all(lo <= np.array([c, c]) + 0.01 + 1e-9) and np.all(hi >= np.array([10 - c, 8 - c]) - 0.01 - 1e-9)


def test_corridor_keeps_clearance_and_contains_segment_with_margin():
    box = (0, 10, 0, 10)
    obs = [square(4, 1, 1), square(4, 6, 1), rect(7, 7.5, 0, 10)]
    c, m = 0.3, 0.0697
    start, wps = np.array([1.0, 4.0]), np.array([[4.5, 4.0], [6.0, 5.0]])
    cells = corridors(start, wps, obs, box, c, m)
    assert len(cells) == 2
    for cell in cells:
        d = shapely.distance(cell.polygon, [shapely.Polygon(o) for o in obs])
        assert np.all(d >= c - 1e-9)
        assert np.all(cell.vertices >= c - 1e-9) and np.all(cell.vertices <= 10 - c + 1e-9)
        assert cell.polygon.area > 0.1
    pts = np.vstack([start, wps])
    for j, cell in enumerate(cells):
        seg = pts[j] + np.linspace(0, 1, 50)[:, None] * (pts[j + 1] - pts[j])
        assert np.all(cell.contains(seg, margin=m))
    # corridor 0 grew: it reaches up to (nearly) the clearance of the squares above and below
    d0 = shapely.distance(cells[0].polygon, [shapely.Polygon(o) for o in obs[:2]])
    assert np.all(d0 < c + 0.02)


def test_corridor_refused_when_waypoints_too_close():
    obs = [square(4, 4, 1)]
    with pytest.raises(ConfigError) as ei:
        corridors([1, 3.8], [[8, 3.8]], obs, (0, 10, 0, 10), 0.3, 0.07, source="t.yaml")
    assert ei.value.key == "free_space" and ei.value.file == "t.yaml"


def test_free_space_cells_used_and_validated():
    box = (0, 10, 0, 10)
    obs = [square(4, 6, 1)]
    big = rect(0.5, 9.5, 0.5, 5.5)
    cells = corridors([1, 1], [[5, 3], [9, 5]], obs, box, 0.3, 0.07, free_space=[big])
    assert len(cells) == 2 and all(np.allclose(c.vertices, Cell.from_vertices(big).vertices) for c in cells)
    with pytest.raises(ConfigError) as ei:  # overlaps the obstacle
        corridors([1, 1], [[5, 3]], obs, box, 0.3, 0.07, free_space=[rect(0.5, 9.5, 0.5, 6.5)])
    assert ei.value.key == "free_space[0]"
    with pytest.raises(ConfigError) as ei:  # segment leaves every cell
        corridors([1, 1], [[5, 3], [9, 8]], obs, box, 0.3, 0.07, free_space=[big])
    assert ei.value.key == "free_space"
