"""Collaborative neurodynamic optimisation (CNO, SPEC §4.2).

A population of M neurodynamic models (3) does scatter local search; particle swarm
optimisation re-seeds their initial states between runs:

1. initial states: the given warm starts (shifted previous solution, extended backup),
   the rest uniform in Omega from the run's seeded ``numpy.random.Generator``;
2. run every model to its equilibrium x_i (one vectorised population run);
3. fitness F(x) = f(x) if max violation <= feas_tol, else FEAS_OFFSET + violation
   (larger than any feasible scaled objective), so feasibility comes first;
4. personal bests p_i, global best p_g;
5. PSO: v_i <- w v_i + c1 r1 (p_i - x_i) + c2 r2 (p_g - x_i), x_i(0) <- P_Omega(x_i + v_i);
6. wavelet mutation when the diversity (1/M) sum ||p_i - p_g|| falls below a threshold;
7. stop after k_max iterations, after S iterations without improvement of the global best
   (by ``cno.improve_tol``, relative; while no feasible point is known, of its violation:
   :meth:`CNO.significant`), or when the wall-clock budget expires (then the best point
   found so far is returned).

Each model keeps its multipliers (lam, mu) from one run to the next (a warm dual start). A
model that has not reached its equilibrium within a run's budget of Euler steps
(``neuro.max_steps``) is not re-seeded: it carries on from its state in the next run (step
2 runs every model *to its equilibrium*; the budget only bounds one run). At the end the
best model is polished in the metric ``cno.polish_metric`` (default newton, the exact
Hessian of the Lagrangian) (``cno.polish_steps`` more Euler steps at most, until its whole
state has settled: KKT residual, primal and dual velocity and its last step all within
``neuro.tol``), batched with up to ``cno.polish_candidates`` - 1 models of the last round
whose objective is lower than the best's (by more than 1e-3, relative) and whose violation
is within ``cno.polish_viol``: such a model, closing in on a better KKT point but not yet
feasible to ``feas_tol``, is taken if its polish settles feasible at a lower fitness. A
best point whose model never converged gives way to the best converged one unless it is
better by more than 1e-3.
"""

from __future__ import annotations

import time

import numpy as np

from ..problems import HorizonProblem
from .base import SolveResult
from .neurodynamics import NeurodynamicModel

FEAS_OFFSET = 1.0e6


def wavelet_sigma(phi: np.ndarray, a: float) -> np.ndarray:
    """Morlet-type wavelet sigma = a^-1/2 exp(-(phi/a)^2/2) cos(5 phi/a) (SPEC §4.2 step 5)."""
    return a**-0.5 * np.exp(-0.5 * (phi / a) ** 2) * np.cos(5.0 * phi / a)


