"""Exact derivatives of the single-shooting horizon problems, assembled stage by stage.

:class:`~neuroplan.problems.horizon.HorizonProblem` poses (4)/(5) in the inputs x alone (single
shooting): the states are the RK4 rollout of x. Differentiating that rollout as one expression
(``problem.derivatives: single``) gives dense Jacobians whose generated C grows like K^2 (and the
Hessian of the Lagrangian faster still: 9.5 MB of C for the UWV's K = 20, 154 MB at K = 80, too
large to compile). Here (``problem.derivatives: stages``, the default) the same derivatives come
from three small functions of one stage, evaluated for all stages and candidates in one mapped
call each, and the chain rule of the rollout, written out in numpy:

* stage k = 0..K-1 has the variables y_k = (z_k, x_k, x_{k-1}) (the state at node k, the stage's
  input and the input before it; z_0 and x_{-1} are parameters) and returns z_{k+1} = RK4(z_k, x_k)
  with A_k = dz_{k+1}/dz_k, B_k = dz_{k+1}/dx_k, its residuals r_k of J (node k+1's, the inputs'
  and, for (5), the heading's: the single-shooting order) and its rows c_k of g (the rows between
  the nodes of sub-step k, the node rows and the obstacle row of node k+1), with their Jacobians in y_k;
  the last stage also returns node K's terminal residuals, f_rest, (4e)-(4g) and h;
* the sensitivities S_k = dz_k/dx follow S_0 = 0, S_{k+1} = A_k S_k + B_k E_k (E_k picks x_k), so
  dy_k/dx = Y_k = [S_k; E_k; E_{k-1}] and every row's gradient is its Jacobian in y_k times Y_k;
* the Hessian of the Lagrangian L = f + w.g + v.h is, by the second-order adjoint,
  sum_k Y_k^T Q_k Y_k with Q_k the Hessian in y_k of l_k + lambda_{k+1}.RK4(z_k, x_k), l_k the stage's
  part of L and lambda the costates, lambda_{K-1} = grad_z l_{K-1}, lambda_k = grad_z l_k + A_k^T lambda_{k+1}
  (exact: nothing is dropped, unlike a Gauss-Newton product).

The numbers are those of the single-shooting expressions to rounding
(``tests/test_shooting_derivatives.py`` compares both on recorded problems). The generated C holds one stage
of each kind, so it does not grow with K, and compiles in seconds.
"""

from __future__ import annotations

import casadi as ca
import numba as nb
import numpy as np

from .codegen import FAST_FLAGS, compiled
from .primitives import _rk4_and_samples, buffered_call

#: gcc flags of the stage Hessians (see StageDerivatives)
HESSIAN_FLAGS = ("-O0", "-ffp-contract=off")

#: the chain rule's loops, compiled (numba; cached in __pycache__ like the neurodynamic kernels):
#: plain double-precision arithmetic in a fixed order, so the numbers do not depend on M
_jit = nb.njit(cache=True, nogil=True, fastmath=False, boundscheck=False)


@_jit
def _sensitivities(AB, nx, m):
    """S (M, K, nx, n): S_0 = 0, S_{k+1} = A_k S_k + B_k E_k (only the columns of x_0..x_k are non-zero)."""
    M, K1 = AB.shape[0], AB.shape[1]
    K = K1 + 1
    n = K * m
    S = np.zeros((M, K, nx, n))
    for a in range(M):
        for k in range(K1):
            w = k * m
            for i in range(nx):
                for j in range(nx):
                    coef = AB[a, k, i, j]
                    for c in range(w):
                        S[a, k + 1, i, c] += coef * S[a, k, j, c]
                for j in range(m):
                    S[a, k + 1, i, w + j] = AB[a, k, i, nx + j]
    return S


