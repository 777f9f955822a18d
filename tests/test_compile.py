"""``neuroplan compile`` (issue #38 item 2): everything an experiment needs compiled ahead, so
that its runs compile nothing; the IPOPT planner's stage-wise form by default; one clear line
for bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from neuroplan.experiments.compile import _compile_key

ROOT = Path(__file__).resolve().parents[1]
NEUROPLAN = str(Path(sys.executable).with_name("neuroplan"))


def _experiment(tmp_path: Path, planners, seeds=(0,), vehicles=("uwv",)) -> Path:
    exp = {"experiment": "compile-test", "terrains": [str(ROOT / "terrains" / "quick.yaml")],
           "vehicles": list(vehicles), "planners": list(planners), "starts": [0], "seeds": list(seeds),
           "output": str(tmp_path / "results"), "overrides": {"horizon.Tp": 3.0}}
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(exp))
    return path


def _run(args, env_extra: dict, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_extra}
    return subprocess.run([NEUROPLAN, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=1800)


def test_the_compile_key_ignores_seed_and_plant_only():
    base = {"run": {"terrain": "a", "vehicle": "uwv", "planner": "ipopt", "start": 0, "seed": 0},
            "problem": {"Q": 1.0}, "plant": {}}
    same = {**base, "run": {**base["run"], "seed": 7}, "plant": {"noise": {"position": 0.02}}}
    other_start = {**base, "run": {**base["run"], "start": 1}}
    other_setting = {**base, "problem": {"Q": 2.0}}
    assert _compile_key(base) == _compile_key(same)
    assert _compile_key(base) != _compile_key(other_start)
    assert _compile_key(base) != _compile_key(other_setting)


def test_compile_refuses_a_missing_file_with_one_line(tmp_path):
    r = _run(["compile", str(tmp_path / "nope.yaml")], {}, tmp_path)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nope.yaml" in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "results").exists()


def test_compile_sets_up_every_distinct_case_without_running_it(tmp_path):
    """Interpreted (NEUROPLAN_JIT=0, as the suite runs): the wiring, two seeds one set-up, no run folder."""
    exp = _experiment(tmp_path, ["ipopt", "dsp"], seeds=(0, 1))
    r = _run(["compile", str(exp)], {"NEUROPLAN_JIT": "0"}, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "2 distinct case(s) of 4" in r.stdout
    assert "quick-uwv-ipopt-s0: ready" in r.stdout and "quick-uwv-dsp-s0: ready" in r.stdout
    assert not (tmp_path / "results").exists()


@pytest.mark.slow
def test_after_compile_a_run_compiles_nothing(tmp_path):
    """Compiled, with an empty cache: ``compile`` builds the libraries (and says what it compiles,
    how large, once per machine); the run afterwards finds them all in the cache."""
    exp = _experiment(tmp_path, ["ipopt"])
    env = {"NEUROPLAN_JIT": "1", "NEUROPLAN_CACHE": str(tmp_path / "cache"),
           "NEUROPLAN_COMPILE_LOG": str(tmp_path / "compile.log")}
    c = _run(["compile", str(exp)], env, tmp_path)
    assert c.returncode == 0, c.stderr
    said = [ln for ln in c.stderr.splitlines() if ln.startswith("neuroplan: compiling ")]
    assert said and all("MB of C" in ln and "once per machine" in ln for ln in said)
    assert any("nlpsol-ipopt" in ln for ln in said)  # the stage-wise form's solver, the default
    log = (tmp_path / "compile.log").read_text().splitlines()
    assert len(log) == len(said)
    # the stage-wise form: no generated function of more than a few MB (the single-shooting
    # form's were 14-44 MB)
    assert all(int(ln.split("\t")[1]) < 5_000_000 for ln in log)
    r = _run(["run", str(exp)], env, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "neuroplan: compiling " not in r.stderr
    assert len((tmp_path / "compile.log").read_text().splitlines()) == len(log)
