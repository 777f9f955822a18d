"""The independent verifier (SPEC §5) on synthetic run folders."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from neuroplan.config import (
    ConfigError,
    Experiment,
    load_terrain,
    load_vehicle,
    resolve_case,
    vehicle_from_resolved,
)
from neuroplan.results import TRAJECTORY_COLUMNS, compute_metrics, read_run, write_run_folder
from neuroplan.vehicles import make_vehicle
from neuroplan.verify import DYNAMICS_TOL, collect_run_dirs, verify_command, verify_run


# ----------------------------------------------------------------------------- builders
def make_config(vehicle: str = "uwv", planner: str = "ndp", start: int = 0) -> dict:
    terrain = load_terrain("a")
    spec = load_vehicle(vehicle)
    exp = Experiment("test", (terrain,), ("a",), (spec,), (planner,), None, (0,), Path("results"), {}, "<test>")
    return resolve_case(exp, terrain, spec, planner, start, 0)


def simulate(config: dict, taus: np.ndarray) -> pd.DataFrame:
    """Rows from the configured start at rest under ``taus``, RK4 at the vehicle's h."""
    veh = make_vehicle(vehicle_from_resolved(config))
    start = np.asarray(config["terrain"]["starts"][config["run"]["start"]], float)
    z = veh.rollout(np.concatenate([start, np.zeros(veh.nv)]), taus)
    t = np.arange(len(z)) * veh.h
    rows = np.column_stack([t, z, np.vstack([taus, np.zeros((1, veh.m))])])
    return pd.DataFrame(rows, columns=list(TRAJECTORY_COLUMNS[config["vehicle"]["model"]]))


def uwv_taus(peak: float = 0.05) -> np.ndarray:
    """Turn, drive straight, turn back, rest (ends exactly at rest: linear wheel dynamics)."""
    a = 0.02
    return np.vstack([
        np.tile([a, -a], (5, 1)), np.tile([-a, a], (5, 1)),
        np.tile([peak, peak], (10, 1)), np.tile([-peak, -peak], (10, 1)),
        np.tile([-a, a], (5, 1)), np.tile([a, -a], (5, 1)),
        np.zeros((10, 2)),
    ])


def asv_taus() -> np.ndarray:
    """Surge and a yaw pulse, then coast until (nearly) at rest."""
    taus = np.zeros((115, 2))
    taus[:10, 0] = 2.0
    taus[2:7, 1] = 0.2
    return taus


def with_goal_at_end(config: dict, traj: pd.DataFrame) -> dict:
    cfg = json.loads(json.dumps(config))
    cfg["terrain"]["goal"] = [float(traj[c].iloc[-1]) for c in ("x", "y", "psi")]
    return cfg


def steps_frame() -> pd.DataFrame:
    return pd.DataFrame({"t": [0.0, 0.5], "phase": ["navigation", "terminal"], "waypoint": [1, 1],
                         "accepted": [True, True], "objective": [10.0, 1.0], "solve_time_s": [0.01, 0.02],
                         "iterations": [3, 2], "evaluations": [30, 20], "max_violation": [0.0, 0.0]})


def write(tmp_path: Path, name: str, cfg: dict, traj: pd.DataFrame) -> Path:
    rd = tmp_path / "exp" / name
    metrics = compute_metrics(cfg, traj, steps_frame(), wall_time_s=0.1)
    return write_run_folder(rd, cfg, traj, steps_frame(), {}, metrics)


@pytest.fixture
def good_uwv():
    cfg = make_config("uwv")
    traj = simulate(cfg, uwv_taus())
    return with_goal_at_end(cfg, traj), traj


