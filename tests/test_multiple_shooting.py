"""The stage-wise (multiple-shooting) form of problems (4) and (5) (issue 17), on real recorded
horizon problems (results/bench/bank.npz), interpreted: it is the single-shooting problem itself
(same objective and rows at a rolled-out point, every row once), FATROP solves it to the point
IPOPT finds on the single-shooting form, its multipliers are the single-shooting ones, and its
generated code grows with the horizon only by the sparsity data."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from neuroplan.bench import bank as B
from neuroplan.bench import harness as H
from neuroplan.config import vehicle_from_resolved
from neuroplan.problems.codegen import _source
from neuroplan.problems.multiple_shooting import FATROP_OPTS, StagewiseProblem
from neuroplan.vehicles import make_vehicle

#: per vehicle a navigation problem (a first step: the vehicle at rest) and a terminal one
CASES = ["a-uwv-s0-k000", "a-uwv-s0-k054", "d-asv-s1-k004", "d-asv-s1-k026"]
#: problems on which FATROP (warm) and warm IPOPT reach the same local minimum (measured: on 39
#: of the main bank's 40 ASV problems they do; on d-asv-s1-k004 FATROP stops in another, J 64.09
#: against 55.51)
SAME_MINIMUM = ["a-uwv-s0-k000", "d-asv-s0-k004"]


@pytest.fixture(scope="module")
def problems(recorded_bank):
    bk = recorded_bank  # (conftest: fails, saying how to re-record it, if missing or of another layout)
    store = H._Problems()
    out = {}
    for bp in bk.problems:
        if bp.problem in CASES + SAME_MINIMUM:
            res = H.apply_settings(bk.runs[bp.run], {})
            nx = make_vehicle(vehicle_from_resolved(res)).nx
            P, res, cache = store.get(res, bp.kind, H._n_facets(nx, bp.pvec))
            out[bp.problem] = (bp, P, res, cache)
    assert sorted(out) == sorted(set(CASES + SAME_MINIMUM))
    return out


def _same_problem(P, sw, pvec, rng):
    """At the rolled-out states of random inputs: the same objective, every single-shooting row
    once among the path rows with its value, the equalities where h is, the gaps closed."""
    assert np.array_equal(np.sort(sw.path_ss), np.arange(P.n_g + P.n_h))
    assert np.array_equal(~sw.is_ineq[sw.path_pos], sw.path_ss >= P.n_g)  # h's rows are the equalities
    fg = ca.Function("fg", [sw.w_sym, sw.p_sym], [sw.f_sym, sw.g_sym])
    x = rng.uniform(-1, 1, P.n)
    f, g = fg(sw.lift(x, pvec), pvec)
    f1, g1, h1 = P.fgh(x[None], pvec)
    assert float(f) == pytest.approx(float(f1[0]), rel=1e-12)
    g = np.asarray(g).ravel()
    assert np.abs(g[sw.path_pos] - np.concatenate([g1[0], h1[0]])[sw.path_ss]).max() <= 1e-12
    gaps = np.setdiff1d(np.arange(sw.n_c), sw.path_pos)
    assert gaps.size == P.K * sw.nz and np.all(~sw.is_ineq[gaps]) and np.abs(g[gaps]).max() <= 1e-12


@pytest.mark.parametrize("K", [6])
@pytest.mark.parametrize("mode", ["none", "unactuated", "all", "all-3", "all-3-rows"])
def test_short_horizons_and_every_between_mode(problems, K, mode):
    """The row bookkeeping at the shortest horizon (Tc < T: K > Tc / h = 5) and without (some of)
    the rows between the nodes, for both vehicles and both problems (the parameter vector does not depend on K)."""
    rng = np.random.default_rng(K)
    for case in CASES:
        bp, P0, res, _ = problems[case]
        # all-3: 2 samples inside every sub-step joined by the smooth max; all-3-rows: a row per sample
        res = H.apply_settings(res, {"problem.between_bounds": mode.split("-")[0],
                                     "problem.between_samples": 3 if mode.startswith("all-3") else 2,
                                     "problem.between_sharpness": 0.0 if mode == "all-3-rows" else 2000.0})
        P, _, _ = H._Problems().get(res, bp.kind, P0.max_facets, K)
        assert P.K == K
        _same_problem(P, StagewiseProblem(P), bp.pvec, rng)


@pytest.mark.parametrize("case", CASES)
def test_the_stagewise_form_is_the_same_problem(problems, case):
    bp, P, res, cache = problems[case]
    assert P.kind == ("terminal" if case.endswith(("k054", "k026")) else "navigate")
    sw = StagewiseProblem(P)
    # every single-shooting row (g and h) is one path row of the stage-wise form, once
    assert np.array_equal(np.sort(sw.path_ss), np.arange(P.n_g + P.n_h))
    fg = ca.Function("fg", [sw.w_sym, sw.p_sym], [sw.f_sym, sw.g_sym])
    rng = np.random.default_rng(3)
    for x in (B.primary_start(bp.warm), rng.uniform(-1, 1, P.n)):
        w = sw.lift(x, bp.pvec)
        f, g = fg(w, bp.pvec)
        f, g = float(f), np.asarray(g).ravel()
        f1, g1, h1 = P.fgh(x[None], bp.pvec)
        assert f == pytest.approx(float(f1[0]), rel=1e-12)
        full = np.concatenate([g1[0], h1[0]])
        assert np.abs(g[sw.path_pos] - full[sw.path_ss]).max() <= 1e-12
        gaps = np.setdiff1d(np.flatnonzero(~sw.is_ineq), sw.path_pos)
        assert gaps.size == P.K * sw.nz and np.abs(g[gaps]).max() <= 1e-12  # the rolled-out states close the gaps
    _same_problem(P, sw, bp.pvec, rng)
    b = sw.bounds(bp.pvec, 5e-7)
    assert np.all(b["ubg"][sw.is_ineq] == -5e-7) and np.all(b["lbg"][~sw.is_ineq] == 0.0)
    assert np.array_equal(b["lbx"][sw.iz[0]], b["ubx"][sw.iz[0]])  # z~_0 fixed


@pytest.mark.parametrize("case", SAME_MINIMUM)
def test_fatrop_finds_ipopts_point_with_the_single_shooting_multipliers(problems, case):
    bp, P, res, cache = problems[case]
    feas = float(res["cno"]["feas_tol"])
    fa = H.solve_fatrop_warm(P, res, cache, bp.pvec, bp.warm, None)
    ip = H.solve_ipopt_warm(P, res, cache, bp.pvec, bp.warm, None, duals=H.bank_duals(bp, P))
    J, ok, viol = H.judge_full(P, fa.x, bp.pvec, feas)
    Ji, oki, _ = H.judge_full(P, ip.x, bp.pvec, feas)
    assert ok[0] and oki[0]
    assert abs(J[0] - Ji[0]) / max(abs(Ji[0]), 1.0) <= 1e-6
    # the path rows' multipliers are those of the single-shooting rows: a KKT point there
    # (to FATROP's tolerance on its scaled error, as IPOPT's; a wrong mapping is off by O(1))
    assert H.kkt_of(P, fa.x, bp.pvec, fa.lam, fa.mu) <= 1e-4
    assert np.all(fa.lam >= -1e-9)


def test_generated_code_grows_with_the_horizon_by_its_sparsity_data_only():
    """The stage-wise functions hold each distinct stage once (a mapped loop): from K = 10 to
    30 the largest generated source (the Hessian of the Lagrangian) grows by the sparsity
    patterns and index lists only (measured: ~9 kB per stage for the UWV, 0.8 MB at K = 10),
    where single shooting's grows like K^2 (its K = 20 derivatives: 4 MB of C)."""
    res = H.apply_settings(B._resolved_case("quick", "uwv", 0), {})
    store = H._Problems()
    sizes = {}
    for K in (10, 30):
        P, _, _ = store.get(res, "navigate", 8, K)
        sw = StagewiseProblem(P)
        nlp = {"x": sw.w_sym, "p": sw.p_sym, "f": sw.f_sym, "g": sw.g_sym}
        ref = ca.nlpsol("f", "fatrop", nlp, {**FATROP_OPTS, "equality": [bool(e) for e in ~sw.is_ineq]})
        sizes[K] = {k: len(_source(ref.get_function(k), comments=False)) for k in ref.get_function()}
    for name in sizes[10]:
        assert sizes[30][name] - sizes[10][name] <= 20 * 15_000, (name, sizes[10][name], sizes[30][name])
    assert max(sizes[30].values()) <= 1_500_000
