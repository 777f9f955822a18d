"""The neurodynamic model (3): a primal-dual augmented-Lagrangian projection network (SPEC §4.1).

Continuous-time model. With rho > 0, a positive definite metric D(x) (below) and the
state (x, lam, mu), let s(x, lam, mu) be the minimiser over the box, x + s in Omega, of the
convex model of the augmented Lagrangian L_rho(., lam, mu) with its penalty terms linearised
inside the square (the metric projection taken linearly implicitly):

    m(s) = [grad f + J_h^T (mu + rho h)].s + |s|^2_{D} / 2
           + (1 / 2 rho) ||(lam + rho (g + J_g s))^+||^2 + (rho/2) |J_h s|^2 ,

whose gradient at s = 0 is grad_x L_rho, and let lam^+ = (lam + rho (g + J_g s))^+ and
mu^+ = mu + rho (h + J_h s) be the multipliers that minimiser implies. The network is

    eps x'   = s(x, lam, mu)                  (= -x + P^D_Omega(...): the projection layer)
    eps lam' = -lam + (lam + rho (g(x) + J_g(x) s))^+
    eps mu'  = rho (h(x) + J_h(x) s)

i.e. model (3) with the projection taken in the metric D and the dual layer driven by the
linearised constraints at the projected point. Its equilibria are exactly the KKT points
of problem (2): s = 0 gives lam = (lam + rho g)^+ (lam >= 0, g <= 0, lam.g = 0) and h = 0,
and s = 0 minimises the strictly convex m over the box iff -(grad f + J_g^T lam + J_h^T mu)
lies in the normal cone of Omega at x; conversely at a KKT point s = 0 is that minimiser
(m is strictly convex) and then lam' = mu' = 0. ``tests/test_neurodynamics.py`` checks this.
The Euler step of neuronal time eps with unit step is a stabilised SQP step (the dual layer
jumps to the multipliers of its own linearised step; Wright, Comput. Optim. Appl. 11, 1998;
Gill & Robinson, 2013), so near a KKT point the transient converges fast.

Metric (``neuro.metric``): ``gauss_newton`` (default) D = 2 J_r^T J_r + nu' I, with
f = ||r||^2 + f_rest (problems.py); ``newton`` the exact Hessian of the Lagrangian
f + lam.g + mu.h with its eigenvalues mirrored and floored at ``curvature_floor`` times the
largest; ``identity`` D = I / alpha (the plain gradient projection, made linearly implicit
in its penalty terms). nu' = (nu + regularisation) x the largest diagonal entry of
D + rho J_A^T J_A (Levenberg-Marquardt). The Gauss-Newton metric leaves out the curvature
of the constraints and of the dynamics, so near a KKT point the unit step converges only
linearly, often slowly (measured on a-uwv-s0-k055 of the bench: the KKT residual still
1e-2 after 40 steps); in the newton metric the same problem reaches 1e-7 in 10 steps, as
long as the floor is far below the smallest curvature (a floor of 1e-3 x the largest,
above the Hessian's smallest eigenvalue 0.02 there, held the rate at 0.5 per step). CNO
(:mod:`neuroplan.solvers.cno`) runs its population in the cheap Gauss-Newton metric and
polishes its best model in the newton metric.

Integration (explicit Euler with step control). Every Euler step, for all M models at once:
the metric projection is solved by a semismooth-Newton active-set iteration until its
active set settles (``qp_iters`` passes at most, compiled: :mod:`neuroplan.solvers.kernels`);
the Euler step dt (neuronal time, in units of eps) starts at 1 and halves, up to
``max_halvings`` times, until x + dt s satisfies Armijo on the merit L_rho(., lam, mu)
(c = 1e-4, rounding-level changes count as none); then x, lam, mu all take that step
(lam += dt (lam^+ - lam), mu += dt (mu^+ - mu)). A model for which no trial passes keeps
x and grows nu. x stays in Omega at every step (x + dt s is a convex combination of two
points of the box). nu shrinks /3 after a full step and grows x``nu_up`` after a shortened one.

Adaptive rho (per model): after a step whose violation did not fall below
``rho_decrease`` x the previous one (and is above tol), rho grows x``rho_growth`` up to
``rho_max``. rho does not enter the equilibrium conditions.

Stopping rule per model: the KKT residual at (x, lam, mu), i.e. the natural residual
||x - P_Omega(x - grad_x L)||_inf of the Lagrangian L = f + lam.g + mu.h, the violation
max(g^+, |h|) (of the problem with the margin, below) and the complementarity
max |min(lam, -g)|, all <= tol, and the velocity ||eps x'||_inf = ||s||_inf <= tol; or the
budget of ``max_steps`` Euler steps. A settling run (``run(settle=True)``, CNO's polish) stops
only when, besides, the dual velocity ||lam^+ - lam||_inf, ||mu^+ - mu||_inf and the last step
taken (primal and dual) are within tol, so the whole recorded state has come to rest; rho
then also grows on a dual velocity that does not fall at a KKT point to tol (a multiplier
of an inactive row wears down only by rho |g| per step otherwise). Recorded runs keep, per state, x, lam, mu, the
velocity ||x'||_inf and the KKT residual (Figs. 1 and 6). A model whose derivatives turn non-finite stops, counts as failed.

Margin (``neuro.margin``, default 5e-7 = tol/2): the models integrate the network of problem
(2) with g replaced by g + margin (every scaled inequality tightened by the margin) and stop
when that problem's violation is within the margin and its complementarity within
tol - margin. The returned point then satisfies g <= 0 exactly, as the Procedure's
acceptance test and the verifier require (a KKT point of (2) itself sits on its active
bounds within the tolerance on either side, and the exact test rejects the ones outside),
and it is a KKT point of (2) itself to tol. With margin 0 the equilibria are exactly the
KKT points of (2) (the tests check both).

All M models of a population advance together: one CasADi ``map`` call evaluates every
model's derivatives, compiled kernels (:mod:`neuroplan.solvers.kernels`) set up and solve
every model's projection and evaluate its KKT parts and merit, and a handful of batched numpy
operations do the rest. Only the active models' derivatives are carried from step to step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..problems import HorizonProblem
from . import kernels, stageqp


@dataclass
class NeuroResult:
    x: np.ndarray  # (M, n) final primal states
    lam: np.ndarray  # (M, n_g)
    mu: np.ndarray  # (M, n_h)
    f: np.ndarray  # (M,) scaled objective
    violation: np.ndarray  # (M,) max scaled violation
    residual: np.ndarray  # (M,) KKT residual at the end (max of natural residual, violation, complementarity)
    steps: int  # Euler steps taken (all models advance together)
    evaluations: int  # derivative evaluations, summed over models
    neuronal_time: np.ndarray  # (M,) neuronal time each model ran
    converged: np.ndarray  # (M,) bool
    trace: dict | None = field(default=None)  # t (S,), x (S, M, n), lam, mu, xdot (S, M), residual (S, M)


def kkt_parts(d: dict, X: np.ndarray, lam: np.ndarray, mu: np.ndarray):
    """(natural residual, violation, complementarity) per model, from derivatives ``d`` at X.

    natural residual ||x - P_Omega(x - grad_x L)||_inf with L = f + lam.g + mu.h (it covers
    the box multipliers), violation max(max g^+, max |h|), complementarity max |min(lam, -g)|
    (which also measures lam < 0)."""
    M = X.shape[0]
    nat, viol, comp = np.empty(M), np.empty(M), np.empty(M)
    c = np.ascontiguousarray
    kernels.kkt_parts(c(d["grad_f"], dtype=float), c(d["J_g"], dtype=float), c(d["J_h"], dtype=float),
                      c(d["g"], dtype=float), c(d["h"], dtype=float), c(X, dtype=float), c(lam, dtype=float),
                      c(mu, dtype=float), nat, viol, comp)
    return nat, viol, comp


def kkt_residual(P, X, pvec, lam, mu) -> np.ndarray:
    """max(natural residual, violation, complementarity) of candidates X (k, n) with
    multipliers lam (k, n_g), mu (k, n_h) on problem P (scaled, as the solvers see it)."""
    X = np.atleast_2d(np.asarray(X, float))
    d = P.derivs(X, pvec)
    nat, viol, comp = kkt_parts(d, X, np.atleast_2d(lam), np.atleast_2d(mu))
    return np.maximum(np.maximum(nat, viol), comp)


_BLAS_LIMITED = False


def single_thread_blas() -> None:
    """Limit BLAS to one thread in this process (once; threadpoolctl).

    The models' linear algebra works on matrices of the horizon's size (40 x 40 for K = 20),
    where BLAS threads cost far more than they give: measured on the 2-core machine of the
    bench while another process kept one core busy, one ``numpy.linalg.eigh`` of a 40 x 40
    matrix took 15 ms with OpenBLAS's threads and 0.4 ms with one thread."""
    global _BLAS_LIMITED
    if not _BLAS_LIMITED:
        from threadpoolctl import threadpool_limits
        threadpool_limits(limits=1, user_api="blas")
        _BLAS_LIMITED = True


