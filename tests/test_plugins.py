"""Plugin registries (issue 36 items 1, 2, 6; SPEC §10).

A plugin here is a real (if tiny) distribution: a module and a ``*.dist-info`` folder with
``METADATA`` and ``entry_points.txt`` in a temporary folder put on the path, which
importlib.metadata finds exactly as it finds an installed package (in this process with
``sys.path``, in a ``neuroplan`` subprocess with PYTHONPATH). Checked:

* ``neuroplan plugins`` lists the built-ins and a plugin package's planner and solver with
  its distribution, version and settings;
* a name given twice, a plugin that fails to import, settings that do not check: one line on
  stderr, exit 2, nothing written (``plugins`` and ``run``); an experiment that does not use
  a broken plugin still loads;
* a plugin's settings enter the resolved config, overrides of them are type-checked, and the
  case identity holds them with the distribution name and version; the built-ins' run ids do
  not change when a plugin is installed;
* a solver plugin runs as Procedure 1 under its own name, a planner plugin in the runner's
  loop (neuroplan.sim);
* the plant section enters the identity only when it is non-empty.
"""

from __future__ import annotations

import copy
import importlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

from neuroplan.config import (
    ConfigError,
    Experiment,
    load_experiment,
    load_terrain,
    load_vehicle,
    registry,
    resolve_case,
    run_id,
)
from neuroplan.config.identity import case_identity

ROOT = Path(__file__).resolve().parents[1]

#: a solver plugin (returns the best of its warm starts, scaled: Procedure 1's backup keeps it
#: safe whatever it returns) and a planner plugin (stays at rest), with settings of their own
PLUGIN_SOURCE = '''
import numpy as np

from neuroplan.sim import Planner, PlanStep
from neuroplan.sim.records import StepRecord
from neuroplan.solvers.base import SolveResult


class WarmSolver:
    settings = {"warmsolver": {"shrink": 1.0, "tries": 1, "note": "x"}}
    reads = ("cno.feas_tol",)

    def __init__(self, problem, resolved):
        self.problem = problem
        self.feas_tol = float(resolved["cno"]["feas_tol"])
        self.shrink = float(resolved["warmsolver"]["shrink"])

    def solve(self, pvec, warm, rng, budget_s=None, record=False):
        X = np.clip(np.array([np.asarray(w, float).ravel() for w in warm]), -1, 1) * self.shrink
        f, g, h = self.problem.fgh(X, np.asarray(pvec, float))
        viol = self.problem.violation(g, h)
        i = int(np.argmin(np.where(np.isfinite(viol), viol, np.inf)))
        ok = bool(viol[i] <= self.feas_tol)
        return SolveResult(X[i].copy(), float(f[i]), ok, float(viol[i]), 0, len(X), 0.0, 0.0, False, None,
                           "" if ok else "infeasible")


class StillPlanner(Planner):
    name = "still"
    settings = {"still": {"gain": 0.0}}
    reads = ("geometry",)

    def __init__(self, resolved):
        self.gain = float(resolved["still"]["gain"])

    def plan(self, obs):
        V = self.world.vehicle
        rec = StepRecord(obs.t, obs.phase, obs.waypoint, True, 0.0, 0.0, 0, 0, 0.0)
        return PlanStep(np.zeros((V.n_exec, V.m)) * self.gain, rec)
'''


def make_dist(folder: Path, dist: str, version: str, entry_points: dict, module: str | None = None,
              source: str = PLUGIN_SOURCE) -> Path:
    """A distribution ``dist`` in ``folder``: module ``module`` (if given) and its dist-info."""
    folder.mkdir(parents=True, exist_ok=True)
    if module:
        (folder / f"{module}.py").write_text(source)
    info = folder / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = []
    for group, eps in entry_points.items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in eps.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return folder


@pytest.fixture
def installed(monkeypatch, tmp_path):
    """``install(dist, version, entry_points, module=None, source=...)``: a distribution on
    this process's path (and the registry rescanned); returns its folder."""
    made = []

    def install(dist, version, entry_points, module=None, source=PLUGIN_SOURCE):
        folder = make_dist(tmp_path / f"site{len(made)}", dist, version, entry_points, module, source)
        monkeypatch.syspath_prepend(str(folder))
        importlib.invalidate_caches()
        registry.reset()
        made.append((folder, module))
        return folder

    yield install
    for _, module in made:
        sys.modules.pop(module, None)
    registry.reset()


