"""`neuroplan replay`: a run re-run with its own solver and stream, each problem solved by the other solver too."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from neuroplan.bench.replay import STEP_COLUMNS, Replay, replay_run
from neuroplan.config import load_experiment
from neuroplan.experiments.driver import expand_cases, run_case

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The quick terrain's UWV case under the IPOPT planner, NDP and DSP (run folders)."""
    tmp = tmp_path_factory.mktemp("replay")
    cfg = yaml.safe_load((ROOT / "configs" / "quick.yaml").read_text())
    cfg.update(vehicles=["uwv"], planners=["ipopt", "ndp", "dsp"], output=str(tmp / "results"))
    path = tmp / "quick.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = {}
    for case in expand_cases(load_experiment(path)):
        m = run_case(case, str(tmp / "runs"))
        out[case["run"]["planner"]] = tmp / "runs" / m["run_id"]
    return out


def _solving_steps(run_dir: Path) -> pd.DataFrame:
    st = pd.read_csv(run_dir / "steps.csv")
    return st[st["phase"] != "hold"].reset_index(drop=True)


def _spy_budgets(monkeypatch, cls) -> list:
    """The ``budget_s`` of every ``cls.solve`` call from now on (the test's monkeypatch)."""
    seen, solve = [], cls.solve

    def spy(self, pvec, warm, rng, budget_s, record=False):
        seen.append(budget_s)
        return solve(self, pvec, warm, rng, budget_s, record)
    monkeypatch.setattr(cls, "solve", spy)
    return seen


def test_replay_against_its_own_solver_gives_the_runs_plans(runs, monkeypatch):
    # IPOPT is deterministic: the same problem and warm starts give the same plan, so a replay
    # of an IPOPT run against IPOPT must find, at every step, the run's objective and verdict
    from neuroplan.solvers.ipopt import IpoptSolver
    budgets = _spy_budgets(monkeypatch, IpoptSolver)
    rep = replay_run(runs["ipopt"], "ipopt")
    # both IPOPTs (the run's and the other) solve on the run's budget, ipopt.budget_s, not on
    # the Procedure's fallback of one control period (Tc)
    run_budget = float(yaml.safe_load((runs["ipopt"] / "config.yaml").read_text())["ipopt"]["budget_s"])
    assert budgets and set(budgets) == {run_budget}
    st = _solving_steps(runs["ipopt"])
    assert rep.reproduced
    assert tuple(rep.steps.columns) == STEP_COLUMNS and len(rep.steps) == len(st) > 3
    np.testing.assert_array_equal(rep.steps["objective"].to_numpy(float), st["objective"].to_numpy(float))
    np.testing.assert_array_equal(rep.steps["other_objective"].to_numpy(float), st["objective"].to_numpy(float))
    assert list(rep.steps["other_accepted"]) == list(st["accepted"].astype(bool))
    s = rep.summary()
    assert s["other_better"] == 0 and s["run_better"] == 0 and s["same"] == int(st["accepted"].sum())


def test_replay_of_an_ndp_run_reproduces_it_and_judges_ipopts_plans(runs):
    rep = replay_run(runs["ndp"])  # the other solver by default: IPOPT
    st = _solving_steps(runs["ndp"])
    assert rep.other == "ipopt" and rep.reproduced
    np.testing.assert_array_equal(rep.steps["objective"].to_numpy(float), st["objective"].to_numpy(float))
    assert list(rep.steps["accepted"]) == list(st["accepted"].astype(bool))
    assert np.isfinite(rep.steps["other_objective"]).all()
    both = rep.steps["accepted"] & rep.steps["other_accepted"]
    assert both.any()
    gap = rep.steps["gap"].to_numpy(float)
    assert np.isfinite(gap[both.to_numpy()]).all() and np.isnan(gap[~both.to_numpy()]).all()
    # an accepted plan has passed the Procedure's own test: rejected ones name their reason
    assert (rep.steps.loc[~rep.steps["other_accepted"], "other_reason"].str.len() > 0).all()


