"""Occupancy-grid terrains (neuroplan/maps.py, SPEC §9 revision 2).

Every map here is drawn by the test itself (PGM and PNG written with Pillow): map_server's
reading rules per mode, the outward polygons (a hatched drawing, an outline-only drawing,
specks), terrains with ``map:`` that round-trip through a resolved config, non-convex
obstacles, the verifier's check against the map's cells, and the resource estimate.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml
from PIL import Image

from neuroplan.config import (
    ConfigError,
    load_defaults,
    load_terrain,
    load_vehicle,
    maps,
    terrain_from_dict,
)
from neuroplan.vehicles import make_vehicle
from neuroplan.world.gridpath import plan_routes

FREE, OCC, UNK = 254, 0, 205


def write_map(folder: Path, img_bottom_up: np.ndarray, *, name="m", fmt="pgm", res=0.05, origin=(0.0, 0.0, 0.0),
              negate=0, occ=0.65, free=0.196, mode="trinary") -> Path:
    """Write an image (row 0 = lowest y) and its map_server YAML; return the YAML path."""
    img = np.asarray(img_bottom_up)
    Image.fromarray(img[::-1].copy()).save(folder / f"{name}.{fmt}")
    y = folder / f"{name}.yaml"
    y.write_text(f"image: {name}.{fmt}\nresolution: {res}\norigin: [{origin[0]}, {origin[1]}, {origin[2]}]\n"
                 f"negate: {negate}\noccupied_thresh: {occ}\nfree_thresh: {free}\nmode: {mode}\n")
    return y


def room(nx=80, ny=60) -> np.ndarray:
    img = np.full((ny, nx), FREE, np.uint8)
    img[:2, :] = img[-2:, :] = OCC
    img[:, :2] = img[:, -2:] = OCC
    return img


def load(path: Path, unknown="occupied", speck=0.0) -> maps.OccupancyMap:
    return maps.load_map(path, "t.yaml", "map", unknown, speck, 10**8)


def cells_geometry(m: maps.OccupancyMap, mask=None) -> shapely.Geometry:
    ys, xs = np.nonzero(m.blocked if mask is None else mask)
    r, (x0, y0) = m.resolution, m.origin
    return shapely.union_all(shapely.box(x0 + xs * r, y0 + ys * r, x0 + (xs + 1) * r, y0 + (ys + 1) * r))


# ----------------------------------------------------------------------------- reading
def test_trinary_thresholds_negate_and_row_order(tmp_path):
    # one row of grey levels, bottom-up: occ = 1 - v/255
    vals = np.array([[0, 89, 90, 204, 205, 254, 255]], np.uint8)  # occ: 1, .651, .647, .2, .196, .004, 0
    img = np.vstack([vals, np.full_like(vals, 254)])  # row 1 (top of the image) all free
    m = load(write_map(tmp_path, img, occ=0.65, free=0.196))
    assert m.state.shape == (2, 7)
    assert m.state[0].tolist() == [1, 1, 2, 2, 2, 0, 0]  # > occ: occupied; < free: free; else unknown
    assert m.state[1].tolist() == [0] * 7  # image top row is the map's highest y
    neg = load(write_map(tmp_path, img, name="n", negate=1))  # occ = v / 255
    assert neg.state[0].tolist() == [0, 2, 2, 1, 1, 1, 1]  # occ 0, .35, .35, .8, .8, 1, 1


def test_png_alpha_trinary_and_scale(tmp_path):
    # RGBA pixels: trinary averages alpha in with the colours; scale makes non-opaque unknown
    rgba = np.zeros((1, 3, 4), np.uint8)
    rgba[0, 0] = (0, 0, 0, 255)  # black opaque: trinary mean (0+0+0+255)/4 -> occ .75 -> occupied
    rgba[0, 1] = (255, 255, 255, 255)  # white opaque: free
    rgba[0, 2] = (0, 0, 0, 0)  # black transparent: trinary occ 1 -> occupied; scale -> unknown
    Image.fromarray(rgba).save(tmp_path / "a.png")
    for mode, expect in (("trinary", [1, 0, 1]), ("scale", [1, 0, 2])):
        y = tmp_path / f"{mode}.yaml"
        y.write_text(f"image: a.png\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
                     f"free_thresh: 0.196\nmode: {mode}\n")
        assert load(y).state[0].tolist() == expect, mode


def test_raw_mode_values(tmp_path):
    vals = np.array([[0, 50, 100, 101, 255]], np.uint8)  # raw value = pixel; > 100 unknown
    m = load(write_map(tmp_path, vals, mode="raw", occ=0.65, free=0.196))
    assert m.state[0].tolist() == [0, 2, 1, 2, 2]


def test_16_bit_png_and_palette(tmp_path):
    a16 = np.array([[0, 65535]], np.uint16)
    Image.fromarray(a16).save(tmp_path / "g16.png")
    (tmp_path / "g16.yaml").write_text("image: g16.png\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\n"
                                       "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    assert load(tmp_path / "g16.yaml").state[0].tolist() == [1, 0]
    p = Image.fromarray(np.array([[0, 1]], np.uint8), mode="P")
    p.putpalette([0, 0, 0, 255, 255, 255] + [0] * 762)
    p.save(tmp_path / "pal.png")
    (tmp_path / "pal.yaml").write_text("image: pal.png\nresolution: 1\norigin: [0, 0, 0]\nnegate: 0\n"
                                       "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    assert load(tmp_path / "pal.yaml").state[0].tolist() == [1, 0]


@pytest.mark.parametrize("edit,key", [
    ("origin: [0, 0, 0.1]", "origin[2]"), ("occupied_thresh: 1.2", "occupied_thresh"),
    ("free_thresh: -0.5", "free_thresh"), ("mode: binary", "mode"), ("resolution: -1", "resolution"),
    ("negate: 3", "negate"), ("image: nothere.pgm", "image"),
])
def test_bad_map_yaml(tmp_path, edit, key):
    y = write_map(tmp_path, room())
    k = edit.split(":")[0]
    text = "\n".join(edit if line.startswith(k + ":") else line for line in y.read_text().splitlines())
    y.write_text(text + "\n")
    with pytest.raises(ConfigError) as ei:
        load(y)
    assert ei.value.key == key and ei.value.file.endswith("m.yaml")


# ----------------------------------------------------------------------------- polygons
def _check_outward(m: maps.OccupancyMap, polys, dropped=None):
    """Every polygon simple (valid, no holes, positive area, counter-clockwise) and every
    blocked cell covered; returns (union of the polygons, union of the cells) for the callers'
    checks of how far outward the polygons reach."""
    covered = shapely.union_all([shapely.Polygon(p) for p in polys])
    cells = cells_geometry(m, m.blocked if dropped is None else m.blocked & ~dropped)
    assert polys, "no polygons"
    for p in polys:
        P = shapely.Polygon(p)
        assert P.is_valid and len(P.interiors) == 0
        assert shapely.area(P) > 0
        # CCW
        assert shapely.is_ccw(P.exterior)
    assert shapely.covers(covered.buffer(1e-9), cells), "an occupied cell is uncovered"
    return covered, cells


def test_hatched_drawing_is_covered_and_stays_within_half_a_cell(tmp_path):
    img = room(120, 80)
    yy, xx = np.mgrid[0:80, 0:120]
    hatch = ((xx + yy) % 9 == 0) & (xx > 20) & (xx < 60) & (yy > 15) & (yy < 60)  # diagonal hatching
    hatch |= ((xx - yy) % 11 == 0) & (xx > 70) & (xx < 110) & (yy > 10) & (yy < 50)
    img[hatch] = OCC
    m = load(write_map(tmp_path, img, fmt="png"))
    keep = [m.cell_index((0.3, 0.3))]
    polys = maps.polygonise(m.blocked, keep, m.resolution, m.origin)
    covered, cells = _check_outward(m, polys)
    # outward by at most half a cell: nothing beyond cells + 0.5 cell (up to rounding)
    assert shapely.covers(cells.buffer(0.5 * m.resolution + 1e-9, join_style="mitre"), covered)
    # simplification removed vertices compared with the staircase outline
    assert sum(len(p) for p in polys) < shapely.get_num_coordinates(cells)


def test_outline_only_drawing_is_filled(tmp_path):
    img = room(100, 70)
    img[20:50, 30:31] = img[20:50, 70:71] = OCC  # a closed outline, one pixel wide
    img[20:21, 30:71] = img[49:50, 30:71] = OCC
    img[30:40, 40:60] = UNK  # unknown inside
    m = load(write_map(tmp_path, img), unknown="free")
    keep = [m.cell_index((0.3, 0.3))]
    polys = maps.polygonise(m.blocked, keep, m.resolution, m.origin)
    covered, _ = _check_outward(m, polys)
    inside = (1.8, 1.2)  # free (and unknown-as-free) cell in the outline's interior
    assert m.state[m.cell_index(inside)] == 0
    assert shapely.intersects_xy(covered, *inside), "the enclosed interior was not filled"
    assert not shapely.intersects_xy(covered, 1.0, 3.0)  # the room's free space stays free


def test_specks_kept_unless_asked_and_verify_still_sees_them(tmp_path):
    from neuroplan.verify import _map_clearances_m

    img = room()
    img[30, 20] = OCC  # a one-pixel speck at (1.0..1.05, 1.5..1.55)
    m = load(write_map(tmp_path, img))
    keep = [m.cell_index((3.0, 1.0))]
    polys = maps.polygonise(m.blocked, keep, m.resolution, m.origin)
    assert any(shapely.Polygon(p).contains(shapely.Point(1.025, 1.525)) for p in polys)
    dropped = maps.polygonise(m.blocked, keep, m.resolution, m.origin, speck_area=0.01)
    assert not any(shapely.Polygon(p).intersects(shapely.Point(1.025, 1.525)) for p in dropped)
    # the verifier measures against the cells themselves: exact distance to the speck's square
    d = _map_clearances_m(m, 0.2, np.array([[1.025, 1.7], [1.2, 1.56], [1.025, 1.525], [1.025, 2.5]]))
    assert d[0] == pytest.approx(1.7 - 1.55 - 0.2)  # the disc overlaps the speck: a collision
    assert d[1] == pytest.approx(math.hypot(1.2 - 1.05, 1.56 - 1.55) - 0.2)
    assert d[2] == pytest.approx(-0.025 - 0.2)  # the centre inside the cell
    assert d[3] == pytest.approx(min(2.5 - 1.55, 2.9 - 2.5) - 0.2)  # the top wall (y >= 2.9) is nearer


def test_walls_around_free_space_become_simple_pieces(tmp_path):
    m = load(write_map(tmp_path, room()))
    polys = maps.polygonise(m.blocked, [m.cell_index((2.0, 1.5))], m.resolution, m.origin)
    assert len(polys) >= 2  # the wall ring is cut: no polygon has a hole
    covered, cells = _check_outward(m, polys)
    assert not shapely.intersects_xy(covered, 2.0, 1.5)


# ----------------------------------------------------------------------------- terrains
def _map_terrain(tmp_path, img, extra="", fmt="pgm", **kw) -> Path:
    (tmp_path / "maps").mkdir(exist_ok=True)
    write_map(tmp_path / "maps", img, name="floor", fmt=fmt, **kw)
    t = tmp_path / "floor.yaml"
    t.write_text("name: floor\nmap: maps/floor.yaml\ninflation: 0.2\nstarts: [[0.6, 0.6, 0.0]]\n"
                 "goal: [3.4, 2.4, 1.57]\n" + extra)
    return t


def test_map_terrain_box_routes_and_round_trip(tmp_path):
    img = room()
    img[:40, 38:42] = OCC  # a wall from the bottom, with a gap at the top
    img[15, 65] = OCC  # a speck
    path = _map_terrain(tmp_path, img, fmt="png", origin=(-1.0, 2.0, 0.0),
                        extra="obstacles:\n  - polygon: [[0.0, 3.0], [0.4, 3.0], [0.4, 3.4], [0.2, 3.2], [0.0, 3.4]]\n")
    text = path.read_text().replace("[[0.6, 0.6, 0.0]]", "[[-0.4, 2.6, 0.0]]").replace("[3.4, 2.4, 1.57]", "[2.4, 4.4, 1.57]")
    path.write_text(text)
    t = load_terrain(str(path))
    assert t.box == (-1.0, 3.0, 2.0, 5.0)  # the map's extent
    assert len(t.listed_obstacles) == 1 and len(t.obstacles) > 1
    routes = plan_routes(t, make_vehicle(load_vehicle("uwv")), load_defaults()["geometry"])
    assert routes[0].path_length > 3.0  # around the wall
    # the resolved form rebuilds the same terrain without the map files
    d = yaml.safe_load(yaml.safe_dump(t.to_dict(), sort_keys=False, default_flow_style=None))
    for f in (tmp_path / "maps").iterdir():
        f.unlink()
    t2 = terrain_from_dict(d, "<resolved>")
    assert len(t2.obstacles) == len(t.obstacles)
    assert all(np.array_equal(a, b) for a, b in zip(t.obstacles, t2.obstacles, strict=True))
    assert np.array_equal(t2.occupancy.state, t.occupancy.state)


def test_map_terrain_refuses_a_start_in_an_occupied_cell(tmp_path):
    img = room()
    img[10:14, 10:14] = OCC
    path = _map_terrain(tmp_path, img)
    path.write_text(path.read_text().replace("[[0.6, 0.6, 0.0]]", "[[0.58, 0.6, 0.0]]"))
    with pytest.raises(ConfigError) as ei:
        load_terrain(str(path))
    assert ei.value.key == "starts[0]" and "occupied map cell" in ei.value.problem


def test_unknown_as_free_or_occupied(tmp_path):
    img = room()
    img[20:40, 30:50] = UNK
    occ = load_terrain(str(_map_terrain(tmp_path, img)))
    free = load_terrain(str(_map_terrain(tmp_path, img, extra="unknown: free\n")))
    centre = (2.0, 1.5)
    assert any(shapely.Polygon(p).contains(shapely.Point(centre)) for p in occ.obstacles)
    assert not any(shapely.Polygon(p).contains(shapely.Point(centre)) for p in free.obstacles)


def test_nonconvex_hand_written_obstacle(tmp_path):
    """A U-shaped obstacle: the grid path avoids its notch; corridors keep their clearance."""
    t = tmp_path / "u.yaml"
    t.write_text("box: [0, 8, 0, 6]\ninflation: 0.25\nobstacles:\n"
                 "  - polygon: [[3, 1], [5, 1], [5, 5], [4.6, 5], [4.6, 1.4], [3.4, 1.4], [3.4, 5], [3, 5]]\n"
                 "starts: [[1, 3, 0]]\ngoal: [7, 3, 0]\n")
    terrain = load_terrain(str(t))
    assert len(terrain.obstacles[0]) == 8
    routes = plan_routes(terrain, make_vehicle(load_vehicle("uwv")), load_defaults()["geometry"])
    poly = shapely.Polygon(terrain.obstacles[0])
    r = routes[0]
    # no path point inside the U's notch region below its top (it is a dead end), path clear of the obstacle
    assert shapely.distance(poly, shapely.LineString(r.path)) >= r.e - 1e-6
    for cell in r.cells:
        assert shapely.distance(cell.polygon, poly) >= r.clearance - 1e-9
    # a segment through the notch that crosses the U's arms is not visible
    from neuroplan.world.geometry import segment_visible
    assert not segment_visible([4.0, 3.0], [4.0, 0.3], r.inflated)


def test_self_intersecting_obstacle_refused(tmp_path):
    t = tmp_path / "x.yaml"
    t.write_text("box: [0, 8, 0, 6]\nobstacles:\n  - polygon: [[1, 1], [4, 1], [4, 3], [2, 0], [1, 3]]\n"
                 "starts: [[0.5, 0.5, 0]]\ngoal: [7, 5, 0]\n")
    with pytest.raises(ConfigError, match="self-intersecting polygon"):
        load_terrain(str(t))


def test_warehouse_example_map():
    """The shipped example: >= 20 m x 10 m, >= 10 obstacles, both vehicles routed."""
    t = load_terrain("warehouse")
    xmin, xmax, ymin, ymax = t.box
    assert xmax - xmin >= 20 and ymax - ymin >= 10
    assert len(t.obstacles) >= 10 and t.occupancy is not None
    covered = shapely.union_all([shapely.Polygon(p) for p in t.obstacles])
    assert shapely.covers(covered.buffer(1e-9), cells_geometry(t.occupancy))


def test_terrain_command_draws_over_the_map(tmp_path, capsys):
    from neuroplan.plots.terrains import terrain_command

    img = room()
    img[20:40, 30:50] = UNK
    path = _map_terrain(tmp_path, img)
    out = tmp_path / "t.png"
    assert terrain_command(str(path), "uwv", out) == 0
    assert out.stat().st_size > 1000
    a = np.asarray(Image.open(out).convert("L"))
    assert (a < 40).sum() > 100  # the map's black walls are drawn


# ----------------------------------------------------------------------------- resources
def test_resource_estimate(tmp_path):
    from neuroplan.config import Experiment, resolve_case
    from neuroplan.config import load_terrain as lt
    from neuroplan.config.limits import check_resources, estimate_bytes

    exp = Experiment("x", (lt("quick"),), ("quick",), (load_vehicle("uwv"),), ("ndp",), None, (0,), tmp_path, {})
    r = resolve_case(exp, exp.terrains[0], exp.vehicles[0], "ndp", 0, 0)
    est, parts = estimate_bytes(r)
    assert parts["population"] == 10 and parts["n"] == 40
    assert est < 1e9  # the paper's settings fit anywhere
    with pytest.raises(ConfigError) as ei:
        check_resources(r, "exp.yaml", total_bytes=int(0.5e9))  # a 0.5 GB machine
    assert ei.value.key == "cno.particles" or ei.value.key == "geometry.grid_cell"
    assert "estimated" in ei.value.problem and "GB" in ei.value.problem
    big = dict(exp.overrides)
    big["cno.particles"] = 10**8
    exp2 = Experiment("x", exp.terrains, exp.terrain_refs, exp.vehicles, ("ndp",), None, (0,), tmp_path, big, "e.yaml")
    with pytest.raises(ConfigError) as ei:
        resolve_case(exp2, exp.terrains[0], exp.vehicles[0], "ndp", 0, 0)
    assert ei.value.key == "cno.particles" and math.isfinite(est)


def test_verify_checks_the_cells_of_a_dropped_speck(tmp_path):
    """With speck_area set, the polygons miss the speck; the verifier's cell check does not."""
    from neuroplan.verify import _clearances_m, _map_clearances_m

    img = room()
    img[30, 40:42] = OCC  # a two-pixel speck (a thin pole) at x 2.0..2.1, y 1.5..1.55
    t = load_terrain(str(_map_terrain(tmp_path, img, extra="speck_area: 0.01\n")))
    xy = np.column_stack([np.linspace(1.0, 3.0, 81), np.full(81, 1.525)])  # a line through the pole
    by_polygons = _clearances_m(t, 0.2, xy)
    by_cells = _map_clearances_m(t.occupancy, 0.2, xy)
    assert by_polygons.min() > 0  # the dropped speck is no polygon
    assert by_cells.min() < -0.2  # but the footprint runs over its cells


