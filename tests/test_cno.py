"""Collaborative neurodynamic optimisation (SPEC §4.2): global search, determinism, budget,
feasibility-first fitness, wavelet mutation.

The test problem is a 2-D double well with analytic derivatives implementing the interface
of ``neuroplan.problems.HorizonProblem`` that the solvers use:

    f = (x1^2 - 0.5)^2 + 0.3 x1 + x2^2     (r = (x1^2 - 0.5, x2), f_rest = 0.3 x1)
    g = x1 + x2 - b <= 0                    (b = pvec[0]; b = 1.5 leaves it inactive)

over [-1, 1]^2: a local minimum at x1 ~ 0.615 (f ~ 0.199), the global one at x1 ~ -0.773
(f ~ -0.222), the barrier at x1 ~ 0.158.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neuroplan.config import load_defaults
from neuroplan.solvers.cno import CNO, FEAS_OFFSET, wavelet_sigma

DEFAULTS = load_defaults()
NEURO, CNO_CFG = DEFAULTS["neuro"], DEFAULTS["cno"]
METRICS = ["gauss_newton", "newton", "identity"]
FREE = np.array([1.5])  # b: the inequality is inactive on the whole box
LOCAL_WARM = np.array([0.62, 0.05])  # a poor warm start, in the local minimum's basin


class DoubleWell:
    n, n_r, n_g, n_h = 2, 2, 1, 0

    @staticmethod
    def _f(X):
        return (X[:, 0] ** 2 - 0.5) ** 2 + 0.3 * X[:, 0] + X[:, 1] ** 2

    def fgh(self, X, pvec):
        X = np.atleast_2d(X)
        g = (X[:, 0] + X[:, 1] - pvec[0])[:, None]
        return self._f(X), g, np.zeros((X.shape[0], 0))

    def derivs(self, X, pvec):
        X = np.atleast_2d(np.asarray(X, float))
        M = X.shape[0]
        f, g, h = self.fgh(X, pvec)
        x1, x2 = X[:, 0], X[:, 1]
        J_r = np.zeros((M, 2, 2))
        J_r[:, 0, 0], J_r[:, 1, 1] = 2 * x1, 1.0
        return {"f": f, "grad_f": np.stack([4 * x1 * (x1 ** 2 - 0.5) + 0.3, 2 * x2], axis=1),
                "J_r": J_r, "g": g, "J_g": np.ones((M, 1, 2)), "h": h, "J_h": np.zeros((M, 0, 2))}

    def hessian(self, X, pvec, W, Vh):
        X = np.atleast_2d(X)
        H = np.zeros((X.shape[0], 2, 2))
        H[:, 0, 0], H[:, 1, 1] = 12 * X[:, 0] ** 2 - 2, 2.0  # g is linear
        return H

    def violation(self, g, h):
        return np.maximum(g, 0).max(axis=-1)


def make_cno(metric="gauss_newton", **cno_kw):
    return CNO(DoubleWell(), dict(NEURO, metric=metric), dict(CNO_CFG, **cno_kw))


def grid_min(b, n=2001):
    """Dense grid over the box: (min f over feasible grid points, its argmin)."""
    t = np.linspace(-1, 1, n)
    X = np.stack(np.meshgrid(t, t, indexing="ij"), axis=-1).reshape(-1, 2)
    f = DoubleWell._f(X)
    f[X.sum(axis=1) - b > 0] = np.inf
    i = int(np.argmin(f))
    return f[i], X[i], t[1] - t[0]


def test_problem_derivatives():
    P, rng = DoubleWell(), np.random.default_rng(2)
    X = rng.uniform(-1, 1, (4, 2))
    d, e = P.derivs(X, FREE), 1e-6
    r = np.stack([X[:, 0] ** 2 - 0.5, X[:, 1]], axis=1)
    np.testing.assert_allclose(d["f"], (r ** 2).sum(1) + 0.3 * X[:, 0])
    for k in range(2):
        dX = np.zeros_like(X)
        dX[:, k] = e
        fd = (P.fgh(X + dX, FREE)[0] - P.fgh(X - dX, FREE)[0]) / (2 * e)
        np.testing.assert_allclose(d["grad_f"][:, k], fd, atol=1e-7)
        gd = (P.derivs(X + dX, FREE)["grad_f"] - P.derivs(X - dX, FREE)["grad_f"]) / (2 * e)
        np.testing.assert_allclose(P.hessian(X, FREE, None, None)[:, :, k], gd, atol=1e-6)


# ----------------------------------------------------------------------------- global search
@pytest.mark.parametrize("metric", METRICS)
def test_finds_global_minimum_from_poor_warm_start(metric):
    fg, xg, dx = grid_min(FREE[0])
    cno = make_cno(metric)
    s = cno.solve(FREE, [LOCAL_WARM], np.random.default_rng(0))
    assert s.feasible and not s.timed_out and s.failure == ""
    assert s.f <= fg + 1e-9  # at least as good as the best of 4 million grid points
    assert np.abs(s.x - xg).max() <= dx
    assert s.x[0] < 0  # the warm start's basin was left
    np.testing.assert_allclose(s.f, DoubleWell._f(s.x[None])[0])
    assert 1 <= s.iterations <= CNO_CFG["max_iterations"]
    assert s.iterations >= CNO_CFG["stall_iterations"] + 1  # no early exit without a stall
    assert s.evaluations >= s.iterations * CNO_CFG["particles"]
    assert s.neuronal_time > 0 and s.wall_time_s > 0


def test_finds_global_minimum_for_many_seeds():
    """Two warm starts in the local basin (shifted solution and backup), the other 8 particles
    uniform: the global minimum is found for every seed (measured 50/50)."""
    fg, _, _ = grid_min(FREE[0])
    cno = make_cno()
    for seed in range(10):
        s = cno.solve(FREE, [LOCAL_WARM, np.array([0.55, -0.1])], np.random.default_rng(seed))
        assert s.f <= fg + 1e-9, (seed, s.x, s.f)


@pytest.mark.parametrize("metric,max_steps", [("gauss_newton", None), ("newton", None), ("identity", 400)])
def test_constrained_global_minimum(metric, max_steps):
    """b = -0.9 cuts the global well (x1 + x2 <= -0.9 is active there). Single models from
    three starts need 26 steps (gauss_newton), 27 (newton), 243 (identity): with the default
    budget of 60 steps the identity models stop at violation ~1.3e-4..6e-4, which passes
    feas_tol = 1e-3 with f *below* the constrained optimum, so identity gets 400 steps here."""
    b = np.array([-0.9])
    fg, xg, dx = grid_min(b[0])
    neuro = dict(NEURO, metric=metric, max_steps=max_steps or NEURO["max_steps"])
    s = CNO(DoubleWell(), neuro, CNO_CFG).solve(b, [LOCAL_WARM], np.random.default_rng(0))
    assert s.feasible and s.violation <= 1e-6
    assert s.f <= fg + 1e-6
    assert np.abs(s.x - xg).max() <= 2 * dx
    assert abs(s.x.sum() - b[0]) < 1e-6  # on the constraint


def test_same_seed_is_bit_identical():
    cno = make_cno()
    a = cno.solve(FREE, [LOCAL_WARM], np.random.default_rng(0), record=True)
    b = make_cno().solve(FREE, [LOCAL_WARM], np.random.default_rng(0), record=True)
    assert a.x.tobytes() == b.x.tobytes()
    assert a.f == b.f and a.violation == b.violation
    assert (a.iterations, a.evaluations, a.neuronal_time) == (b.iterations, b.evaluations, b.neuronal_time)
    for k in ("t", "x", "lam", "mu"):
        assert a.trace[k].tobytes() == b.trace[k].tobytes()
    # the seed matters: a different generator draws different initial states
    c = cno.solve(FREE, [LOCAL_WARM], np.random.default_rng(1), record=True)
    assert c.evaluations != a.evaluations or c.x.tobytes() != a.x.tobytes()


def test_identical_swarm_without_mutation_stays_put():
    """PSO alone cannot move a swarm whose particles all sit at p_g (v = 0): with every
    particle warm-started at the same local point and mutation off, CNO returns that local
    minimum after 1 + S iterations. (With mutation_prob = 0.2 and 10 particles jittered around
    it, the global minimum was found for 4 of 30 seeds: exploration comes from the uniform
    initial states, not from PSO or the mutation.)"""
    M = CNO_CFG["particles"]
    cno = make_cno(mutation_prob=0.0)
    s = cno.solve(FREE, [LOCAL_WARM] * M, np.random.default_rng(0))
    assert s.x[0] > 0.5 and s.f > 0.19
    assert s.iterations == CNO_CFG["stall_iterations"] + 1


def test_max_iterations_respected():
    s = make_cno(max_iterations=2, stall_iterations=5).solve(FREE, [LOCAL_WARM], np.random.default_rng(0))
    assert s.iterations == 2


def test_a_falling_violation_is_an_improvement():
    """SPEC §4.2 step 6: while no feasible point is known, the global best improves as its
    violation falls (its fitness is FEAS_OFFSET + violation, so an improvement relative to the
    fitness, 1e-4 x 1e6, never counted); reaching feasibility counts; a feasible best improves
    by cno.improve_tol relative to its objective, as before."""
    cno = make_cno()
    tol, rel = cno.feas_tol, cno.improve_tol
    inf = FEAS_OFFSET
    assert cno.significant(inf + 1e-3, 1e-3, np.inf, np.inf)
    assert cno.significant(inf + 5e-4, 5e-4, inf + 1e-3, 1e-3)
    assert not cno.significant(inf + 1e-3 * (1 - rel / 10), 1e-3 * (1 - rel / 10), inf + 1e-3, 1e-3)
    assert cno.significant(0.5, 0.5 * tol, inf + 2 * tol, 2 * tol)
    assert cno.significant(0.5, 0.0, inf + 1e-9 + tol, tol + 1e-9)
    assert not cno.significant(0.5 - rel / 10, 0.0, 0.5, 0.0)
    assert cno.significant(0.5 - 2 * rel, 0.0, 0.5, 0.0)


def test_models_closing_in_on_the_feasible_set_are_not_stopped():
    """Models whose runs bring the violation down round after round, all still infeasible,
    run on to k_max (they stopped after S + 1 rounds: measured on a K = 80 problem of the
    scaling study, whose models reached the feasible set in the fifth round); with a violation
    that no longer falls, CNO stops after S rounds without improvement."""
    from neuroplan.solvers.neurodynamics import NeuroResult

    def stub(violations):
        calls = iter(violations)

        def run(X, pvec, lam=None, mu=None, record=False, deadline=None, max_steps=None, settle=False):
            M = X.shape[0]
            v = next(calls)
            return NeuroResult(x=X.copy(), lam=np.zeros((M, 1)), mu=np.zeros((M, 0)), f=np.zeros(M),
                               violation=np.full(M, v), residual=np.full(M, v), steps=1, evaluations=M,
                               neuronal_time=np.ones(M), converged=np.zeros(M, bool))
        return run

    cno = make_cno(particles=3, max_iterations=10, stall_iterations=3, polish_steps=0)
    cno.model.run = stub([1e-2 * 0.5 ** k for k in range(10)])
    s = cno.solve(FREE, [LOCAL_WARM], np.random.default_rng(0))
    assert s.iterations == 10 and not s.feasible
    cno.model.run = stub([1e-2] + [1e-2] * 9)
    s = cno.solve(FREE, [LOCAL_WARM], np.random.default_rng(0))
    assert s.iterations == 4


def test_polish_takes_a_better_model_that_the_population_left_short_of_feasible():
    """cno.polish_candidates: the best model by fitness (feasible, in the local minimum) is
    polished together with a model of the last run that has a lower objective but a violation
    above feas_tol (within polish_viol); the polished candidate wins when it settles feasible.
    Measured on the paper's c-asv start 0 at t = 7.5 s: 6 models crept at a violation of 1e-5
    towards J = 135.2 while the warm start's model reached J = 166.9 feasible; the run took
    166.9 under one random stream in eight. A candidate beyond polish_viol, or a budget of one
    candidate, leaves the result to the best model alone."""
    from neuroplan.solvers.neurodynamics import NeuroResult

    local, near_global = np.array([0.615, 0.0]), np.array([-0.77, 0.0])

    def make(viol_near, **kw):
        cno = make_cno(particles=2, max_iterations=1, **kw)

        def run(X, pvec, lam=None, mu=None, record=False, deadline=None, max_steps=None, settle=False):
            x = np.stack([local, near_global])
            f = DoubleWell._f(x)
            return NeuroResult(x=x, lam=np.zeros((2, 1)), mu=np.zeros((2, 0)), f=f,
                               violation=np.array([0.0, viol_near]), residual=np.array([0.0, 1e-3]), steps=8,
                               evaluations=2, neuronal_time=np.ones(2), converged=np.array([True, False]))
        cno.model.run = run
        seen = []
        polish = cno.polisher.run

        def polisher(X, *a, **k):
            seen.append(len(X))
            return polish(X, *a, **k)
        cno.polisher.run = polisher
        return cno.solve(FREE, [local], np.random.default_rng(0)), seen

    s, seen = make(1e-5)
    assert seen == [2] and s.feasible and s.x[0] < 0 and s.f == pytest.approx(-0.2224, abs=1e-3)
    s, seen = make(1e-5, polish_candidates=1)
    assert seen == [1] and s.x[0] > 0 and s.f == pytest.approx(0.199, abs=1e-3)
    s, seen = make(CNO_CFG["polish_viol"] * 2)
    assert seen == [1] and s.x[0] > 0


# ----------------------------------------------------------------------------- box, trace
@pytest.mark.parametrize("metric", METRICS)
def test_trace_and_result_stay_in_box(metric):
    warm = [np.array([3.0, -7.0]), np.array([1.0, 1.0])]  # outside the box: clipped
    s = make_cno(metric).solve(np.array([0.2]), warm, np.random.default_rng(4), record=True)
    tr = s.trace
    assert tr is not None and set(tr) >= {"t", "x", "lam", "mu"}
    S = len(tr["t"])
    assert tr["x"].shape == (S, 2) and tr["lam"].shape == (S, 1) and tr["mu"].shape == (S, 0)
    assert np.isfinite(tr["x"]).all()
    assert tr["x"].min() >= -1 and tr["x"].max() <= 1
    assert s.x.min() >= -1 and s.x.max() <= 1
    assert (np.diff(tr["t"]) >= 0).all()


# ----------------------------------------------------------------------------- budget
def test_tiny_budget_returns_best_initial_point():
    """budget_s ~ 0: the models cannot take a step, so CNO returns the best of the initial
    states by fitness; here the infeasible warm start has the lower f and must lose."""
    b = np.array([-0.9])
    infeasible_low = np.array([-0.77, 0.0])  # f = -0.222, g = 0.13 > 0
    feasible_high = np.array([-1.0, -0.5])  # f = 0.2, g = -0.6
    far = np.array([0.9, -1.0])  # f = 1.1, g = 0.8 > 0 (worse violation)
    cno = make_cno(particles=3)
    s = cno.solve(b, [infeasible_low, far, feasible_high], np.random.default_rng(0), budget_s=1e-9)
    assert s.timed_out and s.iterations == 1
    assert np.isfinite(s.x).all() and s.x.min() >= -1 and s.x.max() <= 1
    np.testing.assert_array_equal(s.x, feasible_high)
    assert s.feasible and s.f == pytest.approx(0.2)


def test_tiny_budget_all_infeasible_returns_least_violation():
    b = np.array([-1.9])  # only a corner region is feasible
    warm = [np.array([0.9, -1.0]), np.array([-0.5, -0.5]), np.array([0.0, 1.0])]
    s = make_cno(particles=3).solve(b, warm, np.random.default_rng(0), budget_s=1e-9)
    assert s.timed_out and not s.feasible and s.failure == "infeasible"
    np.testing.assert_array_equal(s.x, warm[1])  # violation 0.9, the smallest
    assert s.violation == pytest.approx(0.9)


def test_small_budget_default_population():
    s = make_cno().solve(FREE, [LOCAL_WARM], np.random.default_rng(0), budget_s=1e-9, record=True)
    assert s.timed_out
    assert s.x.shape == (2,) and np.isfinite(s.x).all() and np.abs(s.x).max() <= 1


# ----------------------------------------------------------------------------- fitness
@settings(max_examples=200, deadline=None, derandomize=True)
@given(f_feas=st.floats(-1e5, 1e5), f_inf=st.floats(-1e12, 1e12),
       excess=st.floats(1e-12, 1e6), viol_ok=st.floats(0.0, 1.0))
def test_infeasible_never_beats_feasible(f_feas, f_inf, excess, viol_ok):
    cno = make_cno()
    tol = cno.feas_tol
    fit = cno.fitness(np.array([f_feas, f_inf]), np.array([viol_ok * tol, tol + excess]))
    assert fit[0] == f_feas  # feasible: its objective
    assert fit[1] > fit[0]


@settings(max_examples=100, deadline=None, derandomize=True)
@given(f1=st.floats(-1e12, 1e12), f2=st.floats(-1e12, 1e12),
       v1=st.floats(1e-2, 1e3), dv=st.floats(1e-3, 1e3))
def test_infeasible_ranked_by_violation(f1, f2, v1, dv):
    cno = make_cno()
    fit = cno.fitness(np.array([f1, f2]), np.array([v1, v1 + dv]))
    assert fit[0] < fit[1]


def test_infeasible_never_beats_feasible_large_objective():
    cno = make_cno()
    fit = cno.fitness(np.array([2.0 * FEAS_OFFSET, 0.0]), np.array([0.0, 1.0]))
    assert fit[1] > fit[0]


# ----------------------------------------------------------------------------- mutation
def test_wavelet_sigma():
    for a in (1.0, 5.75, 1e4):
        phi = np.linspace(-2.5 * a, 2.5 * a, 10001)
        s = wavelet_sigma(phi, a)
        assert np.abs(s).max() <= a ** -0.5 + 1e-15
        assert wavelet_sigma(np.array([0.0]), a)[0] == pytest.approx(a ** -0.5)
        np.testing.assert_allclose(s, s[::-1])  # even in phi
        assert s.min() < 0 < s.max()


def _random_states(rng, M=400, n=5):
    X = rng.uniform(-1, 1, (M, n))
    X[:20] = 1.0
    X[20:40] = -1.0
    return X


@pytest.mark.parametrize("k", [0, 1, 5, 10])
def test_mutation_keeps_points_in_box(k):
    cno = make_cno(mutation_prob=1.0)
    rng = np.random.default_rng(k)
    X = _random_states(rng)
    Y = cno.mutate(X, k, rng)
    assert Y.shape == X.shape and np.isfinite(Y).all()
    assert Y.min() >= -1 and Y.max() <= 1
    # each move follows the spec's rule: toward u = 1 by sigma (1 - x) or toward l = -1 by
    # |sigma| (x + 1), |sigma| <= a^-1/2 <= 1, so the box holds without clipping
    a = np.exp(-np.log(cno.g_w) * (1 - k / cno.k_max) ** cno.zeta + np.log(cno.g_w))
    up, down = Y > X, Y < X
    assert ((Y[up] - X[up]) <= a ** -0.5 * (1 - X[up]) + 1e-12).all()
    assert ((X[down] - Y[down]) <= a ** -0.5 * (X[down] + 1) + 1e-12).all()
    # the points on a bound (20 of the 400, all five coordinates: 100 per bound) are not stuck
    # there: those that move, move inward (about half have sigma < 0 at x = 1, > 0 at x = -1)
    assert (Y[X == 1.0] < 1.0).sum() >= 20 and (Y[X == -1.0] > -1.0).sum() >= 20


def test_mutation_shrinks_with_iterations():
    """a grows from 1 (k = 0) to g = 1e4 (k = k_max): late mutations are at most 2 g^-1/2."""
    cno = make_cno(mutation_prob=1.0)
    rng = np.random.default_rng(0)
    X = _random_states(rng)
    early = np.abs(cno.mutate(X, 0, rng) - X).max()
    late = np.abs(cno.mutate(X, cno.k_max, rng) - X).max()
    assert early > 0.5
    assert late <= 2 / np.sqrt(cno.g_w) + 1e-12


@pytest.mark.parametrize("k", [0, 3, 10])
def test_mutation_off_leaves_points_unchanged(k):
    cno = make_cno(mutation_prob=0.0)
    rng = np.random.default_rng(k)
    X = _random_states(rng)
    np.testing.assert_array_equal(cno.mutate(X, k, rng), X)


def test_mutation_probability():
    cno = make_cno(mutation_prob=0.2)
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.9, 0.9, (2000, 5))
    changed = (cno.mutate(X, 0, rng) != X).mean()
    assert 0.18 < changed < 0.22
