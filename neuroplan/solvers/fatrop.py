"""FATROP-MPC's solver: the stage-wise (multiple-shooting) form of problems (4) and (5) solved
by CasADi's FATROP (SPEC §4.5, revision 3), warm started from the shifted previous plan.

:class:`FatropNLP` is one FATROP solver of a problem's stage-wise form
(:class:`~neuroplan.problems.multiple_shooting.StagewiseProblem`): started from the inputs x0 and the
states they roll out from z(t) (CasADi's FATROP interface takes no multipliers), the
inequalities aimed at g <= -margin like IPOPT's and CNO's, the problem's functions compiled like
every solver's (``problem.jit``). It returns the single-shooting inputs and the path rows'
multipliers as the single-shooting ones. The bench's ``fatrop_warm`` and ``fatrop_multi10``
(:mod:`neuroplan.bench.harness`) run the same class, with IPOPT's tolerance and iteration limit.

:class:`FatropSolver` is the planner ``fatrop``'s solver inside Procedure 1, the
``solve(pvec, warm, rng, budget_s, record) -> SolveResult`` of :mod:`neuroplan.solvers.base`:

* the primary start is the shifted previous plan ``warm[-1]`` when the Procedure provides more
  than one warm start (the plan accepted last, or the backup executed instead, shifted by Tc),
  else ``warm[0]`` (the extended backup); its states are the inputs' RK4 rollout from the
  current state z(t), which under the nominal model are the previous plan's own states shifted
  (the executed part of a plan is the rollout of its inputs), the tail at rest;
* with ``fatrop.multistart = S > 0``, S more starts ``rng.uniform(-1, 1, n)`` follow (the run's
  seeded generator: a run is reproducible), skipped once the solve's budget is spent;
* every FATROP result *and every provided warm start* is a candidate, judged by the single-
  shooting problem (``HorizonProblem.fgh``/``violation``) with the same feasibility tolerance
  ``cno.feas_tol`` as every solver; the best feasible one (least scaled objective) wins, else
  the least violated one (:func:`~neuroplan.solvers.ipopt.best_candidate`, IPOPT's rule).

The budget: FATROP has no wall-clock limit of its own (no ``max_wall_time``, and CasADi's
FATROP interface does not call an ``iteration_callback``), so a solve is limited by its number
of iterations. ``fatrop.max_iter`` bounds every solve; when a solve's ``budget_s`` cannot pay for
that many iterations, by an estimate of one iteration's cost (:data:`ITERATION_COST` times one
evaluation of the Hessian of the Lagrangian and the constraints' Jacobian, timed when the
solver is built), the solve runs a FATROP solver whose ``max_iter`` is the largest power of two
the budget pays for (the one of ``fatrop.budget_s`` built with the solver, any other on first
use; the same functions and library). With the defaults
(20 s, 300 iterations) the cap needs the estimate above 67 ms per iteration (measured on terrain
quick: 1.4-2.2 ms compiled, 7-54 ms interpreted), and a cap of 256 or more changes only a
solve that needs more iterations (they take 10-40). A solve that ends past ``budget_s`` reports ``timed_out``. FATROP is deterministic,
so a solve depends only on its inputs, the generator state and (where the budget binds) the cap.
``record`` is accepted for the interface; there are no neuronal transients (``trace`` stays None).
"""

from __future__ import annotations

import time

import numpy as np

from ..problems import HorizonProblem
from ..problems.multiple_shooting import FATROP_OPTS, stagewise
from .base import SolveResult
from .ipopt import best_candidate

#: one FATROP iteration's cost in evaluations of (Hessian of the Lagrangian + Jacobian of the
#: constraints), for the budget's iteration cap: measured on terrain quick (interpreted) ~2.6 ms per
#: iteration against ~1 ms per evaluation pair; 4 leaves room for line-search trials and FATROP's
#: own linear algebra
ITERATION_COST = 4.0


