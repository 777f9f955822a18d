"""The compiled per-step kernels of the neurodynamic model (neuroplan/solvers/kernels.py)
against their definitions, written out in numpy."""

import numpy as np
import pytest

from neuroplan.solvers import kernels


def _qp_data(rng, M=6, n=12, ng=9, rho=10.0):
    A = rng.standard_normal((M, n, n))
    B = A @ A.transpose(0, 2, 1) / n + 0.1 * np.eye(n)
    c = rng.standard_normal((M, n))
    Jg = rng.standard_normal((M, ng, n))
    shift = rng.standard_normal((M, ng))
    X = rng.uniform(-1, 1, (M, n))
    return B, c, Jg, shift, np.full(M, rho), -1.0 - X, 1.0 - X


def _m(B, c, Jg, shift, rho, s):
    """m(s) - m(0) of box_qp's piecewise quadratic, one model."""
    pen = np.maximum(shift + Jg @ s, 0.0)
    return c @ s + 0.5 * s @ B @ s + 0.5 * rho * (pen @ pen - np.maximum(shift, 0.0) @ np.maximum(shift, 0.0))


def _grad_m(B, c, Jg, shift, rho, s):
    return c + B @ s + rho * Jg.T @ np.maximum(shift + Jg @ s, 0.0)


def _box_qp(B, c, Jg, shift, rho, lo, hi, max_iter=50):
    M, n = c.shape
    sets = np.zeros((M, Jg.shape[1] + 2 * n), bool)
    s, dm = np.zeros((M, n)), np.zeros(M)
    iters, settled = np.zeros(M, np.int64), np.zeros(M, bool)
    kernels.box_qp(B, c, Jg, shift, rho, lo, hi, sets, max_iter, s, dm, iters, settled)
    return s, dm, settled


@pytest.mark.parametrize("rho", [1.0, 1e3, 1e6])
def test_box_qp_returns_the_minimiser_and_its_value(rho):
    """s is the minimiser over the box (its projected gradient vanishes: m is strictly convex, so
    that is the unique minimiser), and dm is m(s) - m(0), also where rho is large (the value
    along the line is updated, not recomputed: the kernel that recomputed m(s) lost the pass's
    decrease to rounding at rho = 1e3 on these data and stopped before its sets settled)."""
    rng = np.random.default_rng(7)
    B, c, Jg, shift, rv, lo, hi = _qp_data(rng, rho=rho)
    s, dm, settled = _box_qp(B, c, Jg, shift, rv, lo, hi)
    assert settled.all()
    for k in range(c.shape[0]):
        assert np.all(s[k] >= lo[k]) and np.all(s[k] <= hi[k])
        gm = _grad_m(B[k], c[k], Jg[k], shift[k], rho, s[k])
        pg = np.abs(s[k] - np.clip(s[k] - gm, lo[k], hi[k])).max()
        assert pg <= 1e-9 * (1.0 + np.abs(gm).max())
        m_ref = _m(B[k], c[k], Jg[k], shift[k], rho, s[k])
        assert dm[k] == pytest.approx(m_ref, rel=1e-7, abs=1e-9 * (1 + abs(m_ref)))
        assert dm[k] <= 0.0


