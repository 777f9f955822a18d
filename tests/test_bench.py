"""``neuroplan bench``: bank recording and selection, the solvers' common judging, gaps, goals.

Timings are never asserted here (benchmarks live in ``neuroplan bench``); these tests check
that the bench measures what it says it measures (SPEC §9 rev. 2: one feasibility
tolerance, the gap with the floor 1, the violation and kkt columns, warm IPOPT with the
previous solve's multipliers, any subset of solvers).
"""

from __future__ import annotations

import math
import os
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
    # the hard set's selection keeps the first steps (the turn about) as well
    sel3 = dict(bank.select_steps(rec, nx, 8, early=3))
    assert sel3[0] == "first" and sel3[1] == sel3[2] == "early" and sel3[5] == sel3[11] == "switch"
    assert sel3[17] == "terminal" and len(sel3) == 8


def _df(rows):
    return pd.DataFrame(rows, columns=["problem", "vehicle", "solver", "solve_time_s", "objective", "feasible"])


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
    assert harness.BENCH_COLUMNS == ["problem", "vehicle", "solver", "solve_time_s", "objective", "feasible", "gap",
                                     "violation", "kkt"]
    p = g[g.problem == "p"].set_index("solver")["gap"]
    assert p["cno"] == 0.0  # the infeasible 1.0 does not count as the best
    assert p["ipopt_warm"] == pytest.approx(0.1)
    assert p["slsqp_warm"] == pytest.approx(0.5)
    assert np.isnan(p["ipopt_multi10"])
    assert g[g.problem == "q"]["gap"].isna().all()
    assert g["violation"].isna().all() and g["kkt"].isna().all()  # missing columns come as NaN


def test_gap_has_a_floor_of_one():
    """Objectives near zero: rounding is no gap, (J - J_best) / max(|J_best|, 1) (SPEC §9 rev. 2)."""
    df = _df([("p", "uwv", "cno", 0.1, 1e-17, True), ("p", "uwv", "ipopt_warm", 0.1, 3e-15, True),
              ("q", "uwv", "cno", 0.1, 0.03, True), ("q", "uwv", "ipopt_warm", 0.1, 0.0305, True),
              ("r", "uwv", "cno", 0.1, -250.0, True), ("r", "uwv", "ipopt_warm", 0.1, -247.5, True)])
    g = harness.add_gaps(df).set_index(["problem", "solver"])["gap"]
    assert g["p", "ipopt_warm"] == pytest.approx(3e-15 - 1e-17, abs=1e-20) and g["p", "ipopt_warm"] < 1e-12
    assert g["q", "ipopt_warm"] == pytest.approx(5e-4)  # not 1.7% relative to 0.03
    assert g["r", "ipopt_warm"] == pytest.approx(0.01)  # |J_best| > 1: relative to it


def _goal_rows(n=20, cno_off=(0, 1), ipopt_off=(5,), kkt_bad=(0,), cno_t=0.05, ip_t=0.01):
    rows = []
    for i in range(n):
        for s, J, t in (("cno", 1.0 + (0.01 if i in cno_off else 0.0), cno_t),
                        ("ipopt_warm", 1.0 + (0.01 if i in ipopt_off else 0.0), ip_t),
                        ("ipopt_multi10", 1.0, 0.2), ("slsqp_warm", 1.0, 0.02), ("fatrop_warm", 1.0, 0.005),
                        ("fatrop_multi10", 1.0, 0.1)):
            rows.append({"problem": f"p{i:02d}", "vehicle": "uwv", "solver": s, "solve_time_s": t, "objective": J,
                         "feasible": True, "violation": 0.0,
                         "kkt": float("nan") if s == "slsqp_warm" else (1e-3 if i in kkt_bad else 1e-7)})
    return rows