# ----------------------------------------------------------------------------- passing runs
def test_consistent_uwv_run_passes(tmp_path, good_uwv):
    cfg, traj = good_uwv
    r = verify_run(write(tmp_path, "good", cfg, traj))
    assert r.ok, r.messages
    assert r.dynamics_ok and r.collisions_ok and r.bounds_status == "pass" and r.arrived
    assert r.dynamics_error < 1e-8  # RK4 at h vs 10x finer RK4 on this gentle run
    assert r.start_error == 0.0
    assert 0 < r.min_clearance_m < 0.8 + 1e-9
    assert r.max_input_ratio == pytest.approx(0.5)
    assert r.verdict == "PASS"


def test_last_row_input_is_ignored(tmp_path, good_uwv):
    """The last row's input is never executed: NaN (or anything) there changes nothing."""
    cfg, traj = good_uwv
    last = traj.copy()
    last.loc[last.index[-1], ["tau_r", "tau_l"]] = [np.nan, 5.0]
    r = verify_run(write(tmp_path, "last", cfg, last))
    assert r.ok and r.max_input_ratio == pytest.approx(0.5)
    assert read_run(r.path).metrics["max_input_ratio"] == r.max_input_ratio


def test_consistent_asv_run_passes(tmp_path):
    cfg = make_config("asv")
    traj = simulate(cfg, asv_taus())
    cfg = with_goal_at_end(cfg, traj)
    r = verify_run(write(tmp_path, "asv", cfg, traj))
    assert r.ok, r.messages
    assert 0 < r.dynamics_error < DYNAMICS_TOL
    assert r.max_input_ratio == pytest.approx(0.25)
    assert r.max_velocity_ratio < 1


def test_metrics_agree_with_verify(tmp_path, good_uwv):
    """results.compute_metrics and the verifier compute bounds and clearance separately."""
    for cfg, traj in [good_uwv, (make_config("asv"), simulate(make_config("asv"), asv_taus())),
                      (make_config("uwv"), simulate(make_config("uwv"), uwv_taus(0.12)))]:
        rd = write(tmp_path, f"run-{cfg['vehicle']['model']}-{len(traj)}", cfg, traj)
        m = read_run(rd).metrics
        r = verify_run(rd)
        assert m["max_input_ratio"] == r.max_input_ratio
        assert m["max_velocity_ratio"] == r.max_velocity_ratio
        assert m["min_clearance_m"] == pytest.approx(r.min_clearance_m, abs=1e-12)
        assert m["success"] == r.arrived
        assert m["final_position_error_m"] == pytest.approx(r.final_position_error_m)


# ----------------------------------------------------------------------------- failures
def test_perturbed_row_fails_dynamics(tmp_path, good_uwv):
    cfg, traj = good_uwv
    bad = traj.copy()
    bad.loc[17, "x"] += 1e-3
    r = verify_run(write(tmp_path, "perturbed", cfg, bad))
    assert not r.dynamics_ok and not r.ok
    assert r.dynamics_error == pytest.approx(1e-3, rel=1e-3)
    assert r.dynamics_row in (16, 17)
    assert r.collisions_ok and r.bounds_status == "pass" and r.arrived
    assert "dynamics" in r.verdict


def test_perturbed_velocity_fails_dynamics_relative_to_scale(tmp_path, good_uwv):
    cfg, traj = good_uwv
    bad = traj.copy()
    bad.loc[25, "omega_l"] += 2e-3  # 2e-4 of the 10 rad/s scale
    r = verify_run(write(tmp_path, "perturbed-w", cfg, bad))
    assert not r.dynamics_ok
    assert r.dynamics_error == pytest.approx(2e-4, rel=0.05)


def test_wrong_start_fails_dynamics(tmp_path, good_uwv):
    cfg, traj = good_uwv
    bad = traj.copy()
    bad[["x", "y"]] += 0.1  # a consistent trajectory, but not from the configured start
    r = verify_run(write(tmp_path, "moved", with_goal_at_end(cfg, bad), bad))
    assert r.dynamics_error < 1e-8 and r.start_error == pytest.approx(0.1)
    assert not r.dynamics_ok