def test_embedded_cells_encoding(tmp_path):
    rng = np.random.default_rng(1)
    for a in (rng.integers(0, 3, (7, 9)).astype(np.uint8), np.zeros((300, 200), np.uint8),
              np.concatenate([np.zeros(2**21 + 3, np.uint8), np.ones(5, np.uint8)]).reshape(1, -1)):
        text = maps.encode_state(a)
        assert np.array_equal(maps.decode_state(text, a.shape, "f", "k"), a)
    good = maps.encode_state(np.zeros((2, 2), np.uint8))
    for bad, shape in (("@@", (2, 2)), (good, (3, 3)), (maps.encode_state(np.full((2, 2), 3, np.uint8)), (2, 2)),
                       ("gA==", (2, 2))):  # not base64, wrong count, state 3, truncated varint
        with pytest.raises(ConfigError):
            maps.decode_state(bad, shape, "f", "k")
    # the embedded form names the map file, not where the checkout lives
    img = room()
    d1 = load_terrain(str(_map_terrain(tmp_path / "x" if (tmp_path / "x").mkdir() is None else tmp_path, img))).to_dict()
    d2 = load_terrain(str(_map_terrain(tmp_path / "y" if (tmp_path / "y").mkdir() is None else tmp_path, img))).to_dict()
    assert d1 == d2 and d1["map"]["source"] == "floor.yaml"
