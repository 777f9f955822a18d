"""configs/quick.yaml end to end: `neuroplan run`, then `neuroplan verify`; bad input exits 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("quick")
    cfg = yaml.safe_load((ROOT / "configs" / "quick.yaml").read_text())
    cfg["output"] = str(tmp / "results")
    path = tmp / "quick.yaml"
    path.write_text(yaml.safe_dump(cfg))
    proc = _cli("run", str(path), "--jobs", "1")
    return tmp, cfg, proc


@pytest.mark.slow  # closed-loop runs: make test-slow (CI runs it after make test)
def test_quick_runs_and_verifies(quick_run):
    tmp, cfg, proc = quick_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    exp_dir = Path(cfg["output"]) / cfg["experiment"]
    runs = sorted(p for p in exp_dir.iterdir() if p.is_dir())
    assert len(runs) == 2
    for r in runs:
        for f in ("config.yaml", "trajectory.csv", "steps.csv", "neurons.npz", "metrics.json", "COMPLETE"):
            assert (r / f).is_file(), f
    assert (exp_dir / "metrics.csv").is_file()
    v = _cli("verify", str(exp_dir))
    assert v.returncode == 0, v.stdout + v.stderr
    assert "2 run(s) verified, 0 failed" in v.stdout


@pytest.mark.slow  # closed-loop runs: make test-slow (CI runs it after make test)
def test_same_seed_same_bytes(quick_run, tmp_path):
    import numpy as np  # noqa: F401

    from neuroplan.config import load_experiment
    from neuroplan.experiments.driver import expand_cases, run_case
    tmp, cfg, _ = quick_run
    exp = load_experiment(tmp / "quick.yaml")
    case = [c for c in expand_cases(exp) if c["run"]["vehicle"] == "uwv"][0]
    m = run_case(case, str(tmp_path))
    first = Path(cfg["output"]) / cfg["experiment"] / m["run_id"]
    again = tmp_path / m["run_id"]
    assert (first / "trajectory.csv").read_bytes() == (again / "trajectory.csv").read_bytes()
    import pandas as pd
    a = pd.read_csv(first / "steps.csv").drop(columns=["solve_time_s"])
    b = pd.read_csv(again / "steps.csv").drop(columns=["solve_time_s"])
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize("mutate,fragment", [
    (lambda c: c.update(bogus=1), "bogus: unknown key"),
    (lambda c: c.update(planners=["nope"]), "unknown planner"),
    (lambda c: c.update(vehicles=["tank"]), "unknown vehicle name"),
    (lambda c: c["overrides"].update({"cno.particles": "ten"}), "expected an integer"),
    (lambda c: c["overrides"].update({"horizon.Tc": 5.0}), "must not exceed T"),
    (lambda c: c["overrides"].update({"cno.nope": 1}), "unknown key"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, mutate, fragment):
    cfg = yaml.safe_load((ROOT / "configs" / "quick.yaml").read_text())
    cfg["output"] = str(tmp_path / "out")
    mutate(cfg)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    proc = _cli("run", str(path))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and str(path) in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_start_inside_obstacle_and_unreachable_goal(tmp_path):
    terr = yaml.safe_load((ROOT / "terrains" / "quick.yaml").read_text())
    terr["starts"] = [[2.0, 2.5, 0.0]]
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(terr))
    cfg = {"experiment": "x", "terrains": ["t.yaml"], "vehicles": ["uwv"], "output": str(tmp_path / "out")}
    (tmp_path / "e.yaml").write_text(yaml.safe_dump(cfg))
    proc = _cli("run", str(tmp_path / "e.yaml"))
    assert proc.returncode == 2 and "starts[0]" in proc.stderr and "inflated obstacle" in proc.stderr
    terr["starts"] = [[0.7, 1.0, 0.0]]
    terr["obstacles"].append({"rect": [2.3, 2.45, 0.0, 3.0]})  # a wall across the room
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(terr))
    proc = _cli("run", str(tmp_path / "e.yaml"))
    assert proc.returncode == 2 and "no path" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_terrain_command_draws(tmp_path):
    out = tmp_path / "a.png"
    proc = _cli("terrain", "a", "--vehicle", "uwv", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 20_000


@pytest.mark.slow  # closed-loop runs: make test-slow (CI runs it after make test)
def test_run_notes_and_prunes_folders_of_other_settings(tmp_path):
    """A run folder left by other settings (older defaults) stays out of sight only with
    --prune; without it `run` says so on stderr and keeps it."""
    import shutil
    cfg = {"experiment": "st", "terrains": ["quick"], "vehicles": ["uwv"], "planners": ["dsp"], "starts": [0],
           "seeds": [0], "output": str(tmp_path / "results")}
    path = tmp_path / "st.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert _cli("run", str(path), "--jobs", "1").returncode in (0, 1)
    exp_dir = tmp_path / "results" / "st"
    (run,) = [p for p in exp_dir.iterdir() if p.is_dir()]
    shutil.copytree(run, exp_dir / (run.name[:-10] + "0123456789"))  # as if from other settings
    p1 = _cli("run", str(path), "--jobs", "1")
    assert "1 run folder(s)" in p1.stderr and "--prune" in p1.stderr
    assert len([p for p in exp_dir.iterdir() if p.is_dir()]) == 2
    p2 = _cli("run", str(path), "--jobs", "1", "--prune")
    assert p2.returncode in (0, 1)
    assert [p.name for p in exp_dir.iterdir() if p.is_dir()] == [run.name]
    assert len((exp_dir / "metrics.csv").read_text().strip().splitlines()) == 2
