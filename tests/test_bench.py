"""``neuroplan bench``: bank recording and selection, the solvers' common judging, gaps, goals.

Timings are never asserted here (benchmarks live in ``neuroplan bench``); these tests check
that the bench measures what it says it measures.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from neuroplan.bench import bank, harness, report


def _rec(targets, kinds):
    nx = 5
    out = []
    for t, k in zip(targets, kinds, strict=True):
        p = np.zeros(nx + 3 + 4)
        p[nx:nx + 2] = t
        out.append({"kind": k, "pvec": p, "warm": np.zeros((1, 4))})
    return out, nx


def test_select_steps_keeps_first_switches_terminal_and_fills_quota():
    targets = [(1, 0)] * 5 + [(2, 0)] * 6 + [(3, 1)] * 6 + [(3, 1)] * 5
    kinds = ["navigate"] * 17 + ["terminal"] * 5
    rec, nx = _rec(targets, kinds)
    sel = dict(bank.select_steps(rec, nx, 8))
    assert len(sel) == 8
    assert sel[0] == "first" and sel[5] == "switch" and sel[11] == "switch" and sel[17] == "terminal"
    assert sum(v == "regular" for v in sel.values()) == 4
    # a quota smaller than the special steps keeps the first and the terminal step
    sel2 = dict(bank.select_steps(rec, nx, 3))
    assert len(sel2) == 3 and sel2[0] == "first" and sel2[17] == "terminal"


def test_gaps_are_relative_to_the_best_feasible_result():
    df = pd.DataFrame({
        "problem": ["p"] * 4 + ["q"] * 2,
        "vehicle": ["uwv"] * 6,
        "solver": ["cno", "ipopt_warm", "ipopt_multi10", "slsqp_warm", "cno", "ipopt_warm"],
        "solve_time_s": [0.1] * 6,
        "objective": [2.0, 2.2, 1.0, 3.0, 5.0, 6.0],
        "feasible": [True, True, False, True, False, False],
    })
    g = harness.add_gaps(df)
    assert list(g.columns) == harness.BENCH_COLUMNS
    p = g[g.problem == "p"].set_index("solver")["gap"]
    assert p["cno"] == 0.0  # the infeasible 1.0 does not count as the best
    assert p["ipopt_warm"] == pytest.approx(0.1)
    assert p["slsqp_warm"] == pytest.approx(0.5)
    assert np.isnan(p["ipopt_multi10"])
    assert g[g.problem == "q"]["gap"].isna().all()


def test_goals_report_a_missed_quality_goal():
    rows = []
    for i in range(20):
        for s, J, t in (("cno", 1.0 + (0.01 if i < 2 else 0.0), 0.05), ("ipopt_warm", 1.0, 0.01),
                        ("ipopt_multi10", 1.0, 0.2), ("slsqp_warm", 1.0, 0.02)):
            rows.append({"problem": f"p{i}", "vehicle": "uwv", "solver": s, "solve_time_s": t,
                         "objective": J, "feasible": True})
    df = harness.add_gaps(pd.DataFrame(rows))
    gl = {name: (ok, meas) for name, ok, meas in report.goals(df, {"uwv": 0.5})}
    ok, meas = gl["CNO within 1e-3 of the best on >= 95% of the bank"]
    assert not ok and meas == "90.0%"
    ok, meas = gl["uwv: CNO median <= 10-start IPOPT median"]
    assert ok and meas == "ratio 0.25"
    assert gl["uwv: CNO median <= 0.2 Tc = 100 ms"][0]


@pytest.fixture(scope="module")
def tiny_bank():
    """Two problems recorded from a real closed-loop IPOPT run on the quick terrain."""
    resolved = bank._resolved_case("quick", "uwv", 0)
    rec = bank.record_run(resolved)
    assert len(rec) >= 3 and rec[0]["warm"].shape[0] == 1 and rec[1]["warm"].shape[0] == 2
    nx = 5
    sel = bank.select_steps(rec, nx, 2)
    probs = [bank.BankProblem(f"quick-uwv-s0-k{k:03d}", "uwv", "quick", 0, k, rec[k]["kind"], tag, 0,
                           rec[k]["pvec"], rec[k]["warm"]) for k, tag in sel]
    return bank.Bank([resolved], probs)


def test_bank_roundtrip_is_exact(tiny_bank, tmp_path):
    path = tmp_path / "bank.npz"
    bank.save_bank(tiny_bank, path)
    back = bank.load_bank(path)
    assert back.runs == tiny_bank.runs
    for a, b in zip(tiny_bank.problems, back.problems, strict=True):
        assert a.problem == b.problem and a.kind == b.kind and a.tag == b.tag
        assert np.array_equal(a.pvec, b.pvec) and np.array_equal(a.warm, b.warm)


def test_run_bank_judges_every_solver_alike(tiny_bank):
    df = harness.run_bank(tiny_bank, log=None)
    assert list(df.columns) == harness.BENCH_COLUMNS
    assert len(df) == len(tiny_bank.problems) * len(harness.SOLVERS)
    for pid, g in df.groupby("problem"):
        assert set(g.solver) == set(harness.SOLVERS)
        assert g.feasible.any(), pid
        assert g.gap.min() == 0.0
        assert (g.gap.dropna() >= 0).all()
        assert (g.solve_time_s > 0).all()
    # recomputing a solver's objective from scratch gives the recorded value
    bp = tiny_bank.problems[0]
    store = harness._Problems()
    P, res, cache = store.get(tiny_bank.runs[0], bp.kind, harness._n_facets(5, bp.pvec))
    x = harness.solve_ipopt_warm(P, res, cache, bp.pvec, bp.warm, np.random.default_rng(0))
    J, ok = harness.judge(P, x, bp.pvec, float(res["cno"]["feas_tol"]))
    row = df[(df.problem == bp.problem) & (df.solver == "ipopt_warm")].iloc[0]
    assert J[0] == pytest.approx(row.objective, rel=1e-9) and bool(ok[0]) == bool(row.feasible)


def test_corrupt_bank_is_bad_input(tmp_path):
    (tmp_path / "bank.npz").write_bytes(b"not a bank")
    r = subprocess.run([sys.executable, "-m", "neuroplan.cli", "bench", "--out", str(tmp_path), "--no-scaling"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "bank.npz" in lines[0] and "rebuild-bank" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank.npz"]


def test_settings_use_todays_solver_defaults_and_check_keys():
    from neuroplan.config import ConfigError, load_defaults
    recorded = bank._resolved_case("quick", "uwv", 0)
    recorded["neuro"]["max_steps"] = 999  # as if recorded under older defaults
    recorded["problem"]["Q"] = 7.0        # the recorded problem itself stays as it was
    out = harness.apply_settings(recorded, {"cno.particles": 4})
    assert out["neuro"] == load_defaults()["neuro"]
    assert out["cno"]["particles"] == 4 and out["problem"]["Q"] == 7.0
    assert recorded["neuro"]["max_steps"] == 999  # the input is not modified
    for bad in ({"cno.nope": 1}, {"neuro": 1}, {"cno.particles": "many"}):
        with pytest.raises(ConfigError):
            harness.apply_settings(recorded, bad)
    with pytest.raises(ConfigError):
        harness.parse_settings(["cno.particles"])
