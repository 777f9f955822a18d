"""FATROP-MPC, the fourth planner (issue 36 item 5, SPEC §4.5 revision 3): Procedure 1 with the
stage-wise form of problems (4)/(5) solved by CasADi's FATROP (neuroplan/solvers/fatrop.py).

On terrain ``quick`` (functions interpreted, NEUROPLAN_JIT=0 as every test): the solver's point
on recorded receding-horizon problems is feasible to ``cno.feas_tol`` by the single-shooting
problem's own rows, what it reports is what the problem recomputes there, it is a KKT point with
the multipliers it returns and better than the warm starts it was given; its multistart draws
from the run's generator (same seed, same bytes) and stops at the budget; a ``fatrop`` run
through the CLI reaches the goal, passes ``neuroplan verify`` and gives the same trajectory bytes
again; bad ``fatrop.*`` overrides are bad input (exit 2, one line, nothing written).
"""

from __future__ import annotations

import copy
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from neuroplan.config import Experiment, case_seed, load_terrain, load_vehicle, resolve_case
from neuroplan.planners.procedure import run_procedure
from neuroplan.solvers.fatrop import FatropSolver
from neuroplan.solvers.neurodynamics import kkt_residual

#: heavy (minutes on 2 cores): run by `make test-all`, left out of `make test`, which stays under 10 min
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *args], capture_output=True, text=True, cwd=cwd)


def _resolved(vehicle: str, steps: int | None = None, **overrides) -> dict:
    t, v = load_terrain("quick"), load_vehicle(vehicle)
    exp = Experiment("fatrop-test", (t,), ("quick",), (v,), ("fatrop",), None, (0,), Path("/tmp"), dict(overrides))
    resolved = resolve_case(exp, t, v, "fatrop", 0, 0)
    if steps is not None:
        resolved["horizon"]["Tp"] = steps * resolved["horizon"]["Tc"]
    return resolved


class _Recorder:
    """A FatropSolver that keeps every call Procedure 1 makes (problem, pvec, warm starts)."""

    def __init__(self, problem, resolved, calls):
        self.inner = FatropSolver(problem, resolved)
        self.budget_s = self.inner.budget_s
        self.problem, self.calls = problem, calls

    def solve(self, pvec, warm, rng, budget_s, record=False):
        self.calls.append((self.problem, np.array(pvec, float), [np.array(w, float) for w in warm]))
        return self.inner.solve(pvec, warm, rng, budget_s, record)


@pytest.fixture(scope="module", params=["uwv", "asv"])
def recorded(request):
    """Three receding-horizon steps of fatrop on quick: the solves Procedure 1 asked for."""
    resolved = _resolved(request.param, steps=3)
    calls: list = []
    out = run_procedure(resolved, lambda P: _Recorder(P, resolved, calls), np.random.default_rng(case_seed(resolved)))
    assert len(out.steps) == 3 and len(calls) == 3
    return resolved, calls


def test_the_point_is_feasible_by_the_common_test_and_reported_truthfully(recorded):
    resolved, calls = recorded
    feas_tol = float(resolved["cno"]["feas_tol"])
    for P, pvec, warm in calls:
        r = FatropSolver(P, resolved).solve(pvec, warm, np.random.default_rng(0), 20.0)
        f, g, h = P.fgh(r.x[None], pvec)
        viol = float(P.violation(g, h)[0])
        assert r.feasible and r.failure == ""
        assert viol <= feas_tol and r.violation == viol
        assert r.f == pytest.approx(float(f[0]), rel=1e-12, abs=1e-12)
        assert np.all(np.abs(r.x) <= 1.0)


def test_fatrop_solves_the_problem_not_just_returns_a_warm_start(recorded):
    """FATROP's own point (not a warm start): feasible, a KKT point of the single-shooting problem
    (2) with the multipliers it returns, and of lower objective than every feasible warm start."""
    resolved, calls = recorded
    feas_tol = float(resolved["cno"]["feas_tol"])
    for P, pvec, warm in calls:
        s = FatropSolver(P, resolved)
        x, lam, mu, iters, _ = s.nlp.run(warm[-1] if len(warm) > 1 else warm[0], pvec)
        assert iters > 0
        f, g, h = P.fgh(np.vstack([x] + warm), pvec)
        viol = P.violation(g, h)
        assert viol[0] <= feas_tol
        ok = viol[1:] <= feas_tol
        assert ok.any()  # the extended backup is feasible by construction
        assert f[0] < f[1:][ok].min() - 1e-9 * max(1.0, abs(f[0]))
        kkt = float(kkt_residual(P, x[None], pvec, lam[None], mu[None])[0])
        assert kkt <= 1e-4
        r = s.solve(pvec, warm, np.random.default_rng(0), 20.0)
        assert np.array_equal(r.x, x)  # Procedure 1 gets FATROP's point, the best candidate


