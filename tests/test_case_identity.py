"""Case identity and exit codes (SPEC §9, revision 2).

* the same case run in two experiments of different names (one with another planner whose
  settings differ), under the serial, process and Dask executors, lands in a run folder of
  the same name with byte-identical trajectory.csv;
* a case made to crash (the NEUROPLAN_CRASH_CASE test hook) gives exit 1 with the case
  named and its traceback kept in its folder, while the other cases still run;
* a missed goal is a result (exit 0), and a failure only with --strict;
* ``plot`` exits 1 when a figure lacks its runs, 0 with --allow-missing.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from neuroplan.experiments.executors import dask_available

#: a short NDP case: few steps, a small population (the random stream matters: PSO draws)
NDP_OVERRIDES = {"cno.particles": 3, "cno.max_iterations": 2, "horizon.Tp": 3.0}


def _cli(*args, env=None):
    full = {**os.environ, "NEUROPLAN_JIT": "0", **(env or {})}
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          env=full, timeout=600)


def _experiment(tmp: Path, name: str, planners: list[str], overrides: dict, sub: str = "") -> Path:
    folder = tmp / (sub or name)
    folder.mkdir(parents=True, exist_ok=True)
    cfg = {"experiment": name, "terrains": ["quick"], "vehicles": ["uwv"], "planners": planners, "starts": [0],
           "seeds": [0], "output": str(folder / "results"), "overrides": overrides}
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _trajectories(exp_dir: Path, planner: str) -> dict[str, bytes]:
    return {d.name: (d / "trajectory.csv").read_bytes() for d in exp_dir.iterdir()
            if d.is_dir() and f"-{planner}-" in d.name and (d / "COMPLETE").exists()}


def test_same_case_same_bytes_in_any_experiment_and_executor(tmp_path):
    executors = [("alpha", ["ndp"], {}, "serial"), ("beta", ["ndp", "dsp"], {"dsp.n": 7}, "process")]
    if dask_available():
        executors.append(("gamma", ["dsp", "ndp"], {"dsp.n": 5}, "dask"))
    seen = {}
    for name, planners, extra, executor in executors:
        path = _experiment(tmp_path, name, planners, {**NDP_OVERRIDES, **extra})
        proc = _cli("run", path, "--executor", executor, "--jobs", "1")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        seen[name] = _trajectories(path.parent / "results" / name, "ndp")
        assert len(seen[name]) == 1
    first = seen["alpha"]
    for name, traj in seen.items():
        assert traj.keys() == first.keys(), f"{name}: the ndp case got another run id"
        assert traj == first, f"{name}: trajectory.csv differs"


def test_identity_ignores_experiment_output_and_other_planners():
    from neuroplan.config import case_seed, run_id
    base = {"experiment": "a", "run": {"terrain": "t", "vehicle": "uwv", "planner": "dsp", "start": 0, "seed": 1},
            "terrain": {"name": "t", "box": [0, 1, 0, 1]}, "vehicle": {"model": "uwv"}, "horizon": {"h": 0.1},
            "geometry": {"beta": 50.0}, "problem": {"Q": 1.0}, "procedure": {"kappa": 0.1}, "dsp": {"n": 9},
            "neuro": {"rho": 1.0, "margin": 1e-7}, "cno": {"particles": 10, "feas_tol": 1e-3}, "ipopt": {"tol": 1e-8}}
    other = {**base, "experiment": "b", "neuro": {"rho": 2.0, "margin": 0.0}, "cno": {"particles": 3, "feas_tol": 1e-6},
             "ipopt": {"tol": 1e-6}, "terrain": {**base["terrain"], "name": "t"}}
    assert run_id(base) == run_id(other)
    assert case_seed(base).entropy == case_seed(other).entropy
    changed = {**base, "dsp": {"n": 7}}
    assert run_id(changed) != run_id(base)
    ndp = {**base, "run": {**base["run"], "planner": "ndp"}}
    assert run_id({**ndp, "cno": {"particles": 3, "feas_tol": 1e-3}}) != run_id(ndp)
    ipopt = {**base, "run": {**base["run"], "planner": "ipopt"}}
    assert run_id({**ipopt, "cno": {"particles": 3, "feas_tol": 1e-3}}) == run_id(ipopt)  # reads cno.feas_tol only
    assert run_id({**ipopt, "cno": {"particles": 10, "feas_tol": 1e-6}}) != run_id(ipopt)
    # the IPOPT planner's inequalities aim at g <= -neuro.margin (solvers/ipopt.py): it reads that key
    # of neuro alone (issue 36: its identity omitted it, so an override changed results but not the id)
    assert run_id({**ipopt, "neuro": {"rho": 2.0, "margin": 1e-7}}) == run_id(ipopt)
    assert run_id({**ipopt, "neuro": {"rho": 1.0, "margin": 1e-6}}) != run_id(ipopt)


def test_crash_missed_goal_strict_and_plot(tmp_path):
    # DSP is fast and deterministic; Tp = 2 s is too short to reach the goal (a missed goal)
    path = _experiment(tmp_path, "codes", ["dsp"], {"horizon.Tp": 2.0, "dsp.n": 5})
    cfg = yaml.safe_load(path.read_text())
    cfg["vehicles"] = ["uwv", "asv"]
    path.write_text(yaml.safe_dump(cfg))
    exp_dir = path.parent / "results" / "codes"

    crash = _cli("run", path, "--jobs", "1", env={"NEUROPLAN_CRASH_CASE": "quick-asv-dsp"})
    assert crash.returncode == 1, crash.stdout + crash.stderr
    assert "case crashed: quick-asv-dsp-s0-seed0-" in crash.stderr
    crashed = [d for d in exp_dir.iterdir() if d.name.startswith("quick-asv-dsp")]
    assert len(crashed) == 1 and not (crashed[0] / "COMPLETE").exists()
    assert "crash requested by NEUROPLAN_CRASH_CASE" in (crashed[0] / "traceback.txt").read_text()
    assert (exp_dir / next(d.name for d in exp_dir.iterdir() if d.name.startswith("quick-uwv-dsp")) / "COMPLETE").exists()

    ok = _cli("run", path, "--jobs", "1")  # the crashed case runs again; both miss the goal
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "missed the goal" in ok.stderr
    assert not (crashed[0] / "traceback.txt").exists()
    strict = _cli("run", path, "--jobs", "1", "--strict")
    assert strict.returncode == 1 and "--strict" in strict.stderr

    v = _cli("verify", exp_dir)  # missed goals (and DSP's bound ratios) are results
    assert v.returncode == 0, v.stdout + v.stderr
    assert "goal missed" in v.stdout

    p = _cli("plot", exp_dir)  # no NDP runs, no terrain (a)/(d): the figures lack runs
    assert p.returncode == 1 and "no run for" in p.stderr
    p = _cli("plot", exp_dir, "--allow-missing")
    assert p.returncode == 0, p.stderr
    assert (exp_dir / "figures" / "fig10.png").is_file()


@pytest.mark.parametrize("args", [("run", "--executor", "fleet"), ("sweep", "--executor", "fleet")])
def test_unknown_executor_is_bad_input(tmp_path, args):
    path = _experiment(tmp_path, "bad", ["dsp"], {})
    target = path
    if args[0] == "sweep":
        target = tmp_path / "s.yaml"
        target.write_text(yaml.safe_dump({"base": str(path), "grid": {"dsp.n": [5]}}))
    proc = _cli(args[0], target, *args[1:])
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (path.parent / "results").exists()
