"""Stage-by-stage derivatives (problem.derivatives: stages, issue 17) against the single-shooting
expressions differentiated as a whole (problem.derivatives: single), on real recorded horizon
problems (results/bench/bank.npz) of both vehicles and both problems, interpreted: the same f,
gradient, residual Jacobian, rows, row Jacobians and Hessian of the Lagrangian to rounding, for
every mode of the rows between the nodes and down to the shortest horizons; and the stage functions' generated code
does not depend on K."""

from __future__ import annotations

import numpy as np
import pytest

from neuroplan.bench import harness as H
from neuroplan.config import vehicle_from_resolved
from neuroplan.problems.codegen import _source
from neuroplan.problems.shooting_derivatives import adjoint_rows, forward_rows, row_groups
from neuroplan.vehicles import make_vehicle

CASES = ["a-uwv-s0-k000", "a-uwv-s0-k054", "d-asv-s1-k004", "d-asv-s1-k026"]


@pytest.fixture(scope="module")
def recorded(recorded_bank):
    bk = recorded_bank  # (conftest: fails, saying how to re-record it, if missing or of another layout)
    out = {bp.problem: (bp, bk.runs[bp.run]) for bp in bk.problems if bp.problem in CASES}
    assert sorted(out) == sorted(CASES)
    return out


def _problem(store, run, bp, K=None, **settings):
    res = H.apply_settings(run, settings)
    if K is not None:  # a horizon of K sub-steps (and at most that executed)
        h = float(res["horizon"]["h"])
        res["horizon"]["Tc"] = min(float(res["horizon"]["Tc"]), (K - 1) * h)
    nx = make_vehicle(vehicle_from_resolved(res)).nx
    P, _, _ = store.get(res, bp.kind, H._n_facets(nx, bp.pvec), K)
    return P


def _agree(P, pvec, rng, M=3):
    """derivs and hessian of both modes at M random points (and random weights) agree to rounding."""
    X = rng.uniform(-1, 1, (M, P.n))
    a, b = P.derivs(X, pvec, mode="single"), P.derivs(X, pvec, mode="stages")
    c = P.derivs(X, pvec, mode="stages", dense=False)  # the stage form alone (the neurodynamic model's, long K)
    assert set(a) == set(b)
    assert set(c) == set(b) - {"J_r", "J_g", "J_h"} | {"AB", "Jy", "w_r"}
    for k in a:
        assert a[k].shape == b[k].shape, k
        scale = max(float(np.abs(a[k]).max()) if a[k].size else 0.0, 1.0)
        np.testing.assert_allclose(b[k], a[k], rtol=0, atol=1e-12 * scale, err_msg=k)
        if k in c:  # f, g, h the same numbers; grad f by the adjoint sweep, to rounding
            np.testing.assert_allclose(c[k], a[k], rtol=0, atol=1e-12 * scale, err_msg=k)
    # the stage form's sweeps are the dense Jacobians' products: J d by the forward sweep and
    # J^T w by the adjoint one, for every row (J_r's unscaled: w_r apart) at random d and w
    SD = P.stagewise_derivatives()
    J = np.concatenate([b["J_r"] / c["w_r"][:, None, None], b["J_g"], b["J_h"]], axis=1)
    rows = []  # the stage rows of J's rows, in J's order (each block's rows by their destination)
    for k in (0, 1, 2):
        rk = np.flatnonzero(SD._row_block == k)
        rk = rk[np.argsort(SD._row_dest[rk])]
        assert np.array_equal(SD._row_dest[rk], np.arange(rk.size))
        rows.append(rk)
    rows = np.concatenate(rows)
    order, ptr = row_groups(SD._row_stage, SD._row_block, P.K, (0, 1, 2))
    D = rng.standard_normal((M, P.n))
    vals = np.zeros((M, c["Jy"].shape[1]))
    forward_rows(c["AB"], c["Jy"], order, ptr, D, SD.nx, SD.m, P.K, vals)
    ref = np.einsum("mrn,mn->mr", J, D)
    np.testing.assert_allclose(vals[:, rows], ref, rtol=0, atol=1e-11 * max(1.0, float(np.abs(ref).max())))
    Wr = np.zeros((M, c["Jy"].shape[1]))
    Wr[:, rows] = rng.standard_normal((M, rows.size))
    out = np.empty((M, P.n))
    adjoint_rows(c["AB"], c["Jy"], order, ptr, Wr, SD.nx, SD.m, P.K, out)
    ref = np.einsum("mrn,mr->mn", J, Wr[:, rows])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-11 * max(1.0, float(np.abs(ref).max())))
    W = np.abs(rng.normal(size=(M, P.n_g)))
    Vh = rng.normal(size=(M, P.n_h))
    Ha, Hb = P.hessian(X, pvec, W, Vh, mode="single"), P.hessian(X, pvec, W, Vh, mode="stages")
    np.testing.assert_allclose(Hb, Ha, rtol=0, atol=1e-12 * max(float(np.abs(Ha).max()), 1.0))
    return a


