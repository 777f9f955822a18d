"""Generated worlds (issue 18): ``neuroplan worlds``, the worlds sweep config and
``neuroplan worlds-summary``.

* determinism: the same seed gives byte-identical YAMLs and worlds.csv, world i is the same
  whatever N, through the command line too;
* every generated world (both families, a forced family each) loads as a terrain file and
  routes for both vehicles with the planner's geometry (what ``neuroplan run`` checks);
* the difficulty score on hand-made terrains (an open box, a gap of known width) and on the
  generated ones (bottleneck >= 2 e_max, tortuosity >= 1);
* worlds.csv columns, the committed terrains/worlds and configs/worlds*.yaml;
* bad options: one line on stderr, exit 2, nothing written;
* the failure reasons on synthetic runs, and the summary of a small real sweep (2 small
  worlds, UWV, DSP / IPOPT / NDP with a short Tp; one case crashed by the driver's test hook,
  one run folder removed so that it is missing).
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import shapely
import yaml

from neuroplan.config import (
    ConfigError,
    load_defaults,
    load_terrain,
    load_vehicle,
    terrain_from_dict,
)
from neuroplan.world.geometry import inflation_radius
from neuroplan.world.gridpath import plan_routes
from neuroplan.world.worlds import (
    CSV_COLUMNS,
    NAME_RE,
    VEHICLE_COLUMNS,
    WORLDS_CSV,
    WorldOptions,
    bottleneck_m,
    family_of,
    generate_world,
    generate_worlds,
    parse_range,
    terrain_difficulty,
    worldgen_defaults,
    worlds_csv_text,
)

ROOT = Path(__file__).resolve().parents[1]
GEOM = load_defaults()["geometry"]
VEHICLES = [load_vehicle("uwv"), load_vehicle("asv")]


def _cli(*args, cwd, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout, env={**os.environ, **(env or {})})


def _tree(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.is_dir(), p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))}


def _one_clean_line(proc, fragment: str) -> None:
    assert proc.returncode == 2, f"exit {proc.returncode}\nstdout: {proc.stdout}\nstderr: {proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("neuroplan: ") and fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def cfg() -> dict:
    return worldgen_defaults()


@pytest.fixture(scope="module")
def mixed(cfg):
    """Worlds 0..5 of seed 7 (clutter and rooms alternate)."""
    return generate_worlds(6, 7, WorldOptions("mixed"), cfg)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """`neuroplan worlds --n 4 --seed 3` into a folder."""
    out = tmp_path_factory.mktemp("w") / "worlds"
    proc = _cli("worlds", "--n", 4, "--seed", 3, "--out", out, cwd=out.parent)
    assert proc.returncode == 0, proc.stderr
    return out


# ----------------------------------------------------------------------------- determinism
def test_same_seed_same_bytes_and_world_i_whatever_n(cfg, mixed):
    again = generate_worlds(6, 7, WorldOptions("mixed"), cfg)
    assert [w.text for w in again] == [w.text for w in mixed]
    assert worlds_csv_text(again) == worlds_csv_text(mixed)
    fewer = generate_worlds(3, 7, WorldOptions("mixed"), cfg)
    assert [w.text for w in fewer] == [w.text for w in mixed[:3]]
    # world 4 alone, from its own stream
    alone = generate_world(7, 4, WorldOptions("mixed"), cfg, VEHICLES, GEOM)
    assert alone.text == mixed[4].text and alone.row == mixed[4].row
    other = generate_worlds(2, 8, WorldOptions("mixed"), cfg)
    assert other[0].text != mixed[0].text


def test_command_line_is_deterministic(written, tmp_path):
    out = tmp_path / "more"
    proc = _cli("worlds", "--n", 5, "--seed", 3, "--out", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for p in sorted(written.glob("*.yaml")):
        assert p.read_bytes() == (out / p.name).read_bytes(), p.name
    a = (written / WORLDS_CSV).read_text().splitlines()
    b = (out / WORLDS_CSV).read_text().splitlines()
    assert b[:len(a)] == a and len(b) == len(a) + 1
    # --force rewrites the same bytes and removes the worlds a smaller N no longer has
    proc = _cli("worlds", "--n", 4, "--seed", 3, "--out", out, "--force", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in written.iterdir())
    assert all(p.read_bytes() == (written / p.name).read_bytes() for p in out.iterdir())


# ----------------------------------------------------------------------------- connectivity, loading
#: shapely's buffer (8 segments a quarter circle) inscribes the inflated obstacles: a point
#: outside one is at least e cos(pi / 16) > 0.98 e from the obstacle
INSCRIBED = 0.98


def _keeps_clear(points: np.ndarray, obstacles, e: float) -> float:
    """The smallest distance of the polyline ``points`` from the (uninflated) obstacles, by
    shapely on the file's polygons (not the grid's occupancy), over e."""
    if not obstacles:
        return math.inf
    union = shapely.union_all([shapely.Polygon(o) for o in obstacles])
    return float(shapely.distance(union, shapely.LineString(points))) / e


def _check_world_file(path: Path, row: dict) -> None:
    terrain = load_terrain(str(path))  # the project's own terrain loading, from the file
    assert terrain.name == row["name"] and terrain.inflation == 0.0 and len(terrain.starts) == 1
    e_max = max(inflation_radius(terrain, v, GEOM) for v in VEHICLES)
    assert float(row["inflation_m"]) == pytest.approx(e_max, abs=1e-6)
    doc = yaml.safe_load(path.read_text())  # start and goal as written, read without the project's loader
    start, goal = np.asarray(doc["starts"][0][:2], float), np.asarray(doc["goal"][:2], float)
    for v in VEHICLES:
        # the route `neuroplan run` plans from the file: grid path, waypoints, corridor cells
        route = plan_routes(terrain, v, GEOM)[0]
        e = float(route.e)
        assert route.n_waypoints >= 1 and len(route.cells) == route.n_waypoints
        assert int(row[f"n_waypoints_{v.name}"]) == route.n_waypoints
        # worlds.csv's path length, checked against geometry computed here rather than against
        # the same plan_routes call again: it is the length of a path from the written start to
        # the written goal that keeps the vehicle's inflation from every obstacle (shapely on
        # the file's polygons), so no shorter than the straight line between them
        length = float(row[f"path_length_m_{v.name}"])
        path = np.asarray(route.path, float)
        assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
        assert length == pytest.approx(float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()), abs=1e-5)
        assert length >= float(np.linalg.norm(goal - start)) - 1e-9
        assert _keeps_clear(path, terrain.obstacles, e) >= INSCRIBED, v.name
        # the waypoint chain from the start ends at the goal and each leg sees the next waypoint:
        # past the inflated obstacles (the visibility walk), or, where a bunched waypoint was
        # skipped, keeping the clearance its corridor needs (c + m_s + corridor_margin_extra)
        chain = np.vstack([start, route.waypoints])
        assert np.allclose(chain[-1], goal)
        need = min(INSCRIBED * e, route.clearance + route.corridor_margin) / e
        legs = [_keeps_clear(chain[j:j + 2], terrain.obstacles, e) for j in range(len(chain) - 1)]
        assert min(legs) >= need - 1e-9, (v.name, legs, need)
    box = terrain.box
    for p in (terrain.starts[0][:2], terrain.goal[:2]):
        assert min(p[0] - box[0], box[1] - p[0], p[1] - box[2], box[3] - p[1]) >= 1.0 - 1e-9


def test_every_generated_world_loads_and_routes_for_both_vehicles(written):
    rows = list(csv.DictReader((written / WORLDS_CSV).open()))
    assert [r["file"] for r in rows] == sorted(p.name for p in written.glob("*.yaml"))
    for r in rows:
        _check_world_file(written / r["file"], r)


@pytest.mark.parametrize("family", ["clutter", "rooms"])
def test_each_family_routes(tmp_path, cfg, family):
    worlds = generate_worlds(3, 11, WorldOptions(family), cfg)
    assert {w.family for w in worlds} == {family} and all(family_of(w.name) == family for w in worlds)
    for w in worlds:
        (tmp_path / w.file).write_text(w.text)
        _check_world_file(tmp_path / w.file, {k: str(v) for k, v in w.row.items()})


def test_worlds_pass_experiment_validation(tmp_path, mixed):
    """An experiment over the worlds validates as `neuroplan run` does (routes of every case)."""
    from neuroplan.config import experiment_from_dict
    from neuroplan.experiments.driver import expand_cases

    for w in mixed:
        (tmp_path / w.file).write_text(w.text)
    exp = experiment_from_dict({"experiment": "wv", "terrains": [w.file for w in mixed], "vehicles": ["uwv", "asv"],
                                "planners": ["ndp", "ipopt", "dsp"], "starts": [0]}, tmp_path / "exp.yaml")
    assert len(expand_cases(exp)) == len(mixed) * 2 * 3


def test_sizes_and_options(cfg):
    w = generate_world(5, 0, WorldOptions("rooms", width=(6.0, 6.0), height=(5.0, 5.0), fill=(0.1, 0.1)), cfg,
                       VEHICLES, GEOM)
    assert (w.row["width_m"], w.row["height_m"], w.row["fill"], w.family) == (6.0, 5.0, 0.1, "rooms")
    t = terrain_from_dict(yaml.safe_load(w.text), "w")
    assert t.box == (0.0, 6.0, 0.0, 5.0)
    # the options change nothing but the size and fill: the same stream draws the layout
    a = generate_world(5, 2, WorldOptions("clutter", fill=(0.2, 0.2)), cfg, VEHICLES, GEOM)
    b = generate_world(5, 2, WorldOptions("clutter", fill=(0.2, 0.2)), cfg, VEHICLES, GEOM)
    assert a.text == b.text and a.row["fill"] == 0.2


# ----------------------------------------------------------------------------- difficulty
def _terrain(obstacles, start=(1.0, 3.0), goal=(9.0, 3.0), box=(0, 10, 0, 6)):
    return terrain_from_dict({"name": "t", "box": list(box), "obstacles": obstacles,
                              "starts": [[*start, 0.0]], "goal": [*goal, 0.0]}, "t.yaml")


def test_difficulty_of_an_open_box_and_a_gap():
    asv = VEHICLES[1]
    e = inflation_radius(_terrain([]), asv, GEOM)
    open_ = terrain_difficulty(_terrain([]), asv, GEOM)
    assert open_["tortuosity"] == pytest.approx(1.0, abs=0.01)
    assert open_["bottleneck_m"] == pytest.approx(2.0, abs=0.06)  # the start and goal are 1 m from the box edge
    diffs = {}
    for gap in (1.0, 2.0):
        lo, hi = 3.0 - gap / 2, 3.0 + gap / 2
        t = _terrain([{"rect": [4.9, 5.1, 0.0, lo]}, {"rect": [4.9, 5.1, hi, 6.0]}])
        d = terrain_difficulty(t, asv, GEOM)
        assert d["bottleneck_m"] == pytest.approx(min(gap, 2.0), abs=0.08)
        assert d["constriction"] == pytest.approx(2 * e / d["bottleneck_m"])
        assert d["difficulty"] == pytest.approx(d["tortuosity"] * d["constriction"])
        diffs[gap] = d["difficulty"]
    assert diffs[1.0] > diffs[2.0] > 0
    # a wall with the gap at one end: the path detours, tortuosity grows
    t = _terrain([{"rect": [4.9, 5.1, 1.2, 6.0]}], start=(1.0, 5.0), goal=(9.0, 5.0))
    d = terrain_difficulty(t, asv, GEOM)
    assert d["tortuosity"] > 1.3
    assert bottleneck_m(_terrain([{"rect": [4.9, 5.1, 0.0, 6.0]}]), 0.05) == 0.0  # not joined at all


def test_difficulty_columns_of_generated_worlds(mixed):
    for w in mixed:
        r = w.row
        assert r["tortuosity"] >= 1.0 - 1e-9
        assert r["bottleneck_m"] >= 2 * r["inflation_m"] - 1e-9  # the grid path itself keeps e_max
        assert 0 < r["constriction"] <= 1.0 + 1e-9
        assert r["difficulty"] == pytest.approx(r["tortuosity"] * r["constriction"], rel=1e-5)
        assert r["difficulty"] == pytest.approx(max(r[f"difficulty_{v.name}"] for v in VEHICLES), rel=1e-5)
        assert 0 <= r["obstacle_fraction"] < 0.6 and r["n_obstacles"] >= 1 and r["attempts"] >= 1


# ----------------------------------------------------------------------------- CSV, committed data
def test_worlds_csv_columns(written):
    df = pd.read_csv(written / WORLDS_CSV)
    expected = list(CSV_COLUMNS) + [f"{c}_{v.name}" for v in VEHICLES for c in VEHICLE_COLUMNS]
    assert list(df.columns) == expected
    assert list(df["index"]) == [0, 1, 2, 3] and (df["seed"] == 3).all()
    assert list(df["family"]) == ["clutter", "rooms", "clutter", "rooms"]
    assert all(NAME_RE.match(n) for n in df["name"]) and list(df["file"]) == [f"{n}.yaml" for n in df["name"]]
    assert df[["width_m", "height_m"]].stack().between(6.0, 10.0).all()


def test_committed_worlds_and_sweep_config(cfg):
    from neuroplan.experiments.sweep import read_sweep

    folder = ROOT / "terrains" / "worlds"
    df = pd.read_csv(folder / WORLDS_CSV)
    assert len(df) == 100 and (df["seed"] == 1).all() and list(df["index"]) == list(range(100))
    assert sorted(p.name for p in folder.glob("*.yaml")) == list(df["file"])
    # what `make worlds` writes: the first worlds again, byte for byte
    for w in generate_worlds(2, 1, WorldOptions(cfg["family"]), cfg):
        assert (folder / w.file).read_text() == w.text, w.file
    exp = yaml.safe_load((ROOT / "configs" / "worlds.yaml").read_text())
    assert exp["terrains"] == [f"../terrains/worlds/{f}" for f in df["file"]]
    assert exp["vehicles"] == ["uwv", "asv"] and set(exp["planners"]) == {"ndp", "ipopt", "dsp"}
    s = read_sweep(ROOT / "configs" / "worlds-sweep.yaml")
    assert s.name == "worlds-sweep" and [p["planners"] for p in s.points] == ["ndp", "ipopt", "fatrop", "dsp"]
    assert len(s.base.terrains) == 100 and [v.name for v in s.base.vehicles] == ["uwv", "asv"]
    assert s.base.output.resolve() == (ROOT / "results").resolve()


def test_make_targets_stay_out_of_test_and_ci():
    text = (ROOT / "Makefile").read_text()
    assert "\nworlds:" in text and "\nworlds-sweep:" in text
    for target in ("test", "reproduce-ci"):
        body = text.split(f"\n{target}:", 1)[1].split("\n\n", 1)[0]
        assert "worlds" not in body, target


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("args, fragment", [
    (["--n", "0"], "--n: expected an integer from 1 to 10000, got '0'"),
    (["--n", "ten"], "--n: expected an integer"),
    (["--seed", "-1"], "--seed: expected an integer"),
    (["--width", "9:7"], "--width: expected numbers from 2 to 100 with LOW <= HIGH"),
    (["--fill", "nan"], "--fill: expected a number or LOW:HIGH"),
    (["--fill", "2"], "--fill: expected numbers from 0 to 0.9"),
    (["--family", "caves"], "--family: expected one of clutter, rooms, mixed"),
    (["--family", "clutter", "--fill", "0.9", "--n", "2"], "--fill: world 0 (clutter"),
])
def test_bad_options(tmp_path, args, fragment):
    before = _tree(tmp_path)
    proc = _cli("worlds", *args, "--out", "w", cwd=tmp_path)
    _one_clean_line(proc, fragment)
    assert _tree(tmp_path) == before


def test_bad_out(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("x")
    before = _tree(tmp_path)
    _one_clean_line(_cli("worlds", "--n", 1, "--out", "file", cwd=tmp_path), "file: --out: exists and is not a folder")
    _one_clean_line(_cli("worlds", "--n", 1, "--out", "file/w", cwd=tmp_path), "is not a folder")
    _one_clean_line(_cli("worlds", "--n", 1, "--out", "full", cwd=tmp_path), "full: --out: folder is not empty")
    assert _tree(tmp_path) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_unwritable_out(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        _one_clean_line(_cli("worlds", "--n", 1, "--out", "ro/w", cwd=tmp_path), "not writable")
        assert list(ro.iterdir()) == []
    finally:
        os.chmod(ro, 0o700)


def test_parse_range():
    assert parse_range("8", "--width", 2, 100) == (8.0, 8.0)
    assert parse_range(" 7:10 ", "--width", 2, 100) == (7.0, 10.0)
    for bad in ("", "7:", "1:2:3", "inf", "x"):
        with pytest.raises(ConfigError):
            parse_range(bad, "--width", 2, 100)


# ----------------------------------------------------------------------------- failure reasons
class _Route:
    n_waypoints = 3

    def phi(self, p) -> float:  # route left: 10 m at x = 0, 0 at x = 10
        return float(10.0 - p[0])


def _run(x: np.ndarray, accepted=None, recovering=None, reason="", success=False):
    t = np.arange(len(x)) * 0.1
    traj = pd.DataFrame({"t": t, "x": x, "y": np.zeros_like(x)})
    ts = t[::5]
    n = len(ts)
    steps = pd.DataFrame({"t": ts, "phase": "navigation", "waypoint": 2,
                          "accepted": np.ones(n, bool) if accepted is None else accepted(ts),
                          "recovering": np.zeros(n, bool) if recovering is None else recovering(ts),
                          "reason": reason, "solve_time_s": 0.01})
    steps.loc[steps["accepted"], "reason"] = ""
    metrics = {"success": success, "final_position_error_m": 5.0, "final_heading_error_rad": 0.1}
    return {"horizon": {"Tp": float(t[-1])}}, traj, steps, metrics


SETTINGS = {"window_s": 30.0, "stall_progress_m": 0.1, "failure_fraction": 0.5}


@pytest.mark.parametrize("case, reason, fragment", [
    ("reached", "", ""),
    ("stalled", "stalled", "route left shrank by 0.0"),
    ("timed", "timed out", "still progressing at Tp = 59.9 s"),
    ("solver", "solver failures", "mostly 'infeasible'"),
    ("corridor", "unreachable corridor", "the backup lost sight of waypoint 2"),
])
def test_failure_reasons(case, reason, fragment):
    from neuroplan.plots.worlds import classify_run

    late = lambda ts: ts >= 35.0  # noqa: E731
    moving = np.linspace(0.0, 8.0, 600)
    parked = np.minimum(moving, 4.0)
    run = {"reached": _run(moving, success=True), "stalled": _run(parked), "timed": _run(moving),
           "solver": _run(parked, accepted=lambda ts: ~late(ts), reason="infeasible"),
           "corridor": _run(parked, recovering=late)}[case]
    v = classify_run(*run, SETTINGS, _Route())
    assert v.reason == reason and fragment in v.detail, v
    assert v.route_left_m == pytest.approx(10.0 - run[1]["x"].iloc[-1])


# ----------------------------------------------------------------------------- the summary of a sweep
@pytest.fixture(scope="module")
def smoke_sweep(tmp_path_factory):
    """2 small generated worlds x UWV x {dsp, ipopt, ndp}, Tp = 8 s (the clutter world is
    reached in about 6 s, the rooms world is not); DSP on the rooms world crashes (test hook), IPOPT's run
    folder on it is removed afterwards (missing)."""
    from neuroplan.experiments.sweep import run_sweep

    folder = tmp_path_factory.mktemp("smoke")
    cfg = worldgen_defaults()
    worlds = generate_worlds(2, 1, WorldOptions("mixed", width=(5.0, 5.0), height=(5.0, 5.0)), cfg)
    for w in worlds:
        (folder / w.file).write_text(w.text)
    base = {"experiment": "smoke", "terrains": [w.file for w in worlds], "vehicles": ["uwv"], "planners": ["dsp"],
            "starts": [0], "seeds": [0], "output": "results",
            "overrides": {"horizon.Tp": 8.0, "cno.particles": 4, "cno.max_iterations": 2}}
    (folder / "exp.yaml").write_text(yaml.safe_dump(base))
    (folder / "sweep.yaml").write_text(yaml.safe_dump({"base": "exp.yaml", "grid": {"planners": ["dsp", "ipopt", "ndp"]}}))
    os.environ["NEUROPLAN_CRASH_CASE"] = "w001-rooms-uwv-dsp"
    try:
        rc = run_sweep(folder / "sweep.yaml", executor="process", jobs=2, quiet=True)
    finally:
        del os.environ["NEUROPLAN_CRASH_CASE"]
    assert rc == 1  # a case crashed
    out = folder / "results" / "sweep"
    gone = next(out.glob("w001-rooms-uwv-ipopt-*"))
    shutil.rmtree(gone)
    return out, worlds, gone.name


@pytest.mark.slow  # a sweep of 6 closed-loop cases: make test-slow (CI runs it after make test)
def test_summary_of_a_smoke_sweep(smoke_sweep):
    from neuroplan.plots.worlds import PLANNERS_CSV, REASONS, RUN_COLUMNS, RUNS_CSV, SUMMARY_DIR

    out, worlds, gone = smoke_sweep
    proc = _cli("worlds-summary", out, cwd=out)
    assert proc.returncode == 0, proc.stderr
    s = out / SUMMARY_DIR
    assert sorted(p.name for p in s.iterdir()) == ["failures.csv", "failures.md", "planners.csv", "runs.csv",
                                                    "summary.png"]
    runs = pd.read_csv(s / RUNS_CSV, keep_default_na=False, na_values=[""])
    assert list(runs.columns) == list(RUN_COLUMNS) and len(runs) == 6
    by = {(r.world, r.planner): r for r in runs.itertuples(index=False)}
    clutter, rooms = worlds[0].name, worlds[1].name
    for p in ("dsp", "ipopt", "ndp"):
        r = by[(clutter, p)]
        assert r.status == "reached" and r.reached_goal and pd.isna(r.failure_reason) and r.arrival_time_s > 0
        assert r.family == "clutter"
    assert by[(clutter, "ipopt")].arrival_ratio_ipopt == 1.0
    assert by[(clutter, "ndp")].arrival_ratio_ipopt == pytest.approx(by[(clutter, "ndp")].arrival_time_s /
                                                                     by[(clutter, "ipopt")].arrival_time_s)
    assert by[(rooms, "dsp")].status == "crashed" and "crash requested" in by[(rooms, "dsp")].failure_detail
    assert by[(rooms, "ipopt")].status == "missing" and by[(rooms, "ipopt")].run_id == gone
    ndp = by[(rooms, "ndp")]  # 8 s are too short for the rooms world's 4.3 m (about 10 s)
    assert ndp.status == "failed" and ndp.failure_reason in REASONS[:4] and ndp.t_final_s == pytest.approx(8.0)
    assert ndp.route_left_m > 0 and "route left" in ndp.failure_detail
    # the difficulty is that of worlds.csv for the UWV, recomputed from the run folder
    for w in worlds:
        got = runs.loc[(runs["world"] == w.name) & (runs["status"] != "missing"), "difficulty"]
        assert np.allclose(got, w.row["difficulty_uwv"], rtol=1e-6), w.name
    planners = pd.read_csv(s / PLANNERS_CSV)
    assert list(planners["planner"]) == ["ndp", "ipopt", "dsp"] and (planners["vehicle"] == "uwv").all()
    row = planners.set_index("planner").loc["dsp"]
    assert (row["cases"], row["complete"], row["reached"], row["crashed"]) == (2, 1, 1, 1)
    assert planners.set_index("planner").loc["ipopt", "missing"] == 1
    assert (planners["solve_time_median_s"] > 0).all()
    fails = pd.read_csv(s / "failures.csv")
    assert len(fails) == 3 and set(fails["failure_reason"]) >= {"crashed", "missing"}
    md = (s / "failures.md").read_text()
    assert "| UWV | DSP | 2 | 1 |" in md and gone in md
    from PIL import Image
    with Image.open(s / "summary.png") as im:
        assert im.width > 1000 and im.height > 300


def test_summary_bad_input(tmp_path):
    _one_clean_line(_cli("worlds-summary", tmp_path / "nope", cwd=tmp_path), "does not exist or is not a folder")
    (tmp_path / "empty").mkdir()
    _one_clean_line(_cli("worlds-summary", tmp_path / "empty", cwd=tmp_path), "no run folder and no sweep.csv")
    assert list((tmp_path / "empty").iterdir()) == []


def test_sweep_plans_routes_once_whatever_the_planner_and_seed(tmp_path, monkeypatch):
    """A sweep over planners and seeds (configs/worlds-sweep.yaml sweeps the planners) plans
    each terrain's routes once per vehicle, not once per grid point."""
    import neuroplan.world.gridpath as gridpath
    from neuroplan.experiments.sweep import read_sweep, sweep_cases

    calls = []
    real = gridpath.try_routes  # what the driver plans routes with (issue 38: a start may have none)
    monkeypatch.setattr(gridpath, "try_routes", lambda *a, **k: calls.append(a[0].name) or real(*a, **k))
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump({"terrains": ["quick"], "vehicles": ["uwv", "asv"],
                                                       "planners": ["dsp"], "output": "results"}))
    (tmp_path / "s.yaml").write_text(yaml.safe_dump({"base": "exp.yaml", "grid": {"planners": ["dsp", "ipopt", "ndp"],
                                                                                   "seeds": [0, 1]}}))
    pairs = sweep_cases(read_sweep(tmp_path / "s.yaml"))
    assert len(pairs) == 3 * 2 * 2 and calls == ["quick", "quick"]
