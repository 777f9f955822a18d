"""The neurodynamic model (3): an augmented-Lagrangian projection network (SPEC §4.1).

With rho > 0 and L_rho(x, lam, mu) = f + (||(lam + rho g)^+||^2 - ||lam||^2)/(2 rho)
+ mu.h + (rho/2)||h||^2, the model used here is

    eps  x'  = -x + P_Omega( x - alpha D(x)^-1 grad_x L_rho(x, lam, mu) )       (primal layer)
    eps_d lam' = -lam + (lam + rho g(x))^+                                        (dual layer)
    eps_d mu'  =  rho h(x)

a two-timescale projection network (the dual layer slower, see Integration) with a
state-dependent metric D(x). Its equilibria are exactly the KKT points of problem (2): at an equilibrium
lam = (lam + rho g)^+ gives lam >= 0, g <= 0, lam.g = 0; h = 0; and, D being positive
definite with the structure below, x = P_Omega(x - alpha D^-1 grad L) holds iff x is a
stationary point of L over the box (Bertsekas, "Projected Newton methods for optimization
problems with simple constraints", SIAM J. Control Optim. 20(2), 1982), i.e. iff
-grad_x L lies in the normal cone of Omega at x. ``tests/test_neurodynamics.py`` checks this.

Metric (``neuro.metric``):

* ``gauss_newton`` (default): D = 2 J_r^T J_r + rho J_gA^T J_gA + rho J_h^T J_h + delta I,
  where f = ||r||^2 + f_rest (see problems.py) and A are the constraints whose shifted
  multiplier (lam + rho g)^+ is positive; rows/columns of inputs that sit on a bound with
  the gradient pushing outward are replaced by their diagonal (Bertsekas' reduced metric),
  so the projection in that metric is the plain clip. The plain first-order flow (D = I)
  crawls on these problems (SPEC §4.1: Hessian eigenvalues up to 255 against flat
  directions); the Gauss-Newton metric makes the primal layer converge in a few
  neuronal time constants.
* ``newton``: the exact Hessian of the Lagrangian (CasADi), its eigenvalues clipped from
  below, plus the Gauss-Newton terms of the penalty; slower per step, rarely better here.
* ``identity``: the plain model (3), D = I.

Integration: explicit Euler in neuronal time with step eps (one neuronal time unit per
step) and step control on the merit function L_rho(., lam, mu): the metric is regularised,
D = H + nu I (Levenberg-Marquardt), and nu grows (x4, up to 10 times) until the step
x <- P_Omega(x - alpha D^-1 grad L) decreases L_rho (Armijo, c = 1e-4); a model for which
no trial decreases L_rho stays where it is, so L_rho never increases along the primal
flow; nu shrinks (/3) after a first-try success. The projection is a clip, so x stays in
Omega at every step. The dual layer moves on the slow timescale: once a model's primal
residual falls below omega (1e-2, shrinking x0.2 after every dual move, down to tol) its
multipliers take one step of rate ``dual_rate`` (1: the method-of-multipliers update).

Stopping rule per model: ||eps x'||_inf <= tol, dual residual ||(lam + rho g)^+ - lam||_inf
<= tol and ||h||_inf <= tol, or the budget of ``max_steps`` Euler steps (neuronal time)
runs out. A model whose derivatives turn non-finite stops and counts as failed.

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
        self.max_halvings = 10
        self.lm0 = 1e-2
        self.near = float(cfg.get("near", 0.0))
        self.omega0 = 1e-2
        self.omega_shrink = 0.2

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

    def metric_matrix(self, X, d, grad, a, mu, pvec):
        """Reduced Gauss-Newton metric H (M, n, n) and the eps-active mask (M, n).

        H = 2 J_r^T J_r + rho J_gA^T J_gA + rho J_h^T J_h over the constraints that are
        active or within ``near`` of their bound; rows and columns of inputs on a bound with
        the gradient pushing outward are decoupled (Bertsekas' reduced metric), so the
        projection in the metric is the plain clip.
        """
        rho = self.rho
        M, n = X.shape
        delta = 1e-3
        active = ((X <= -1 + delta) & (grad > 0)) | ((X >= 1 - delta) & (grad < 0))
        if self.metric == "identity":
            return None, active
        Jr, Jg = d["J_r"], d["J_g"]
        if self.metric == "newton":
            # exact Hessian of the augmented Lagrangian's smooth part, made positive definite
            # by clipping its eigenvalues from below (relative to the largest)
            v = mu + rho * d["h"] if d["h"].shape[1] else np.zeros((M, 0))
            H = self.problem.hessian(X, pvec, a, v)
            ev, U = np.linalg.eigh(H)
            floor = 1e-3 * np.maximum(np.abs(ev).max(axis=1, keepdims=True), 1e-12)
            ev = np.maximum(np.abs(ev), floor)
            H = np.einsum("mij,mj,mkj->mik", U, ev, U)
        else:
            Jr_t = Jr.transpose(0, 2, 1)
            H = 2.0 * (Jr_t @ Jr)
        near = (a > 0) | (d["g"] > -self.near)
        Jga = Jg * near[:, :, None]
        H = H + rho * (Jga.transpose(0, 2, 1) @ Jga)
        if d["h"].shape[1]:
            H += rho * (d["J_h"].transpose(0, 2, 1) @ d["J_h"])
        keep = ~active
        H *= keep[:, :, None] & keep[:, None, :]
        return H, active

    def direction(self, H, active, grad, nu):
        """D^-1 grad L with D = H + nu I (Levenberg-Marquardt regularisation), batched."""
        if H is None:
            return grad
        n = grad.shape[1]
        D = H.copy()
        idx = np.arange(n)
        diag = np.einsum("mnn->mn", H)
        scale = np.maximum(diag.max(axis=1), 1e-12)[:, None]
        D[:, idx, idx] = np.where(active, scale, diag) + nu[:, None] * scale
        try:
            return np.linalg.solve(D, grad[..., None])[..., 0]
        except np.linalg.LinAlgError:  # a singular or non-finite metric: pseudo-inverse
            with np.errstate(all="ignore"):
                D = np.where(np.isfinite(D), D, 0.0)
                return (np.linalg.pinv(D) @ grad[..., None])[..., 0]

    def residual(self, X, step):
        """||-x + P_Omega(x - alpha D^-1 grad L)||_inf = ||eps x'||_inf."""
        return np.abs(np.clip(X - self.alpha * step, -1.0, 1.0) - X).max(axis=1)

    # ------------------------------------------------------------------ run
    def run(self, X0, pvec, lam0=None, mu0=None, record=False, deadline=None) -> NeuroResult:
        P = self.problem
        X = np.clip(np.array(X0, float), -1.0, 1.0)
        M = X.shape[0]
        lam = np.zeros((M, P.n_g)) if lam0 is None else np.array(lam0, float)
        mu = np.zeros((M, P.n_h)) if mu0 is None else np.array(mu0, float)
        active = np.ones(M, bool)
        t_neuro = np.zeros(M)
        res = np.full(M, np.inf)
        evals = 0
        trace = {"t": [], "x": [], "lam": [], "mu": []} if record else None
        d = P.derivs(X, pvec)
        evals += M
        steps = 0
        nu = np.full(M, self.lm0)
        omega = np.full(M, self.omega0)
        diverged = np.zeros(M, bool)
        for step_no in range(1, self.max_steps + 1):
            steps = step_no
            grad, a = self.grad_L(d, lam, mu)
            H, act = self.metric_matrix(X, d, grad, a, mu, pvec)
            step = self.direction(H, act, grad, nu)
            target = np.clip(X - step, -1.0, 1.0)
            res = np.abs(target - X).max(axis=1)
            dual_res = (np.abs(np.maximum(lam + self.rho * d["g"], 0.0) - lam).max(axis=1) if P.n_g
                        else np.zeros(M))
            h_res = np.abs(d["h"]).max(axis=1) if P.n_h else np.zeros(M)
            done = (res <= self.tol) & (dual_res <= self.tol) & (h_res <= self.tol)
            active &= ~done
            if record:
                trace["t"].append(t_neuro.copy())
                trace["x"].append(X.copy())
                trace["lam"].append(lam.copy())
                trace["mu"].append(mu.copy())
            if not active.any() or (deadline is not None and time.perf_counter() > deadline):
                break
            idx = np.flatnonzero(active)
            # step control on the merit function L_rho(., lam, mu), multipliers fixed: the
            # metric's regularisation nu grows until the step decreases L_rho (Armijo)
            L0 = self.merit(d["f"][idx], d["g"][idx], d["h"][idx], lam[idx], mu[idx])
            pending = np.ones(idx.size, bool)
            first = np.ones(idx.size, bool)
            Xn = X[idx].copy()
            gn = np.empty((idx.size, P.n_g))
            hn = np.empty((idx.size, P.n_h))
            st = step[idx]
            for trial_no in range(self.max_halvings + 1):
                j = np.flatnonzero(pending)
                if trial_no:
                    st_j = self.direction(None if H is None else H[idx[j]], act[idx[j]], grad[idx[j]], nu[idx[j]])
                    if H is None:
                        st_j = st_j * 0.5**trial_no
                else:
                    st_j = st[j]
                trial = np.clip(X[idx[j]] - self.alpha * st_j, -1.0, 1.0)
                ft, gt, ht = P.fgh(trial, pvec)
                Lt = self.merit(ft, gt, ht, lam[idx[j]], mu[idx[j]])
                decrease = np.einsum("mn,mn->m", grad[idx[j]], trial - X[idx[j]])
                ok = Lt <= L0[j] + 1e-4 * decrease
                jj = j[ok]
                Xn[jj], gn[jj], hn[jj] = trial[ok], gt[ok], ht[ok]
                pending[jj] = False
                if trial_no == self.max_halvings:
                    # no acceptable step: the model stays where it is (L_rho never increases)
                    jn = j[~ok]
                    _, gn[jn], hn[jn] = d["f"][idx[jn]], d["g"][idx[jn]], d["h"][idx[jn]]
                    pending[jn] = False
                first[j[~ok]] = False
                if not pending.any():
                    break
                nu[idx[j[~ok]]] = np.minimum(nu[idx[j[~ok]]] * 4.0, 1e12)
            nu[idx[first]] = np.maximum(nu[idx[first]] / 3.0, 1e-9)
            dt = np.full(idx.size, self.eps)
            X[idx] = Xn
            t_neuro[idx] += dt
            # dual layer on the slow timescale: it moves once the primal layer has (nearly)
            # settled, ||eps x'|| <= omega, omega shrinking after each dual move
            ready = res[idx] <= omega[idx]
            if ready.any():
                r_ = idx[ready]
                kd = self.dual_rate
                lam[r_] += kd * (np.maximum(lam[r_] + self.rho * gn[ready], 0.0) - lam[r_])
                if P.n_h:
                    mu[r_] += kd * self.rho * hn[ready]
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