def test_qp_setup_and_multipliers_match_their_formulas():
    rng = np.random.default_rng(3)
    M, n, ng, nh = 5, 10, 7, 2
    B0 = rng.standard_normal((M, n, n))
    B0 = B0 @ B0.transpose(0, 2, 1)
    grad_f = rng.standard_normal((M, n))
    Jg, Jh = rng.standard_normal((M, ng, n)), rng.standard_normal((M, nh, n))
    g, h = rng.standard_normal((M, ng)), rng.standard_normal((M, nh))
    lam, mu = np.abs(rng.standard_normal((M, ng))) * (rng.random((M, ng)) < 0.5), rng.standard_normal((M, nh))
    rho, lm = rng.uniform(1, 100, M), rng.uniform(1e-6, 1e-2, M)
    B = B0.copy()
    c, grad, shift = np.empty((M, n)), np.empty((M, n)), np.empty((M, ng))
    kernels.qp_setup(B, grad_f, Jg, g, Jh, h, lam, mu, rho, lm, c, grad, shift)
    r = rho[:, None]
    B_ref = B0 + r[:, :, None] * (Jh.transpose(0, 2, 1) @ Jh)
    c_ref = grad_f + ((mu + r * h)[:, None, :] @ Jh)[:, 0]
    a = np.maximum(lam + r * g, 0.0)
    grad_ref = c_ref + (a[:, None, :] @ Jg)[:, 0]
    diag = np.einsum("mii->mi", B_ref) + r * np.einsum("mgn,mgn,mg->mn", Jg, Jg, a > 0)
    B_ref[:, np.arange(n), np.arange(n)] += (lm * diag.max(axis=1))[:, None]
    np.testing.assert_allclose(B, B_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c, c_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(grad, grad_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(shift, lam / r + g, rtol=1e-14)
    s = rng.uniform(-0.1, 0.1, (M, n))
    lam_p, mu_p = np.empty((M, ng)), np.empty((M, nh))
    kernels.qp_multipliers(Jg, g, Jh, h, lam, mu, rho, s, lam_p, mu_p)
    np.testing.assert_allclose(lam_p, np.maximum(lam + r * (g + (Jg @ s[..., None])[..., 0]), 0.0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mu_p, mu + r * (h + (Jh @ s[..., None])[..., 0]), rtol=1e-12, atol=1e-12)
    # a non-finite entry of the metric is set to 0 (the model then fails its step, not the population)
    B = B0.copy()
    B[1, 2, 3] = np.inf
    kernels.qp_setup(B, grad_f, Jg, g, Jh, h, lam, mu, rho, lm, c, grad, shift)
    assert np.isfinite(B[0]).all() and B[1, 2, 3] == 0.0


def test_kkt_parts_and_merit_match_their_formulas():
    rng = np.random.default_rng(5)
    M, n, ng, nh = 6, 8, 5, 1
    grad_f, X = rng.standard_normal((M, n)), rng.uniform(-1, 1, (M, n))
    Jg, Jh = rng.standard_normal((M, ng, n)), rng.standard_normal((M, nh, n))
    g, h = rng.standard_normal((M, ng)), rng.standard_normal((M, nh))
    lam, mu = np.abs(rng.standard_normal((M, ng))), rng.standard_normal((M, nh))
    f, rho = rng.standard_normal(M), rng.uniform(1, 10, M)
    g[2, 1] = np.nan
    nat, viol, comp = np.empty(M), np.empty(M), np.empty(M)
    kernels.kkt_parts(grad_f, Jg, Jh, g, h, X, lam, mu, nat, viol, comp)
    gl = grad_f + np.einsum("mgn,mg->mn", Jg, lam) + np.einsum("mhn,mh->mn", Jh, mu)
    np.testing.assert_allclose(nat, np.abs(X - np.clip(X - gl, -1, 1)).max(axis=1), rtol=1e-12)
    v_ref = np.maximum(np.maximum(g, 0.0).max(axis=1), np.abs(h).max(axis=1))
    np.testing.assert_allclose(viol, v_ref, rtol=1e-14)  # NaN where g has one (model 2)
    assert np.isnan(viol[2]) and np.isnan(comp[2])
    np.testing.assert_allclose(comp, np.abs(np.minimum(lam, -g)).max(axis=1), rtol=1e-14)
    out = np.empty(M)
    kernels.merit(f, g, h, lam, mu, rho, out)
    r = rho[:, None]
    pg = np.maximum(lam + r * g, 0.0)
    ref = f + ((pg**2).sum(-1) - (lam**2).sum(-1)) / (2 * rho) + (mu * h).sum(-1) + 0.5 * rho * (h**2).sum(-1)
    np.testing.assert_allclose(out, ref, rtol=1e-12)
    assert np.isnan(out[2])


def test_kernels_without_rows_and_with_non_finite_entries():
    """n_g = 0 or n_h = 0; the LM weight's floor; NaN and inf spread as in the numpy code they replace."""
    rng = np.random.default_rng(11)
    M, n = 3, 6
    for ng, nh in ((0, 0), (0, 1), (4, 0)):
        B = np.zeros((M, n, n))
        Jg, Jh = np.zeros((M, ng, n)), np.zeros((M, nh, n))
        g, h = np.zeros((M, ng)), np.zeros((M, nh))
        lam, mu = np.zeros((M, ng)), np.zeros((M, nh))
        grad_f, rho, lm = rng.standard_normal((M, n)), np.ones(M), np.full(M, 2.0)
        c, grad, shift = np.empty((M, n)), np.empty((M, n)), np.empty((M, ng))
        kernels.qp_setup(B, grad_f, Jg, g, Jh, h, lam, mu, rho, lm, c, grad, shift)
        np.testing.assert_array_equal(c, grad_f)
        np.testing.assert_array_equal(grad, grad_f)
        # B = 0 and no penalty rows: the largest diagonal entry is floored at 1e-12
        np.testing.assert_array_equal(B, np.broadcast_to(2e-12 * np.eye(n), (M, n, n)))
        nat, viol, comp = np.empty(M), np.empty(M), np.empty(M)
        X = rng.uniform(-1, 1, (M, n))
        kernels.kkt_parts(grad_f, Jg, Jh, g, h, X, lam, mu, nat, viol, comp)
        np.testing.assert_allclose(nat, np.abs(X - np.clip(X - grad_f, -1, 1)).max(axis=1), rtol=1e-14)
        np.testing.assert_array_equal(viol, 0.0)
        np.testing.assert_array_equal(comp, 0.0)
    ng, nh = 3, 1
    Jg, Jh = rng.standard_normal((M, ng, n)), rng.standard_normal((M, nh, n))
    g, h = rng.standard_normal((M, ng)), rng.standard_normal((M, nh))
    lam, mu = np.zeros((M, ng)), rng.standard_normal((M, nh))
    grad_f, X = rng.standard_normal((M, n)), rng.uniform(-1, 1, (M, n))
    # a NaN in J_g on a row whose multiplier is 0 makes the natural residual NaN (model 0 only)
    Jg[0, 1, 2] = np.nan
    nat, viol, comp = np.empty(M), np.empty(M), np.empty(M)
    kernels.kkt_parts(grad_f, Jg, Jh, g, h, X, lam, mu, nat, viol, comp)
    assert np.isnan(nat[0]) and np.isfinite(nat[1:]).all()
    # lam + rho g NaN: the gradient of L_rho is NaN (numpy's maximum), model 1 only
    B = np.tile(np.eye(n), (M, 1, 1))
    g2 = g.copy()
    g2[1, 0] = np.nan
    Jg[0, 1, 2] = 0.0
    c, grad, shift = np.empty((M, n)), np.empty((M, n)), np.empty((M, ng))
    kernels.qp_setup(B, grad_f, Jg, g2, Jh, h, lam, mu, np.ones(M), np.full(M, 1e-3), c, grad, shift)
    assert np.isnan(grad[1]).all() and np.isfinite(grad[[0, 2]]).all()
    # an inf in J_h: the entries of B it reaches become non-finite and are set to 0 on both sides of the diagonal
    B = np.tile(np.eye(n), (M, 1, 1))
    Jh2 = Jh.copy()
    Jh2[2, 0, 4] = np.inf
    kernels.qp_setup(B, grad_f, Jg, g, Jh2, h, lam, mu, np.ones(M), np.full(M, 1e-3), c, grad, shift)
    assert np.isfinite(B).all()
    np.testing.assert_array_equal(B[2], B[2].T)
    assert B[2, 4, 0] == 0.0 and B[2, 0, 4] == 0.0


def test_box_qp_settles_only_at_the_minimiser_near_the_bounds():
    """Inputs within 5e-4 of a bound put them in the epsilon-active bound set, which the pass moves
    onto the bound; the free variables' step must account for that move, or the next pass sees no
    set change and reports 'settled' off the minimiser (before the fix: 20-36 of 200 models per
    seed settled with a projected gradient up to 8e-3 of the gradient)."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        M, n, ng, rho = 200, 10, 6, 10.0
        A = rng.standard_normal((M, n, n))
        B = A @ A.transpose(0, 2, 1) / n + 0.05 * np.eye(n)
        c, Jg, shift = 3 * rng.standard_normal((M, n)), rng.standard_normal((M, ng, n)), rng.standard_normal((M, ng))
        X = rng.uniform(-1, 1, (M, n))
        near = rng.random((M, n)) < 0.3
        X[near] = np.sign(X[near]) * (1 - rng.uniform(0, 5e-4, near.sum()))
        lo, hi = -1.0 - X, 1.0 - X
        s, dm, settled = _box_qp(B, c, Jg, shift, np.full(M, rho), lo, hi)
        assert settled.mean() > 0.9
        for k in np.flatnonzero(settled):
            gm = _grad_m(B[k], c[k], Jg[k], shift[k], rho, s[k])
            assert np.abs(s[k] - np.clip(s[k] - gm, lo[k], hi[k])).max() <= 1e-9 * (1.0 + np.abs(gm).max())