def test_time_not_increasing_fails_dynamics(tmp_path, good_uwv):
    cfg, traj = good_uwv
    bad = traj.copy()
    bad.loc[10, "t"] = bad.loc[9, "t"]
    r = verify_run(write(tmp_path, "time", cfg, bad))
    assert not r.dynamics_ok and math.isinf(r.dynamics_error)


def test_trajectory_through_an_obstacle_fails_collisions(tmp_path):
    # from (1, 1) straight along +x for ~2.1 m: into the wall rect [3.0, 3.3] x [0, 5.5]
    cfg = make_config("uwv")
    b = 0.05
    taus = np.vstack([np.tile([b, b], (10, 1)), np.zeros((40, 2)), np.tile([-b, -b], (10, 1))])
    traj = simulate(cfg, taus)
    assert traj["x"].iloc[-1] > 3.0
    r = verify_run(write(tmp_path, "crash", with_goal_at_end(cfg, traj), traj))
    assert not r.collisions_ok and not r.ok
    assert r.min_clearance_m < -0.2  # the centre itself is inside the wall
    assert r.dynamics_ok and r.bounds_status == "pass" and r.arrived
    assert r.verdict == "FAIL(collisions)"


def test_collision_between_rows_is_caught_by_dense_points(tmp_path):
    """Every row keeps 3 cm of clearance, but within one row interval the vehicle drives
    6.25 cm toward the box edge and back: only the fine-integration points see it."""
    cfg = make_config("uwv")
    cfg["terrain"]["starts"][0] = [5.0, 0.2 + 0.03 + 0.0625, -math.pi / 2]  # facing the edge y = 0
    veh = make_vehicle(vehicle_from_resolved(cfg))
    z = [np.array([*cfg["terrain"]["starts"][0], 0.0, 0.0])]
    # 0.5 s at +0.06 N m: 0.25 m/s toward the edge; then 1 s at -0.06 N m: stop and come back
    rows = [(0.5, [0.06, 0.06]), (1.0, [-0.06, -0.06])]
    for dt, tau in rows:
        z.append(veh.rollout(z[-1], np.tile(tau, (100, 1)), h=dt / 100)[-1])
    t = [0.0, 0.5, 1.5]
    taus = [rows[0][1], rows[1][1], [0.0, 0.0]]
    traj = pd.DataFrame(np.column_stack([t, np.array(z), np.array(taus)]), columns=list(TRAJECTORY_COLUMNS["uwv"]))
    row_clearance = traj["y"].to_numpy() - 0.2
    assert row_clearance.min() == pytest.approx(0.03, abs=1e-9)
    r = verify_run(write(tmp_path, "dip", cfg, traj))
    assert r.dynamics_ok, r.messages
    assert not r.collisions_ok
    assert r.min_clearance_m == pytest.approx(0.03 - 0.0625, abs=1e-9)
    assert r.min_clearance_t_s == pytest.approx(1.0)


def test_input_above_bound_fails_bounds(tmp_path):
    cfg = make_config("uwv")
    traj = simulate(cfg, uwv_taus(peak=0.12))  # 1.2 x the 0.1 N m bound
    cfg = with_goal_at_end(cfg, traj)
    r = verify_run(write(tmp_path, "over", cfg, traj))
    assert r.max_input_ratio == pytest.approx(1.2)
    assert r.bounds_status == "fail" and not r.ok
    assert r.dynamics_ok and r.collisions_ok and r.arrived
    assert r.verdict == "FAIL(bounds)"


def test_dsp_bound_violations_are_reported_not_failed(tmp_path):
    cfg = make_config("uwv", planner="dsp")
    traj = simulate(cfg, uwv_taus(peak=0.12))
    r = verify_run(write(tmp_path, "dsp", with_goal_at_end(cfg, traj), traj))
    assert r.bounds_status == "reported" and r.ok
    assert r.max_input_ratio == pytest.approx(1.2)
    assert r.verdict == "PASS(bounds reported)"


