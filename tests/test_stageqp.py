"""The metric projection in stage form (neuroplan/solvers/stageqp.py, issue 17) against the dense
kernel it replaces for long horizons (neuroplan/solvers/kernels.py): on random stage data, whose
dense Jacobians come from the same chain rule the problems use (problems/shooting_derivatives.py), the
same minimiser, value and settled sets; and on a real recorded problem, CNO returns the same
point with either projection."""

from __future__ import annotations

import numpy as np
import pytest

from neuroplan.problems.shooting_derivatives import _project, _sensitivities
from neuroplan.solvers import kernels, stageqp


def _stage_data(rng, M=4, K=7, nx=3, m=2, nr=3, nc=4, nh=2, empty=()):
    """Random stage data and the dense Jacobians they stand for (the chain rule the problems use).
    Stages in ``empty`` have no residual or penalty rows; stage 0's columns of x_{-1} (a
    parameter) are non-zero, as real input-rate rows have them, and the chain drops them."""
    ny = nx + 2 * m
    AB = 0.6 * rng.standard_normal((M, K - 1, nx, nx + m))
    keep = [k for k in range(K) if k not in empty]
    stage = np.array([k for k in keep for _ in range(nr)] + [k for k in keep for _ in range(nc)]
                     + [K - 1] * (nh + 1), np.int64)
    nrt, ng = len(keep) * nr, len(keep) * nc
    block = np.array([0] * nrt + [1] * ng + [2] * nh + [3], np.int64)
    dest = np.concatenate([np.arange(nrt), rng.permutation(ng), np.arange(nh), [0]]).astype(np.int64)
    R = stage.size
    Jy = rng.standard_normal((M, R, ny))
    w_r = np.full(M, 0.7)
    n = K * m
    S = _sensitivities(AB, nx, m)
    Jr, Jg, Jh, gf = np.empty((M, nrt, n)), np.empty((M, ng, n)), np.empty((M, nh, n)), np.empty((M, 1, n))
    _project(S, Jy, stage, dest, block, 0.7, Jr, Jg, Jh, gf)
    return AB, Jy, stage, block, dest, w_r, Jr, Jg, Jh


def _both(rng, rho, lm=1e-3, near=False, **kw):
    AB, Jy, stage, block, dest, w_r, Jr, Jg, Jh = _stage_data(rng, **kw)
    M, ng, n = Jg.shape
    nh = Jh.shape[1]
    grad_f = rng.standard_normal((M, n))
    g = rng.standard_normal((M, ng))
    h = 0.1 * rng.standard_normal((M, nh))
    lam = np.maximum(rng.standard_normal((M, ng)), 0.0)
    mu = rng.standard_normal((M, nh))
    rv = np.full(M, rho)
    lmv = np.full(M, lm)
    X = rng.uniform(-1, 1, (M, n))
    if near:  # inputs at or near their bounds, where the bound set decides
        X[:, ::3] = np.sign(X[:, ::3]) * (1.0 - rng.uniform(0, 1e-3, X[:, ::3].shape))
    lo, hi = -1.0 - X, 1.0 - X
    # dense: B = 2 J_r'J_r, then qp_setup adds rho J_h'J_h and the LM weight
    B = 2.0 * Jr.transpose(0, 2, 1) @ Jr
    c1, gr1, sh1 = np.empty((M, n)), np.empty((M, n)), np.empty((M, ng))
    kernels.qp_setup(B, grad_f, Jg, g, Jh, h, lam, mu, rv, lmv, c1, gr1, sh1)
    out = {}
    sets = np.zeros((M, ng + 2 * n), bool)
    s, dm, it, st = np.zeros((M, n)), np.zeros(M), np.zeros(M, np.int64), np.zeros(M, bool)
    kernels.box_qp(B, c1, Jg, sh1, rv, lo, hi, sets, 50, s, dm, it, st)
    out["dense"] = (s, dm, st, sets, c1, gr1, sh1)
    c2, gr2, sh2, lmw = np.empty((M, n)), np.empty((M, n)), np.empty((M, ng)), np.empty(M)
    G = stageqp.stage_rows(stage, block, AB.shape[1] + 1)
    Q = np.empty((M, AB.shape[1] + 1, Jy.shape[2], Jy.shape[2]))
    stageqp.qp_setup_stages(grad_f, AB, Jy, *G["all"], *G["g"], *G["h"], block, dest, w_r, g, h, lam, mu, rv, lmv, 2.0,
                            c2, gr2, sh2, lmw, Q)
    sets2 = np.zeros((M, ng + 2 * n), bool)
    s2, dm2, it2, st2 = np.zeros((M, n)), np.zeros(M), np.zeros(M, np.int64), np.zeros(M, bool)
    stageqp.box_qp_stages(AB, Jy, *G["all"], *G["g"], block, dest, w_r, 2.0, lmw, Q, c2, sh2, rv, lo, hi, sets2,
                          50, s2, dm2, it2, st2)
    out["stages"] = (s2, dm2, st2, sets2, c2, gr2, sh2)
    # the full metric for reference checks
    Bfull = 2.0 * Jr.transpose(0, 2, 1) @ Jr + rho * Jh.transpose(0, 2, 1) @ Jh + lmw[:, None, None] * np.eye(n)
    return out, Bfull, Jg, rv, lo, hi