def test_goals_are_issue_14s():
    df = harness.add_gaps(pd.DataFrame(_goal_rows()))
    gl = {name: (ok, meas) for name, ok, meas in report.goals(df)}
    assert list(gl) == ["uwv: CNO violation <= 1e-6 and KKT residual <= 1e-6 on >= 95%",
                        "CNO within 1e-3 of the best on >= 99% of the problems",
                        "uwv: CNO median <= warm IPOPT median", "uwv: CNO p95 <= 2 x warm IPOPT p95",
                        "uwv: CNO median <= fatrop_multi10 median (ten models against ten local solves)",
                        "problems where any solver beats warm IPOPT by more than 1e-3 (informational)"]
    ok, meas = gl["uwv: CNO violation <= 1e-6 and KKT residual <= 1e-6 on >= 95%"]
    assert ok and meas == "95.0% (19/20)"
    ok, meas = gl["CNO within 1e-3 of the best on >= 99% of the problems"]
    assert not ok and meas == "90.0% (18/20)"
    ok, meas = gl["uwv: CNO median <= warm IPOPT median"]
    assert not ok and meas.endswith("(ratio 5.00)")
    ok, meas = gl["uwv: CNO p95 <= 2 x warm IPOPT p95"]
    assert not ok and meas.endswith("(ratio 5.00)")
    ok, meas = gl["uwv: CNO median <= fatrop_multi10 median (ten models against ten local solves)"]
    assert ok and meas == ("50 ms against 100 ms; CNO's median over each solver's: fatrop_warm 10.00, "
                           "fatrop_multi10 0.50, ipopt_warm 5.00, ipopt_multi10 0.25")
    ok, meas = gl["problems where any solver beats warm IPOPT by more than 1e-3 (informational)"]
    assert ok and meas.startswith("1 of 20: p05 (") and "slsqp_warm" in meas
    # a violation above 1e-6 fails the KKT goal even with a small residual
    rows = _goal_rows(kkt_bad=())
    for r in rows[:8]:
        r["violation"] = 2e-6
    gl = {n: (ok, m) for n, ok, m in report.goals(harness.add_gaps(pd.DataFrame(rows)))}
    assert gl["uwv: CNO violation <= 1e-6 and KKT residual <= 1e-6 on >= 95%"] == (False, "90.0% (18/20)")
    # fast enough: median <= warm IPOPT's, p95 <= 2x
    gl = {n: (ok, m) for n, ok, m in report.goals(harness.add_gaps(pd.DataFrame(_goal_rows(cno_t=0.015))))}
    assert not gl["uwv: CNO median <= warm IPOPT median"][0] and gl["uwv: CNO p95 <= 2 x warm IPOPT p95"][0]


def test_an_infeasible_warm_ipopt_is_beaten():
    df = _df([("p", "asv", "ipopt_warm", 0.1, 0.5, False), ("p", "asv", "cno", 0.1, 2.0, True),
              ("q", "asv", "ipopt_warm", 0.1, 2.0, True), ("q", "asv", "cno", 0.1, 1.999, True)])
    beat = report.beats_warm_ipopt(harness.add_gaps(df))
    assert beat == {"p": ["cno"]}  # q: 1e-3 x 2 / 2 = 5e-4, not more than 1e-3


@pytest.mark.parametrize("subset", [("ipopt_warm", "slsqp_warm"), ("cno",), ("ipopt_warm",), ("slsqp_warm",),
                                    ("cno", "ipopt_multi10"), ("cno", "fatrop_multi10"), ("fatrop_warm", "ipopt_warm")])
def test_goals_for_any_subset_of_solvers(subset):
    """Any subset gives goals without a traceback (it was a KeyError in goals())."""
    rows = [r for r in _goal_rows() if r["solver"] in subset]
    df = harness.add_gaps(pd.DataFrame(rows))
    assert list(df.columns) == harness.BENCH_COLUMNS
    names = [g[0] for g in report.goals(df)]
    has_cno, has_ip = "cno" in subset, "ipopt_warm" in subset
    assert any("KKT" in n for n in names) == has_cno
    assert any("within 1e-3" in n for n in names) == has_cno
    assert any("warm IPOPT median" in n for n in names) == (has_cno and has_ip)
    assert any("fatrop_multi10 median" in n for n in names) == (has_cno and "fatrop_multi10" in subset)
    assert any("beats warm IPOPT" in n for n in names) == (has_ip and len(subset) > 1)
    assert len(report.summarise(df)) == len(subset)


