"""Tests of neuroplan.world.gridpath on the five terrains and on bad inputs (SPEC §2, §2.1, §9)."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
import shapely
import yaml

from neuroplan.config import ConfigError, load_defaults, load_terrain, load_vehicle
from neuroplan.world.geometry import G_numpy, cells_for_waypoint, segment_visible, visible_from
from neuroplan.world.gridpath import (
    SNAP_CELLS,
    plan_route,
    plan_routes,
    select_waypoints,
    waypoint_radii,
)

GEOM = load_defaults()["geometry"]
GEOM = dict(GEOM, prune_waypoints=False)  # the visibility walk itself; pruning: tests/test_accept.py
TERRAINS = "abcde"
VEHICLES = ("uwv", "asv")
CASES = [(t, v, s) for t in TERRAINS for v in VEHICLES for s in (0, 1)]


@pytest.fixture(scope="module")
def routes():
    """Every route of terrains a–e x {uwv, asv} x both starts, computed once.

    Geometry only needs the vehicle's clearance (footprint + sway), which the VehicleSpec
    provides, so these tests do not depend on the dynamics models.
    """
    out = {}
    for t in TERRAINS:
        terrain = load_terrain(t)
        for v in VEHICLES:
            for r in plan_routes(terrain, load_vehicle(v), GEOM):
                out[(t, v, r.start_index)] = r
    return out


@pytest.mark.parametrize("case", CASES, ids=[f"{t}-{v}-s{s}" for t, v, s in CASES])
def test_route_path_and_waypoints(routes, case):
    r = routes[case]
    cell = GEOM["grid_cell"]
    path = r.path
    assert np.allclose(path[0], r.start[:2]) and np.allclose(path[-1], r.goal[:2])
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert np.all(steps > 0)
    assert np.all(steps[1:-1] <= cell * math.sqrt(2) + 1e-9)  # connected 8-neighbour moves
    assert steps[0] <= SNAP_CELLS * cell + 1e-9 and steps[-1] <= SNAP_CELLS * cell + 1e-9
    assert r.path_length == pytest.approx(steps.sum())
    assert r.path_phi[0] == pytest.approx(r.path_length)  # φ(start) = length of the shortest path
    assert np.all(np.diff(r.path_phi) < 0)
    # every path point outside the inflated obstacles, and each step a visible segment
    assert not np.any(shapely.contains_xy(r.union, path[:, 0], path[:, 1]))
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert segment_visible(a, b, r.union)
    # waypoints (SPEC §2 step 5)
    w = r.waypoints
    assert np.allclose(w[-1], r.goal[:2])
    assert np.all(np.diff(r.waypoint_phi) < 0)
    phis = np.array([r.phi(p) for p in w])
    assert np.allclose(phis, r.waypoint_phi) and phis[-1] == 0.0
    assert r.phi(r.start[:2]) == pytest.approx(r.path_phi[0])
    chain = np.vstack([r.start[None, :2], w])
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        assert segment_visible(a, b, r.inflated, box=r.terrain.box, margin=r.e)
    # each chosen waypoint but the goal is where visibility ends: the next path point is hidden
    idx = [int(np.flatnonzero(np.all(path == p, axis=1))[0]) for p in w]
    anchors = [0] + idx[:-1]  # the point A from which waypoint k was chosen
    for a, i in zip(anchors[:-1], idx[:-1], strict=True):
        assert not segment_visible(path[a], path[i + 1], r.union)
    # radii: positive, at most the maximum, disjoint discs
    assert np.all(r.radii > 0) and np.all(r.radii <= GEOM["waypoint_radius_max"] + 1e-12)
    if len(w) > 1:
        d = np.linalg.norm(w[:, None] - w[None], axis=2) + np.eye(len(w)) * 1e9
        assert np.all(r.radii[:, None] + r.radii[None, :] < d)


@pytest.mark.parametrize("case", CASES, ids=[f"{t}-{v}-s{s}" for t, v, s in CASES])
def test_route_corridors(routes, case):
    r = routes[case]
    terrain = r.terrain
    xmin, xmax, ymin, ymax = terrain.box
    obstacles = [shapely.Polygon(o) for o in terrain.obstacles]
    assert len(r.cells) == len(r.waypoints)
    c = r.clearance
    for cell in r.cells:
        assert cell.polygon.area > 0
        assert np.all(shapely.distance(cell.polygon, obstacles) >= c - 1e-9)
        v = cell.vertices
        assert np.all(v[:, 0] >= xmin + c - 1e-9) and np.all(v[:, 0] <= xmax - c + 1e-9)
        assert np.all(v[:, 1] >= ymin + c - 1e-9) and np.all(v[:, 1] <= ymax - c + 1e-9)
    m_s = r.smoothing_margin
    assert r.cells[0].contains(r.start[:2], margin=m_s)
    for i, w in enumerate(r.waypoints):
        assert r.cells[i].contains(w, margin=m_s)
        if i + 1 < len(r.cells):
            assert r.cells[i + 1].contains(w, margin=m_s)
    # the conservative G of (4d) is <= 0 along every segment with the cells in use for its waypoint
    chain = np.vstack([r.start[None, :2], r.waypoints])
    for i in range(len(r.waypoints)):
        seg = chain[i] + np.linspace(0, 1, 41)[:, None] * (chain[i + 1] - chain[i])
        assert np.all(G_numpy(seg, cells_for_waypoint(r.cells, i), r.beta) <= 1e-12)


def test_free_cells_and_phi(routes):
    r = routes[("a", "uwv", 0)]
    g = r.grid
    centres = g.centres(g.free_index)
    assert not np.any(shapely.intersects_xy(r.union, centres[:, 0], centres[:, 1]))
    xmin, xmax, ymin, ymax = r.terrain.box
    assert np.all(centres[:, 0] >= xmin + r.e) and np.all(centres[:, 1] <= ymax - r.e)
    assert g.free.sum() == len(g.free_index)
    # φ is finite on the free space of terrain a (one connected component) and at least the
    # straight-line distance to the goal
    d = g.dist[g.free_index]
    assert np.all(np.isfinite(d))
    assert np.all(d >= np.linalg.norm(centres - r.goal[:2], axis=1) - 1e-9)
    assert r.phi(r.goal[:2]) == 0.0


def test_e_for_vehicles(routes):
    assert routes[("a", "uwv", 0)].e == pytest.approx(0.2 + math.log(12) / 50 + 0.05)
    assert routes[("a", "asv", 0)].e == pytest.approx(0.32 + math.log(12) / 50 + 0.05)
    assert routes[("c", "uwv", 0)].e == pytest.approx(0.5)


def test_plan_route_matches_plan_routes(routes):
    r = plan_route(load_terrain("b"), load_vehicle("uwv"), GEOM, 1)
    assert np.array_equal(r.waypoints, routes[("b", "uwv", 1)].waypoints)


def test_select_waypoints_simple():
    # an L-shaped path around a square: one corner waypoint, then the goal
    obs = shapely.Polygon([[1, 1], [3, 1], [3, 3], [1, 3]])
    path = np.array([[0.5, 2.0], [0.5, 3.5], [2.0, 3.5], [4.0, 3.5], [4.0, 2.0]])
    w = select_waypoints(path, obs)
    assert np.allclose(w, [[0.5, 3.5], [4.0, 3.5], [4.0, 2.0]]) or np.allclose(w, [[2.0, 3.5], [4.0, 2.0]])
    assert np.all(visible_from(w[0], w[1:2], obs))
    assert np.allclose(select_waypoints(np.array([[0, 0], [1, 0], [2, 0]]), shapely.GeometryCollection()), [[2, 0]])


def test_waypoint_radii():
    w = np.array([[0, 0], [0.4, 0], [5, 0]])
    assert np.allclose(waypoint_radii(w, 0.3, 0.45), [0.18, 0.18, 0.3])
    assert np.allclose(waypoint_radii(w[:1], 0.3, 0.45), [0.3])


# ----------------------------------------------------------------------------- bad inputs
def _write(tmp_path, name, d):
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d))
    return load_terrain(str(p))


BASE = {"name": "t", "box": [0, 10, 0, 8], "inflation": 0.25,
        "obstacles": [{"rect": [3.0, 3.3, 0.0, 5.5]}], "starts": [[1, 1, 0]], "goal": [9, 1.5, 0]}


def test_start_in_inflated_obstacle(tmp_path):
    t = _write(tmp_path, "s", {**BASE, "starts": [[1, 1, 0], [3.5, 2, 0]]})
    plan_route(t, load_vehicle("uwv"), GEOM, 0)  # start 0 is fine
    with pytest.raises(ConfigError) as ei:
        plan_route(t, load_vehicle("uwv"), GEOM, 1)
    assert ei.value.key == "starts[1]" and "inflated obstacle" in ei.value.problem
    assert ei.value.file == str(tmp_path / "s.yaml")


def test_start_too_close_to_box_edge(tmp_path):
    t = _write(tmp_path, "s", {**BASE, "starts": [[0.2, 4, 0]]})
    with pytest.raises(ConfigError) as ei:
        plan_route(t, load_vehicle("uwv"), GEOM, 0)
    assert ei.value.key == "starts[0]" and "box edge" in ei.value.problem


def test_goal_in_inflated_obstacle(tmp_path):
    t = _write(tmp_path, "g", {**BASE, "goal": [3.4, 3, 0]})
    with pytest.raises(ConfigError) as ei:
        plan_route(t, load_vehicle("asv"), GEOM, 0)
    assert ei.value.key == "goal" and "inflated obstacle" in ei.value.problem


def test_goal_enclosed_by_walls_is_unreachable(tmp_path):
    walls = {**BASE, "box": [0, 10, 0, 10], "goal": [8, 8, 0],
             "obstacles": [{"rect": [6, 10, 6, 6.3]}, {"rect": [6, 6.3, 6, 10]}]}
    t = _write(tmp_path, "walls", walls)
    with pytest.raises(ConfigError) as ei:
        plan_route(t, load_vehicle("uwv"), GEOM, 0)
    assert ei.value.key == "goal" and "no path from start 0" in ei.value.problem


def test_huge_box_refused_before_allocating(tmp_path):
    """Refused before the grid is allocated: the bytes allocated on the way (tracemalloc sees
    numpy's buffers too) are counted, not the seconds, which a loaded machine stretches. The
    grid the box asks for (4 x 10^10 cells of 0.05 m by default, 10^4 x max_grid_cells) would
    be gigabytes at a byte a cell; refusing it allocates well under 10 MB."""
    t = _write(tmp_path, "huge", {**BASE, "box": [0, 10000, 0, 10000]})
    V = load_vehicle("uwv")
    cells = (10000 / float(GEOM["grid_cell"])) ** 2
    assert cells > 100 * int(GEOM["max_grid_cells"])  # a grid of a byte per cell: > 100 x the cap
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError) as ei:
            plan_route(t, V, GEOM, 0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert ei.value.key == "box" and "max_grid_cells" in ei.value.problem
    assert peak < 10e6, f"{peak / 1e6:.1f} MB allocated before the refusal"


def test_start_index_out_of_range():
    with pytest.raises(ConfigError) as ei:
        plan_route(load_terrain("a"), load_vehicle("uwv"), GEOM, 5)
    assert ei.value.key == "starts"


# ----------------------------------------------------------------------------- command
def test_terrain_command_validates_out(tmp_path):
    from neuroplan.plots.terrains import terrain_command

    with pytest.raises(ConfigError) as ei:
        terrain_command("a", "uwv", tmp_path / "a.jpg")
    assert ei.value.key == "--out"
    with pytest.raises(ConfigError) as ei:
        terrain_command("a", "uwv", tmp_path / "missing" / "a.png")
    assert ei.value.key == "--out"
    assert not list(tmp_path.iterdir())


def test_terrain_command_writes_png_and_table(tmp_path, capsys):
    from neuroplan.plots.terrains import terrain_command

    out = tmp_path / "a.png"
    assert terrain_command("a", "uwv", out) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]  # no temporary file left
    text = capsys.readouterr().out
    assert "start 0" in text and "start 1" in text and "path length" in text
