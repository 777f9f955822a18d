"""IPOPT as the bench runs it: :class:`BenchIpopt`, the planner's own NLP plus the multipliers
of the solution and a primal-dual warm start (:data:`IPOPT_WARM_START`).

A leaf module: :mod:`neuroplan.bench.bank` (which replays the IPOPT planner's solves to record
their multipliers) and :mod:`neuroplan.bench.harness` (which runs the solvers on the bank) both
use it and it imports neither, so the two form no import circle (issue #39).
``neuroplan.bench.harness`` re-exports its names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: IPOPT options of a primal-dual warm start (``ipopt_warm`` where the bank holds the
#: previous solve's multipliers): ``warm_start_init_point`` makes IPOPT take the given
#: multipliers (``lam_g0``, ``lam_x0``) as well as the point; its other warm-start options
#: (pushes off the bounds 1e-3, ``mu_init`` 0.1) stay IPOPT's defaults. Measured on the 22
#: consecutive step pairs of the previous bank (layout 2; start = the shifted IPOPT solution
#: of the step before, with its shifted multipliers): primal-only 391 iterations in all,
#: these options 390; smaller pushes and mu_init, as often advised for warm starts, cost
#: more (pushes 1e-6 / mu_init 1e-3: 403; 1e-6 / 1e-6: 547; 1e-9 / 1e-9: 586), and none
#: was faster in wall time: an interior-point method gains little from a dual warm start
#: (measured before IpoptSolver aimed its inequalities at g <= -neuro.margin)
IPOPT_WARM_START = {"ipopt.warm_start_init_point": "yes"}


@dataclass
class IpoptRun:
    x: np.ndarray  # clipped to Omega
    lam_g: np.ndarray  # (n_g + n_h,) multipliers of vertcat(g, h), CasADi's sign (that of f + lam.g)
    lam_x: np.ndarray  # (n,) multipliers of the box
    iterations: int
    status: str

    def lam(self, n_g: int) -> np.ndarray:
        return self.lam_g[:n_g]

    def mu(self, n_g: int) -> np.ndarray:
        return self.lam_g[n_g:]


class BenchIpopt:
    """IPOPT on one HorizonProblem, as ``solvers.ipopt.IpoptSolver`` solves it, plus the
    multipliers of the solution and a primal-dual warm start.

    The cold solve is the planner's own NLP object (``IpoptSolver.nlp`` with its bounds
    ``lbg``/``ubg``), so from the same start it gives the planner's point bit for bit; the
    warm-start solver is the same NLP (``HorizonProblem.nlpsol``) with the planner's options
    (``IpoptSolver.opts``) and :data:`IPOPT_WARM_START`."""

    def __init__(self, P, res: dict):
        from ..solvers.ipopt import IpoptSolver
        # the bench's IPOPT solves the single-shooting form (the problem CNO solves, the same
        # variables and multipliers); the planner's default, the stage-wise form, is FATROP's
        ref = IpoptSolver(P, {**res, "ipopt": {**res["ipopt"], "form": "single"}})
        self.n, self.n_g, self.n_h = P.n, P.n_g, P.n_h
        self.cold, self.lbg, self.ubg = ref.nlp, ref.lbg, ref.ubg
        # the planner's options and IPOPT_WARM_START, built now, not inside a timed solve;
        # compiled like the cold solve and CNO's functions (problem.jit): neither solver is timed
        # on CasADi's interpreter against the other's C
        self.warm = P.nlpsol("ipopt_warm", {**ref.opts, **IPOPT_WARM_START})

    def run(self, x0: np.ndarray, pvec: np.ndarray, lam_g0: np.ndarray | None = None,
            lam_x0: np.ndarray | None = None) -> IpoptRun:
        """One IPOPT solve from x0; with lam_g0 (and lam_x0, else zero) a primal-dual warm start."""
        args = dict(x0=np.asarray(x0, float), p=np.asarray(pvec, float), lbx=-1.0, ubx=1.0, lbg=self.lbg, ubg=self.ubg)
        if lam_g0 is not None and np.size(lam_g0):
            nlp = self.warm
            args["lam_g0"] = np.asarray(lam_g0, float)
            args["lam_x0"] = np.zeros(self.n) if lam_x0 is None or not np.size(lam_x0) else np.asarray(lam_x0, float)
        else:
            nlp = self.cold
        sol = nlp(**args)
        st = nlp.stats()
        x = np.clip(np.asarray(sol["x"].full(), float).ravel(), -1.0, 1.0)
        return IpoptRun(x, np.asarray(sol["lam_g"].full(), float).ravel(), np.asarray(sol["lam_x"].full(), float).ravel(),
                        int(st.get("iter_count", 0)), str(st.get("return_status", "")))