@pytest.fixture(scope="module")
def tiny_bank():
    """Problems recorded from a real closed-loop IPOPT run on the quick terrain."""
    resolved = bank._resolved_case("quick", "uwv", 0)
    rec = bank.record_run(resolved)
    assert len(rec) >= 3 and rec[0]["warm"].shape[0] == 1 and rec[1]["warm"].shape[0] == 2
    nx = 5
    sel = [(0, "first"), (1, "regular"), *[(k, t) for k, t in bank.select_steps(rec, nx, 4) if k > 1][:1]]
    probs = [bank.BankProblem(f"quick-uwv-s0-k{k:03d}", "uwv", "quick", 0, k, rec[k]["kind"], tag, 0,
                              rec[k]["pvec"], rec[k]["warm"], "main", rec[k]["lam_g0"], rec[k]["lam_x0"])
             for k, tag in sel]
    probs[-1].set = "hard"  # one of the hard set, to check the split of the report
    return bank.Bank([resolved], probs), rec


@pytest.mark.slow  # the bench on a bank recorded from a closed-loop IPOPT run: make test-slow (CI runs it after make test)
def test_bank_records_the_previous_solves_multipliers(tiny_bank):
    tb, rec = tiny_bank
    assert rec[0]["lam_g0"].size == 0  # the first step has no previous solve
    with_d = [k for k in range(1, len(rec)) if rec[k]["lam_g0"].size]
    assert len(with_d) >= len(rec) // 2  # the IPOPT planner's plans are mostly accepted
    from neuroplan.solvers.ipopt import IpoptSolver
    k = with_d[0]
    prev = rec[k - 1]
    res = harness.apply_settings(tb.runs[0], {})
    P, res, cache = harness._Problems().get(res, prev["kind"], harness._n_facets(5, prev["pvec"]))
    lg, lx = rec[k]["lam_g0"], rec[k]["lam_x0"]
    assert lg.shape == (P.n_g + P.n_h,) and lx.shape == (P.n,) and np.all(np.isfinite(lg))
    assert np.all(lg[:P.n_g] >= 0.0)  # multipliers of g <= 0
    # they are the shift of IPOPT's multipliers at the previous step (the bench's replica of
    # the planner's NLP gives the planner's point, bit for bit)
    x0 = bank.primary_start(np.clip(prev["warm"], -1, 1))
    ref, _, _ = IpoptSolver(P, tb.runs[0])._run(x0, prev["pvec"])
    mine = harness.BenchIpopt(P, tb.runs[0]).run(x0, prev["pvec"])
    assert np.array_equal(ref, mine.x)
    sg, sx = bank.shift_duals(P, mine.lam_g, mine.lam_x, P.vehicle.n_exec)
    assert np.array_equal(sg, lg) and np.array_equal(sx, lx)
    ne, m = P.vehicle.n_exec, P.m
    assert np.array_equal(rec[k]["warm"][-1], np.concatenate([mine.x[ne * m:], np.zeros(ne * m)]))


def test_shift_duals_moves_stagewise_rows_and_keeps_the_end_rows():
    class FakeP:
        K, m = 4, 2
        n_gvel, n_gobs = 4 * 4 - 2, 4  # 4 (4c) rows per sub-step, 2 in the last
    ne = 1
    stages = np.array([0] * 4 + [1] * 4 + [2] * 4 + [3] * 2)
    lam_g = np.arange(14 + 4 + 5, dtype=float) + 1  # vel (14), obs (4), end rows + h (5)
    lam_x = np.arange(8, dtype=float) + 100
    sg, sx = bank.shift_duals(FakeP, lam_g, lam_x, ne, stages)
    assert np.array_equal(sg[:8], lam_g[4:12])  # sub-steps 1, 2 -> 0, 1
    assert np.all(sg[8:14] == 0)  # sub-step 3 has 2 rows, not 4: sub-step 2 starts at 0; the last too
    assert np.array_equal(sg[14:17], lam_g[15:18]) and sg[17] == 0
    assert np.array_equal(sg[18:], lam_g[18:])
    assert np.array_equal(sx[:6], lam_x[2:]) and np.all(sx[6:] == 0)


def test_gvel_stages_follow_the_inputs():
    for terrain, vehicle in (("quick", "uwv"), ("d", "asv")):
        res = harness.apply_settings(bank._resolved_case(terrain, vehicle, 0), {})
        from neuroplan.config import vehicle_from_resolved
        from neuroplan.problems import HorizonProblem
        from neuroplan.vehicles import make_vehicle
        P = HorizonProblem(make_vehicle(vehicle_from_resolved(res)), res["problem"], res["geometry"]["beta"], "navigate")
        st = bank.gvel_stages(P)
        assert st.shape == (P.n_gvel,) and st.min() == 0 and st.max() >= P.K - 2
        assert np.all(np.diff(st) >= 0)  # the rows come sub-step by sub-step
        counts = np.bincount(st, minlength=P.K)
        assert np.all(counts[:-1] == counts[0]) and counts[-1] <= counts[0]  # the last: (4e) may replace rows


