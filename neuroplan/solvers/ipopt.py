"""Reference solver: IPOPT through CasADi (SPEC §4.5).

The same horizon problems (4) and (5) as NDP, with the same discretisation and scaling
(:class:`~neuroplan.problems.HorizonProblem`), in one of two forms (``ipopt.form``):

* ``stagewise`` (the default): the multiple-shooting form FATROP solves
  (:class:`~neuroplan.problems.multiple_shooting.StagewiseProblem`): the states are variables and the
  RK4 steps equalities, so every function IPOPT evaluates is a few stage functions mapped over
  the horizon, and its generated C (a few MB) compiles in seconds to a minute;
* ``single``: the single-shooting form NDP solves, ``x_sym``, ``p_sym``, ``f_sym`` and the
  constraints ``vertcat(g_sym, h_sym)`` with bounds ``[-inf]*n_g + [0]*n_h <= . <= 0`` and
  ``-1 <= x <= 1`` (the box Omega): its Hessian of the Lagrangian differentiates the whole
  rollout, tens of MB of C per problem (minutes of gcc each).

The two are the same problem: a stage-wise point maps to its inputs, judged by the same
single-shooting test below. One ``nlpsol('ipopt')`` is built per problem and reused across
receding-horizon steps (the current state, waypoint, cells and objective scale are parameters);
a start ``x0`` of the stage-wise form is lifted with the states its inputs roll out to.

:meth:`IpoptSolver.solve`:

* the primary start is the shifted previous solution ``warm[-1]`` when the Procedure
  provides more than one warm start, else ``warm[0]`` (the extended backup);
* with ``ipopt.multistart = S > 0``, S more starts ``rng.uniform(-1, 1, n)`` follow (from the
  run's seeded generator, so a run is reproducible);
* every IPOPT result *and every provided warm start itself* is a candidate; all candidates
  are evaluated together by ``problem.fgh`` and judged feasible when
  ``problem.violation <= cno.feas_tol`` (the same test as CNO's); the best feasible one
  (least scaled objective) wins, else the least violated one;
* ``ipopt.max_wall_time`` limits each NLP solve to ``ipopt.budget_s``; the remaining
  starts of a multistart are skipped once ``budget_s`` (the per-solve budget the
  Procedure passes) is spent, and ``timed_out`` is reported.

IPOPT itself is deterministic, so a solve depends only on its inputs and the generator
state (up to a wall-time limit being hit). ``record`` is accepted for interface
compatibility; IPOPT has no neuronal transients, so ``trace`` stays None.
"""

from __future__ import annotations

import time

import numpy as np

from ..problems import HorizonProblem
from ..problems.codegen import LARGE_FLAGS
from ..problems.multiple_shooting import stagewise
from .base import SolveResult


