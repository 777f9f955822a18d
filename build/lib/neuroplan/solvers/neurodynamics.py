"""The neurodynamic model (3): an augmented-Lagrangian projection network (SPEC §4.1).

With rho > 0 and L_rho(x, lam, mu) = f + (||(lam + rho g)^+||^2 - ||lam||^2)/(2 rho)
+ mu.h + (rho/2)||h||^2, the model used here is

    eps  x'  = -x + P_Omega( x - alpha D(x)^-1 grad_x L_rho(x, lam, mu) )       (primal layer)
    eps_d lam' = -lam + (lam + rho g(x))^+                                        (dual layer)
    eps_d mu'  =  rho h(x)

a two-timescale projection network (the dual layer slower, see Integration) with a
state-dependent metric D(x) and the projection taken in that metric. Its equilibria are
exactly the KKT points of problem (2): at an equilibrium lam = (lam + rho g)^+ gives
lam >= 0, g <= 0, lam.g = 0; h = 0; and for any positive definite D, x = P^D_Omega(x -
alpha D^-1 grad L) holds iff -grad_x L lies in the normal cone of Omega at x (the
projection in a metric is the minimiser of a strictly convex quadratic over the box).
``tests/test_neurodynamics.py`` checks this.

Metric (``neuro.metric``):

* ``gauss_newton`` (default): D = H_f + rho J_gA^T J_gA + rho J_h^T J_h + nu' I with
  H_f = 2 J_r^T J_r, where f = ||r||^2 + f_rest (see problems.py). The plain first-order
  flow (D = I) crawls on these problems (SPEC §4.1: Hessian eigenvalues up to 255 against
  flat directions); the metric makes the primal layer converge in a few neuronal time
  constants.
* ``newton``: H_f = the exact Hessian of the Lagrangian (CasADi), its eigenvalues clipped
  from below; slower per step, rarely better here.
* ``identity``: the plain model (3), D = I, P_Omega the clip.

Integration (metric models). The penalty terms of L_rho are stiff (rho J_g^T J_g against
the objective's curvature) and switch on and off with their active set, so they are
integrated linearly implicitly (semi-implicit Euler): the full step y - x minimises over
the box the convex model

    m(y) = alpha [grad f + J_h^T (mu + rho h)].(y - x) + |y - x|^2_{H_f + rho J_h^T J_h + nu' I} / 2
           + (1 / 2 rho) ||(lam + rho (g + J_g (y - x)))^+||^2,

whose gradient at y = x is alpha grad L_rho, so the equilibria are unchanged; the penalty
set A is the one at y (not at x). This box-constrained piecewise quadratic is solved for
all models at once by a semismooth Newton (primal-dual active-set) iteration on the penalty
set and the bounds (Hintermueller, Ito, Kunisch, SIAM J. Optim. 13(3), 2003) warm-started
from the model's sets of the previous step, at most ``qp_iters`` passes, every pass's
iterate clipped into the box a candidate and the one that lowers m most kept (a model
none of whose passes lowers m takes the diagonally scaled projected-gradient step). Step
control on the merit function L_rho(., lam, mu): the Euler step dt (neuronal time, in
units of eps) halves, up to ``max_halvings`` times, until x + dt (y - x) satisfies Armijo
(c = 1e-4, changes at rounding level count as none); a model for which no trial does
stays put, so L_rho never increases along the primal flow. The Levenberg-Marquardt weight
nu' = (nu + regularisation) x the metric's largest diagonal entry, nu shrinking /3 after a
full step and growing x``nu_up`` after a shortened one. x stays in Omega at every step.
The identity metric keeps the plain model: a projected-arc search on clip(x - dt alpha
grad L).

The dual layer moves on the slow timescale: once a model's primal residual falls below
omega (1e-2, shrinking x0.2 after every dual move, down to tol) its multipliers take one
step of rate ``dual_rate`` (1: the method-of-multipliers update).

Stopping rule per model: ||eps x'||_inf <= tol, the natural residual ||x - P_Omega(x -
grad L)||_inf <= tol, the dual residual ||(lam + rho g)^+ - lam||_inf <= tol and ||h||_inf
<= tol, or the budget of ``max_steps`` Euler steps (neuronal time) runs out: CNO re-seeds
the models and runs them again, so a short budget per run is a trade between PSO
exchanges and local descent (``neuroplan bench`` measured it: 15 steps). A model whose
derivatives turn non-finite stops and counts as failed.

All M models of a population advance together as one vectorised computation: one CasADi
``map`` call evaluates every model's derivatives, numpy does the rest batched along axis 0.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..problems import HorizonProblem


@dataclass
class NeuroResult:
    x: np.ndarray  # (M, n) final primal states
    lam: np.ndarray  # (M, n_g)
    mu: np.ndarray  # (M, n_h)
    f: np.ndarray  # (M,) scaled objective
    violation: np.ndarray  # (M,) max scaled violation
    residual: np.ndarray  # (M,) ||eps x'||_inf at the end
    steps: int  # Euler steps taken (all models advance together)
    evaluations: int  # derivative evaluations, summed over models
    neuronal_time: np.ndarray  # (M,) neuronal time each model ran
    converged: np.ndarray  # (M,) bool
    trace: dict | None = field(default=None)  # t (S,), x (S, M, n), lam (S, M, n_g), mu (S, M, n_h)


class NeurodynamicModel:
    """A population of M models (3) advanced together."""

    def __init__(self, problem: HorizonProblem, cfg: dict):
        self.problem = problem
        self.rho = float(cfg["rho"])
        self.eps = float(cfg["eps"])
        self.alpha = float(cfg["alpha"])
        self.metric = cfg["metric"]
        self.reg = float(cfg["regularisation"])
        self.dual_rate = float(cfg["dual_rate"])
        self.max_steps = int(cfg["max_steps"])
        self.tol = float(cfg["tol"])
        self.max_halvings = min(int(cfg["max_halvings"]), 60)  # 2^-60: below rounding
        self.nu_up = float(cfg["nu_up"])
        self.lm0 = 1e-2
        self.omega0 = 1e-2
        self.omega_shrink = 0.2
        self.qp_iters = max(1, int(cfg["qp_iters"]))

    # ------------------------------------------------------------------ pieces
    def merit(self, f, g, h, lam, mu):
        """L_rho(x, lam, mu) for a batch (axis 0)."""
        rho = self.rho
        pg = np.maximum(lam + rho * g, 0.0)
        return f + ((pg**2).sum(-1) - (lam**2).sum(-1)) / (2 * rho) + (mu * h).sum(-1) + 0.5 * rho * (h**2).sum(-1)

    def grad_L(self, d, lam, mu):
        a = np.maximum(lam + self.rho * d["g"], 0.0)
        grad = d["grad_f"] + (a[:, None, :] @ d["J_g"])[:, 0]
        if d["h"].shape[1]:
            grad += ((mu + self.rho * d["h"])[:, None, :] @ d["J_h"])[:, 0]
        return grad, a

    def base_metric(self, X, d, a, mu, pvec):
        """The objective's part of the metric, H_f (M, n, n), or None for the identity metric.

        gauss_newton: H_f = 2 J_r^T J_r; newton: the exact Hessian of the Lagrangian's smooth
        part with its eigenvalues clipped from below (relative to the largest).
        """
        if self.metric == "identity":
            return None
        if self.metric == "newton":
            M = X.shape[0]
            v = mu + self.rho * d["h"] if d["h"].shape[1] else np.zeros((M, 0))
            H0 = self.problem.hessian(X, pvec, a, v)
            ev, U = np.linalg.eigh(H0)
            floor = 1e-3 * np.maximum(np.abs(ev).max(axis=1, keepdims=True), 1e-12)
            ev = np.maximum(np.abs(ev), floor)
            return np.einsum("mij,mj,mkj->mik", U, ev, U)
        Jr = d["J_r"]
        return 2.0 * (Jr.transpose(0, 2, 1) @ Jr)

    def step(self, X, d, lam, mu, nu, pvec, sets=None):
        """The full step s = y - x of the primal layer (M, n) and the gradient of L_rho.

        identity metric: y = P_Omega(x - alpha grad L), the plain model (3).

        gauss_newton / newton: the penalty terms of L_rho are stiff (rho J_g^T J_g against
        the objective's curvature), so they are integrated linearly implicitly: y minimises
        over the box Omega the convex model

            m(y) = alpha [grad f + J_h^T (mu + rho h)].(y - x) + |y - x|^2_{H_f + nu' I} / 2
                   + (1 / 2 rho) ||(lam + rho (g + J_g (y - x)))^+||^2 + (rho/2) |J_h (y - x)|^2

        i.e. y = P_Omega^D(x - D^-1 alpha grad L) in the metric D = H_f + rho J_gA^T J_gA
        + rho J_h^T J_h + nu' I, the projection taken in that metric, with the penalty's
        active set A evaluated at y instead of x. m is convex with gradient alpha grad L at
        y = x, so y = x exactly at the KKT points, and any y with m(y) < m(x) is a descent
        direction of L_rho. nu' = (nu + regularisation) times the largest diagonal entry of
        the metric (Levenberg-Marquardt). Solved per model by a semismooth Newton
        (primal-dual active-set) iteration on the penalty set A and the bounds together,
        vectorised over the population (Hintermueller, Ito, Kunisch, SIAM J. Optim. 13(3),
        2003), for at most ``qp_iters`` passes, starting from ``sets`` (the model's sets of
        its previous step) if given; of every pass's iterate clipped into the box, the one
        that lowers m most is the step, else (none does) the diagonally scaled projected
        gradient step. Returns (s, grad L, the sets of the chosen step).
        """
        rho, al = self.rho, self.alpha
        P = self.problem
        grad, a = self.grad_L(d, lam, mu)
        lo, hi = -1.0 - X, 1.0 - X
        Hf = self.base_metric(X, d, a, mu, pvec)
        if Hf is None:
            return np.clip(-al * grad, lo, hi), grad, None
        M, n = X.shape
        idx = np.arange(n)
        Jg, g = d["J_g"], d["g"]
        B = Hf
        c = d["grad_f"].copy()
        if P.n_h:
            Jh = d["J_h"]
            B = B + rho * (Jh.transpose(0, 2, 1) @ Jh)
            c += ((mu + rho * d["h"])[:, None, :] @ Jh)[:, 0]
        c *= al
        A0 = a > 0
        diag0 = np.einsum("mii->mi", B) + rho * np.einsum("mgn,mgn,mg->mn", Jg, Jg, A0)
        scale = np.maximum(diag0.max(axis=1), 1e-12)
        B = B.copy()
        B[:, idx, idx] += ((nu + self.reg) * scale)[:, None]
        B[~np.isfinite(B)] = 0.0
        shift = lam / rho + g  # (lam + rho (g + J_g s))^+ / rho = (shift + J_g s)^+
        ng = g.shape[1]
        if sets is None:  # the sets at s = 0: explicit penalty set, bounds pushed outward
            sets = np.concatenate([A0, (X >= 1.0) & (c < 0), (X <= -1.0) & (c > 0)], axis=1)
        pen = lambda t: (np.maximum(t, 0.0) ** 2).sum(axis=1)  # noqa: E731
        pen0 = pen(shift)

        def mv(Mx, v):  # batched matrix-vector product
            return (Mx @ v[..., None])[..., 0]

        best = np.zeros((M, n))
        best_dm = np.zeros(M)  # s = 0: no change
        best_sets = sets.copy()
        todo = np.arange(M)  # models whose sets have not settled yet
        for _ in range(self.qp_iters):
            St = sets[todo]
            A, up, dn = St[:, :ng], St[:, ng:ng + n], St[:, ng + n:]
            Jt, sh = Jg[todo], shift[todo]
            JA = Jt * A[:, :, None]
            D = B[todo] + rho * (JA.transpose(0, 2, 1) @ JA)
            lin = c[todo] + al * rho * (JA.transpose(0, 2, 1) @ np.where(A, sh, 0.0)[..., None])[..., 0]
            act = up | dn
            free = ~act
            lo_t, hi_t = lo[todo], hi[todo]
            sb = np.where(up, hi_t, np.where(dn, lo_t, 0.0))
            Dm = D * (free[:, :, None] & free[:, None, :])
            Dm[:, idx, idx] += act
            rhs = np.where(free, -lin - mv(D, sb), sb)
            try:
                s = np.linalg.solve(Dm, rhs[..., None])[..., 0]
            except np.linalg.LinAlgError:
                with np.errstate(all="ignore"):
                    s = (np.linalg.pinv(np.where(np.isfinite(Dm), Dm, 0.0)) @ rhs[..., None])[..., 0]
            s = np.where(np.isfinite(s), s, 0.0)
            # the sets this iterate implies (semismooth Newton / primal-dual active sets)
            dg = np.einsum("mii->mi", D)
            mub = np.where(act, -(mv(D, s) + lin), 0.0)
            nup = mub + dg * (s - hi_t) > 0
            ndn = (mub + dg * (s - lo_t) < 0) & ~nup
            Js = mv(Jt, s)
            new = np.concatenate([sh + Js > 0, nup, ndn], axis=1)
            # safeguard: every pass's iterate, clipped into the box, is a candidate; the one
            # that lowers the model m most is the step
            sc = np.clip(s, lo_t, hi_t)
            Jsc = mv(Jt, sc) if (sc != s).any() else Js
            dmc = (np.einsum("mi,mi->m", c[todo], sc) + 0.5 * np.einsum("mi,mi->m", sc, mv(B[todo], sc))
                   + al * 0.5 * rho * (pen(sh + Jsc) - pen0[todo]))
            imp = dmc < best_dm[todo]
            ti = todo[imp]
            best[ti], best_dm[ti], best_sets[ti] = sc[imp], dmc[imp], new[imp]
            settled = (new == St).all(axis=1)
            sets[todo] = new
            todo = todo[~settled]
            if not todo.size:
                break
        s = best
        bad = ~(best_dm < 0)  # no pass lowered the model: the scaled projected gradient step
        if bad.any():
            dgB = np.einsum("mii->mi", B)[bad]
            s[bad] = np.clip(-al * grad[bad] / np.maximum(dgB, 1e-300), lo[bad], hi[bad])
            best_sets[bad] = sets[bad]
        sets = best_sets
        return s, grad, sets

    # ------------------------------------------------------------------ run
    def run(self, X0, pvec, lam0=None, mu0=None, record=False, deadline=None) -> NeuroResult:
        P = self.problem
        rho = self.rho
        X = np.clip(np.array(X0, float), -1.0, 1.0)
        M = X.shape[0]
        lam = np.zeros((M, P.n_g)) if lam0 is None else np.array(lam0, float)
        mu = np.zeros((M, P.n_h)) if mu0 is None else np.array(mu0, float)
        active = np.ones(M, bool)
        t_neuro = np.zeros(M)
        res = np.full(M, np.inf)
        trace = {"t": [], "x": [], "lam": [], "mu": []} if record else None
        d = P.derivs(X, pvec)
        evals = M
        steps = 0
        nu = np.full(M, self.lm0)
        omega = np.full(M, self.omega0)
        diverged = np.zeros(M, bool)
        sets, have_sets = None, np.zeros(M, bool)  # penalty and bound sets of the last step
        for step_no in range(1, self.max_steps + 1):
            steps = step_no
            idx = np.flatnonzero(active)
            dsub = d if idx.size == M else {k: v[idx] for k, v in d.items()}  # step() does not write d
            s, grad, st = self.step(X[idx], dsub, lam[idx], mu[idx], nu[idx], pvec,
                                    None if sets is None or not have_sets[idx].all() else sets[idx])
            if st is not None:
                if sets is None:
                    sets = np.zeros((M, st.shape[1]), bool)
                sets[idx] = st
                have_sets[idx] = True
            a = np.maximum(lam[idx] + rho * dsub["g"], 0.0)
            res[idx] = np.abs(s).max(axis=1)
            dual_res = (np.abs(a - lam[idx]).max(axis=1) if P.n_g else np.zeros(idx.size))
            h_res = np.abs(d["h"][idx]).max(axis=1) if P.n_h else np.zeros(idx.size)
            # the natural residual ||x - P_Omega(x - grad L)||_inf as well: metric-independent
            nat = np.abs(np.clip(X[idx] - grad, -1.0, 1.0) - X[idx]).max(axis=1)
            done = (res[idx] <= self.tol) & (nat <= self.tol) & (dual_res <= self.tol) & (h_res <= self.tol)
            if record:
                trace["t"].append(t_neuro.copy())
                trace["x"].append(X.copy())
                trace["lam"].append(lam.copy())
                trace["mu"].append(mu.copy())
            active[idx[done]] = False
            keep = ~done
            idx, grad, s = idx[keep], grad[keep], s[keep]
            if not idx.size or (deadline is not None and time.perf_counter() > deadline):
                break
            # step control on the merit L_rho(., lam, mu), multipliers fixed: the Euler step
            # dt (in units of eps) halves until the step decreases L_rho (Armijo, c = 1e-4)
            L0 = self.merit(d["f"][idx], d["g"][idx], d["h"][idx], lam[idx], mu[idx])
            plain = self.metric == "identity"
            dt = np.ones(idx.size)
            pending = np.ones(idx.size, bool)
            moved = np.zeros(idx.size, bool)
            gn = d["g"][idx].copy()
            hn = d["h"][idx].copy()
            Xn = X[idx].copy()
            for _ in range(self.max_halvings + 1):
                j = np.flatnonzero(pending)
                if plain:  # projected arc: the shortened gradient step, then the clip
                    trial = np.clip(X[idx[j]] - (self.alpha * dt[j])[:, None] * grad[j], -1.0, 1.0)
                else:  # the segment towards the metric projection
                    trial = X[idx[j]] + dt[j, None] * s[j]
                ft, gt, ht = P.fgh(trial, pvec)
                Lt = self.merit(ft, gt, ht, lam[idx[j]], mu[idx[j]])
                dec = np.einsum("mn,mn->m", grad[j], trial - X[idx[j]])
                # Armijo, with rounding-level changes of L_rho counted as no change
                ok = Lt <= L0[j] + 1e-4 * dec + 4e-16 * (1.0 + np.abs(L0[j]))
                jj = j[ok]
                Xn[jj], gn[jj], hn[jj] = trial[ok], gt[ok], ht[ok]
                moved[jj] = True
                pending[jj] = False
                if not pending.any():
                    break
                dt[j[~ok]] *= 0.5
            # no acceptable step: the model stays where it is (L_rho never increases)
            dt[~moved] = 0.0
            # Levenberg-Marquardt: the metric's regularisation shrinks after a full step and
            # grows by nu_up after a shortened one (growing it by nu_up per halving instead
            # was measured worse on the bench: 95% instead of 100% of UWV problems within 1e-3)
            full = dt == 1.0
            nu[idx[full]] = np.maximum(nu[idx[full]] / 3.0, 1e-9)
            nu[idx[~full]] = np.minimum(nu[idx[~full]] * self.nu_up, 1e12)
            X[idx] = np.clip(Xn, -1.0, 1.0)
            t_neuro[idx] += dt * self.eps
            # dual layer on the slow timescale: it moves once the primal layer has (nearly)
            # settled, ||eps x'|| <= omega, omega shrinking after each dual move
            ready = res[idx] <= omega[idx]
            if ready.any():
                r_ = idx[ready]
                kd = self.dual_rate
                lam[r_] += kd * (np.maximum(lam[r_] + rho * gn[ready], 0.0) - lam[r_])
                if P.n_h:
                    mu[r_] += kd * rho * hn[ready]
                omega[r_] = np.maximum(omega[r_] * self.omega_shrink, self.tol)
            d_new = P.derivs(X[idx], pvec)
            evals += idx.size
            for key in d:
                d[key][idx] = d_new[key]
            # numerical faults (NaN/inf from a diverging ODE or model): that model stops and
            # counts as failed (infinite violation); the others go on
            bad = ~(np.isfinite(d["f"]) & np.isfinite(d["grad_f"]).all(1) & np.isfinite(d["g"]).all(1)
                    & np.isfinite(d["h"]).all(1) & np.isfinite(X).all(1) & np.isfinite(lam).all(1))
            if bad.any():
                diverged |= bad
                active &= ~bad
        f = np.where(diverged, np.inf, d["f"])
        viol = np.where(diverged, np.inf, P.violation(d["g"], d["h"]))
        if record:
            trace = {k: np.array(v) for k, v in trace.items()}
        return NeuroResult(X, lam, mu, f.copy(), viol, res, steps, evals, t_neuro, ~active & ~diverged, trace)