@pytest.mark.slow  # the bench on a bank recorded from a closed-loop IPOPT run: make test-slow (CI runs it after make test)
def test_bank_roundtrip_is_exact(tiny_bank, tmp_path):
    tb, _ = tiny_bank
    path = tmp_path / "bank.npz"
    bank.save_bank(tb, path)
    back = bank.load_bank(path)
    assert back.runs == tb.runs and back.layout == bank.BANK_LAYOUT
    for a, b in zip(tb.problems, back.problems, strict=True):
        assert a.problem == b.problem and a.kind == b.kind and a.tag == b.tag and a.set == b.set
        assert np.array_equal(a.pvec, b.pvec) and np.array_equal(a.warm, b.warm)
        assert np.array_equal(a.lam_g0, b.lam_g0) and np.array_equal(a.lam_x0, b.lam_x0)


@pytest.mark.slow  # the bench on a bank recorded from a closed-loop IPOPT run: make test-slow (CI runs it after make test)
def test_run_bank_judges_every_solver_alike(tiny_bank):
    tb, _ = tiny_bank
    df = harness.run_bank(tb, log=None)
    assert list(df.columns) == harness.BENCH_COLUMNS
    assert len(df) == len(tb.problems) * len(harness.SOLVERS)
    for pid, g in df.groupby("problem"):
        assert set(g.solver) == set(harness.SOLVERS)
        assert g.feasible.any(), pid
        assert g.gap.min() == 0.0
        assert (g.gap.dropna() >= 0).all()
        assert (g.solve_time_s > 0).all()
        assert (g.feasible == (g.violation <= 1e-6)).all()  # one tolerance for every solver
        s = g.set_index("solver")
        assert np.isnan(s.at["slsqp_warm", "kkt"])  # SLSQP returns no multipliers
        for name in ("cno", "ipopt_warm", "ipopt_multi10", "fatrop_warm", "fatrop_multi10"):
            assert np.isfinite(s.at[name, "kkt"]) and s.at[name, "kkt"] >= s.at[name, "violation"], (pid, name)
    # recomputing a solver's objective, violation and KKT residual from scratch gives the recorded values
    bp = next(p for p in tb.problems if p.lam_g0.size)
    store = harness._Problems()
    res = harness.apply_settings(tb.runs[0], {})
    P, res, cache = store.get(res, bp.kind, harness._n_facets(5, bp.pvec))
    out = harness.solve_ipopt_warm(P, res, cache, bp.pvec, bp.warm, np.random.default_rng(0), duals=harness.bank_duals(bp))
    J, ok, viol = harness.judge_full(P, out.x, bp.pvec, float(res["cno"]["feas_tol"]))
    row = df[(df.problem == bp.problem) & (df.solver == "ipopt_warm")].iloc[0]
    assert J[0] == pytest.approx(row.objective, rel=1e-9) and bool(ok[0]) == bool(row.feasible)
    assert viol[0] == pytest.approx(row.violation, rel=1e-9, abs=1e-15)
    assert harness.kkt_of(P, out.x, bp.pvec, out.lam, out.mu) == pytest.approx(row.kkt, rel=1e-6, abs=1e-12)
    # IPOPT's solution is a KKT point with its own multipliers (interior point: to about sqrt(tol))
    assert row.kkt <= 1e-4
    # and the dual warm start reaches the same point as the primal-only start
    cold = harness.solve_ipopt_warm(P, res, cache, bp.pvec, bp.warm, np.random.default_rng(0))
    assert P.objective(cold.x, bp.pvec) == pytest.approx(J[0], rel=1e-6)


