"""The neurodynamic model (3) (SPEC §4.1): KKT equilibria, convergence, box invariance.

The problems here are small CasADi problems implementing the interface of
``neuroplan.problems.HorizonProblem`` that the model uses (``n``, ``n_g``, ``n_h``, ``n_r``,
``derivs``, ``fgh``, ``hessian``, ``violation``), so every derivative is exact.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from neuroplan.config import load_defaults
from neuroplan.solvers.neurodynamics import NeurodynamicModel

NEURO = load_defaults()["neuro"]
METRICS = ["gauss_newton", "newton", "identity"]
P0 = np.zeros(1)


class CasadiProblem:
    """min ||r(x, p)||^2 + f_rest(x, p)  s.t.  g(x, p) <= 0, h(x, p) = 0, x in [-1, 1]^n.

    ``residuals``, ``g``, ``h`` map CasADi symbols (x, p) to lists of SX expressions and
    ``f_rest`` to one expression; batches of M candidates go through ``Function.map(M)``
    as in ``neuroplan.problems``.
    """

    def __init__(self, n, residuals, g=None, h=None, f_rest=None, n_p=1):
        x, p = ca.SX.sym("x", n), ca.SX.sym("p", n_p)
        r = ca.vertcat(*residuals(x, p))
        gg = ca.vertcat(*g(x, p)) if g else ca.SX(0, 1)
        hh = ca.vertcat(*h(x, p)) if h else ca.SX(0, 1)
        f = ca.sumsqr(r) + (f_rest(x, p) if f_rest else 0)
        self.n, self.n_r, self.n_g, self.n_h = n, r.numel(), gg.numel(), hh.numel()
        w, v = ca.SX.sym("w", self.n_g), ca.SX.sym("v", self.n_h)
        lag = f + ca.dot(w, gg) + ca.dot(v, hh)
        self._fun = {
            "fgh": ca.Function("fgh", [x, p], [f, gg, hh]),
            "derivs": ca.Function("derivs", [x, p], [f, ca.gradient(f, x), ca.jacobian(r, x), gg,
                                                     ca.jacobian(gg, x), hh, ca.jacobian(hh, x)]),
            "hess": ca.Function("lag_hessian", [x, p, w, v], [ca.hessian(lag, x)[0]]),
        }
        self._maps = {}

    def _eval(self, name, X, pvec, *extra):
        X = np.atleast_2d(np.asarray(X, float))
        M = X.shape[0]
        if (name, M) not in self._maps:
            self._maps[name, M] = self._fun[name].map(M)
        P = np.repeat(np.asarray(pvec, float).reshape(-1, 1), M, axis=1)
        out = self._maps[name, M](X.T, P, *(np.asarray(e, float).reshape(M, -1).T for e in extra))
        out = out if isinstance(out, (list, tuple)) else [out]
        return M, [np.asarray(o.full()) for o in out]

    def fgh(self, X, pvec):
        M, (f, g, h) = self._eval("fgh", X, pvec)
        return f.ravel(), g.T.reshape(M, self.n_g), h.T.reshape(M, self.n_h)

    def derivs(self, X, pvec):
        M, (f, gf, Jr, g, Jg, h, Jh) = self._eval("derivs", X, pvec)
        n = self.n

        def mat(J, rows):  # mapped matrix outputs are concatenated horizontally: (rows, M*n)
            return J.reshape(rows, M, n).transpose(1, 0, 2)

        return {"f": f.ravel(), "grad_f": gf.T.reshape(M, n), "J_r": mat(Jr, self.n_r),
                "g": g.T.reshape(M, self.n_g), "J_g": mat(Jg, self.n_g),
                "h": h.T.reshape(M, self.n_h), "J_h": mat(Jh, self.n_h)}

    def hessian(self, X, pvec, W, Vh):
        M, (H,) = self._eval("hess", X, pvec, W, Vh)
        return H.reshape(self.n, M, self.n).transpose(1, 0, 2)

    def violation(self, g, h):
        v = np.maximum(g, 0).max(axis=-1) if g.shape[-1] else np.zeros(g.shape[:-1])
        if h.shape[-1]:
            v = np.maximum(v, np.abs(h).max(axis=-1))
        return v


def cfg(**kw):
    return dict(NEURO, **kw)


def kkt_residuals(P, X, lam, mu, pvec=P0):
    """(projected Lagrangian gradient, max violation, complementarity, min multiplier) per model."""
    d = P.derivs(X, pvec)
    gl = d["grad_f"] + np.einsum("mgn,mg->mn", d["J_g"], lam) + np.einsum("mhn,mh->mn", d["J_h"], mu)
    pg = np.abs(X - np.clip(X - gl, -1.0, 1.0)).max(axis=1)
    comp = np.abs(lam * d["g"]).max(axis=1)
    return pg, P.violation(d["g"], d["h"]), comp, lam.min(axis=1)


# ----------------------------------------------------------------------------- problems
# Constrained quadratic min ||x - c||^2 s.t. x2 + x3 <= 0.3, x2 - 2 x3 = 0, x in [-1, 1]^3,
# built backwards from its KKT point: x* = (1, 0.2, 0.1) with x1 on its upper bound (box
# multiplier 1), the inequality active with lam* = 0.4 and mu* = 0.3, so that
# c = x* - (lam* a + mu* e)/2 + (0.5, 0, 0) = (1.5, 0.55, 0). Strictly convex with LICQ:
# x*, lam*, mu* is the only KKT point.
C_Q = np.array([1.5, 0.55, 0.0])
X_STAR = np.array([1.0, 0.2, 0.1])
LAM_STAR = np.array([0.4])
MU_STAR = np.array([0.3])


def quadratic():
    return CasadiProblem(3, lambda x, p: [x[i] - C_Q[i] for i in range(3)],
                         g=lambda x, p: [x[1] + x[2] - 0.3], h=lambda x, p: [x[1] - 2 * x[2]])


def double_well():
    """f = (x1^2 - 0.5)^2 + 0.3 x1 + x2^2 (r = (x1^2 - 0.5, x2), f_rest = 0.3 x1) with an
    inactive inequality x1 + x2 <= 1.5 (see test_no_inequalities for why it is there)."""
    return CasadiProblem(2, lambda x, p: [x[0] ** 2 - 0.5, x[1]], f_rest=lambda x, p: 0.3 * x[0],
                         g=lambda x, p: [x[0] + x[1] - 1.5])


def nonconvex():
    """Non-SOS objective part, a nonlinear inequality and a parametrised equality."""
    return CasadiProblem(3, lambda x, p: [x[0] - 0.3 * x[1] - 0.9, 2 * (x[1] + 0.4), x[2] - x[0] * x[1]],
                         f_rest=lambda x, p: 0.4 * ca.sin(3 * x[0]) * ca.cos(2 * x[1]),
                         g=lambda x, p: [x[0] ** 2 + x[1] ** 2 - 0.8, -x[2] - 0.5],
                         h=lambda x, p: [x[0] + x[1] + x[2] - p[0]])


def stiff(g=True):
    """Ill-conditioned least squares (Hessian eigenvalues ~2 to ~2e4), unconstrained minimiser
    inside the box, optionally with an inactive inequality."""
    s, c = np.array([1.0, 10.0, 100.0]), np.array([0.3, -0.5, 0.7])
    return CasadiProblem(3, lambda x, p: [s[i] * (x[i] + 0.2 * x[(i + 1) % 3] - c[i]) for i in range(3)],
                         g=(lambda x, p: [x[0] - 2.0]) if g else None)


# ----------------------------------------------------------------------------- the helper
def test_helper_derivatives_match_finite_differences():
    P = nonconvex()
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (3, 3))
    pv = np.array([0.1])
    d = P.derivs(X, pv)
    f, g, h = P.fgh(X, pv)
    np.testing.assert_allclose(d["f"], f)
    np.testing.assert_allclose(d["g"], g)
    np.testing.assert_allclose(d["h"], h)
    e = 1e-6
    for k in range(3):
        dX = np.zeros_like(X)
        dX[:, k] = e
        fp, gp, hp = P.fgh(X + dX, pv)
        fm, gm, hm = P.fgh(X - dX, pv)
        np.testing.assert_allclose(d["grad_f"][:, k], (fp - fm) / (2 * e), atol=1e-7)
        np.testing.assert_allclose(d["J_g"][:, :, k], (gp - gm) / (2 * e), atol=1e-7)
        np.testing.assert_allclose(d["J_h"][:, :, k], (hp - hm) / (2 * e), atol=1e-7)
    W, V = rng.uniform(0, 1, (3, 2)), rng.uniform(-1, 1, (3, 1))
    H = P.hessian(X, pv, W, V)
    assert H.shape == (3, 3, 3)
    np.testing.assert_allclose(H, H.transpose(0, 2, 1), atol=1e-12)
    # f = ||r||^2 + f_rest: J_r consistent with grad f where f_rest is absent (quadratic)
    Q = quadratic()
    dq = Q.derivs(X, P0)
    r = X - C_Q
    np.testing.assert_allclose(dq["grad_f"], 2 * np.einsum("mrn,mr->mn", dq["J_r"], r), atol=1e-12)


# ----------------------------------------------------------------------------- convergence
# (metric, max_steps, tolerance on x and multipliers, expected upper bound on steps);
# measured on 5 random starts: gauss_newton 14 steps, newton 14, identity 251.
CONVERGENCE = [("gauss_newton", 200, 1e-6, 30), ("newton", 200, 1e-6, 30), ("identity", 3000, 1e-4, 600)]


@pytest.mark.parametrize("metric,max_steps,tol,step_bound", CONVERGENCE)
def test_quadratic_converges_to_known_kkt_point(metric, max_steps, tol, step_bound):
    P = quadratic()
    X0 = np.random.default_rng(0).uniform(-1, 1, (5, 3))
    m = NeurodynamicModel(P, cfg(metric=metric, max_steps=max_steps))
    r = m.run(X0, P0)
    assert r.converged.all(), (metric, r.steps, r.residual)
    assert r.steps <= step_bound, (metric, r.steps)
    np.testing.assert_allclose(r.x, np.broadcast_to(X_STAR, r.x.shape), atol=tol)
    np.testing.assert_allclose(r.lam, np.broadcast_to(LAM_STAR, r.lam.shape), atol=10 * tol)
    np.testing.assert_allclose(r.mu, np.broadcast_to(MU_STAR, r.mu.shape), atol=10 * tol)
    pg, viol, comp, lam_min = kkt_residuals(P, r.x, r.lam, r.mu)
    assert (lam_min >= 0).all()
    assert pg.max() < 10 * tol and viol.max() < tol and comp.max() < tol
    np.testing.assert_allclose(r.f, np.sum((X_STAR - C_Q) ** 2), atol=10 * tol)
    assert r.violation.max() < tol
    assert r.evaluations >= 5 and (r.neuronal_time > 0).all()


@pytest.mark.parametrize("metric", METRICS)
def test_nonconvex_constrained_returns_kkt_point(metric):
    """Non-SOS objective, nonlinear active inequality, equality with a parameter."""
    P = nonconvex()
    pv = np.array([0.1])
    X0 = np.random.default_rng(5).uniform(-1, 1, (6, 3))
    m = NeurodynamicModel(P, cfg(metric=metric, max_steps=3000))
    r = m.run(X0, pv)
    assert r.converged.all()
    pg, viol, comp, lam_min = kkt_residuals(P, r.x, r.lam, r.mu, pv)
    ptol = 1e-5 if metric == "identity" else 1e-6
    assert pg.max() < ptol, pg
    assert viol.max() < 1e-6 and comp.max() < 1e-6 and (lam_min >= 0).all()
    # the circle constraint is active there (it is the reason lam > 0)
    assert (r.lam[:, 0] > 1e-3).all()


@pytest.mark.parametrize("metric", METRICS)
def test_double_well_each_basin_reaches_its_stationary_point(metric):
    """From either side of the barrier the model settles at a minimiser (roots of
    f'(x1) = 4 x1^3 - 2 x1 + 0.3, x2 = 0), with the metric ones on the start's own side.
    The identity metric's first full step from x1 = 0.9 is x1 - f'(0.9) = -0.516, which
    lowers the merit, so it jumps the barrier: the Euler discretisation is not basin-preserving."""
    roots = np.sort(np.roots([4.0, 0.0, -2.0, 0.3]).real)  # left min, barrier, right min
    P = double_well()
    X0 = np.array([[0.6, 0.3], [0.9, -0.8], [-0.2, 0.9], [-1.0, 1.0]])
    r = NeurodynamicModel(P, cfg(metric=metric, max_steps=500)).run(X0, P0)
    assert r.converged.all()
    np.testing.assert_allclose(r.x[:, 1], 0.0, atol=1e-5)
    dist = np.abs(r.x[:, :1] - roots[[0, 2]][None, :])  # (4, 2) distance to either minimum
    assert (dist.min(axis=1) < 1e-5).all(), r.x
    if metric != "identity":
        np.testing.assert_allclose(r.x[:, 0], [roots[2], roots[2], roots[0], roots[0]], atol=1e-5)


def test_population_models_are_independent():
    """Batching M models together gives each model the run it would have alone."""
    P = quadratic()
    X0 = np.random.default_rng(3).uniform(-1, 1, (4, 3))
    for metric in METRICS:
        m = NeurodynamicModel(P, cfg(metric=metric, max_steps=400))
        rb = m.run(X0, P0)
        for i in range(4):
            ri = m.run(X0[i:i + 1], P0)
            np.testing.assert_allclose(ri.x[0], rb.x[i], atol=1e-12)
            np.testing.assert_allclose(ri.lam[0], rb.lam[i], atol=1e-12)
            assert ri.neuronal_time[0] == rb.neuronal_time[i]


# ----------------------------------------------------------------------------- equilibria
@pytest.mark.parametrize("metric", METRICS)
def test_kkt_point_is_an_equilibrium(metric):
    """Started at (x*, lam*, mu*) the model stays there (tol = 0: it keeps stepping until its
    residual is exactly zero or the budget is spent)."""
    P = quadratic()
    M = 2
    X, L, U = (np.repeat(v[None], M, axis=0) for v in (X_STAR, LAM_STAR, MU_STAR))
    # (margin 0: with a margin the equilibria are the KKT points of (2) with g <= -margin)
    r = NeurodynamicModel(P, cfg(metric=metric, tol=0.0, max_steps=10, margin=0.0)).run(X, P0, L, U, record=True)
    # Gauss-Newton/Newton: exactly still (residual 0 after one step of 3e-17). Identity: rounding
    # noise amplified by the penalty curvature (rho = 100) drifts by ~2e-10 in 10 steps.
    tol = 1e-12 if metric != "identity" else 1e-8
    assert np.abs(r.trace["x"] - X_STAR).max() < tol
    assert np.abs(r.x - X_STAR).max() < tol
    assert np.abs(r.lam - LAM_STAR).max() < 100 * tol
    assert np.abs(r.mu - MU_STAR).max() < 100 * tol
    # with the default tolerance the KKT point is recognised at once
    r1 = NeurodynamicModel(P, cfg(metric=metric, margin=0.0)).run(X, P0, L, U)
    assert r1.converged.all() and r1.steps == 0  # recognised before any Euler step
    np.testing.assert_array_equal(r1.x, X)


@pytest.mark.parametrize("metric", METRICS)
def test_non_kkt_points_move(metric):
    P = quadratic()
    m = NeurodynamicModel(P, cfg(metric=metric, max_steps=5))
    # a feasible point that is not stationary: the primal layer moves
    x0 = np.zeros((1, 3))
    r = m.run(x0, P0, LAM_STAR[None], MU_STAR[None], record=True)
    # x0 is no KKT point, by hand: grad L(0) = 2 (0 - c) + lam* a + mu* e = (-3, -0.4, -0.2),
    # so the natural residual ||0 - P_box(0 - grad L)||_inf = 1; the model sees that at step 0
    # (g(0) = -0.3 <= 0 and h(0) = 0: no violation; complementarity 0.4 * 0.3 = 0.12 < 1) ...
    assert r.trace["residual"][0, 0] == pytest.approx(1.0)
    assert r.steps >= 1 and r.residual[0] < 0.1  # ... and moves toward x* (residual 1 -> < 0.1)
    assert np.abs(r.x - x0).max() > 0.1
    # x* with wrong multipliers is not an equilibrium of the joint state: the duals move
    # (the primal layer first moves to the penalty solution, ~3.5e-3 away, and comes back as
    # the dual layer converges to lam*, mu*)
    m = NeurodynamicModel(P, cfg(metric=metric, max_steps=50))
    r = m.run(X_STAR[None], P0, np.zeros((1, 1)), np.zeros((1, 1)), record=True)
    assert np.abs(r.trace["x"][:, 0] - X_STAR).max() > 1e-3
    np.testing.assert_allclose(r.lam[0], LAM_STAR, atol=1e-4)
    np.testing.assert_allclose(r.mu[0], MU_STAR, atol=1e-4)


# ----------------------------------------------------------------------------- the box
@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("make", [quadratic, stiff, nonconvex], ids=["quadratic", "stiff", "nonconvex"])
def test_trace_never_leaves_the_box(metric, make):
    """Every recorded state lies in [-1, 1]^n, even started outside it (the initial state is
    clipped) and on the stiff problem where the identity metric bangs between the bounds."""
    P = make()
    pv = np.array([0.1])
    rng = np.random.default_rng(7)
    X0 = rng.uniform(-3, 3, (6, P.n))
    X0[0] = 5.0
    r = NeurodynamicModel(P, cfg(metric=metric, max_steps=80)).run(X0, pv, record=True)
    tr = r.trace
    S = len(tr["t"])
    assert tr["x"].shape == (S, 6, P.n) and tr["lam"].shape == (S, 6, P.n_g)
    assert tr["mu"].shape == (S, 6, P.n_h)
    assert S >= 1 and np.isfinite(tr["x"]).all()
    assert tr["x"].min() >= -1.0 and tr["x"].max() <= 1.0
    assert r.x.min() >= -1.0 and r.x.max() <= 1.0
    np.testing.assert_array_equal(tr["x"][0], np.clip(X0, -1, 1))
    assert (np.diff(tr["t"], axis=0) >= 0).all()
    assert (tr["lam"] >= 0).all()


def test_recorded_run_ends_at_result_when_converged():
    P = quadratic()
    r = NeurodynamicModel(P, cfg(max_steps=200)).run(np.zeros((2, 3)), P0, record=True)
    assert r.converged.all()
    np.testing.assert_array_equal(r.trace["x"][-1], r.x)


# ----------------------------------------------------------------------------- known defects
def test_no_inequalities():
    r = NeurodynamicModel(stiff(g=False), cfg(max_steps=100)).run(np.zeros((2, 3)), P0)
    assert r.converged.all()


def test_identity_merit_never_increases_on_stiff_problem():
    P = stiff()
    r = NeurodynamicModel(P, cfg(metric="identity", max_steps=30)).run(np.zeros((1, 3)), P0, record=True)
    f = P.fgh(r.trace["x"][:, 0], P0)[0]  # the inequality stays inactive: L_rho = f
    assert (np.diff(f) <= 1e-9 * np.abs(f[:-1])).all()


@pytest.mark.parametrize("metric", METRICS)
def test_margin_keeps_the_exact_constraints(metric):
    """With the default margin the returned point satisfies g <= 0 exactly (no rounding-level
    violation for the exact acceptance test) and is a KKT point of (2) to tol."""
    P = nonconvex()
    pv = np.array([0.1])
    c = cfg(metric=metric, max_steps=3000)
    assert c["margin"] > 0
    r = NeurodynamicModel(P, c).run(np.random.default_rng(5).uniform(-1, 1, (6, 3)), pv)
    assert r.converged.all()
    _, g, h = P.fgh(r.x, pv)
    assert (g <= 0.0).all() and np.abs(h).max() <= c["margin"]
    pg, viol, comp, lam_min = kkt_residuals(P, r.x, r.lam, r.mu, pv)
    assert pg.max() <= (1e-5 if metric == "identity" else 1e-6) and comp.max() <= 1e-6
