"""scipy's SLSQP on a horizon problem: a local SQP solver with exact CasADi derivatives.

Used by ``neuroplan bench`` (``slsqp_warm``) as one of the local solvers practitioners
reach for. It solves the scaled problem (2) as :class:`~neuroplan.problems.HorizonProblem`
poses it (inequalities g <= 0, equalities h = 0, the box Omega as bounds) from one start
and returns the point clipped to Omega.
"""

from __future__ import annotations

import numpy as np

from ..problems import HorizonProblem


class SlsqpSolver:
    """SLSQP (``scipy.optimize.minimize``) with the problem's exact gradient and Jacobians."""

    def __init__(self, problem: HorizonProblem, maxiter: int = 200, ftol: float = 1e-10):
        self.P, self.maxiter, self.ftol = problem, int(maxiter), float(ftol)

    def run(self, x0: np.ndarray, pvec: np.ndarray) -> np.ndarray:
        """The point SLSQP ends at from ``x0`` (clipped to Omega)."""
        from scipy.optimize import minimize

        P = self.P
        memo: dict = {}

        def ev(x):
            k = x.tobytes()
            if k not in memo:
                memo.clear()
                memo[k] = P.derivs(x[None, :], pvec)
            return memo[k]

        cons = [{"type": "ineq", "fun": lambda x: -ev(x)["g"][0], "jac": lambda x: -ev(x)["J_g"][0]}]
        if P.n_h:
            cons.append({"type": "eq", "fun": lambda x: ev(x)["h"][0], "jac": lambda x: ev(x)["J_h"][0]})
        with np.errstate(all="ignore"):
            out = minimize(lambda x: float(ev(x)["f"][0]), np.array(x0, float).copy(), jac=lambda x: ev(x)["grad_f"][0],
                           bounds=[(-1.0, 1.0)] * P.n, constraints=cons, method="SLSQP",
                           options={"maxiter": self.maxiter, "ftol": self.ftol})
        return np.clip(out.x, -1.0, 1.0)