def test_negative_surge_breaks_the_one_sided_bound(tmp_path):
    cfg = make_config("asv")
    cfg["vehicle"]["bounds"]["nu_min"][0] = 0.0  # the strict one-sided bound u >= 0
    taus = np.zeros((30, 2))
    taus[:5, 0] = -2.0  # reverse thrust from rest: u < 0 although nu_min[u] = 0
    traj = simulate(cfg, taus)
    assert traj["u"].min() < 0
    r = verify_run(write(tmp_path, "reverse", with_goal_at_end(cfg, traj), traj))
    assert r.bounds_status == "fail"
    assert r.max_velocity_ratio == pytest.approx(1 + abs(traj["u"].min()) / 0.5)


def test_final_row_off_goal_fails_arrival(tmp_path, good_uwv):
    cfg, traj = good_uwv
    cfg = json.loads(json.dumps(cfg))
    cfg["terrain"]["goal"][0] += 0.06
    r = verify_run(write(tmp_path, "short", cfg, traj))
    assert not r.arrived and r.ok  # a missed goal is a result, not a failure (SPEC §5 rev. 2)
    assert r.verdict == "PASS(goal missed)"
    assert r.final_position_error_m == pytest.approx(0.06)
    assert r.dynamics_ok and r.collisions_ok and r.bounds_status == "pass"
    # moving at the end fails arrival too
    cfg2, _ = good_uwv
    traj2 = simulate(make_config("uwv"), uwv_taus()[:-25])  # stop in the middle of braking
    r2 = verify_run(write(tmp_path, "moving", with_goal_at_end(cfg2, traj2), traj2))
    assert not r2.arrived and r2.final_rest_ratio > 0.01


def test_dishonest_metrics_fail(tmp_path, good_uwv):
    """What metrics.json reports must agree with the recomputed values."""
    cfg, traj = good_uwv
    for key, value in (("max_input_ratio", 0.4), ("success", False), ("min_clearance_m", 1.0),
                       ("max_velocity_ratio", 0.9)):
        rd = write(tmp_path, f"liar-{key}", cfg, traj)
        mpath = rd / "metrics.json"
        m = json.loads(mpath.read_text())
        m[key] = value
        mpath.write_text(json.dumps(m))
        r = verify_run(rd)
        assert not r.honest and not r.ok and r.verdict == "FAIL(honesty)", key
        assert any(msg.startswith(f"honesty: {key}") for msg in r.messages)


# ----------------------------------------------------------------------------- command
def test_verify_command_table_and_exit_codes(tmp_path, good_uwv, capsys):
    cfg, traj = good_uwv
    good = write(tmp_path, "a-good", cfg, traj)
    assert verify_command([good]) == 0
    out = capsys.readouterr().out
    assert "a-good" in out and "PASS" in out and "dyn_err" in out
    bad = traj.copy()
    bad.loc[5, "y"] += 1e-3
    write(tmp_path, "b-bad", cfg, bad)
    (tmp_path / "exp" / ".c.tmp-1").mkdir()  # ignored
    (tmp_path / "exp" / "figures").mkdir()  # ignored
    assert [p.name for p in collect_run_dirs([tmp_path / "exp"])] == ["a-good", "b-bad"]
    assert verify_command([tmp_path / "exp"]) == 1
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[1].startswith("a-good") and lines[2].startswith("b-bad")
    assert "FAIL(dynamics)" in lines[2]
    assert "2 run(s) verified, 1 failed" in out


def test_verify_command_bad_paths(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        verify_command([tmp_path / "nowhere"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no COMPLETE marker"):
        verify_command([tmp_path / "empty"])
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(ConfigError, match="run_dir"):
        verify_command([tmp_path / "file.txt"])


def test_cli_exit_code_2_on_bad_path(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "neuroplan.cli", "verify", str(tmp_path / "nowhere")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "run_dir" in proc.stderr and "does not exist" in proc.stderr
    assert proc.stdout == ""