@_jit
def _project(S, Jy, stage, dest, block, w_r, out_r, out_g, out_h, out_f):
    """Rows of single-shooting Jacobians: row r of block ``block[r]`` (0: J_r, scaled by w_r;
    1: J_g; 2: J_h; 3: the gradient of f_rest), at its row ``dest[r]``, is Jy[:, r] Y_{stage[r]},
    Y_k = [S_k; E_k; E_{k-1}]; every block its own contiguous array."""
    M, R, ny = Jy.shape
    nx = S.shape[2]
    n = S.shape[3]
    m = (ny - nx) // 2
    for a in range(M):
        for r in range(R):
            k = stage[r]
            d = dest[r]
            b = block[r]
            out = out_r if b == 0 else (out_g if b == 1 else (out_h if b == 2 else out_f))
            w = w_r if b == 0 else 1.0
            w_ = k * m
            for c in range(n):
                out[a, d, c] = 0.0
            for i in range(nx):
                coef = Jy[a, r, i]
                if coef != 0.0:
                    for c in range(w_):
                        out[a, d, c] += coef * S[a, k, i, c]
            for j in range(m):
                out[a, d, w_ + j] = Jy[a, r, nx + j]
                if k:
                    out[a, d, w_ - m + j] += Jy[a, r, nx + m + j]
            if w != 1.0:
                for c in range(n):
                    out[a, d, c] *= w


@_jit
def _forward(AB, Jy, order, ptr, d, nx, m, K, vals, dz, y):
    """vals[r] = Jy[r] . dy_k for every row r of stage k (rows ``order[ptr[k]:ptr[k+1]]``), with
    dy_k = (dz_k, d_k, d_{k-1}), dz_0 = 0, d_{-1} = 0, dz_{k+1} = A_k dz_k + B_k d_k."""
    ny = nx + 2 * m
    for i in range(nx):
        dz[i] = 0.0
    for k in range(K):
        for i in range(nx):
            y[i] = dz[i]
        for j in range(m):
            y[nx + j] = d[k * m + j]
            y[nx + m + j] = d[(k - 1) * m + j] if k > 0 else 0.0
        for p in range(ptr[k], ptr[k + 1]):
            r = order[p]
            v = 0.0
            for i in range(ny):
                v += Jy[r, i] * y[i]
            vals[r] = v
        if k < K - 1:
            for i in range(nx):
                v = 0.0
                for j in range(nx):
                    v += AB[k, i, j] * y[j]
                for j in range(m):
                    v += AB[k, i, nx + j] * y[nx + j]
                dz[i] = v


@_jit
def _adjoint(AB, Jy, order, ptr, wrow, nx, m, K, out, mu, tmp, gy):
    """out = sum_r wrow[r] Jy[r] Y_k (the transposed product J^T wrow), by the backward sweep
    mu_k = gy_k,z + A_k^T mu_{k+1}: out[d_k] = gy_k,x + B_k^T mu_{k+1} + gy_{k+1},prev."""
    ny = nx + 2 * m
    for a in range(K * m):
        out[a] = 0.0
    for i in range(nx):
        mu[i] = 0.0
    for k in range(K - 1, -1, -1):
        for i in range(ny):
            gy[i] = 0.0
        for p in range(ptr[k], ptr[k + 1]):
            r = order[p]
            w = wrow[r]
            if w != 0.0:
                for i in range(ny):
                    gy[i] += w * Jy[r, i]
        for j in range(m):
            v = gy[nx + j]
            if k < K - 1:
                for i in range(nx):
                    v += AB[k, i, nx + j] * mu[i]
            out[k * m + j] += v
            if k > 0:
                out[(k - 1) * m + j] += gy[nx + m + j]
        if k > 0:
            for i in range(nx):
                v = gy[i]
                if k < K - 1:
                    for j in range(nx):
                        v += AB[k, j, i] * mu[j]
                tmp[i] = v
            for i in range(nx):
                mu[i] = tmp[i]