@pytest.mark.slow  # the bench on a bank recorded from a closed-loop IPOPT run: make test-slow (CI runs it after make test)
def test_any_subset_of_solvers_runs_end_to_end(tiny_bank, tmp_path):
    """``neuroplan bench --solver ipopt_warm --solver slsqp_warm`` (it ended in a KeyError in
    goals()); the summary states the single tolerance and the gap; the hard set is reported
    apart; the scaling study (of CNO) is skipped without CNO."""
    tb, _ = tiny_bank
    bank.save_bank(tb, tmp_path / "bank.npz")
    r = subprocess.run([sys.executable, "-m", "neuroplan.cli", "bench", "--out", str(tmp_path),
                        "--solver", "ipopt_warm", "--solver", "slsqp_warm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    df = pd.read_csv(tmp_path / "bench.csv")
    assert list(df.columns) == harness.BENCH_COLUMNS and set(df.solver) == {"ipopt_warm", "slsqp_warm"}
    hard = pd.read_csv(tmp_path / "bench_hard.csv")
    assert list(hard.columns) == harness.BENCH_COLUMNS
    assert set(df.problem) | set(hard.problem) == {p.problem for p in tb.problems}
    assert set(hard.problem) == {p.problem for p in tb.problems if p.set == "hard"}
    md = (tmp_path / "summary.md").read_text()
    assert "<= 1e-06 (`cno.feas_tol`)" in md and "gap = (J - J_best) / max(|J_best|, 1)" in md
    assert "`problem.bound_margin` = " in md
    assert "## Hard set" in md and "## Goals (hard set)" in md
    assert "beats warm IPOPT by more than 1e-3" in md and "not run" in md and "cno" in md
    assert "KKT residual <= 1e-6 on" not in md  # CNO did not run: its goals are not evaluated
    assert "scaling study and end-to-end NDP runs skipped" in md  # they measure CNO
    assert not (tmp_path / "scaling.csv").exists()
    bc = pd.read_csv(tmp_path / "bank.csv")
    assert {"set", "multipliers"} <= set(bc.columns)


def test_help_names_every_solver():
    """``neuroplan bench --help`` lists every solver ``--solver`` takes (the FATROP rows were
    missing from it); the help is static text, so it is checked against harness.SOLVERS."""
    r = subprocess.run([sys.executable, "-m", "neuroplan.cli", "bench", "--help"], capture_output=True, text=True,
                       env={**os.environ, "COLUMNS": "200"})
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    for s in harness.SOLVERS:
        assert s in text, s


def test_quick_subset_keeps_a_few_of_each_set():
    def bp(i, veh, s):
        return bank.BankProblem(f"p{i}", veh, "a", 0, i, "navigate", "regular", 0, np.zeros(3), np.zeros((1, 2)), s)
    probs = [bp(i, v, s) for i, (v, s) in enumerate([(v, s) for s in ("main", "hard") for v in ("uwv", "asv")
                                                     for _ in range(6)])]
    q = bank._quick_subset(bank.Bank([], probs))
    counts = pd.Series([(p.set, p.vehicle) for p in q.problems]).value_counts()
    assert counts[("main", "uwv")] == 4 and counts[("main", "asv")] == 4
    assert counts[("hard", "uwv")] == 2 and counts[("hard", "asv")] == 2


def test_hard_runs_are_valid_starts():
    """The hard set's starts: inside the U-trap of (b), and the paper's starts turned by pi."""
    from neuroplan.config import load_terrain
    for terrain, vehicle, label, spec, quota in bank.HARD_RUNS:
        pose, s = bank._hard_pose(terrain, spec)
        if label == "trap":
            assert terrain == "b" and s == -1 and 4.3 < pose[0] < 6.0 and 3.3 < pose[1] < 6.7
        else:
            psi0 = load_terrain(terrain).starts[s][2]
            assert abs(math.cos(pose[2] - psi0) + 1.0) < 1e-12  # turned by pi
        resolved = bank._resolved_case(terrain, vehicle, max(s, 0), pose=pose)
        assert resolved["terrain"]["starts"] == [pose] and resolved["run"]["start"] == 0
        assert quota >= bank.HARD_EARLY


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


def test_recorded_problems_get_todays_bounds():
    """A bank recorded with the old back-off and the ASV's u >= -0.002 is benched with today's
    bounds (SPEC's u >= 0, today's back-offs); the bounds do not enter the parameter vectors."""
    from neuroplan.config import load_defaults, load_vehicle
    rec = bank._resolved_case("d", "asv", 0)
    rec["problem"]["bound_margin"] = 0.002
    rec["problem"]["Q"] = 3.0
    rec["vehicle"]["bounds"]["nu_min"] = [-0.002, -0.2, -0.5]
    rec["cno"]["feas_tol"] = 1e-3
    del rec["problem"]["rest_band"]  # a key newer than the recording: today's default
    out = harness.apply_settings(rec, {})
    d = load_defaults()
    for k in harness.BOUND_KEYS:
        assert out["problem"][k] == d["problem"][k]
    assert out["problem"]["bound_margin"] != 0.002 and out["problem"]["rest_band"] == d["problem"]["rest_band"]
    assert out["problem"]["Q"] == 3.0
    assert out["vehicle"]["bounds"] == load_vehicle("asv").to_dict()["bounds"]
    assert out["vehicle"]["bounds"]["nu_min"][0] == 0.0
    assert out["cno"]["feas_tol"] == 1e-6
    assert rec["vehicle"]["bounds"]["nu_min"][0] == -0.002  # the input is not modified



@pytest.mark.slow  # the bench on a bank recorded from a closed-loop IPOPT run: make test-slow (CI runs it after make test)
def test_a_bank_that_does_not_fit_todays_rows_is_found(tiny_bank):
    """Multipliers recorded for other constraint rows (a change of problem (4)'s rows that
    leaves the parameters alone) make the bank misfit: neuroplan bench records it again."""
    import copy
    tb, _ = tiny_bank
    assert harness.bank_misfit(tb) == ""
    bad = copy.deepcopy(tb)
    bp = next(p for p in bad.problems if p.lam_g0.size)
    bp.lam_g0 = np.concatenate([bp.lam_g0, [0.0]])
    why = harness.bank_misfit(bad)
    assert "1 sets of multipliers for other constraint rows" in why and bp.problem in why
    res = harness.apply_settings(bad.runs[0], {})
    P, _, _ = harness._Problems().get(res, bp.kind, harness._n_facets(5, bp.pvec))
    assert harness.bank_duals(bp) is not None and harness.bank_duals(bp, P) is None
    bad.problems[0].pvec = bad.problems[0].pvec[:-1]
    assert "1 parameter vectors of another length" in harness.bank_misfit(bad)


@pytest.mark.slow  # the bench on a bank recorded from a closed-loop IPOPT run: make test-slow (CI runs it after make test)
def test_scaling_rows_for_cno_and_fatrop(tiny_bank):
    """The scaling study (issue 17): CNO against K (M = 10) and M (K = 20), fatrop_warm against K
    (M = 1) beside it, gaps against the best of CNO and the reference solves; the exponents fit."""
    from neuroplan.bench import scaling
    tb, _ = tiny_bank
    raw = scaling.run_scaling(tb, 1, Ks=(10, 20), Ms=(5, 10), log=None)
    assert set(raw.solver) == {"cno", "fatrop_warm"}
    assert set(zip(raw.solver, raw.K, raw.M, strict=True)) == {("cno", 10, 10), ("cno", 20, 10), ("cno", 20, 5),
                                                              ("fatrop_warm", 10, 1), ("fatrop_warm", 20, 1)}
    assert (raw.solve_time_s > 0).all()
    assert raw[raw.K == 20].feasible.all()  # the recorded problems at their own horizon
    tab = scaling.scaling_table(raw)
    assert list(tab.columns[:4]) == ["vehicle", "solver", "K", "M"]
    for solver in ("cno", "fatrop_warm"):
        assert np.isfinite(scaling.growth_exponent(tab, "uwv", "K", solver))
    assert np.isfinite(scaling.growth_exponent(tab, "uwv", "M"))


def test_codegen_table_keeps_the_largest_source_per_vehicle_horizon_and_family():
    from neuroplan.bench import scaling
    rows = [{"vehicle": "uwv", "K": 20, "kind": "navigate", "family": scaling._family(o), "function": f, "bytes": b}
            for o, f, b in [("problem", "derivs", 4_000_000), ("problem", "fgh", 200_000), ("ipopt", "nlp_hess_l", 5_000_000),
                            ("ipopt_warm", "nlp_jac_g", 6_000_000), ("fatrop", "nlp_hess_l", 900_000)]]
    tab = scaling.codegen_table(rows)
    assert tab.to_dict("records") == [
        {"vehicle": "uwv", "K": 20, "family": "cno", "largest": "derivs", "MB": 4.0},
        {"vehicle": "uwv", "K": 20, "family": "fatrop", "largest": "nlp_hess_l", "MB": 0.9},
        {"vehicle": "uwv", "K": 20, "family": "ipopt", "largest": "nlp_jac_g", "MB": 6.0}]
    assert scaling.codegen_table([]).empty