class IpoptSolver:
    """IPOPT on one :class:`HorizonProblem` (navigation (4) or terminal (5))."""

    def __init__(self, problem: HorizonProblem, resolved: dict):
        self.problem = problem
        cfg = resolved["ipopt"]
        self.multistart = int(cfg["multistart"])
        self.feas_tol = float(resolved["cno"]["feas_tol"])
        self.budget_s = float(cfg["budget_s"])
        P = problem
        self.n, self.n_g, self.n_h = P.n, P.n_g, P.n_h
        self.opts = opts = {  # the bench's warm IPOPT adds its warm-start options to these
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(cfg["max_iter"]),
            "ipopt.tol": float(cfg["tol"]),
            "ipopt.max_wall_time": self.budget_s,
            "error_on_fail": False,
        }
        self.form = str(cfg["form"])
        # the inequalities aim at g <= -margin (neuro.margin, the same as the neurodynamic
        # models'), so that a returned point keeps SPEC's exact bounds at the nodes despite
        # IPOPT's own tolerances; equalities stay h = 0
        self.margin = margin = float(resolved["neuro"]["margin"])
        if self.form == "stagewise":
            self.sw = stagewise(P)
            # -O1, not -O3: half the gcc time (the ASV's 3 MB of C: 46 against 97 s of CPU), and IPOPT's
            # own work dominates a solve (median 137 against 176 ms on 40 ASV bank problems, side by side
            # on this loaded 2-core machine); the same numbers either way (-ffp-contract=off)
            self.nlp = self.sw.nlpsol("ipopt_stagewise", "ipopt", opts, flags=LARGE_FLAGS)
        else:
            self.sw = None
            self.nlp = P.nlpsol("ipopt", opts)  # compiled C where the problem's functions are (problem.jit)
        self.lbg = np.concatenate([np.full(self.n_g, -np.inf), np.zeros(self.n_h)])
        self.ubg = np.concatenate([np.full(self.n_g, -margin), np.zeros(self.n_h)])
        self.last_multipliers = None

    def _run(self, x0: np.ndarray, pvec: np.ndarray) -> tuple[np.ndarray, int, str]:
        """One IPOPT solve from x0: (x, iterations, return status)."""
        sw = self.sw
        if sw is None:
            sol = self.nlp(x0=x0, p=pvec, lbx=-1.0, ubx=1.0, lbg=self.lbg, ubg=self.ubg)
        else:
            sol = self.nlp(x0=sw.lift(x0, pvec), p=pvec, **sw.bounds(pvec, self.margin))
        st = self.nlp.stats()
        w = np.asarray(sol["x"].full(), float).ravel()
        lg = np.asarray(sol["lam_g"].full(), float).ravel()
        if sw is None:
            x = np.clip(w, -1.0, 1.0)
            self.last_multipliers = (lg[:self.n_g], lg[self.n_g:])  # of g <= 0 and h = 0
        else:
            x = sw.inputs(w)
            self.last_multipliers = sw.ss_multipliers(lg)
        return x, int(st.get("iter_count", 0)), str(st.get("return_status", ""))

    def solve(self, pvec: np.ndarray, warm: list[np.ndarray], rng: np.random.Generator,
              budget_s: float | None = None, record: bool = False) -> SolveResult:
        t0 = time.perf_counter()
        P, n = self.problem, self.n
        pvec = np.asarray(pvec, float)
        warm = [np.clip(np.asarray(w, float).ravel(), -1.0, 1.0) for w in warm]
        if warm:
            primary = warm[-1] if len(warm) > 1 else warm[0]
        else:
            primary = np.zeros(n)
        starts = [primary] + [rng.uniform(-1.0, 1.0, n) for _ in range(max(0, self.multistart))]
        cands: list[np.ndarray] = list(warm)
        iters, evals, timed_out = 0, 0, False
        for k, x0 in enumerate(starts):
            if k > 0 and budget_s is not None and time.perf_counter() - t0 > budget_s:
                timed_out = True
                break
            x, it, status = self._run(x0, pvec)
            iters += it
            evals += 1
            if "Wall" in status or "CPU" in status:
                timed_out = True
            if np.all(np.isfinite(x)):
                cands.append(x)
        if not cands:
            cands = [primary]
        X = np.array(cands)
        ib, f, viol, feasible = best_candidate(P, X, pvec, self.feas_tol)
        return SolveResult(X[ib].copy(), f, feasible, viol, iters, evals, 0.0,
                           time.perf_counter() - t0, timed_out, None, "" if feasible else "infeasible")


def best_candidate(P: HorizonProblem, X: np.ndarray, pvec: np.ndarray, feas_tol: float):
    """Index, scaled objective, violation and feasibility of the best of candidates X (k, n):
    the least objective among those with violation <= feas_tol, else the least violated."""
    f, g, h = P.fgh(X, pvec)
    viol = P.violation(g, h)
    f = np.where(np.isfinite(f), f, np.inf)
    viol = np.where(np.isfinite(viol), viol, np.inf)
    feas = viol <= feas_tol
    ib = int(np.flatnonzero(feas)[np.argmin(f[feas])]) if feas.any() else int(np.argmin(viol))
    return ib, float(f[ib]), float(viol[ib]), bool(feas[ib])


__all__ = ["IpoptSolver", "best_candidate"]