@_jit
def adjoint_rows(AB, Jy, order, ptr, W, nx, m, K, out):
    """out[a] = sum_r W[a, r] Jy[a, r] Y_k for every model a (rows ``order``, grouped by stage by
    ``ptr``; see :func:`_adjoint`): the transposed product J^T w of rows in stage form, O(K)."""
    M = Jy.shape[0]
    ny = nx + 2 * m
    mu = np.empty(nx)
    tmp = np.empty(nx)
    gy = np.empty(ny)
    for a in range(M):
        _adjoint(AB[a], Jy[a], order, ptr, W[a], nx, m, K, out[a], mu, tmp, gy)


@_jit
def forward_rows(AB, Jy, order, ptr, D, nx, m, K, vals):
    """vals[a, r] = Jy[a, r] Y_k D[a] for every model a and row r of ``order`` (the product J d of
    rows in stage form, one forward sweep each; see :func:`_forward`)."""
    M = Jy.shape[0]
    ny = nx + 2 * m
    dz = np.empty(nx)
    y = np.empty(ny)
    for a in range(M):
        _forward(AB[a], Jy[a], order, ptr, D[a], nx, m, K, vals[a], dz, y)


@_jit
def _costates(AB, r, Jr, Ws, Jc, gl, inv_fs2):
    """lam (M, K-1, nx), lam[:, k] = lambda_{k+1}: lambda_{K-1} = gl, lambda_k = grad_z l_k + A_k^T lambda_{k+1},
    grad_z l_k = inv_fs2 r_k^T Jr_k + w_k^T Jc_k (their first nx columns)."""
    M, K1, nx = AB.shape[0], AB.shape[1], AB.shape[2]
    lam = np.empty((M, K1, nx))
    for a in range(M):
        for i in range(nx):
            lam[a, K1 - 1, i] = gl[a, i]
        for k in range(K1 - 1, 0, -1):
            for i in range(nx):
                v = 0.0
                for q in range(r.shape[2]):
                    v += inv_fs2 * r[a, k, q] * Jr[a, k, q, i]
                for q in range(Ws.shape[2]):
                    v += Ws[a, k, q] * Jc[a, k, q, i]
                for j in range(nx):
                    v += AB[a, k, j, i] * lam[a, k, j]
                lam[a, k - 1, i] = v
    return lam


@_jit
def _hessian(S, Q):
    """H (M, n, n) = sum_k Y_k^T Q_k Y_k, Y_k = [S_k; E_k; E_{k-1}] (the columns beyond x_k are zero)."""
    M, K, nx, n = S.shape
    ny = Q.shape[2]
    m = (ny - nx) // 2
    H = np.zeros((M, n, n))
    Y = np.zeros((ny, n))
    T = np.empty((ny, n))
    for a in range(M):
        for k in range(K):
            w = (k + 1) * m
            for i in range(ny):
                for c in range(w):
                    Y[i, c] = 0.0
            for i in range(nx):
                for c in range(k * m):
                    Y[i, c] = S[a, k, i, c]
            for j in range(m):
                Y[nx + j, k * m + j] = 1.0
                if k:
                    Y[nx + m + j, (k - 1) * m + j] = 1.0
            for i in range(ny):  # T = Q_k Y_k on the first w columns
                for c in range(w):
                    T[i, c] = 0.0
                for j in range(ny):
                    coef = Q[a, k, i, j]
                    if coef != 0.0:
                        for c in range(w):
                            T[i, c] += coef * Y[j, c]
            for j in range(ny):  # H += Y_k^T T
                for c in range(w):
                    coef = Y[j, c]
                    if coef != 0.0:
                        for e in range(w):
                            H[a, c, e] += coef * T[j, e]
    return H