class CNO:
    def __init__(self, problem: HorizonProblem, neuro_cfg: dict, cno_cfg: dict):
        self.problem = problem
        self.model = NeurodynamicModel(problem, neuro_cfg)
        c = cno_cfg
        self.M = int(c["particles"])
        self.k_max = int(c["max_iterations"])
        self.S = int(c["stall_iterations"])
        self.w, self.c1, self.c2 = float(c["w"]), float(c["c1"]), float(c["c2"])
        self.feas_tol = float(c["feas_tol"])
        self.div_thr = float(c["diversity_threshold"])
        self.p_m = float(c["mutation_prob"])
        self.g_w, self.zeta = float(c["wavelet_g"]), float(c["wavelet_zeta"])
        self.improve_tol = float(c["improve_tol"])
        self.polish_steps = int(c["polish_steps"])
        self.polish_candidates = int(c["polish_candidates"])
        self.polish_viol = float(c["polish_viol"])
        # the polish integrates the same network in the metric ``cno.polish_metric`` (default
        # 'newton': the exact Hessian of the Lagrangian, which the Gauss-Newton metric of the
        # population lacks; near a KKT point it makes the unit Euler step a Newton-SQP step)
        pm = str(c["polish_metric"])
        # it settles with rho adapting up to cno.polish_rho_max (the dual layer's jump then clears a
        # multiplier that the penalty rho |g| would only wear down linearly)
        self.polisher = NeurodynamicModel(problem, dict(neuro_cfg, metric=pm, settle_rho_max=float(c["polish_rho_max"])))

    def fitness(self, f: np.ndarray, viol: np.ndarray) -> np.ndarray:
        """Feasibility-first fitness: f if feasible, else FEAS_OFFSET + violation.

        Objectives are scaled per solve (problems.py, f_scale) so that the extended backup
        has |f| <= 1; a feasible scaled objective above FEAS_OFFSET is clipped to it, so no
        infeasible point ever beats a feasible one.
        """
        feas = viol <= self.feas_tol
        fit = np.where(feas, np.minimum(f, FEAS_OFFSET), FEAS_OFFSET + np.maximum(viol, 1e-300))
        return np.where(np.isfinite(fit), fit, np.inf)  # NaN (a numerical fault) never wins

    def significant(self, fit: float, viol: float, gfit: float, gviol: float) -> bool:
        """Whether a new global best (fitness ``fit``, violation ``viol``) improves on the old
        one (``gfit``, ``gviol``) by more than ``cno.improve_tol`` (relative), which resets the
        stall count of SPEC §4.2 step 6. While no feasible point has been found, the global
        best's fitness is FEAS_OFFSET + violation, so its improvement is the violation's,
        measured relative to the violation (relative to the fitness, 1e-4 x 1e6, no fall of a
        violation below 1 would count: CNO stopped after S + 1 iterations with its models
        still closing in on the feasible set; measured on a K = 80 problem of the scaling study,
        a-uwv-s0-k000, best violation 1.4e-6 when it stopped). Reaching feasibility counts."""
        if not np.isfinite(gfit):
            return True
        if gviol > self.feas_tol:  # no feasible global best yet
            return viol <= self.feas_tol or viol < gviol * (1.0 - self.improve_tol)
        return fit < gfit - self.improve_tol * max(1.0, abs(gfit))

    def mutate(self, X: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """Wavelet mutation of the initial states (SPEC §4.2 step 5), Omega = [-1, 1]^n."""
        a = np.exp(-np.log(self.g_w) * (1.0 - k / self.k_max) ** self.zeta + np.log(self.g_w))
        mask = rng.random(X.shape) < self.p_m
        phi = rng.uniform(-2.5 * a, 2.5 * a, X.shape)
        sig = wavelet_sigma(phi, a)
        up = X + sig * (1.0 - X)
        down = X + sig * (X + 1.0)
        Xm = np.where(sig > 0, up, down)
        return np.clip(np.where(mask, Xm, X), -1.0, 1.0)

    def solve(self, pvec: np.ndarray, warm: list[np.ndarray], rng: np.random.Generator,
              budget_s: float | None = None, record: bool = False) -> SolveResult:
        t0 = time.perf_counter()
        deadline = None if budget_s is None else t0 + budget_s
        M, n = self.M, self.problem.n
        X = rng.uniform(-1.0, 1.0, (M, n))
        for i, w0 in enumerate(warm[:M]):
            X[i] = np.clip(w0, -1.0, 1.0)
        V = np.zeros((M, n))
        lam = mu = None
        pbest = X.copy()
        pfit = np.full(M, np.inf)
        gbest, gfit, gf, gviol = X[0].copy(), np.inf, np.inf, np.inf
        glam, gmu, gres = None, None, np.inf
        conv_best = None  # (fitness, x, f, violation, lam, mu, residual) of the best converged model
        evals, t_neuro, stall, it = 0, 0.0, 0, 0
        trace = None
        timed_out = False
        for it in range(1, self.k_max + 1):
            res = self.model.run(X, pvec, lam, mu, record=record, deadline=deadline)
            evals += res.evaluations
            t_neuro += float(res.neuronal_time.sum())
            lam, mu = res.lam, res.mu
            fit = self.fitness(res.f, res.violation)
            cv = np.flatnonzero(res.converged & np.isfinite(fit) & (res.violation <= self.feas_tol))
            if cv.size:
                ic = int(cv[np.argmin(fit[cv])])
                if conv_best is None or fit[ic] < conv_best[0]:
                    ctr = None
                    if record and res.trace is not None:
                        ctr = {k: v[:, ic] for k, v in res.trace.items()}
                    conv_best = (float(fit[ic]), res.x[ic].copy(), float(res.f[ic]), float(res.violation[ic]),
                                 res.lam[ic].copy(), res.mu[ic].copy(), float(res.residual[ic]), ctr)
            better = fit < pfit
            pbest[better], pfit[better] = res.x[better], fit[better]
            ib = int(np.argmin(fit))
            if fit[ib] < gfit:
                significant = self.significant(float(fit[ib]), float(res.violation[ib]), gfit, gviol)
                gbest, gfit, gf, gviol = res.x[ib].copy(), float(fit[ib]), float(res.f[ib]), float(res.violation[ib])
                glam, gmu, gres = res.lam[ib].copy(), res.mu[ib].copy(), float(res.residual[ib])
                if record and res.trace is not None:
                    trace = {k: v[:, ib] for k, v in res.trace.items()}
                stall = 0 if significant else stall + 1
            else:
                stall += 1
            if deadline is not None and time.perf_counter() > deadline:
                timed_out = True
                break
            if stall >= self.S or it == self.k_max:
                break
            # PSO re-seeding of the initial states (step 4)
            r1, r2 = rng.random((M, n)), rng.random((M, n))
            V = self.w * V + self.c1 * r1 * (pbest - res.x) + self.c2 * r2 * (gbest - res.x)
            X = np.clip(res.x + V, -1.0, 1.0)
            diversity = np.linalg.norm(pbest - gbest, axis=1).mean()
            if diversity < self.div_thr:
                X = self.mutate(X, it, rng)
            # a model that has not reached its equilibrium within the run's budget (step 2 is
            # not done for it) carries on from where it is, with its multipliers
            going = ~res.converged & np.isfinite(res.f)
            X[going] = res.x[going]
            V[going] = 0.0
        # final polish: the best model alone, from its state (x, lam, mu), until its whole state
        # has settled (KKT residual, primal and dual velocity and its last step all within the
        # tolerance: NeurodynamicModel.run's settle; or polish_steps more Euler steps). A best
        # model that stopped with its KKT residual and primal velocity within the tolerance may
        # still be moving in its dual layer (onto g <= -margin): it is polished too
        if self.polish_steps > 0 and glam is not None and not timed_out:
            # with it, up to polish_candidates - 1 models of the last run whose objective is
            # lower than the best's by more than 1e-3 (relative) and whose violation is within
            # polish_viol: a model that creeps towards a better KKT point without reaching the
            # feasibility tolerance in the population's metric is settled by the polish too
            cand = np.zeros(0, int)
            if self.polish_candidates > 1 and res.x.shape[0] > 1:
                better = np.isfinite(res.f) & (res.violation <= self.polish_viol) \
                    & (res.f < gf - 1e-3 * max(1.0, abs(gf))) & np.any(res.x != gbest, axis=1)
                cand = np.flatnonzero(better)
                cand = cand[np.argsort(res.f[cand], kind="stable")][:self.polish_candidates - 1]
            X0, L0, U0 = gbest[None], glam[None], gmu[None]
            if cand.size:
                X0 = np.vstack([X0, res.x[cand]])
                L0, U0 = np.vstack([L0, res.lam[cand]]), np.vstack([U0, res.mu[cand]])
            pr = self.polisher.run(X0, pvec, L0, U0, record=record, deadline=deadline,
                                   max_steps=self.polish_steps, settle=True)
            evals += pr.evaluations
            t_neuro += float(pr.neuronal_time.sum())
            pfits = self.fitness(pr.f, pr.violation)
            pfit_ = float(pfits[0])
            # taken if it converged to a point no worse than 1e-3 (relative), or improved
            near = pfit_ <= gfit + 1e-3 * max(1.0, abs(gfit))
            take = 0 if pfit_ <= gfit or (near and pr.converged[0] and pr.violation[0] <= self.feas_tol) else None
            gfit_new = pfit_ if take == 0 else gfit
            # a polished candidate is taken only if it settled, feasible, at a lower fitness
            for j in range(1, len(pfits)):
                if pr.converged[j] and pr.violation[j] <= self.feas_tol and pfits[j] < gfit_new:
                    take, gfit_new = j, float(pfits[j])
            if take is not None:
                if take > 0:
                    trace = None
                    if record and res.trace is not None:
                        trace = {k: v[:, cand[take - 1]] for k, v in res.trace.items()}
                if record and pr.trace is not None and trace is not None:
                    # the polish's states follow, its first one at the same neuronal time as the
                    # last state of the run (the same x, its velocity and residual now measured
                    # in the polish's metric)
                    t_end = trace["t"][-1]
                    trace = {"t": np.concatenate([trace["t"], t_end + pr.trace["t"][:, take]]),
                             **{k: np.concatenate([trace[k], pr.trace[k][:, take]]) for k in trace if k != "t"}}
                gbest, gfit, gf, gviol = pr.x[take].copy(), float(pfits[take]), float(pr.f[take]), float(pr.violation[take])
                glam, gmu, gres = pr.lam[take].copy(), pr.mu[take].copy(), float(pr.residual[take])
        # a best point whose model never converged (KKT residual above tol) gives way to the
        # best converged one unless it is better by more than 1e-3 (relative)
        if not gres <= self.model.tol and conv_best is not None and \
                conv_best[0] <= gfit + 1e-3 * max(1.0, abs(gfit)):
            gfit, gbest, gf, gviol, glam, gmu, gres, trace = conv_best
        feasible = gviol <= self.feas_tol
        return SolveResult(gbest, gf, bool(feasible), gviol, it, evals, t_neuro,
                           time.perf_counter() - t0, timed_out, trace, "" if feasible else "infeasible",
                           glam, gmu, gres)