def test_multistart_draws_from_the_generator_and_keeps_the_budget(recorded):
    resolved, calls = recorded
    P, pvec, warm = calls[0]
    res = copy.deepcopy(resolved)
    res["fatrop"]["multistart"] = 3
    a = FatropSolver(P, res).solve(pvec, warm, np.random.default_rng(7), 20.0)
    b = FatropSolver(P, res).solve(pvec, warm, np.random.default_rng(7), 20.0)
    assert a.evaluations == b.evaluations == 4 and not a.timed_out
    assert a.x.tobytes() == b.x.tobytes() and a.f == b.f
    rng_a, rng_c = np.random.default_rng(7), np.random.default_rng(7)
    FatropSolver(P, res).solve(pvec, warm, rng_a, 20.0)
    c = FatropSolver(P, res).solve(pvec, warm, rng_c, 0.0)  # the budget is spent after the first start
    assert c.evaluations == 1 and c.timed_out and c.feasible
    # the starts are drawn before any is solved: the run's stream does not depend on the clock
    assert rng_c.bit_generator.state == rng_a.bit_generator.state


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fatrop")
    cfg = {"experiment": "fatrop-quick", "terrains": [str(ROOT / "terrains" / "quick.yaml")], "vehicles": ["uwv", "asv"],
           "planners": ["fatrop"], "starts": [0], "seeds": [0], "output": str(tmp / "results")}
    path = tmp / "fatrop-quick.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return tmp, cfg, path, _cli("run", str(path), "--jobs", "1")


def test_a_fatrop_run_reaches_the_goal_and_verifies(cli_run):
    tmp, cfg, path, proc = cli_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    exp_dir = Path(cfg["output"]) / cfg["experiment"]
    runs = sorted(p for p in exp_dir.iterdir() if p.is_dir())
    assert [r.name.split("-")[2] for r in runs] == ["fatrop", "fatrop"]
    import pandas as pd
    m = pd.read_csv(exp_dir / "metrics.csv")
    assert m["success"].all() and (m["fallbacks"] == 0).all(), m.to_string()
    for r in runs:
        conf = yaml.safe_load((r / "config.yaml").read_text())
        assert conf["fatrop"] == yaml.safe_load((ROOT / "configs" / "defaults.yaml").read_text())["fatrop"]
    v = _cli("verify", str(exp_dir))
    assert v.returncode == 0, v.stdout + v.stderr
    assert "2 run(s) verified, 0 failed" in v.stdout


def test_the_same_seed_gives_the_same_bytes(cli_run, tmp_path):
    from neuroplan.config import load_experiment
    from neuroplan.experiments.driver import expand_cases, run_case
    tmp, cfg, path, _ = cli_run
    case = [c for c in expand_cases(load_experiment(path)) if c["run"]["vehicle"] == "uwv"][0]
    m = run_case(case, str(tmp_path))
    first = Path(cfg["output"]) / cfg["experiment"] / m["run_id"]
    assert (first / "trajectory.csv").read_bytes() == (tmp_path / m["run_id"] / "trajectory.csv").read_bytes()


@pytest.mark.parametrize("key, value, why", [("fatrop.tol", -1.0, "fatrop.tol"), ("fatrop.max_iter", 0, "fatrop.max_iter"),
                                             ("fatrop.budget_s", "soon", "fatrop.budget_s"),
                                             ("fatrop.warm", True, "fatrop.warm")])
def test_a_bad_fatrop_setting_is_bad_input(tmp_path, key, value, why):
    cfg = {"experiment": "bad", "terrains": [str(ROOT / "terrains" / "quick.yaml")], "vehicles": ["uwv"],
           "planners": ["fatrop"], "starts": [0], "seeds": [0], "output": str(tmp_path / "results"),
           "overrides": {key: value}}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    proc = _cli("run", str(path), "--jobs", "1")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and why in lines[0], proc.stderr
    assert not (tmp_path / "results").exists()


def test_a_budget_that_pays_for_few_iterations_caps_them(recorded):
    """FATROP cannot be interrupted: the budget caps its iterations by the estimated cost of one
    (FatropNLP.iteration_time); with a budget of two iterations' cost the solve stops after at
    most 2 (FATROP's iteration count includes its iteration 0: 3), where the uncapped solve takes
    more, and returns within 2 x budget + 0.5 s."""
    resolved, calls = recorded
    P, pvec, warm = calls[0]
    s = FatropSolver(P, resolved)
    _, _, _, full_iters, _ = s.nlp.run(warm[-1] if len(warm) > 1 else warm[0], pvec)
    assert full_iters > 3
    budget = 2.5 * s.nlp.iteration_time()
    s.nlp.solver_for(budget)  # built outside the timed solve, as FatropSolver does for fatrop.budget_s
    t0 = time.perf_counter()
    r = s.solve(pvec, warm, np.random.default_rng(0), budget)
    took = time.perf_counter() - t0
    assert 1 <= r.iterations <= 3 and r.evaluations == 1
    assert took <= 2 * budget + 0.5
    assert s.nlp.solver_for(None) is s.nlp.solver and s.nlp.solver_for(1e9) is s.nlp.solver
    # the configured budget: the default pays for max_iter (the cap never binds)
    assert FatropSolver(P, resolved).nlp.solver_for(float(resolved["fatrop"]["budget_s"])) is s.nlp.solver