SHAPES = {"K7": {}, "K1": {"K": 1}, "K2-no-h": {"K": 2, "nh": 0}, "empty-stages": {"K": 6, "empty": (0, 3)},
          "m1-nx1": {"K": 4, "m": 1, "nx": 1}}


@pytest.mark.parametrize("rho", [1.0, 1e3, 1e6])
@pytest.mark.parametrize("near", [False, True])
@pytest.mark.parametrize("shape", list(SHAPES))
def test_stage_projection_is_the_dense_one(rho, near, shape):
    """The same minimiser (to rounding), value and sets; the stage form's s is the minimiser of
    the dense metric's piecewise quadratic (its projected gradient vanishes); also for the
    shortest horizons, no J_h rows, stages without rows and one input."""
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        out, Bf, Jg, rv, lo, hi = _both(rng, rho, near=near, **SHAPES[shape])
        s1, dm1, st1, sets1, c1, gr1, sh1 = out["dense"]
        s2, dm2, st2, sets2, c2, gr2, sh2 = out["stages"]
        np.testing.assert_allclose(c2, c1, rtol=0, atol=1e-12 * (1 + np.abs(c1).max()))
        np.testing.assert_allclose(gr2, gr1, rtol=0, atol=1e-12 * (1 + np.abs(gr1).max()))
        np.testing.assert_array_equal(sh1, sh2)
        # either kernel may stop on a model at the minimiser (its projected gradient at rounding
        # level, checked below) before its settle test fires (a direction whose slope rounds to
        # >= 0); the sets are compared where both settled
        assert st2.sum() >= st2.size // 2 and st1.sum() >= st1.size // 2
        np.testing.assert_allclose(s2, s1, rtol=0, atol=1e-9)
        np.testing.assert_allclose(dm2, dm1, rtol=1e-8, atol=1e-12)
        both = st1 & st2
        np.testing.assert_array_equal(sets1[both], sets2[both])
        for k in range(s2.shape[0]):
            gm = c2[k] + Bf[k] @ s2[k] + rv[k] * Jg[k].T @ np.maximum(sh2[k] + Jg[k] @ s2[k], 0.0)
            g0 = c2[k] + rv[k] * Jg[k].T @ np.maximum(sh2[k], 0.0)  # the gradient's scale: at s = 0
            pg = np.abs(s2[k] - np.clip(s2[k] - gm, lo[k], hi[k])).max()
            assert pg <= 1e-9 * (1.0 + np.abs(g0).max())


def _setup_inputs(rng, **kw):
    AB, Jy, stage, block, dest, w_r, Jr, Jg, Jh = _stage_data(rng, **kw)
    M, ng, n = Jg.shape
    nh = Jh.shape[1]
    G = stageqp.stage_rows(stage, block, AB.shape[1] + 1)
    g, h = rng.standard_normal((M, ng)), rng.standard_normal((M, nh))
    lam, mu = np.maximum(rng.standard_normal((M, ng)), 0.0), rng.standard_normal((M, nh))
    return AB, Jy, block, dest, w_r, Jr, Jg, Jh, G, g, h, lam, mu


