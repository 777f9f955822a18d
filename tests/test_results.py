"""Run folders (SPEC §6): atomic writing, exact read-back, metrics, the experiment table."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from neuroplan.config import (
    Experiment,
    load_terrain,
    load_vehicle,
    resolve_case,
    run_id,
    terrain_from_resolved,
)
from neuroplan.results import (
    COMPLETE_MARKER,
    STEPS_COLUMNS,
    TRAJECTORY_COLUMNS,
    arrival_time_s,
    compute_metrics,
    input_ratios,
    is_complete,
    metrics,
    read_run,
    rebuild_metrics_csv,
    success_mask,
    velocity_ratios,
    write_run_folder,
)
from neuroplan.results import io as results
from neuroplan.vehicles import make_vehicle


# ----------------------------------------------------------------------------- builders
def make_config(vehicle: str = "uwv", planner: str = "ndp", start: int = 0, seed: int = 0) -> dict:
    terrain = load_terrain("a")
    spec = load_vehicle(vehicle)
    exp = Experiment("test", (terrain,), ("a",), (spec,), (planner,), None, (seed,), Path("results"), {}, "<test>")
    return resolve_case(exp, terrain, spec, planner, start, seed)


def simulate(config: dict, taus: np.ndarray) -> pd.DataFrame:
    """Trajectory rows from the configured start at rest under ``taus`` (RK4 at h)."""
    from neuroplan.config import vehicle_from_resolved

    veh = make_vehicle(vehicle_from_resolved(config))
    start = np.asarray(config["terrain"]["starts"][config["run"]["start"]], float)
    z = veh.rollout(np.concatenate([start, np.zeros(veh.nv)]), taus)
    tau_rows = np.vstack([taus, np.zeros((1, veh.m))])  # last row's input is never executed
    t = np.arange(len(z)) * veh.h
    cols = TRAJECTORY_COLUMNS[config["vehicle"]["model"]]
    return pd.DataFrame(np.column_stack([t, z, tau_rows]), columns=list(cols))


def uwv_taus() -> np.ndarray:
    """Turn left, drive straight, turn back, rest: ends at rest (wheel dynamics are linear)."""
    a, b = 0.02, 0.05
    return np.vstack([
        np.tile([a, -a], (5, 1)), np.tile([-a, a], (5, 1)),
        np.tile([b, b], (10, 1)), np.tile([-b, -b], (10, 1)),
        np.tile([-a, a], (5, 1)), np.tile([a, -a], (5, 1)),
        np.zeros((10, 2)),
    ])


def make_steps(n: int = 4) -> pd.DataFrame:
    return pd.DataFrame({
        "t": np.arange(n) * 0.5,
        "phase": ["navigation"] * (n - 1) + ["terminal"],
        "waypoint": np.arange(n) + 1,
        "accepted": [True, False] * (n // 2) + [True] * (n % 2),
        "objective": np.linspace(240.1234567891, 3.3, n),
        "solve_time_s": np.linspace(0.01, 0.04, n),
        "iterations": np.arange(n) + 3,
        "evaluations": (np.arange(n) + 3) * 10,
        "max_violation": [1e-9] * n,
        "neuronal_time": np.full(n, 1.5),  # extra column
    })


def goal_at_end(config: dict, traj: pd.DataFrame) -> dict:
    cfg = json.loads(json.dumps(config))
    cfg["terrain"]["goal"] = [float(traj["x"].iloc[-1]), float(traj["y"].iloc[-1]), float(traj["psi"].iloc[-1])]
    return cfg


# ----------------------------------------------------------------------------- atomic files
def test_atomic_write_leaves_no_temp(tmp_path):
    p = tmp_path / "f.txt"
    results.atomic_write_text(p, "one")
    results.atomic_write_text(p, "two")
    results.atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert p.read_text() == "two"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["b.bin", "f.txt"]


# ----------------------------------------------------------------------------- round trip
def test_round_trip_is_exact(tmp_path):
    cfg = make_config("uwv")
    rng = np.random.default_rng(1)
    traj = simulate(cfg, uwv_taus())
    traj.iloc[:, 1:] += rng.normal(scale=1e-3, size=traj.iloc[:, 1:].shape) * np.pi  # full-precision digits
    traj.iloc[3, 1] = 1e-300
    steps = make_steps(5)
    steps.loc[2, "objective"] = np.nan
    neurons = {"x": rng.normal(size=(3, 40, 7)), "lam": rng.normal(size=(3, 40, 2)).astype(np.float32),
               "t_neuro": np.arange(40, dtype=np.int64)}
    metrics = compute_metrics(cfg, traj, steps, wall_time_s=1.25)
    rd = tmp_path / "exp" / run_id(cfg)
    assert write_run_folder(rd, cfg, traj, steps, neurons, metrics) == rd
    assert is_complete(rd)
    run = read_run(rd)
    pd.testing.assert_frame_equal(run.trajectory, traj, check_exact=True)
    assert np.array_equal(run.trajectory.to_numpy(), traj.to_numpy())
    assert list(run.steps.columns) == list(steps.columns)
    for c in steps.columns:
        a, b = run.steps[c].to_numpy(), steps[c].to_numpy()
        if c == "phase":
            assert list(a) == list(b)
        else:
            assert np.array_equal(a.astype(float), b.astype(float), equal_nan=True), c
    assert run.steps["accepted"].dtype == bool
    assert set(run.neurons) == set(neurons)
    for k, v in neurons.items():
        assert run.neurons[k].dtype == v.dtype and np.array_equal(run.neurons[k], v)
    for k, v in metrics.items():
        if isinstance(v, float) and math.isnan(v):
            assert math.isnan(run.metrics[k]), k
        else:
            assert run.metrics[k] == v, k
    # the config comes back with the versions block; the rest is the resolved config
    versions = run.config.pop("versions")
    assert run.config == cfg
    assert {"python", "numpy", "scipy", "casadi", "shapely", "neuroplan", "git_commit"} <= set(versions)
    assert isinstance(versions["git_commit"], str) and versions["git_commit"]
    # neurons.npz loads without pickles, metrics.json is strict JSON
    with np.load(rd / "neurons.npz", allow_pickle=False) as z:
        assert set(z.files) == set(neurons)
    json.loads((rd / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert yaml.safe_load((rd / "config.yaml").read_text())["run"] == cfg["run"]
    assert (rd / "trajectory.csv").read_text().splitlines()[0] == ",".join(TRAJECTORY_COLUMNS["uwv"])
    assert (rd / "steps.csv").read_text().splitlines()[0].startswith(",".join(STEPS_COLUMNS))


def test_asv_columns_and_wrong_columns_refused(tmp_path):
    cfg = make_config("asv")
    taus = np.zeros((20, 2))
    taus[:5, 0] = 2.0
    traj = simulate(cfg, taus)
    assert tuple(traj.columns) == ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r")
    write_run_folder(tmp_path / "r", cfg, traj, make_steps(), {}, {"success": False})
    assert read_run(tmp_path / "r").trajectory.shape == traj.shape
    with pytest.raises(ValueError, match="exactly"):
        write_run_folder(tmp_path / "bad", cfg, traj[traj.columns[::-1]], make_steps(), {}, {})
    with pytest.raises(ValueError, match="start with"):
        write_run_folder(tmp_path / "bad", cfg, traj, make_steps().iloc[:, 1:], {}, {})
    assert not (tmp_path / "bad").exists()


# ----------------------------------------------------------------------------- atomicity
def _failing_after_trajectory(monkeypatch):
    real = results.atomic_write_text

    def boom(path, text):
        if Path(path).name == "steps.csv":
            raise RuntimeError("simulated crash after trajectory.csv")
        real(path, text)

    monkeypatch.setattr(results, "atomic_write_text", boom)


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    cfg = make_config("uwv")
    traj = simulate(cfg, uwv_taus())
    exp = tmp_path / "exp"
    _failing_after_trajectory(monkeypatch)
    with pytest.raises(RuntimeError, match="simulated crash"):
        write_run_folder(exp / "run1", cfg, traj, make_steps(), {}, {"success": True})
    assert not (exp / "run1").exists()
    assert list(exp.iterdir()) == []  # temp folder removed too
    assert not list(tmp_path.rglob(COMPLETE_MARKER))


def test_interrupted_rewrite_keeps_the_old_run(tmp_path, monkeypatch):
    cfg = make_config("uwv")
    traj = simulate(cfg, uwv_taus())
    rd = tmp_path / "exp" / "run1"
    write_run_folder(rd, cfg, traj, make_steps(), {}, {"success": True, "n_steps": 1})
    _failing_after_trajectory(monkeypatch)
    with pytest.raises(RuntimeError):
        write_run_folder(rd, cfg, traj.iloc[:5], make_steps(), {}, {"success": False, "n_steps": 2})
    run = read_run(rd)
    assert run.metrics["n_steps"] == 1 and len(run.trajectory) == len(traj)
    assert [p.name for p in rd.parent.iterdir()] == ["run1"]


def test_rewrite_replaces_the_old_run(tmp_path):
    cfg = make_config("uwv")
    traj = simulate(cfg, uwv_taus())
    rd = tmp_path / "exp" / "run1"
    write_run_folder(rd, cfg, traj, make_steps(), {"a": np.ones(2)}, {"n_steps": 1})
    (rd / "stale.txt").write_text("from the old run")
    write_run_folder(rd, cfg, traj.iloc[:5], make_steps(), {}, {"n_steps": 2})
    run = read_run(rd)
    assert run.metrics["n_steps"] == 2 and len(run.trajectory) == 5 and run.neurons == {}
    assert not (rd / "stale.txt").exists()
    assert [p.name for p in rd.parent.iterdir()] == ["run1"]


def test_incomplete_folder_is_not_a_run(tmp_path):
    from neuroplan.config import ConfigError

    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "trajectory.csv").write_text("t\n0\n")
    assert not is_complete(tmp_path / "half")
    with pytest.raises(ConfigError, match="no COMPLETE marker"):
        read_run(tmp_path / "half")
    with pytest.raises(ConfigError, match="does not exist"):
        read_run(tmp_path / "nowhere")


# ----------------------------------------------------------------------------- metrics
def test_velocity_and_input_ratios():
    nu_min, nu_max = np.array([0.0, -0.2, -0.5]), np.array([0.5, 0.2, 0.5])
    nu = np.array([[0.25, -0.1, 0.5], [-0.05, 0.3, -1.0], [0.0, 0.0, 0.0]])
    r = velocity_ratios(nu, nu_min, nu_max)
    assert np.allclose(r, [[0.5, 0.5, 1.0], [1.0 + 0.05 / 0.5, 1.5, 2.0], [0, 0, 0]])
    assert np.allclose(input_ratios([[-8.0, 0.5]], [8.0, 1.0]), [[1.0, 0.5]])
    # asymmetric bounds: each side by its own bound
    assert np.allclose(velocity_ratios([[-1.0, 1.0]], [-2.0, -2.0], [4.0, 4.0]), [[0.5, 0.25]])


def test_success_and_arrival_time():
    cfg = make_config("uwv")
    goal = np.asarray(cfg["terrain"]["goal"], float)
    z = np.zeros((6, 5))
    z[:, :3] = goal
    z[0, 0] -= 1.0  # far
    z[1, 3] = 0.2  # moving: 2% of 10 rad/s
    z[2, 2] += 0.09  # heading within 0.1 rad
    z[3, 1] += 0.049  # position within 0.05 m
    z[4, 4] = -0.09  # 0.9% of the bound: at rest
    z[5, 2] += 2 * np.pi  # heading wrapped
    ok = success_mask(cfg, z)
    assert ok.tolist() == [False, False, True, True, True, True]
    t = np.arange(6) * 0.1
    assert arrival_time_s(t, ok) == pytest.approx(0.2)
    assert math.isnan(arrival_time_s(t, np.array([True, True, False])))
    assert arrival_time_s(t[:4], np.array([True, False, True, True])) == pytest.approx(0.2)


def test_compute_metrics_on_a_simulated_run():
    cfg = make_config("uwv")
    traj = simulate(cfg, uwv_taus())
    cfg = goal_at_end(cfg, traj)
    steps = make_steps(4)
    m = compute_metrics(cfg, traj, steps, wall_time_s=3.0)
    assert m["success"] is True
    assert m["fallbacks"] == 2 and m["n_steps"] == 4
    assert m["solve_time_max_s"] == pytest.approx(0.04)
    assert m["solve_time_median_s"] == pytest.approx(0.025)
    assert m["max_input_ratio"] == pytest.approx(0.5)
    w = traj[["omega_r", "omega_l"]].to_numpy()
    assert m["max_velocity_ratio"] == pytest.approx(np.abs(w).max() / 10.0)
    xy = traj[["x", "y"]].to_numpy()
    assert m["path_length_m"] == pytest.approx(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
    # start (1, 1) is 1 m from the box edges y = 0 and x = 0, footprint 0.2 m
    assert 0 < m["min_clearance_m"] <= 0.8 + 1e-9
    assert 0 <= m["arrival_time_s"] <= traj["t"].iloc[-1]
    assert (m["planner"], m["terrain"], m["vehicle"], m["start"], m["seed"]) == ("ndp", "a", "uwv", 0, 0)
    # off the goal: no success, no arrival
    m2 = compute_metrics(make_config("uwv"), traj, steps, wall_time_s=3.0)
    assert m2["success"] is False and math.isnan(m2["arrival_time_s"])
    # no steps at all
    m3 = compute_metrics(cfg, traj, steps.iloc[:0], wall_time_s=0.0)
    assert m3["n_steps"] == 0 and m3["fallbacks"] == 0 and math.isnan(m3["solve_time_p95_s"])


def test_clearance_through_an_obstacle_is_negative():
    cfg = make_config("uwv")
    terrain = terrain_from_resolved(cfg)
    c = metrics.clearance_m(terrain, 0.2, np.array([[5.0, 1.5], [5.0, 2.5], [0.1, 4.0], [-1.0, 4.0]]))
    # centre of rect [4.5,5.5]x[1,2]; 0.5 m above it; 0.1 m from the wall; outside the box
    assert c == pytest.approx([-0.5 - 0.2, 0.5 - 0.2, 0.1 - 0.2, -1.0 - 0.2])


# ----------------------------------------------------------------------------- metrics.csv
def test_rebuild_metrics_csv_ignores_temp_and_incomplete(tmp_path):
    exp = tmp_path / "exp"
    traj = simulate(make_config("uwv"), uwv_taus())
    ids, seed_of = [], {}
    for seed in (1, 0):
        cfg = make_config("uwv", seed=seed)
        rid = run_id(cfg)
        ids.append(rid)
        seed_of[rid] = seed
        write_run_folder(exp / rid, cfg, traj, make_steps(), {}, compute_metrics(cfg, traj, make_steps(), 1.0))
    # a leftover temp folder (even with a marker), an incomplete folder, the figures folder
    tmp = exp / f".{ids[0]}.tmp-12345"
    tmp.mkdir()
    (tmp / "metrics.json").write_text("{}")
    (tmp / COMPLETE_MARKER).write_text("complete\n")
    (exp / "half-run").mkdir()
    (exp / "half-run" / "metrics.json").write_text("{}")
    (exp / "figures").mkdir()
    out = rebuild_metrics_csv(exp)
    assert out == exp / "metrics.csv"
    df = pd.read_csv(out)
    assert df["run_id"].tolist() == sorted(ids)
    assert df["seed"].tolist() == [seed_of[i] for i in sorted(ids)]
    assert {"experiment", "terrain", "vehicle", "planner", "start", "seed", "success", "max_input_ratio"} <= set(df.columns)
    assert (df["terrain"] == "a").all() and (df["experiment"] == "test").all()
    assert not any(p.name.startswith(".metrics") for p in exp.iterdir())


def test_rebuild_metrics_csv_empty(tmp_path):
    (tmp_path / "exp").mkdir()
    out = rebuild_metrics_csv(tmp_path / "exp")
    assert out.read_text().strip().split(",")[0] == "run_id"