@pytest.mark.parametrize("case", CASES)
def test_recorded_problems_agree(recorded, case):
    bp, run = recorded[case]
    P = _problem(H._Problems(), run, bp)
    assert P.derivatives == "stages"  # the default
    a = _agree(P, bp.pvec, np.random.default_rng(1))
    assert np.abs(a["J_g"]).max() > 0 and np.abs(a["J_r"]).max() > 0  # not a trivial comparison


@pytest.mark.parametrize("mode", ["none", "unactuated", "all", "all-3", "all-3-rows"])
@pytest.mark.parametrize("case", ["a-uwv-s0-k054", "d-asv-s1-k004"])
def test_short_horizons_every_between_mode(recorded, case, mode):
    """K = 2 (the shortest horizon with a backup: one generic stage and the last), 3 and 5, every
    problem.between_bounds mode (all: the midpoint; all-3: 2 samples inside every sub-step, joined by
    the smooth max; all-3-rows: the same samples, a row each)."""
    bp, run = recorded[case]
    store = H._Problems()
    samples = 3 if mode.startswith("all-3") else 2
    for K in (2, 3, 5):
        P = _problem(store, run, bp, K, **{"problem.between_bounds": mode.split("-")[0],
                                            "problem.between_samples": samples,
                                            "problem.between_sharpness": 0.0 if mode == "all-3-rows" else 2000.0})
        _agree(P, bp.pvec, np.random.default_rng(K), M=2)


def test_no_equality_rows(recorded):
    """A vehicle whose rest at the end is all tolerances (no row of h): the ASV with its surge
    at rest to a tolerance too."""
    bp, run = recorded["d-asv-s1-k004"]
    run = dict(run)
    run["vehicle"] = dict(run["vehicle"], terminal_tol=[[1, 0.005], [2, 0.01]])
    P = _problem(H._Problems(), run, bp, 4)
    assert P.n_h == 0
    _agree(P, bp.pvec, np.random.default_rng(3), M=2)


def test_stage_code_does_not_grow_with_k(recorded):
    bp, run = recorded["d-asv-s1-k004"]
    store = H._Problems()
    srcs = []
    for K in (6, 12):
        S = _problem(store, run, bp, K).stagewise_derivatives()
        srcs.append({k: _source(f, False) for k, f in S.fns.items()})
    assert sorted(srcs[0]) == ["last_d", "last_h", "stage_d", "stage_h"]
    assert srcs[0] == srcs[1]


def test_bad_mode_is_refused(recorded):
    from neuroplan.config.errors import ConfigError
    from neuroplan.problems import HorizonProblem
    bp, run = recorded["a-uwv-s0-k000"]
    with pytest.raises(ConfigError, match="problem.derivatives"):
        H.apply_settings(run, {"problem.derivatives": "dense"})
    res = H.apply_settings(run, {})
    V = make_vehicle(vehicle_from_resolved(res))
    with pytest.raises(ValueError, match="problem.derivatives"):
        HorizonProblem(V, {**res["problem"], "derivatives": "dense"}, res["geometry"]["beta"], bp.kind, max_facets=8)
