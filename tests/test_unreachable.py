"""Issue 38 item 3: an unreachable world is a result, not a reason to run nothing (SPEC §9 rev. 3).

Terrain ``wall`` (written here): a wall across a 4 m x 3 m box with a 0.75 m gap. The
inflation is e = max(terrain inflation, c + m_s + 0.05) (SPEC §2 step 1, m_s = (ln 4 + ln 3)/50
= 0.050 m): UWV c = 0.2 m, e = 0.300 m, so the gap leaves free cells (0.75 > 2 e); ASV
c = 0.3 + 0.02 m, e = 0.420 m, so the inflated wall ends overlap and no path leads to the
goal. With the paper's terrain (a) beside it the ASV's case on ``wall`` is a run folder of
status ``unreachable``, the other three cases run, exit 0 (``--strict``: 1); ``wall`` alone
stays bad input (exit 2, one line, nothing written). DSP with a short planning time
(``horizon.Tp``), so no compile and a second or two per case.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from neuroplan.config import ConfigError, load_experiment
from neuroplan.experiments.driver import UNREACHABLE, expand_cases, run_experiment
from neuroplan.results import is_complete, read_run

#: heavy (minutes on 2 cores): run by `make test-all`, left out of `make test`, which stays under 10 min
pytestmark = pytest.mark.slow

WALL = {"name": "wall", "box": [0, 4, 0, 3], "inflation": 0.2,
        "obstacles": [{"rect": [1.9, 2.1, 0.0, 1.2]}, {"rect": [1.9, 2.1, 1.95, 3.0]}],
        "starts": [[0.7, 1.5, 0.0]], "goal": [3.3, 1.5, 0.0], "free_space": []}


def _experiment(folder: Path, terrains: list, vehicles=("uwv", "asv"), name: str = "unreach") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "wall.yaml").write_text(yaml.safe_dump(WALL, sort_keys=False))
    exp = {"experiment": name, "terrains": terrains, "vehicles": list(vehicles), "planners": ["dsp"],
           "starts": [0], "seeds": [0], "output": "results", "overrides": {"horizon.Tp": 5.0}}
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(exp, sort_keys=False))
    return path


def _runs(out: Path) -> dict[str, Path]:
    return {p.name: p for p in sorted(out.iterdir()) if p.is_dir() and is_complete(p)}


def _metrics(rd: Path) -> dict:
    return json.loads((rd / "metrics.json").read_text())


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("unreach")
    path = _experiment(folder, ["a", "wall.yaml"])
    rc = run_experiment(path, executor="serial", quiet=True)
    return path, folder / "results" / "unreach", rc


def test_unreachable_case_has_its_folder_and_the_others_ran(mixed, capsys):
    path, out, rc = mixed
    assert rc == 0
    runs = _runs(out)
    assert len(runs) == 4
    blocked = {k: rd for k, rd in runs.items() if _metrics(rd).get("status") == UNREACHABLE}
    assert list(blocked) == [k for k in runs if k.startswith("wall-asv-dsp-s0-seed0-")]
    rd = next(iter(blocked.values()))
    m = _metrics(rd)
    assert m["success"] is False and m["run_id"] == rd.name
    assert "wall.yaml: goal: no path from start 0" in m["reason"] and "e = 0.420 m" in m["reason"]
    run = read_run(rd)
    assert run.config["run"] == {"terrain": "wall", "vehicle": "asv", "planner": "dsp", "start": 0, "seed": 0}
    # nothing ran: the start at rest at t = 0, no step
    assert len(run.trajectory) == 1 and len(run.steps) == 0
    assert run.trajectory.iloc[0].tolist() == [0.0, 0.7, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert m["n_steps"] == 0 and m["t_final_s"] == 0.0
    # the other three ran
    for k, other in runs.items():
        if k not in blocked:
            assert "status" not in _metrics(other) and _metrics(other)["n_steps"] > 0
            assert len(read_run(other).trajectory) > 1
    # metrics.csv counts it as a failure
    df = pd.read_csv(out / "metrics.csv")
    assert len(df) == 4
    row = df[df["run_id"] == rd.name].iloc[0]
    assert row["status"] == UNREACHABLE and not bool(row["success"])
    assert df.loc[df["run_id"] != rd.name, "status"].isna().all()


def test_strict_fails_on_an_unreachable_case_and_a_rerun_keeps_it(mixed, capsys):
    path, out, _ = mixed
    before = {k: rd.stat().st_ino for k, rd in _runs(out).items()}
    assert run_experiment(path, executor="serial", quiet=True, strict=True) == 1
    err = capsys.readouterr().err
    assert "1 case(s) unreachable" in err and "wall-asv-dsp-s0-seed0-" in err and "--strict: failing" in err
    assert run_experiment(path, executor="serial", quiet=True) == 0
    assert {k: rd.stat().st_ino for k, rd in _runs(out).items()} == before  # complete: not written again


def test_verify_report_and_worlds_summary_count_it_as_a_failure(mixed, capsys):
    from neuroplan.plots.report import write_report
    from neuroplan.plots.worlds import write_worlds_summary
    from neuroplan.verify import verify_command, verify_run

    _, out, _ = mixed
    rd = next(rd for rd in _runs(out).values() if _metrics(rd).get("status") == UNREACHABLE)
    res = verify_run(read_run(rd))
    assert res.ok and res.unreachable and not res.arrived
    assert res.verdict == "PASS(unreachable)"
    assert any(m.startswith("unreachable: ") and "no path from start 0" in m for m in res.messages)
    assert verify_command([out]) == 0
    assert "PASS(unreachable)" in capsys.readouterr().out

    html = write_report(out).read_text()
    assert ">unreachable</td>" in html and "PASS(unreachable)" in html

    write_worlds_summary(out)
    runs = pd.read_csv(out / "worlds-summary" / "runs.csv")
    row = runs[runs["run_id"] == rd.name].iloc[0]
    assert row["status"] == "failed" and not bool(row["reached_goal"]) and row["failure_reason"] == "no route"
    planners = pd.read_csv(out / "worlds-summary" / "planners.csv")
    asv = planners[planners["vehicle"] == "asv"].iloc[0]
    assert asv["cases"] == 2 and asv["complete"] == 2 and asv["no route"] == 1


def _cli(*args):
    env = {**os.environ, "NEUROPLAN_JIT": "0"}
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          env=env)


@pytest.mark.parametrize("vehicles", [["asv"], ["uwv", "asv"]])
def test_the_same_terrain_alone_stays_bad_input(tmp_path, vehicles):
    path = _experiment(tmp_path, ["wall.yaml"], vehicles, name="alone")
    r = _cli("run", path, "--executor", "serial")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "wall.yaml: goal: no path from start 0" in lines[0]
    assert not (tmp_path / "results").exists()


def test_other_bad_input_beside_a_reachable_terrain_stays_exit_2(tmp_path):
    path = _experiment(tmp_path, ["a", "wall.yaml"])
    inside = {**WALL, "starts": [[2.0, 0.5, 0.0]]}  # inside the wall
    (tmp_path / "wall.yaml").write_text(yaml.safe_dump(inside, sort_keys=False))
    with pytest.raises(ConfigError) as e:
        run_experiment(path, executor="serial", quiet=True)
    assert "starts[0]" in str(e.value) and "inside an inflated obstacle" in str(e.value)
    assert not (tmp_path / "results").exists()


def test_expand_cases_keeps_unreachable_cases_only_when_asked(tmp_path):
    path = _experiment(tmp_path, ["a", "wall.yaml"])
    exp = load_experiment(path)
    with pytest.raises(ConfigError, match="no path from start 0"):
        expand_cases(exp)
    unreachable: dict = {}
    blocked: dict = {}
    cases = expand_cases(exp, unreachable=unreachable, blocked=blocked)
    assert len(cases) == 4 and list(blocked) == [(1, 1, 0)]
    assert len(unreachable) == 1 and next(iter(unreachable)).startswith("wall-asv-dsp-s0-seed0-")


def _sweep(folder: Path, base_terrains: list, grid: dict) -> Path:
    _experiment(folder / "base", base_terrains, ["asv"], name="exp")
    path = folder / "sw.yaml"
    path.write_text(yaml.safe_dump({"base": "base/exp.yaml", "grid": grid}, sort_keys=False))
    return path


def test_sweep_over_terrains_keeps_going(tmp_path):
    from neuroplan.experiments.sweep import SWEEP_CSV, run_sweep

    path = _sweep(tmp_path, ["a"], {"terrains": ["a", "wall.yaml"]})
    assert run_sweep(path, executor="serial", quiet=True) == 0
    out = tmp_path / "base" / "results" / "sw"
    df = pd.read_csv(out / SWEEP_CSV)
    assert len(df) == 2 and df["complete"].all()
    assert df.set_index("terrain")["status"].to_dict()["wall"] == UNREACHABLE
    assert (df.set_index("terrain")["n_steps"].to_dict()["a"]) > 0


def test_sweep_of_one_unreachable_terrain_is_bad_input(tmp_path):
    from neuroplan.experiments.sweep import run_sweep

    path = _sweep(tmp_path, ["wall.yaml"], {"seeds": [0, 1]})
    with pytest.raises(ConfigError) as e:
        run_sweep(path, executor="serial", quiet=True)
    assert "no path from start 0" in str(e.value) and str(e.value).startswith(str(path))
    assert not (tmp_path / "base" / "results").exists()