def test_lm_weight_is_the_largest_diagonal_entry():
    """qp_setup_stages' LM weight is lm x the largest diagonal entry of 2 J_r'J_r + rho J_h'J_h +
    rho J_A'J_A, the dense qp_setup's rule, by the backward recursion instead of the matrix."""
    rng = np.random.default_rng(5)
    AB, Jy, block, dest, w_r, Jr, Jg, Jh, G, g, h, lam, mu = _setup_inputs(rng)
    M, ng, n = Jg.shape
    rho = 7.0
    c, gr, sh, lmw = np.empty((M, n)), np.empty((M, n)), np.empty((M, ng)), np.empty(M)
    Q = np.empty((M, AB.shape[1] + 1, Jy.shape[2], Jy.shape[2]))
    stageqp.qp_setup_stages(np.zeros((M, n)), AB, Jy, *G["all"], *G["g"], *G["h"], block, dest, w_r, g, h, lam, mu,
                            np.full(M, rho), np.full(M, 0.01), 2.0, c, gr, sh, lmw, Q)
    for k in range(M):
        A = lam[k] + rho * g[k] > 0
        D = 2.0 * Jr[k].T @ Jr[k] + rho * Jh[k].T @ Jh[k] + rho * Jg[k][A].T @ Jg[k][A]
        assert lmw[k] == pytest.approx(0.01 * np.diag(D).max(), rel=1e-12)