class FatropNLP:
    """FATROP on the stage-wise form of one HorizonProblem (see the module docstring)."""

    def __init__(self, P: HorizonProblem, tol: float, max_iter: int, margin: float):
        self.sw = stagewise(P)
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.solver = self._build(self.max_iter)
        self.margin = float(margin)
        self._capped: dict[int, object] = {}
        self._t_iter: float | None = None

    def _build(self, max_iter: int):
        opts = {**FATROP_OPTS, "fatrop.tol": self.tol, "fatrop.max_iter": int(max_iter)}
        return self.sw.nlpsol("fatrop", "fatrop", opts)

    def iteration_time(self) -> float:
        """An estimate of one FATROP iteration's wall time (timed once, see ITERATION_COST)."""
        if self._t_iter is None:
            fns = [self.solver.get_function(k) for k in ("nlp_hess_l", "nlp_jac_g")]
            args = [[np.zeros(fn.sparsity_in(i).shape) for i in range(fn.n_in())] for fn in fns]
            best = np.inf
            with np.errstate(all="ignore"):
                for _ in range(3):
                    t0 = time.perf_counter()
                    for fn, a in zip(fns, args, strict=True):
                        fn.call(a)
                    best = min(best, time.perf_counter() - t0)
            self._t_iter = ITERATION_COST * best
        return self._t_iter

    def solver_for(self, budget_s: float | None):
        """The FATROP solver of a solve given ``budget_s``: the one of ``max_iter``, else (the
        budget pays for fewer iterations) the one of the largest power of two it pays for."""
        if budget_s is None or not np.isfinite(budget_s):
            return self.solver
        afford = int(max(budget_s, 0.0) / max(self.iteration_time(), 1e-9))
        if afford >= self.max_iter:
            return self.solver
        cap = 1 << max(0, afford.bit_length() - 1) if afford >= 1 else 1
        if cap not in self._capped:
            self._capped[cap] = self._build(cap)
        return self._capped[cap]

    def run(self, x0: np.ndarray, pvec: np.ndarray, budget_s: float | None = None):
        """One FATROP solve from the inputs x0 (and their rolled-out states), its iterations
        capped by ``budget_s`` (:meth:`solver_for`; None: ``max_iter``):
        (x in Omega, lam of g <= 0, mu of h = 0, iterations, return status)."""
        sw = self.sw
        pvec = np.asarray(pvec, float)
        solver = self.solver if budget_s is None else self.solver_for(budget_s)
        sol = solver(x0=sw.lift(x0, pvec), p=pvec, **sw.bounds(pvec, self.margin))
        st = solver.stats()
        w = np.asarray(sol["x"].full(), float).ravel()
        lam, mu = sw.ss_multipliers(np.asarray(sol["lam_g"].full(), float).ravel())
        return sw.inputs(w), lam, mu, int(st.get("iter_count", 0) or 0), str(st.get("return_status", ""))


class FatropSolver:
    """The ``fatrop`` planner's solver of one HorizonProblem (navigation (4) or terminal (5))."""

    def __init__(self, problem: HorizonProblem, resolved: dict):
        cfg = resolved["fatrop"]
        self.problem = problem
        self.n = problem.n
        self.multistart = int(cfg["multistart"])
        self.budget_s = float(cfg["budget_s"])  # Procedure 1's wall-clock budget per solve
        self.feas_tol = float(resolved["cno"]["feas_tol"])
        self.nlp = FatropNLP(problem, float(cfg["tol"]), int(cfg["max_iter"]), float(resolved["neuro"]["margin"]))
        self.nlp.solver_for(self.budget_s)  # a capped solver for this budget, if any, built now, not inside a solve
        self.last_multipliers = None

    def solve(self, pvec: np.ndarray, warm, rng: np.random.Generator, budget_s: float | None = None,
              record: bool = False) -> SolveResult:
        t0 = time.perf_counter()
        P, n = self.problem, self.n
        pvec = np.asarray(pvec, float)
        warm = [np.clip(np.asarray(w, float).ravel(), -1.0, 1.0) for w in warm]
        primary = (warm[-1] if len(warm) > 1 else warm[0]) if warm else np.zeros(n)
        starts = [primary] + [rng.uniform(-1.0, 1.0, n) for _ in range(max(0, self.multistart))]
        cands: list[np.ndarray] = list(warm)
        duals: list = [None] * len(cands)
        iters, evals, timed_out, statuses = 0, 0, False, []
        for k, x0 in enumerate(starts):
            if k > 0 and budget_s is not None and time.perf_counter() - t0 > budget_s:
                timed_out = True
                break
            left = None if budget_s is None else budget_s - (time.perf_counter() - t0)
            x, lam, mu, it, status = self.nlp.run(x0, pvec, left)
            iters += it
            evals += 1
            statuses.append(status)
            if np.all(np.isfinite(x)):
                cands.append(x)
                duals.append((lam, mu))
        if budget_s is not None and time.perf_counter() - t0 > budget_s:
            timed_out = True
        if not cands:
            cands, duals = [primary], [None]
        X = np.array(cands)
        ib, f, viol, feasible = best_candidate(P, X, pvec, self.feas_tol)
        lam, mu = duals[ib] if duals[ib] is not None else (None, None)
        self.last_multipliers = duals[ib]
        failure = "" if feasible else "infeasible" + (f" ({statuses[0]})" if statuses and statuses[0] else "")
        return SolveResult(X[ib].copy(), f, feasible, viol, iters, evals, 0.0, time.perf_counter() - t0,
                           timed_out, None, failure, lam, mu)


def factory(problem: HorizonProblem, resolved: dict) -> FatropSolver:
    """The ``fatrop`` solver entry point (``neuroplan.solvers``): ``factory(problem, resolved)``."""
    return FatropSolver(problem, resolved)


#: FatropSolver reads its own section, the feasibility tolerance every solver shares and
#: neuro.margin (its inequalities aim at g <= -margin, as IPOPT's and the neurodynamic models')
factory.reads = ("fatrop", "cno.feas_tol", "neuro.margin")


__all__ = ["FatropNLP", "FatropSolver", "factory", "stagewise"]