class NeurodynamicModel:
    """A population of M models (3) advanced together."""

    def __init__(self, problem: HorizonProblem, cfg: dict):
        single_thread_blas()
        self.problem = problem
        self.rho = float(cfg["rho"])
        self.rho_max = float(cfg["rho_max"])
        self.rho_growth = float(cfg["rho_growth"])
        self.rho_decrease = float(cfg["rho_decrease"])
        self.eps = float(cfg["eps"])
        self.alpha = float(cfg["alpha"])
        self.metric = cfg["metric"]
        self.curv_floor = float(cfg["curvature_floor"])
        self.reg = float(cfg["regularisation"])
        self.dual_rate = float(cfg["dual_rate"])
        self.max_steps = int(cfg["max_steps"])
        self.tol = float(cfg["tol"])
        self.max_halvings = min(int(cfg["max_halvings"]), 60)  # 2^-60: below rounding
        self.nu_up = float(cfg["nu_up"])
        self.lm0 = float(cfg["lm_initial"])
        self.qp_iters = max(1, int(cfg["qp_iters"]))
        # the Gauss-Newton projection in stage form (a Riccati recursion per pass, O(K); see
        # neuroplan.solvers.stageqp) or dense (a Cholesky factor per pass, O(K^3), faster for short
        # horizons): neuro.projection auto | dense | stages, auto = stages from K = neuro.stages_from_K
        self.projection = str(cfg.get("projection", "auto"))
        self.stages_from_K = int(cfg.get("stages_from_K", 30))
        self.stage_form = (self.metric == "gauss_newton" and getattr(problem, "derivatives", "") == "stages"
                           and (self.projection == "stages"
                                or (self.projection == "auto" and problem.K >= self.stages_from_K)))
        self._stage_maps = None
        # upper limit of rho while a run settles (CNO's polish: run(settle=True)); cno.polish_rho_max
        self.settle_rho_max = max(float(cfg.get("settle_rho_max", self.rho_max)), self.rho_max)
        # the models solve (2) with g <= -margin and stop with a violation of that problem
        # within the margin, so the returned point keeps g <= 0 exactly (the Procedure's
        # acceptance test and the verifier use the exact bounds, SPEC §4.3, §5), and its KKT
        # residual for (2) itself stays within tol
        self.margin = min(float(cfg["margin"]), 0.5 * self.tol)
        if self.margin > 0.0:
            self._viol_scale = self.tol / self.margin
            self._comp_scale = self.tol / (self.tol - self.margin)
        else:
            self._viol_scale = self._comp_scale = 1.0
        kernels.warm_up()
        if self.stage_form:
            stageqp.warm_up()

    # ------------------------------------------------------------------ pieces
    def _derivs(self, X, pvec):
        d = self.problem.derivs(X, pvec, dense=False) if self.stage_form else self.problem.derivs(X, pvec)
        if self.margin:
            d["g"] = d["g"] + self.margin
        return d

    def merit(self, f, g, h, lam, mu, rho):
        """L_rho(x, lam, mu) for a batch (axis 0), rho per model."""
        out = np.empty(np.shape(f)[0])
        c = np.ascontiguousarray
        kernels.merit(c(f, dtype=float), c(g, dtype=float), c(h, dtype=float), c(lam, dtype=float), c(mu, dtype=float),
                      c(rho, dtype=float), out)
        return out

    def metric_matrix(self, X, d, lam, mu, pvec):
        """The objective's part of the metric (M, n, n), before rho J_h^T J_h and nu' I."""
        M, n = X.shape
        if self.metric == "identity":
            return np.broadcast_to(np.eye(n) / self.alpha, (M, n, n)).copy()
        if self.metric == "newton":
            H0 = self.problem.hessian(X, pvec, lam, mu)
            ev, U = np.linalg.eigh(H0)
            floor = self.curv_floor * np.maximum(np.abs(ev).max(axis=1, keepdims=True), 1e-12)
            ev = np.maximum(np.abs(ev), floor)
            return np.einsum("mij,mj,mkj->mik", U, ev, U)
        Jr = d["J_r"]
        return 2.0 * (Jr.transpose(0, 2, 1) @ Jr)

    def _maps(self):
        """The row groups of the stage-form kernels (stageqp.stage_rows), and the rows' blocks and destinations."""
        if self._stage_maps is None:
            SD = self.problem.stagewise_derivatives()
            self._stage_maps = (stageqp.stage_rows(SD._row_stage, SD._row_block, self.problem.K), SD._row_block,
                                SD._row_dest)
        return self._stage_maps

    def kkt(self, d, X, lam, mu):
        """:func:`kkt_parts` of derivatives ``d``, dense or (stage form alone) by an adjoint sweep."""
        if "J_g" in d:
            return kkt_parts(d, X, lam, mu)
        G, block, dest = self._maps()
        M = X.shape[0]
        nat, viol, comp = np.empty(M), np.empty(M), np.empty(M)
        c = np.ascontiguousarray
        stageqp.kkt_parts_stages(c(d["grad_f"], dtype=float), c(d["AB"]), c(d["Jy"]), *G["gh"], block, dest,
                                 c(d["g"], dtype=float), c(d["h"], dtype=float), c(X, dtype=float), c(lam, dtype=float),
                                 c(mu, dtype=float), nat, viol, comp)
        return nat, viol, comp

    def _step_stages(self, X, d, lam, mu, nu, rho, sets):
        """:meth:`step` in stage form (neuroplan.solvers.stageqp): the same projection, O(K)."""
        P = self.problem
        M, n = X.shape
        G, block, dest = self._maps()
        c_ = np.ascontiguousarray
        AB, Jy, w_r = c_(d["AB"]), c_(d["Jy"]), c_(d["w_r"])
        g, h = c_(d["g"]), c_(d["h"])
        lam, mu, rho = c_(lam), c_(mu), c_(rho)
        ny = Jy.shape[2]
        c, grad, shift, lmw = np.empty((M, n)), np.empty((M, n)), np.empty((M, P.n_g)), np.empty(M)
        Q = np.empty((M, P.K, ny, ny))
        stageqp.qp_setup_stages(c_(d["grad_f"]), AB, Jy, *G["all"], *G["g"], *G["h"], block, dest, w_r, g, h, lam, mu,
                                rho, nu + self.reg, 2.0, c, grad, shift, lmw, Q)
        s = np.zeros((M, n))
        dm = np.zeros(M)
        iters = np.zeros(M, np.int64)
        settled = np.zeros(M, bool)
        stageqp.box_qp_stages(AB, Jy, *G["all"], *G["g"], block, dest, w_r, 2.0, lmw, Q, c, shift, rho, -1.0 - X,
                              1.0 - X, sets, self.qp_iters, s, dm, iters, settled)
        lam_p, mu_p = np.empty_like(lam), np.empty_like(mu)
        stageqp.qp_multipliers_stages(AB, Jy, *G["gh"], block, dest, g, h, lam, mu, rho, s, lam_p, mu_p)
        return s, lam_p, mu_p, dm, grad

    def step(self, X, d, lam, mu, nu, rho, pvec, sets):
        """The projection s (M, n), the implied multipliers lam^+, mu^+, the model decrease
        m(s) - m(0) and the gradient of L_rho, for models at X with derivatives d.
        ``sets`` (M, n_g + 2n) bool: the active sets to start from, updated in place."""
        if "J_g" not in d:  # the stage form alone (stage_form)
            return self._step_stages(X, d, lam, mu, nu, rho, sets)
        P = self.problem
        M, n = X.shape
        B = np.ascontiguousarray(self.metric_matrix(X, d, lam, mu, pvec))
        c, grad, shift = np.empty((M, n)), np.empty((M, n)), np.empty((M, P.n_g))
        Jg = np.ascontiguousarray(d["J_g"])
        Jh = np.ascontiguousarray(d["J_h"])
        g, h = np.ascontiguousarray(d["g"]), np.ascontiguousarray(d["h"])
        lam, mu, rho = np.ascontiguousarray(lam), np.ascontiguousarray(mu), np.ascontiguousarray(rho)
        # B += rho J_h^T J_h, c, the gradient of L_rho, the Levenberg-Marquardt weight relative to the
        # largest diagonal entry of the full metric, shift = lam / rho + g (compiled, one call)
        kernels.qp_setup(B, np.ascontiguousarray(d["grad_f"]), Jg, g, Jh, h, lam, mu, rho, nu + self.reg, c, grad, shift)
        s = np.zeros((M, n))
        dm = np.zeros(M)
        iters = np.zeros(M, np.int64)
        settled = np.zeros(M, bool)
        kernels.box_qp(B, c, Jg, shift, rho, -1.0 - X, 1.0 - X, sets, self.qp_iters, s, dm, iters, settled)
        lam_p, mu_p = np.empty_like(lam), np.empty_like(mu)
        kernels.qp_multipliers(Jg, g, Jh, h, lam, mu, rho, s, lam_p, mu_p)
        return s, lam_p, mu_p, dm, grad

    # ------------------------------------------------------------------ run
    def run(self, X0, pvec, lam0=None, mu0=None, record=False, deadline=None, max_steps=None,
            settle=False) -> NeuroResult:
        """Integrate the models from (X0, lam0, mu0) until each stops (see the module docstring).

        ``settle`` (CNO's polish): a model stops only once its whole state has settled, i.e.
        also its dual velocity ||lam^+ - lam||, ||mu^+ - mu|| at the state and the last step it
        took (primal and dual, so at least one) are within tol; rho adapts to the dual layer
        too (it grows, up to ``settle_rho_max``, after a full step that did not cut the dual
        velocity below rho_decrease x the previous one)."""
        P = self.problem
        X = np.clip(np.array(X0, float), -1.0, 1.0)
        M, n = X.shape
        lam = np.zeros((M, P.n_g)) if lam0 is None else np.maximum(np.array(lam0, float), 0.0)
        mu = np.zeros((M, P.n_h)) if mu0 is None else np.array(mu0, float)
        max_steps = self.max_steps if max_steps is None else int(max_steps)
        active = np.ones(M, bool)
        t_neuro = np.zeros(M)
        res = np.full(M, np.inf)
        trace = {"t": [], "x": [], "lam": [], "mu": [], "xdot": [], "residual": []} if record else None
        xdot = np.full(M, np.inf)
        d = self._derivs(X, pvec)
        # the derivatives of the active models only (rows of ``ida``; the Jacobians are not copied
        # back and forth between a population-wide array and the active rows every step), and
        # population-wide copies of what the end of the run and the divergence check need
        da, ida = d, np.arange(M)
        dfull = {k: np.array(d[k]) for k in ("f", "grad_f", "g", "h")}
        evals = M
        steps = 0
        nu = np.full(M, self.lm0)
        rho = np.full(M, self.rho)
        diverged = np.zeros(M, bool)
        sets = np.zeros((M, P.n_g + 2 * n), bool)
        kd = self.dual_rate
        viol_prev = None
        last_full = np.zeros(M, bool)
        s_prev = np.zeros((M, n))
        last_move = np.full(M, np.inf)  # max of the last step's |dx|, |dlam|, |dmu| (settle)
        dv_prev = np.full(M, np.inf)  # dual velocity at the previous state (settle)
        for step_no in range(1, max_steps + 2):
            idx = np.flatnonzero(active)
            if not idx.size:
                break
            if idx.size != ida.size:  # models stopped since the last step (idx is a subset of ida)
                sel = np.isin(ida, idx, assume_unique=True)
                da, ida = {k: v[sel] for k, v in da.items()}, idx
            dsub = da
            nat, viol, comp = self.kkt(dsub, X[idx], lam[idx], mu[idx])
            # residual of problem (2) with g <= -margin: the violation must be within the margin
            # (so that g <= 0 holds exactly) and the complementarity within tol - margin
            res[idx] = np.maximum(np.maximum(nat, viol * self._viol_scale), comp * self._comp_scale)
            if viol_prev is None:
                viol_prev = np.full(M, np.inf)
            else:  # adaptive rho: a full step did not cut the violation enough
                slow = (viol > self.tol) & (viol > self.rho_decrease * viol_prev[idx]) & last_full[idx]
                rho[idx[slow]] = np.minimum(rho[idx[slow]] * self.rho_growth, self.rho_max)
            viol_prev[idx] = viol
            last = step_no > max_steps or (deadline is not None and time.perf_counter() > deadline)
            if not last or record:
                # the model's velocity at its state: the projection s (eps x' = s); a model
                # stops when its KKT residual and its velocity are both within tol
                st = sets[idx]
                s, lam_p, mu_p, dm, grad = self.step(X[idx], dsub, lam[idx], mu[idx], nu[idx], rho[idx], pvec, st)
                sets[idx] = st
                xdot[idx] = np.abs(s).max(axis=1) / self.eps
                kkt_ok = (res[idx] <= self.tol) & (xdot[idx] * self.eps <= self.tol)
                done = kkt_ok
                if settle:
                    dv = np.abs(lam_p - lam[idx]).max(axis=1) if P.n_g else np.zeros(idx.size)
                    if P.n_h:
                        dv = np.maximum(dv, np.abs(mu_p - mu[idx]).max(axis=1))
                    done = kkt_ok & (dv <= self.tol) & (last_move[idx] <= self.tol)
                    # adaptive rho on the dual layer too: at a KKT point to tol whose multipliers
                    # still creep at rho |g| per step (an inactive row whose multiplier is still
                    # positive, the primal held by the box), rho grows, up to settle_rho_max,
                    # until the jump clears it
                    slow = kkt_ok & (dv > self.tol) & (dv > self.rho_decrease * dv_prev[idx]) & last_full[idx]
                    rho[idx[slow]] = np.minimum(rho[idx[slow]] * self.rho_growth, self.settle_rho_max)
                    dv_prev[idx] = dv
            else:
                done = res[idx] <= self.tol
            if record:
                trace["t"].append(t_neuro.copy())
                trace["x"].append(X.copy())
                trace["lam"].append(lam.copy())
                trace["mu"].append(mu.copy())
                trace["xdot"].append(xdot.copy())
                trace["residual"].append(res.copy())
            active[idx[done]] = False
            if last:
                break
            keep = ~done
            idx = idx[keep]
            if not idx.size:
                break
            steps = step_no
            dsub = {k: v[keep] for k, v in dsub.items()} if not keep.all() else dsub
            s, lam_p, mu_p, dm, grad = s[keep], lam_p[keep], mu_p[keep], dm[keep], grad[keep]
            Xi, li, mi, ri = X[idx], lam[idx], mu[idx], rho[idx]
            # step control on the merit L_rho(., lam, mu): dt halves until Armijo holds; the
            # first (full-step) trial is evaluated with derivatives, reused if it is accepted
            L0 = self.merit(dsub["f"], dsub["g"], dsub["h"], li, mi, ri)
            dec = np.einsum("mn,mn->m", grad, s)
            tol_L = 4e-16 * (1.0 + np.abs(L0))
            # oscillation damping: a step that reverses the model's previous one (a period-2
            # mode of the unit Euler map) starts at half the step, which averages it out
            sp = s_prev[idx]
            cosv = np.einsum("mn,mn->m", s, sp) / (np.linalg.norm(s, axis=1) * np.linalg.norm(sp, axis=1) + 1e-300)
            dt0 = np.where(cosv < -0.5, 0.5, 1.0)
            trial = np.clip(Xi + dt0[:, None] * s, -1.0, 1.0)
            dn = self._derivs(trial, pvec)
            evals += idx.size
            Lt = self.merit(dn["f"], dn["g"], dn["h"], li, mi, ri)
            ok = Lt <= L0 + 1e-4 * dt0 * dec + tol_L
            dt = dt0.copy()
            Xn = Xi.copy()
            Xn[ok] = trial[ok]
            pending = ~ok
            dt[pending] *= 0.5
            moved = ok.copy()
            for _ in range(self.max_halvings):
                j = np.flatnonzero(pending)
                if not j.size:
                    break
                tr = np.clip(Xi[j] + dt[j, None] * s[j], -1.0, 1.0)
                ft, gt, ht = P.fgh(tr, pvec)
                gt = gt + self.margin
                Lt = self.merit(ft, gt, ht, li[j], mi[j], ri[j])
                okj = Lt <= L0[j] + 1e-4 * dt[j] * dec[j] + tol_L[j]
                Xn[j[okj]] = tr[okj]
                moved[j[okj]] = True
                pending[j[okj]] = False
                dt[j[~okj]] *= 0.5
            dt[~moved] = 0.0
            full = ok  # the first trial was taken: its derivatives are the new ones
            s_prev[idx] = dt[:, None] * s
            last_full[idx] = full
            nu[idx[full]] = np.maximum(nu[idx[full]] / 3.0, 1e-9)
            nu[idx[~full]] = np.minimum(nu[idx[~full]] * self.nu_up, 1e12)
            X[idx] = Xn
            w = (kd * dt)[:, None]
            lam[idx] = li + w * (lam_p - li)
            if P.n_h:
                mu[idx] = mi + w * (mu_p - mi)
            if settle:
                mv = np.abs(Xn - Xi).max(axis=1)
                if P.n_g:
                    mv = np.maximum(mv, np.abs(lam[idx] - li).max(axis=1))
                if P.n_h:
                    mv = np.maximum(mv, np.abs(mu[idx] - mi).max(axis=1))
                last_move[idx] = mv
            t_neuro[idx] += dt * self.eps
            # derivatives at the new states: the full-step trial's where it was taken, new ones
            # where a shorter step was, the old ones where none was
            if full.all():
                da = dn
            else:
                # in place: dsub's arrays are this step's own (a fresh selection, or the last
                # step's derivatives, referenced nowhere else)
                da = dsub
                for key, v in dn.items():
                    da[key][full] = v[full]
                other = ~full & moved
                if other.any():
                    dd = self._derivs(X[idx[other]], pvec)
                    evals += int(other.sum())
                    for key in da:
                        da[key][other] = dd[key]
            ida = idx
            for key in dfull:
                dfull[key][idx] = da[key]
            bad = ~(np.isfinite(dfull["f"]) & np.isfinite(dfull["grad_f"]).all(1) & np.isfinite(dfull["g"]).all(1)
                    & np.isfinite(dfull["h"]).all(1) & np.isfinite(X).all(1) & np.isfinite(lam).all(1))
            if "Jy" in da:  # the stage form: a model with non-finite stage data stays put there, so it has diverged
                bad[idx] |= ~(np.isfinite(da["Jy"]).all((1, 2)) & np.isfinite(da["AB"]).all((1, 2, 3)))
            if bad.any():
                diverged |= bad
                active &= ~bad
        converged = (res <= self.tol) & (xdot * self.eps <= self.tol) & ~diverged
        f = np.where(diverged, np.inf, dfull["f"])
        viol = np.where(diverged, np.inf, P.violation(dfull["g"] - self.margin, dfull["h"]))  # of problem (2) itself
        if record:
            trace = {k: np.array(v) for k, v in trace.items()}
        return NeuroResult(X, lam, mu, f.copy(), viol, res, steps, evals, t_neuro, converged, trace)
