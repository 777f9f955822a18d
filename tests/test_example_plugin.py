"""The example plugin package (issue 36 item 4): examples/neuroplan-example-plugins, installed
with pip as a user would, listed by ``neuroplan plugins``, run beside ndp in an experiment,
verified by ``neuroplan verify``, shown in the report, and passing the conformance battery.

pip installs a copy of the package (built in a temporary folder, so that nothing is written
into the checkout) into a temporary target folder that the ``neuroplan`` subprocesses get on
PYTHONPATH and this process on sys.path: the venv itself is never changed, whether the test
passes or fails. Without ``wheel`` in the venv, ``--no-build-isolation`` cannot build; pip
then builds in isolation, which fetches setuptools from the package index; the test skips if
that cannot reach an index.
"""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from neuroplan.config import registry
from neuroplan.testing import battery as B

#: heavy (minutes on 2 cores): run by `make test-all`, left out of `make test`, which stays under 10 min
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "neuroplan-example-plugins"
DIST = "neuroplan-example-plugins"
OFFLINE = ("Could not find a version", "No matching distribution", "NewConnectionError", "Network is unreachable",
           "Temporary failure in name resolution", "connection")


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The example package installed by pip into a temporary target folder."""
    tmp = tmp_path_factory.mktemp("example")
    src, target = tmp / "src", tmp / "site"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    base = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-input", "--quiet", "--target", str(target)]
    out = None
    for extra in (["--no-build-isolation"], []):
        out = subprocess.run(base + extra + [str(src)], capture_output=True, text=True, timeout=600)
        if out.returncode == 0:
            break
    if out.returncode != 0:
        if any(s in out.stderr for s in OFFLINE):
            pytest.skip(f"pip cannot build the example offline: {out.stderr.strip().splitlines()[-1]}")
        raise AssertionError(out.stdout + out.stderr)
    assert (target / "neuroplan_example_plugins" / "pursuit.py").is_file()
    return target


def _cli(*args, site: Path | None = None, cwd=None) -> subprocess.CompletedProcess:
    env = {**os.environ, "NEUROPLAN_JIT": "0", "PYTHONPATH": os.pathsep.join(
        ([str(site)] if site else []) + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))}
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=900, cwd=cwd)


def test_plugins_lists_the_example_package_once_installed(site):
    out = _cli("plugins", site=site)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    pursuit = next(line for line in lines if line.split()[:1] == ["pursuit"])
    assert f"{DIST} 0.1.0" in pursuit and "neuroplan_example_plugins.pursuit:PurePursuit" in pursuit
    assert "its own loop" in pursuit
    trust = next(line for line in lines if line.split()[:1] == ["trustconstr"])
    assert f"{DIST} 0.1.0" in trust and "Procedure 1 with it" in trust
    assert "settings pursuit: speed = 0.4 (float)" in out.stdout
    assert "settings trustconstr: max_iter = 15 (int), gtol = 1e-08 (float), budget_s = 5.0 (float)" in out.stdout
    # the venv itself does not have it
    bare = _cli("plugins")
    assert bare.returncode == 0 and "pursuit" not in bare.stdout and DIST not in bare.stdout


def test_the_example_plugins_run_beside_ndp_verify_and_report(site, tmp_path):
    exp = tmp_path / "example.yaml"
    exp.write_text(yaml.safe_dump({
        "experiment": "example", "terrains": ["quick"], "vehicles": ["uwv"],
        "planners": ["ndp", "pursuit", "trustconstr"], "starts": [0], "seeds": [0], "output": str(tmp_path / "results"),
        "overrides": {"cno.particles": 4, "cno.max_iterations": 2, "horizon.Tp": 25.0, "pursuit.speed": 0.5}}))
    run = _cli("run", exp, "--jobs", "1", "--executor", "serial", site=site)
    assert run.returncode == 0, run.stdout + run.stderr
    out = tmp_path / "results" / "example"
    dirs = sorted(p.name for p in out.iterdir() if p.is_dir() and (p / "COMPLETE").exists())
    assert [d.split("-")[2] for d in dirs] == ["ndp", "pursuit", "trustconstr"], dirs
    # the plugin's setting and its distribution are in its run's resolved config and identity
    cfg = yaml.safe_load((out / next(d for d in dirs if "-pursuit-" in d) / "config.yaml").read_text())
    assert cfg["pursuit"]["speed"] == 0.5
    metrics = {d.split("-")[2]: yaml.safe_load((out / d / "metrics.json").read_text()) for d in dirs}
    assert metrics["pursuit"]["success"] is True, metrics["pursuit"]  # pure pursuit reaches the goal
    ver = _cli("verify", out, site=site)
    print(ver.stdout)
    assert ver.returncode == 0, ver.stdout + ver.stderr
    rows = [line for line in ver.stdout.splitlines() if line.startswith("quick-uwv-")]
    assert len(rows) == 3 and all(" PASS" in r for r in rows), ver.stdout
    rep = _cli("report", out, site=site)
    assert rep.returncode == 0, rep.stdout + rep.stderr
    html = (out / "report.html").read_text()
    for name in ("pursuit", "trustconstr", "ndp"):
        assert name in html


@pytest.fixture
def installed(site, monkeypatch):
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    registry.reset()
    yield site
    for m in [m for m in sys.modules if m.startswith("neuroplan_example_plugins")]:
        sys.modules.pop(m, None)
    registry.reset()


def test_the_example_plugins_pass_the_battery(installed, tmp_path):
    # the solver: on the battery's horizon problems of the UWV
    factory = registry.get("solvers", "trustconstr").load()
    cases = B.horizon_cases(B.tiny_case("trustconstr", "uwv"))
    B.check_solver_deterministic(factory, cases, "trustconstr")
    B.check_solver_honest(factory, cases, "trustconstr")
    B.check_solver_budget(factory, cases, "trustconstr", settings=("trustconstr.budget_s",))
    B.check_solver_degenerate(factory, cases, "trustconstr")
    # the planner: in closed loop, twice, verified, within budget, and from a start against a wall
    resolved = B.tiny_case("pursuit", "uwv", Tp=20.0)
    run = B.check_planner_deterministic(resolved, tmp_path / "runs")
    B.check_planner_safe(run, "pursuit")
    B.check_planner_budget(run, "pursuit")
    assert B.check_planner_degenerate(B.wall_case(resolved), tmp_path / "wall") == "completed"
    assert B.check_planner_nan(resolved) == "returned"  # it goes on from its own prediction