def row_groups(row_stage: np.ndarray, row_block: np.ndarray, K: int, blocks) -> tuple[np.ndarray, np.ndarray]:
    """(order, ptr): the rows whose block is in ``blocks``, grouped by stage (stable), and the
    offsets of each stage's rows in ``order`` (stage k: order[ptr[k]:ptr[k + 1]])."""
    sel = np.flatnonzero(np.isin(row_block, blocks))
    order = sel[np.argsort(row_stage[sel], kind="stable")].astype(np.int64)
    ptr = np.searchsorted(row_stage[order], np.arange(K + 1)).astype(np.int64)
    return order, ptr


class StageDerivatives:
    """f, grad f, J_r, g, J_g, h, J_h and the Lagrangian's Hessian of one HorizonProblem,
    batched over candidates (M, n) like :meth:`HorizonProblem.derivs` / ``hessian``."""

    def __init__(self, P):

        self.P = P
        V = P.vehicle
        K, m, nx = P.K, P.m, P.nx
        self.K, self.m, self.nx = K, m, nx
        self.ny = ny = nx + 2 * m
        y = ca.SX.sym("y", ny)
        p = ca.SX.sym("p", P.n_param)
        q = P._unpack(p)
        z = [y[i] for i in range(nx)]
        xk = [y[nx + j] for j in range(m)]
        xp = [y[nx + m + j] for j in range(m)]
        tau = [xk[j] * V.tau_max[j] for j in range(m)]
        z1, z_mid = _rk4_and_samples(V, z, tau, P.h, P.n_sub)
        rows_mid = P._mid_rows(z_mid)
        res = P._node_residuals(z1, q["tgt"]) + P._input_residuals(xk, xp)
        if P.kind == "terminal":
            res += P._heading_residuals(z1[2], q["tgt"], P.h)
        inv_fs = 1.0 / q["f_scale"]
        dn = ca.densify
        zn = ca.vertcat(*z1)
        fns = {}
        for last in (False, True):
            rows = rows_mid + P._node_rows(z1, last) + [P._obstacle_row(z1, q)]
            r_k, f_rest, h_k = list(res), ca.SX(0), []
            if last:
                res_K, f_rest, g_term, h_k, g_f, g_v = P._terminal(z1, q)
                r_k += res_K
                rows += g_term + [g_f, g_v]
            r = ca.vertcat(*r_k)
            c = ca.vertcat(*rows)
            h = ca.vertcat(*h_k)
            w = ca.SX.sym("w", c.numel())
            lag = (ca.sumsqr(r) + f_rest) * inv_fs + ca.dot(w, c)
            if last:
                v = ca.SX.sym("v", h.numel())
                if h.numel():
                    lag = lag + ca.dot(v, h)
                fns["last_d"] = ca.Function(
                    "stage_last_d", [y, p],
                    [dn(r), dn(ca.jacobian(r, y)), dn(c), dn(ca.jacobian(c, y)), dn(h), dn(ca.jacobian(h, y)),
                     f_rest, dn(ca.gradient(f_rest, y))])
                fns["last_h"] = ca.Function("stage_last_h", [y, p, w, v], [dn(ca.hessian(lag, y)[0])])
                self.n_r_last, self.n_c_last, self.n_h = r.numel(), c.numel(), h.numel()
            else:
                lam = ca.SX.sym("lam", nx)
                fns["stage_d"] = ca.Function(
                    "stage_d", [y, p],
                    [zn, dn(ca.jacobian(zn, y)[:, :nx + m]), dn(r), dn(ca.jacobian(r, y)), dn(c), dn(ca.jacobian(c, y))])
                fns["stage_h"] = ca.Function("stage_h", [y, p, w, lam], [dn(ca.hessian(lag + ca.dot(lam, zn), y)[0])])
                self.n_r_stage, self.n_c_stage = r.numel(), c.numel()
        if P.jit:
            # the Hessians (CNO's polish only, a few calls per solve) at -O0: a quarter of -O1's compile
            # time (ASV last stage: 1.3 against 5.2 s; -O3: 6.2 s), the same numbers (no fused
            # multiply-adds at any level); the derivatives, called every Euler step, at -O3
            fns = {k: compiled(f, HESSIAN_FLAGS if k.endswith("_h") else FAST_FLAGS, comments=False)
                   for k, f in fns.items()}
        self.fns = fns
        self._maps: dict = {}
        # where each stage's rows sit in g: [mid_0, node_1, ..., mid_{K-1}, node_K], obstacles 1..K,
        # (4e) terminal rows, g_f, g_v (HorizonProblem._build's order)
        n_mid, nc = len(rows_mid), self.n_c_stage
        n_node = nc - n_mid - 1
        n_last = self.n_c_last - n_mid - 1 - (P.n_g - P.n_gvel - P.n_gobs)
        n_vel = (K - 1) * (n_mid + n_node) + n_mid + n_last
        assert n_vel == P.n_gvel and P.n_gobs == K, "stage rows do not match the problem's"
        gidx = []
        for k in range(K):
            o = k * (n_mid + n_node)
            nn = n_last if k == K - 1 else n_node
            idx = list(range(o, o + n_mid + nn)) + [n_vel + k]
            if k == K - 1:
                idx += list(range(n_vel + K, P.n_g))
            gidx.append(np.array(idx, int))
        self.gidx_stage = np.array(gidx[:-1], int).reshape(K - 1, nc)
        self.gidx_last = gidx[-1]
        assert np.array_equal(np.sort(np.concatenate([self.gidx_stage.ravel(), self.gidx_last])), np.arange(P.n_g))
        # the rows _project maps, in derivs' order: J_r's (stage by stage), J_g's (to their rows of g),
        # J_h's, and the gradient of f_rest
        nr, nrL = self.n_r_stage, self.n_r_last
        st_r = [k for k in range(K - 1) for _ in range(nr)] + [K - 1] * nrL
        n_rt = len(st_r)
        st_g = [k for k in range(K - 1) for _ in range(nc)] + [K - 1] * self.n_c_last
        dst_g = list(self.gidx_stage.ravel()) + list(self.gidx_last)
        self._row_stage = np.array(st_r + st_g + [K - 1] * (self.n_h + 1), np.int64)
        self._row_dest = np.concatenate([np.arange(n_rt), np.array(dst_g, int), np.arange(self.n_h), [0]]).astype(np.int64)
        self._row_block = np.array([0] * n_rt + [1] * len(dst_g) + [2] * self.n_h + [3], np.int64)
        self.i_fscale = P.i_f_scale
        self.i_xprev = P.i_f_scale + 1
        # the residual rows and f_rest's gradient row by stage (the gradient of f in stage form)
        self._rf_order, self._rf_ptr = row_groups(self._row_stage, self._row_block, K, (0, 3))

    # ------------------------------------------------------------------ evaluation
    def _call(self, name: str, N: int, args: list[np.ndarray], shapes: list[tuple]) -> list[np.ndarray]:
        """``fns[name]`` mapped over N stages (arguments (N, k); the parameter vector, the
        second argument, shared), through a zero-copy buffer; outputs (N, *shape) in CasADi's
        column-major order (callers transpose matrices)."""
        fn = self.fns[name]
        return buffered_call(self._maps, (name, N), lambda: fn.map(f"{name}_{N}", "serial", N, [1], []), N, args, shapes)

    def _stages(self, X: np.ndarray, pvec: np.ndarray):
        """Rollout and stage inputs: (Y (M, K, ny), pvec)."""
        P, K, m = self.P, self.K, self.m
        X = np.atleast_2d(np.asarray(X, float))
        M = X.shape[0]
        pvec = np.ascontiguousarray(pvec, dtype=float)
        Z = P.rollout(X, pvec)  # (M, K+1, nx)
        xs = X.reshape(M, K, m)
        xprev = np.concatenate([np.broadcast_to(pvec[self.i_xprev:self.i_xprev + m], (M, 1, m)), xs[:, :-1]], axis=1)
        return np.concatenate([Z[:, :K], xs, xprev], axis=2), pvec

    def _eval(self, Yin: np.ndarray, pvec: np.ndarray) -> dict:
        """The stage functions' values and Jacobians at the stage inputs Yin (M, K, ny)."""
        M, K, ny = Yin.shape
        nx, m = self.nx, self.m
        e = {}
        if K > 1:
            N = M * (K - 1)
            nr, nc = self.n_r_stage, self.n_c_stage
            zn, AB, r, Jr, c, Jc = self._call(
                "stage_d", N, [Yin[:, :-1].reshape(N, ny), pvec],
                [(nx,), (nx + m, nx), (nr,), (ny, nr), (nc,), (ny, nc)])
            e["AB"] = AB.transpose(0, 2, 1).reshape(M, K - 1, nx, nx + m)
            e["r"], e["c"] = r.reshape(M, K - 1, nr), c.reshape(M, K - 1, nc)
            e["Jr"] = Jr.transpose(0, 2, 1).reshape(M, K - 1, nr, ny)
            e["Jc"] = Jc.transpose(0, 2, 1).reshape(M, K - 1, nc, ny)
        nrL, ncL, nh = self.n_r_last, self.n_c_last, self.n_h
        rL, JrL, cL, JcL, hL, JhL, fr, gfr = self._call(
            "last_d", M, [Yin[:, -1], pvec], [(nrL,), (ny, nrL), (ncL,), (ny, ncL), (nh,), (ny, nh), (), (ny,)])
        e["rL"], e["cL"], e["hL"], e["f_rest"], e["g_frest"] = rL, cL, hL, fr, gfr
        e["JrL"], e["JcL"], e["JhL"] = JrL.transpose(0, 2, 1), JcL.transpose(0, 2, 1), JhL.transpose(0, 2, 1)
        return e

    def derivs(self, X: np.ndarray, pvec: np.ndarray, dense: bool = True) -> dict:
        """As :meth:`HorizonProblem.derivs` (the same numbers to rounding). ``dense=False``: the
        stage form of the Jacobians in place of J_r, J_g, J_h, O(K) instead of O(K^2): A_k, B_k
        ("AB", (M, K-1, nx, nx+m)), every row in its stage's variables ("Jy", (M, R, ny): J_r's,
        J_g's, J_h's and f_rest's gradient, see ``_row_block``) and J_r's scale ("w_r"); the
        gradient of f by one adjoint sweep."""
        P, K, m, nx = self.P, self.K, self.m, self.nx
        Yin, pvec = self._stages(X, pvec)
        M = Yin.shape[0]
        e = self._eval(Yin, pvec)
        AB = np.ascontiguousarray(e["AB"]) if K > 1 else np.zeros((M, 0, nx, nx + m))
        n = K * m
        fs = np.float64(pvec[self.i_fscale])  # numpy division: f_scale 0 gives inf, as in single mode
        ny = self.ny
        if K > 1:
            r = np.concatenate([e["r"].reshape(M, -1), e["rL"]], axis=1)
            g = np.empty((M, P.n_g))
            g[:, self.gidx_stage] = e["c"]
            g[:, self.gidx_last] = e["cL"]
            rows = np.concatenate([e["Jr"].reshape(M, -1, ny), e["JrL"], e["Jc"].reshape(M, -1, ny), e["JcL"],
                                   e["JhL"], e["g_frest"][:, None, :]], axis=1)
        else:
            r, g = e["rL"], np.empty((M, P.n_g))
            g[:, self.gidx_last] = e["cL"]
            rows = np.concatenate([e["JrL"], e["JcL"], e["JhL"], e["g_frest"][:, None, :]], axis=1)
        nr, ng, nh = r.shape[1], P.n_g, P.n_h
        w_r = np.sqrt(1.0 / fs)  # J_r of f = |r|^2 / f_scale
        f = (np.einsum("ij,ij->i", r, r) + e["f_rest"]) / fs
        out = {"f": f, "g": g, "h": e["hL"]}
        if not dense:
            out.update({"AB": AB, "Jy": rows, "w_r": np.full(M, w_r)})
            W = np.zeros((M, rows.shape[1]))
            W[:, :nr] = (2.0 / fs) * r  # the residual rows come first, in r's order
            W[:, -1] = 1.0 / fs  # f_rest's gradient row
            grad = np.empty((M, n))
            adjoint_rows(AB, rows, self._rf_order, self._rf_ptr, W, nx, m, K, grad)
            out["grad_f"] = grad
            return out
        S = _sensitivities(AB, nx, m)
        Jr, Jg, Jh, gfr = np.empty((M, nr, n)), np.empty((M, ng, n)), np.empty((M, nh, n)), np.empty((M, 1, n))
        _project(S, rows, self._row_stage, self._row_dest, self._row_block, w_r, Jr, Jg, Jh, gfr)
        out.update({"grad_f": (2.0 * (r[:, None, :] @ Jr)[:, 0] / w_r + gfr[:, 0]) / fs, "J_r": Jr, "J_g": Jg, "J_h": Jh})
        return out

    def hessian(self, X: np.ndarray, pvec: np.ndarray, W: np.ndarray, Vh: np.ndarray) -> np.ndarray:
        """As :meth:`HorizonProblem.hessian`: the Hessian of f + w.g + v.h, (M, n, n)."""
        P, K, m, nx, ny = self.P, self.K, self.m, self.nx, self.ny
        Yin, pvec = self._stages(X, pvec)
        M = Yin.shape[0]
        W = np.broadcast_to(np.asarray(W, float).reshape(-1, P.n_g), (M, P.n_g))
        Vh = np.broadcast_to(np.asarray(Vh, float).reshape(-1, P.n_h), (M, P.n_h)) if P.n_h else np.zeros((M, 0))
        e = self._eval(Yin, pvec)
        S = _sensitivities(e["AB"] if K > 1 else np.zeros((M, 0, nx, nx + m)), nx, m)
        fs = np.float64(pvec[self.i_fscale])  # numpy division: f_scale 0 gives inf, as in single mode
        # costates lambda_k = grad_z (sum_{j >= k} l_j) at fixed inputs, k = 1..K-1
        wL = W[:, self.gidx_last]
        gl = (2.0 / fs) * (e["rL"][:, None, :] @ e["JrL"])[:, 0] + (wL[:, None, :] @ e["JcL"])[:, 0] + e["g_frest"] / fs
        if P.n_h:
            gl = gl + (Vh[:, None, :] @ e["JhL"])[:, 0]
        (QL,) = self._call("last_h", M, [Yin[:, -1], pvec, wL, Vh], [(ny, ny)])
        Q = np.empty((M, K, ny, ny))
        Q[:, -1] = QL
        if K > 1:
            Ws = W[:, self.gidx_stage]  # (M, K-1, nc)
            lam = _costates(e["AB"], e["r"], e["Jr"], np.ascontiguousarray(Ws), e["Jc"], np.ascontiguousarray(gl),
                            2.0 / fs)  # lam[:, k] = lambda_{k+1}
            N = M * (K - 1)
            (Qs,) = self._call("stage_h", N, [Yin[:, :-1].reshape(N, ny), pvec, Ws.reshape(N, -1), lam.reshape(N, nx)],
                               [(ny, ny)])
            Q[:, :-1] = Qs.reshape(M, K - 1, ny, ny)
        H = _hessian(S, Q)  # Q symmetric (CasADi's column-major layout is its transpose)
        return 0.5 * (H + H.transpose(0, 2, 1))


__all__ = ["StageDerivatives"]