def test_multipliers_and_kkt_parts_in_stage_form():
    """qp_multipliers_stages and kkt_parts_stages give the dense kernels' numbers (to rounding),
    and a non-finite entry of the stage data makes the natural residual NaN."""
    rng = np.random.default_rng(9)
    AB, Jy, block, dest, w_r, Jr, Jg, Jh, G, g, h, lam, mu = _setup_inputs(rng)
    M, ng, n = Jg.shape
    nh = Jh.shape[1]
    rv = np.full(M, 30.0)
    s = rng.uniform(-0.3, 0.3, (M, n))
    out = [np.empty((M, ng)), np.empty((M, nh)), np.empty((M, ng)), np.empty((M, nh))]
    kernels.qp_multipliers(Jg, g, Jh, h, lam, mu, rv, s, out[0], out[1])
    stageqp.qp_multipliers_stages(AB, Jy, *G["gh"], block, dest, g, h, lam, mu, rv, s, out[2], out[3])
    np.testing.assert_allclose(out[2], out[0], rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(out[3], out[1], rtol=1e-12, atol=1e-10)
    grad_f = rng.standard_normal((M, n))
    X = rng.uniform(-1, 1, (M, n))
    a = [np.empty(M) for _ in range(6)]
    kernels.kkt_parts(grad_f, Jg, Jh, g, h, X, lam, mu, a[0], a[1], a[2])
    stageqp.kkt_parts_stages(grad_f, AB, Jy, *G["gh"], block, dest, g, h, X, lam, mu, a[3], a[4], a[5])
    np.testing.assert_allclose(a[3], a[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(a[4], a[1])
    np.testing.assert_array_equal(a[5], a[2])
    Jy[1, G["g"][0][0], 0] = np.nan
    stageqp.kkt_parts_stages(grad_f, AB, Jy, *G["gh"], block, dest, g, h, X, lam, mu, a[3], a[4], a[5])
    assert np.isnan(a[3][1]) and np.isfinite(a[3][[0, 2, 3]]).all()


def _stage_qp(AB, Jy, stage, block, dest, w_r, c, shift, rho, lo, hi, lm=1e-3):
    M, n = c.shape
    ng = shift.shape[1]
    G = stageqp.stage_rows(stage, block, AB.shape[1] + 1)
    Q = np.empty((M, AB.shape[1] + 1, Jy.shape[2], Jy.shape[2]))
    lmw = np.empty(M)
    z = np.zeros((M, n))
    nh = int((block == 2).sum())
    stageqp.qp_setup_stages(z, AB, Jy, *G["all"], *G["g"], *G["h"], block, dest, w_r, shift, np.zeros((M, nh)),
                            np.zeros((M, ng)), np.zeros((M, nh)), rho, np.full(M, lm), 2.0, z.copy(), z.copy(),
                            np.empty((M, ng)), lmw, Q)
    out = (np.zeros((M, n)), np.zeros(M), np.zeros(M, np.int64), np.zeros(M, bool))
    stageqp.box_qp_stages(AB, Jy, *G["all"], *G["g"], block, dest, w_r, 2.0, lmw, Q, c, shift, rho, lo, hi,
                          np.zeros((M, ng + 2 * n), bool), 50, *out)
    return out


def test_nonfinite_stage_data_stay_put():
    """A model whose stage data are not finite returns s = 0 (it stays put, not settled); the
    other models' projections are unaffected."""
    rng = np.random.default_rng(11)
    AB, Jy, stage, block, dest, w_r, Jr, Jg, Jh = _stage_data(rng)
    M, ng, n = Jg.shape
    c, shift = rng.standard_normal((M, n)), rng.standard_normal((M, ng))
    rho = np.full(M, 10.0)
    X = rng.uniform(-1, 1, (M, n))
    ref = _stage_qp(AB, Jy, stage, block, dest, w_r, c, shift, rho, -1.0 - X, 1.0 - X)
    # an inf in a penalty row that is inactive at s = 0 (shift < 0): the LM weight and the stages'
    # fixed weights stay finite, so only the kernel's own check of the stage data catches it
    row = next(r for r in np.flatnonzero(block == 1) if shift[2, dest[r]] < 0.0)
    Jy[2, row, 1] = np.inf
    got = _stage_qp(AB, Jy, stage, block, dest, w_r, c, shift, rho, -1.0 - X, 1.0 - X)
    assert ref[3].all()
    assert not got[3][2] and not got[0][2].any() and got[1][2] == 0.0
    keep = [0, 1, 3]
    np.testing.assert_array_equal(got[0][keep], ref[0][keep])
    assert got[3][keep].all()


@pytest.mark.parametrize("case", ["a-uwv-s0-k000", "d-asv-s1-k004"])
def test_cno_with_either_projection_returns_the_same_point(case, recorded_bank):
    """On a recorded problem stretched to K = 40, CNO with neuro.projection: stages and dense
    (the same random stream) ends at the same point to 1e-6 (the rounding of the two kernels is
    not the same, and the models' paths carry it: 1e-8 apart on d-asv-s1-k004), feasible, with the
    same objective to 1e-9."""
    from neuroplan.bench import harness as H
    from neuroplan.bench.scaling import _resize_warm
    from neuroplan.config import vehicle_from_resolved
    from neuroplan.solvers.cno import CNO
    from neuroplan.vehicles import make_vehicle
    bk = recorded_bank  # (conftest: fails, saying how to re-record it, if missing or of another layout)
    bp = next(p for p in bk.problems if p.problem == case)
    res0 = H.apply_settings(bk.runs[bp.run], {})
    nx = make_vehicle(vehicle_from_resolved(res0)).nx
    P, res, _ = H._Problems().get(res0, bp.kind, H._n_facets(nx, bp.pvec), 40)
    warm = _resize_warm(bp.warm, bp.warm.shape[1], 40 * P.m)
    out = {}
    for mode in ("dense", "stages"):
        cno = CNO(P, dict(res["neuro"], projection=mode), dict(res["cno"]))
        with np.errstate(all="ignore"):
            r = cno.solve(bp.pvec, list(warm), np.random.default_rng(3), 1e9)
        out[mode] = r.x
    np.testing.assert_allclose(out["stages"], out["dense"], rtol=0, atol=1e-6)
    J, ok = H.judge(P, out["stages"], bp.pvec, float(res["cno"]["feas_tol"]))
    J2, ok2 = H.judge(P, out["dense"], bp.pvec, float(res["cno"]["feas_tol"]))
    assert ok[0] and ok2[0]
    assert float(J[0]) == pytest.approx(float(J2[0]), rel=1e-9)
