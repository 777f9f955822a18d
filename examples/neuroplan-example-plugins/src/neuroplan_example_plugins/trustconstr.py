"""scipy's ``minimize(method="trust-constr")`` as a horizon-problem solver plugin.

Procedure 1 calls it at every step (planner name ``trustconstr``), with its backup, acceptance
test and dense check: whatever it returns, every executed step is safe. It solves the scaled
problem (2) as neuroplan poses it (``g(x) <= 0``, ``h(x) = 0``, ``-1 <= x <= 1``) with the
problem's exact derivatives: gradient and Jacobians from ``problem.derivs``, the Hessians of the
objective and of the constraints from ``problem.hessian`` (the Lagrangian's, by differences of
its weights: ``H(w, v) - H(0, 0)`` is the constraints' part).

From the warm start of least violation (the extended backup or the shifted previous plan),
pulled a hair inside the box; the iterations stop at ``trustconstr.max_iter``, at
``trustconstr.gtol``, or when the wall-clock budget expires (the callback stops them). Every
warm start and the end point are candidates; the best feasible one (least objective) wins,
else the least violated, judged by the problem's own violation and ``cno.feas_tol`` (the one
tolerance Procedure 1 uses), and what is reported is recomputed at that point.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np

from neuroplan.api import SolveResult


def _one_blas_thread():
    """BLAS on one thread while trust-constr runs: its QR factorisations are of small dense
    matrices, which threads only slow down (measured: 0.5 s per QR with two threads on a
    loaded two-core machine, 20x slower than one)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional
        return contextlib.nullcontext()
    return threadpool_limits(1, "blas")


class TrustConstr:
    """``factory(problem, resolved) -> solver`` (the class is the factory)."""

    label = "trust-constr"
    settings = {"trustconstr": {"max_iter": 15, "gtol": 1e-8, "budget_s": 5.0}}
    reads = ("cno.feas_tol",)

    def __init__(self, problem, resolved: dict):
        s = resolved["trustconstr"]
        self.problem = problem
        self.max_iter, self.gtol = int(s["max_iter"]), float(s["gtol"])
        #: the wall-clock budget Procedure 1 passes to every solve (seconds)
        self.budget_s = float(s["budget_s"])
        self.feas_tol = float(resolved["cno"]["feas_tol"])
        # build the problem's derivative and Hessian functions now (once per problem and process),
        # not inside the first solve's budget: a first solve cut short by it would differ from a
        # second one (the battery's determinism check saw it)
        with np.errstate(all="ignore"):
            x, p = np.zeros((1, problem.n)), np.zeros(problem.n_param)
            problem.derivs(x, p)
            problem.hessian(x, p, np.zeros((1, problem.n_g)), np.zeros((1, problem.n_h)))

    def _best(self, X: np.ndarray, pvec: np.ndarray):
        f, g, h = self.problem.fgh(X, pvec)
        viol = self.problem.violation(g, h)
        f = np.where(np.isfinite(f), f, np.inf)
        viol = np.where(np.isfinite(viol), viol, np.inf)
        feas = viol <= self.feas_tol
        i = int(np.flatnonzero(feas)[np.argmin(f[feas])]) if feas.any() else int(np.argmin(viol))
        return i, float(f[i]), float(viol[i]), bool(feas[i])

    def solve(self, pvec, warm, rng, budget_s=None, record=False) -> SolveResult:
        from scipy.optimize import Bounds, NonlinearConstraint, minimize

        t0 = time.perf_counter()
        budget = self.budget_s if budget_s is None else float(budget_s)
        P, pvec = self.problem, np.asarray(pvec, float)
        X = np.clip(np.array([np.asarray(w, float).ravel() for w in warm]), -1.0, 1.0)
        i0, *_ = self._best(X, pvec)
        x0 = np.clip(X[i0], -0.999, 0.999)
        memo: dict = {}

        def ev(x):
            key = x.tobytes()
            if key not in memo:
                memo.clear()
                memo[key] = P.derivs(x[None, :], pvec)
            return memo[key]

        zg, zh = np.zeros((1, P.n_g)), np.zeros((1, P.n_h))
        h0: dict = {}

        def hess(x, w=zg, v=zh):
            return P.hessian(x[None, :], pvec, w, v)[0]

        def hess_f(x):  # the objective's, kept for the constraints' parts at the same x
            key = x.tobytes()
            if key not in h0:
                h0.clear()
                h0[key] = hess(x)
            return h0[key]

        def hess_g(x, w):  # the Lagrangian is linear in its weights: H(w, 0) - H(0, 0)
            return hess(x, np.asarray(w, float)[None, :]) - hess_f(x)

        def hess_h(x, v):
            return hess(x, zg, np.asarray(v, float)[None, :]) - hess_f(x)

        cons = [NonlinearConstraint(lambda x: ev(x)["g"][0], -np.inf, 0.0, jac=lambda x: ev(x)["J_g"][0], hess=hess_g)]
        if P.n_h:
            cons.append(NonlinearConstraint(lambda x: ev(x)["h"][0], 0.0, 0.0, jac=lambda x: ev(x)["J_h"][0],
                                            hess=hess_h))
        timed_out = False

        def stop(intermediate_result):
            nonlocal timed_out
            if time.perf_counter() - t0 > budget:
                timed_out = True
                raise StopIteration

        iterations = 0
        with np.errstate(all="ignore"), _one_blas_thread():
            try:
                out = minimize(lambda x: float(ev(x)["f"][0]), x0, jac=lambda x: ev(x)["grad_f"][0], hess=hess_f,
                               method="trust-constr", bounds=Bounds(-1.0, 1.0), constraints=cons, callback=stop,
                               options={"maxiter": self.max_iter, "gtol": self.gtol, "verbose": 0})
                if np.all(np.isfinite(out.x)):
                    X = np.vstack([X, np.clip(out.x, -1.0, 1.0)])
                iterations = int(getattr(out, "nit", 0))
            except (ValueError, np.linalg.LinAlgError, ArithmeticError):
                pass  # a numerical fault (NaN from the model): the warm starts are what there is
        i, f, viol, feasible = self._best(X, pvec)
        return SolveResult(X[i].copy(), f, feasible, viol, iterations, len(X), 0.0, time.perf_counter() - t0,
                           timed_out, None, "" if feasible else "infeasible")