def test_a_replay_on_a_slower_machine_still_reproduces_the_run(runs, monkeypatch):
    # the run's CNO solves on the run's wall-clock budget (cno.budget_s = 20 s, which its
    # sub-second solves never reach) in the replay too: with every clock reading running 8x
    # fast (a machine 8x slower, or a loaded one), the replay still executes the run. Before
    # the replay gave the Procedure its solver's budget, the run's CNO got the Procedure's
    # fallback, one control period (Tc = 0.5 s), and parted from the run on a loaded machine
    import time

    from neuroplan.solvers import NDPSolver
    budgets = _spy_budgets(monkeypatch, NDPSolver)
    real = time.perf_counter
    t0 = real()
    monkeypatch.setattr(time, "perf_counter", lambda: t0 + 8.0 * (real() - t0))
    rep = replay_run(runs["ndp"], "ipopt")
    monkeypatch.setattr(time, "perf_counter", real)
    run_budget = float(yaml.safe_load((runs["ndp"] / "config.yaml").read_text())["cno"]["budget_s"])
    assert rep.reproduced
    assert budgets and set(budgets) == {run_budget}
    np.testing.assert_array_equal(rep.steps["objective"].to_numpy(float),
                                  _solving_steps(runs["ndp"])["objective"].to_numpy(float))


def test_the_other_solver_leaves_the_runs_stream_alone(runs):
    # CNO beside CNO: had the other one drawn from the run's generator, the run's own CNO
    # would get other random starts and the replay would part from the run
    rep = replay_run(runs["ndp"], "ndp")
    assert rep.reproduced and rep.other == "ndp"
    np.testing.assert_array_equal(rep.steps["objective"].to_numpy(float),
                                  _solving_steps(runs["ndp"])["objective"].to_numpy(float))


@pytest.mark.parametrize("what", ["trajectory", "objective"])
def test_replay_of_a_run_made_by_other_code_says_so(runs, tmp_path, what):
    import shutil
    d = tmp_path / runs["ipopt"].name
    shutil.copytree(runs["ipopt"], d)
    name, col = ("trajectory.csv", "x") if what == "trajectory" else ("steps.csv", "objective")
    df = pd.read_csv(d / name)
    df.loc[1, col] += 1e-6  # as if another version of the planner had made it
    df.to_csv(d / name, index=False)
    assert not replay_run(d, "ipopt").reproduced


def test_summary_counts_which_solver_planned_better():
    steps = pd.DataFrame({"accepted": [True, True, True, False, True], "other_accepted": [True, True, True, True, False],
                          "gap": [0.5, -0.2, 1e-4, np.nan, np.nan], "solve_time_s": [0.1] * 5,
                          "other_solve_time_s": [0.2] * 5})
    s = Replay("r", "ndp", "ipopt", steps, True).summary()
    assert (s["other_better"], s["same"], s["run_better"]) == (1, 1, 1)
    assert (s["accepted"], s["other_accepted"], s["largest_gap"]) == (4, 4, 0.5)


def test_cli_writes_the_table_and_refuses_bad_input(runs, tmp_path):
    out = tmp_path / "rp"
    p = _cli("replay", str(runs["ndp"]), "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert (out / f"{runs['ndp'].name}.csv").is_file() and (out / "summary.csv").is_file()
    assert "1 run(s) replayed; 0 did not reproduce their run" in p.stdout
    import shutil
    old = tmp_path / "old" / runs["ndp"].name  # a run folder of another version: a key it lacks
    shutil.copytree(runs["ndp"], old)
    cfg = yaml.safe_load((old / "config.yaml").read_text())
    del cfg["cno"]["polish_viol"]
    (old / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    for args, fragment in [((str(runs["dsp"]),), "run.planner"), ((str(runs["ndp"]), "--solver", "slsqp"), "--solver"),
                           ((str(tmp_path / "nope"),), "does not exist"), ((str(runs["ndp"]), str(old)), "cno.polish_viol"),
                           ((str(runs["ndp"]), "--out", str(a_file)), "--out")]:
        bad = tmp_path / "bad"
        p = _cli("replay", *args, "--out", str(bad)) if "--out" not in args else _cli("replay", *args)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and fragment in lines[0], p.stderr
        assert not bad.exists() and a_file.read_text() == "x"