def _cli(*args, pythonpath: list[Path] = (), cwd=None):
    env = {**os.environ, "NEUROPLAN_JIT": "0",
           "PYTHONPATH": os.pathsep.join([*map(str, pythonpath), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=300, cwd=cwd)


def _experiment(tmp: Path, planners: list[str], overrides: dict | None = None) -> Path:
    path = tmp / "exp.yaml"
    path.write_text(yaml.safe_dump({"experiment": "plug", "terrains": ["quick"], "vehicles": ["uwv"],
                                    "planners": planners, "starts": [0], "output": str(tmp / "results"),
                                    "overrides": overrides or {}}))
    return path


FAKE = {"neuroplan.solvers": {"warm": "np_fake_plugin:WarmSolver"},
        "neuroplan.planners": {"still": "np_fake_plugin:StillPlanner"}}


# ------------------------------------------------------------------------------ listing
def test_plugins_lists_the_builtins_and_a_plugin_package(tmp_path):
    site = make_dist(tmp_path / "site", "np-fake", "1.2.3", FAKE, "np_fake_plugin")
    proc = _cli("plugins", pythonpath=[site])
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for name in ("ndp", "ipopt", "dsp", "cno", "uwv", "asv"):
        assert any(line.split()[:2] == [name, "neuroplan"] for line in out.splitlines()), name
    assert "reads: cno.feas_tol, geometry, ipopt, neuro.margin, problem, procedure" in out
    warm = next(line for line in out.splitlines() if line.split()[:1] == ["warm"])
    assert "np-fake 1.2.3" in warm and "np_fake_plugin:WarmSolver" in warm and "Procedure 1 with it" in warm
    assert "settings warmsolver: shrink = 1.0 (float), tries = 1 (int), note = 'x' (str)" in out
    still = next(line for line in out.splitlines() if line.split()[:1] == ["still"])
    assert "np-fake 1.2.3" in still and "its own loop" in still
    assert "reads: geometry, procedure, still" in out  # the runner reads procedure (the success test)


# ------------------------------------------------------------------------------ bad plugins
BROKEN = {
    "twice": ({"neuroplan.planners": {"dsp": "np_fake_plugin:StillPlanner"}}, PLUGIN_SOURCE,
              "dsp: the name is given twice, by"),
    "import": ({"neuroplan.planners": {"still": "np_fake_plugin:StillPlanner"}}, "raise ImportError('no libfoo.so')",
               "cannot import: ImportError: no libfoo.so"),
    "missing attribute": ({"neuroplan.planners": {"still": "np_fake_plugin:Nope"}}, PLUGIN_SOURCE, "cannot import"),
    "section of neuroplan's": ({"neuroplan.planners": {"still": "np_fake_plugin:StillPlanner"}},
                               PLUGIN_SOURCE.replace('settings = {"still"', 'settings = {"cno"'),
                               "settings.cno: a plugin's own section may not take the name of neuroplan's"),
    "default of no type": ({"neuroplan.solvers": {"warm": "np_fake_plugin:WarmSolver"}},
                           PLUGIN_SOURCE.replace('"note": "x"', '"note": None'),
                           "settings.warmsolver.note: a default is a bool, int, float, string or a list"),
    "read of no key": ({"neuroplan.solvers": {"warm": "np_fake_plugin:WarmSolver"}},
                       PLUGIN_SOURCE.replace('reads = ("cno.feas_tol",)', 'reads = ("cno.nope",)'),
                       "reads: cno.nope: no such key in section cno"),
    "name of no folder": ({"neuroplan.solvers": {"My-Solver": "np_fake_plugin:WarmSolver"}}, PLUGIN_SOURCE,
                          "My-Solver: a planner or solver name is lower-case letters"),
    "negative count": ({"neuroplan.solvers": {"warm": "np_fake_plugin:WarmSolver"}},
                       PLUGIN_SOURCE.replace('"tries": 1', '"tries": -1'), "settings.warmsolver.tries"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_a_broken_plugin_is_one_line_and_exit_2(tmp_path, case):
    eps, source, expected = BROKEN[case]
    site = make_dist(tmp_path / "site", "np-broken", "0.1", eps, "np_fake_plugin", source)
    proc = _cli("plugins", pythonpath=[site])
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert "np-broken" in lines[0] or case == "twice"
    name = next(iter(next(iter(eps.values()))))
    exp = _experiment(tmp_path, ["ndp", name])
    run = _cli("run", exp, "--jobs", "1", pythonpath=[site])
    assert run.returncode == 2, run.stdout + run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], run.stderr
    assert not (tmp_path / "results").exists()


def test_a_broken_plugin_an_experiment_does_not_use_leaves_it_alone(installed, tmp_path):
    installed("np-broken", "0.1", {"neuroplan.planners": {"still": "np_broken_mod:StillPlanner"}}, "np_broken_mod",
              "raise ImportError('no libfoo.so')")
    exp = load_experiment(_experiment(tmp_path, ["dsp"]))
    assert exp.planners == ("dsp",)
    with pytest.raises(ConfigError, match="cannot import"):
        load_experiment(_experiment(tmp_path, ["still"]))


def test_an_unknown_planner_names_the_registered_ones(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_experiment(_experiment(tmp_path, ["ndp", "rrt"]))
    assert str(err.value).endswith("planners[1]: unknown planner 'rrt' (known: dsp, fatrop, ipopt, ndp, cno)")


# ------------------------------------------------------------------------------ settings and identity
def _resolve(path: Path, planner: str) -> dict:
    exp = load_experiment(path)
    return resolve_case(exp, exp.terrains[0], exp.vehicles[0], planner, 0, 0)


def test_plugin_settings_are_resolved_checked_and_in_the_identity(installed, tmp_path):
    installed("np-fake", "1.2.3", FAKE, "np_fake_plugin")
    path = _experiment(tmp_path, ["ndp", "warm"], {"warmsolver.shrink": 0.5})
    warm = _resolve(path, "warm")
    assert warm["warmsolver"] == {"shrink": 0.5, "tries": 1, "note": "x"}
    ident = case_identity(warm)
    assert ident["warmsolver"] == warm["warmsolver"]
    assert ident["plugins"] == {"solvers": ["np-fake", "1.2.3"]}
    # Procedure 1's own reads and the solver's, nothing of the other planners
    assert set(ident) - {"terrain", "vehicle", "horizon", "planner", "start", "seed"} == {
        "geometry", "problem", "procedure", "cno.feas_tol", "warmsolver", "plugins"}
    # the ndp case of the same experiment: the plugin's section is in its config, not its identity
    ndp = _resolve(path, "ndp")
    assert "warmsolver" in ndp and "warmsolver" not in case_identity(ndp) and "plugins" not in case_identity(ndp)
    assert run_id(ndp) == run_id(_resolve(_experiment(tmp_path, ["ndp"]), "ndp"))
    # an override of a plugin's setting is checked against its default like a built-in's
    for bad, msg in (({"warmsolver.tries": 1.5}, "overrides.warmsolver.tries: expected an integer"),
                     ({"warmsolver.note": 3}, "overrides.warmsolver.note: expected a string"),
                     ({"warmsolver.nope": 3}, "overrides.warmsolver.nope: unknown key")):
        with pytest.raises(ConfigError, match=msg):
            load_experiment(_experiment(tmp_path, ["ndp", "warm"], bad))
    # another version of the plugin, or another value of its setting: another case
    other = copy.deepcopy(warm)
    other["warmsolver"]["shrink"] = 0.25
    assert run_id(other) != run_id(warm)
    rid = run_id(warm)
    installed("np-fake", "1.2.4", FAKE, None)  # the same module, a newer distribution first on the path
    assert registry.get("solvers", "warm").version == "1.2.4"
    assert run_id(warm) != rid


def test_two_plugins_declaring_one_section_differently_are_refused(installed, tmp_path):
    installed("np-fake", "1.2.3", FAKE, "np_fake_plugin")
    installed("np-other", "2.0", {"neuroplan.solvers": {"warm2": "np_other_plugin:WarmSolver"}}, "np_other_plugin",
              PLUGIN_SOURCE.replace('"shrink": 1.0', '"shrink": 2.0'))
    with pytest.raises(ConfigError, match="declares settings section 'warmsolver' that planner 'warm'"):
        load_experiment(_experiment(tmp_path, ["warm", "warm2"]))


def test_the_plant_enters_the_identity_only_when_given():
    t, v = load_terrain("quick"), load_vehicle("uwv")
    exp = Experiment("p", (t,), ("quick",), (v,), ("dsp",), None, (0,), Path("/tmp"), {})
    base = resolve_case(exp, t, v, "dsp", 0, 0)
    assert "plant" not in case_identity(base)
    for empty in ({}, None):
        assert run_id({**base, "plant": empty}) == run_id(base)
    plant = {"noise": {"position": 0.01}}
    ident = case_identity({**base, "plant": plant})
    assert ident["plant"] == plant
    assert run_id({**base, "plant": plant}) != run_id(base)


# ------------------------------------------------------------------------------ running plugins
def _tiny(planner: str, path: Path) -> dict:
    r = _resolve(path, planner)
    r["horizon"]["Tp"] = 2 * r["horizon"]["Tc"]  # two receding-horizon steps
    return r


def test_a_solver_plugin_runs_as_procedure_1_and_a_planner_plugin_in_the_runner(installed, tmp_path):
    from neuroplan.planners import make_planner, run_planner
    from neuroplan.planners.procedure import ProcedurePlanner

    installed("np-fake", "1.2.3", FAKE, "np_fake_plugin")
    path = _experiment(tmp_path, ["warm", "still"])
    warm = _tiny("warm", path)
    assert isinstance(make_planner(warm), ProcedurePlanner)
    out = run_planner(warm, np.random.default_rng(0))
    assert len(out.steps) == 2 and np.all(np.isfinite(out.trajectory.to_numpy(float)))
    still = _tiny("still", path)
    assert type(make_planner(still)).__name__ == "StillPlanner"
    # it declares geometry alone; the runner's route and success test read procedure too
    assert set(case_identity(still)) - {"terrain", "vehicle", "horizon", "planner", "start", "seed"} == {
        "geometry", "procedure", "still", "plugins"}
    out = run_planner(still, np.random.default_rng(0))
    z = out.trajectory[["x", "y"]].to_numpy(float)
    assert len(out.steps) == 2 and np.allclose(z, z[0])  # at rest, where it started


def test_a_solver_plugin_reads_nothing_outside_its_identity(installed, tmp_path):
    from test_planner_access import RecordingConfig, outside_identity

    from neuroplan.planners import run_planner

    installed("np-fake", "1.2.3", FAKE, "np_fake_plugin")
    warm = _tiny("warm", _experiment(tmp_path, ["warm"]))
    log: set = set()
    run_planner(RecordingConfig(warm, log), np.random.default_rng(0))
    assert "warmsolver.shrink" in log
    assert outside_identity(log, warm) == []


def test_the_builtins_are_registered_by_neuroplan_itself():
    text = (ROOT / "pyproject.toml").read_text()
    for group in registry.GROUPS.values():
        assert f'[project.entry-points."{group}"]' in text
    for kind, expected in (("planners", {"ndp", "ipopt", "dsp"}), ("solvers", {"cno", "ipopt"}),
                           ("vehicles", {"uwv", "asv"})):
        assert expected <= set(registry.names(kind))
        for name in expected:
            assert registry.get(kind, name).dist == "neuroplan"
    assert registry.planner("ndp").reads() == ("cno", "geometry", "neuro", "problem", "procedure")
    assert registry.planner("dsp").reads() == ("dsp", "geometry", "problem", "procedure")
    assert registry.planner("ipopt").solver.name == "ipopt" and registry.planner("ndp").solver.name == "cno"
    assert registry.bounds_reported("dsp") and not registry.bounds_reported("ndp")
    assert not registry.bounds_reported("some-uninstalled-plugin")


def test_a_plugin_that_raises_during_a_case_crashes_that_case_alone(tmp_path):
    source = PLUGIN_SOURCE + textwrap.dedent('''

        class BoomPlanner(StillPlanner):
            def plan(self, obs):
                raise RuntimeError("boom at t = %g" % obs.t)
        ''')
    eps = {"neuroplan.planners": {"still": "np_fake_plugin:StillPlanner", "boom": "np_fake_plugin:BoomPlanner"}}
    site = make_dist(tmp_path / "site", "np-fake", "1.2.3", eps, "np_fake_plugin", source)
    exp = _experiment(tmp_path, ["dsp", "boom", "still"], {"dsp.n": 5, "horizon.Tp": 2.0})
    proc = _cli("run", exp, "--jobs", "1", "--executor", "serial", pythonpath=[site])
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "case crashed: quick-uwv-boom-s0-seed0-" in proc.stderr
    out = tmp_path / "results" / "plug"
    (boom,) = [d for d in out.iterdir() if d.name.startswith("quick-uwv-boom-")]
    assert not (boom / "COMPLETE").exists() and "RuntimeError: boom at t = 0" in (boom / "traceback.txt").read_text()
    for other in ("dsp", "still"):
        (d,) = [d for d in out.iterdir() if d.name.startswith(f"quick-uwv-{other}-")]
        assert (d / "COMPLETE").exists(), other
    cfg = yaml.safe_load(next(out.glob("quick-uwv-still-*/config.yaml")).read_text())
    assert cfg["still"] == {"gain": 0.0}
    v = _cli("verify", next(out.glob("quick-uwv-still-*")), pythonpath=[site])  # held to every check, bounds too
    assert v.returncode == 0, v.stdout + v.stderr
    assert "PASS" in v.stdout
