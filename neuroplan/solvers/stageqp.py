"""The metric projection of the neurodynamic model in stage form: a Riccati recursion per pass.

:func:`neuroplan.solvers.kernels.box_qp` solves every model's projection

    min over lo <= s <= hi of  m(s) = c.s + s'Bs/2 + rho/2 ||(shift + J_g s)^+||^2,
    B = 2 J_r^T J_r + rho J_h^T J_h + w I            (the Gauss-Newton metric, w the LM weight)

with dense matrices: B + rho J_A^T J_A is formed and a Cholesky factor of its free block is taken
per pass, O(n^3) = O(K^3) with n = m K inputs. Single shooting makes those matrices dense, but
they are products of a chain: every row of J_r, J_g, J_h is a row Jy of one stage k in that
stage's variables y_k = (z_k, x_k, x_{k-1}) times Y_k = dy_k/dx, and the state's sensitivity
follows dz_{k+1} = A_k dz_k + B_k dx_k (:mod:`neuroplan.problems.shooting_derivatives`). So the same
projection can be solved without them:

* a product J d (every row's value for an input step d) is a forward sweep of the linearised
  dynamics, a product J^T v (the gradient, B d) a backward (adjoint) sweep, each O(K);
* the Newton direction on the free inputs, H_FF d_F = -grad_F - H_FW d_W with
  H = B + rho J_A^T J_A, is the minimiser of an LQ problem in the states dz_k and the inputs
  d_k (the fixed ones set to d_W) with stage weights Jy^T Jy of the stage's rows (residuals
  2 w_r^2, the active penalty rows and J_h's rows rho) and w on the inputs: one backward
  Riccati recursion and one forward sweep, O(K (n_x + m)^3), in the augmented state
  xi_k = (dz_k, d_{k-1}) (the input-rate residuals couple d_k with d_{k-1}).

The iteration is :func:`~neuroplan.solvers.kernels.box_qp`'s (the same penalty and bound sets,
the same projected Newton passes, the same exact line search and stopping test) with these
O(K) pieces in place of the dense ones, so it returns the same minimiser up to rounding
(``tests/test_stageqp.py`` compares the two). The dense kernel is faster for short horizons
(its per-pass cost has a small constant); ``neuro.projection`` chooses (see
:class:`~neuroplan.solvers.neurodynamics.NeurodynamicModel`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..problems.shooting_derivatives import _adjoint, _forward, forward_rows, row_groups
from .kernels import (
    bound_sets,
    chol_factor,
    chol_solve,
    drop_crossing,
    line_step,
    line_value,
    penalty_set,
    step_limit,
    viol_comp,
)

_jit = nb.njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
_inline = nb.njit(cache=True, nogil=True, fastmath=False, boundscheck=False, inline="always")


@_inline
def stage_data_finite(ABk, Jyk, order, ptr, nx, m, K):
    """Whether one model's stage data are finite: A_k, B_k and the rows of ``order``."""
    for p in range(ptr[K]):
        for i in range(Jyk.shape[1]):
            if not np.isfinite(Jyk[order[p], i]):
                return False
    for q in range(K - 1):
        for i in range(nx):
            for j in range(nx + m):
                if not np.isfinite(ABk[q, i, j]):
                    return False
    return True


@_jit
def _riccati(AB, Jy, Qres, gorder, gptr, act_row, r, w, gr, d, isfree, nx, m, K,
             Pm, pv, Kst, kst, Q, Hxx, Hxd, Hdd, hx, hd, PA, PG, Lf, bf, xi, xn, idx):
    """The Newton direction: d[free] minimises gr.d + d'Hd/2 with d[~free] as given, H the
    projection's metric B + rho J_A^T J_A in stage form (module docstring). False if a stage's
    free block is not positive definite."""
    ny = nx + 2 * m
    nxi = nx + m
    # xi = (dz, d_prev): its index in y
    for i in range(nxi):
        for j in range(nxi):
            Pm[i, j] = 0.0
        pv[i] = 0.0
    for k in range(K - 1, -1, -1):
        # the stage's weight in y: the residual and h rows' (fixed for the call) + the active penalty rows'
        for i in range(ny):
            for j in range(ny):
                Q[i, j] = Qres[k, i, j]
        for p in range(gptr[k], gptr[k + 1]):
            row = gorder[p]
            if act_row[row]:
                for i in range(ny):
                    ji = r * Jy[row, i]
                    if ji != 0.0:
                        for j in range(ny):
                            Q[i, j] += ji * Jy[row, j]
        for i in range(nxi):
            yi = i if i < nx else i + m
            for j in range(nxi):
                yj = j if j < nx else j + m
                Hxx[i, j] = Q[yi, yj]
            for j in range(m):
                Hxd[i, j] = Q[yi, nx + j]
            hx[i] = 0.0
        for i in range(m):
            for j in range(m):
                Hdd[i, j] = Q[nx + i, nx + j]
            Hdd[i, i] += w
            hd[i] = gr[k * m + i]
        if k < K - 1:
            # value function of stage k + 1: V(xi) = xi'P xi/2 + p.xi, xi_{k+1} = (A dz + B d, d)
            for i in range(nxi):  # PA = P[:, :nx] A, PG = P[:, :nx] B + P[:, nx:]
                for j in range(nx):
                    v = 0.0
                    for l in range(nx):
                        v += Pm[i, l] * AB[k, l, j]
                    PA[i, j] = v
                for j in range(m):
                    v = Pm[i, nx + j]
                    for l in range(nx):
                        v += Pm[i, l] * AB[k, l, nx + j]
                    PG[i, j] = v
            for i in range(nx):
                for j in range(nx):
                    v = 0.0
                    for l in range(nx):
                        v += AB[k, l, i] * PA[l, j]
                    Hxx[i, j] += v
                for j in range(m):
                    v = 0.0
                    for l in range(nx):
                        v += AB[k, l, i] * PG[l, j]
                    Hxd[i, j] += v
                v = 0.0
                for l in range(nx):
                    v += AB[k, l, i] * pv[l]
                hx[i] += v
            for i in range(m):
                for j in range(m):
                    v = PG[nx + i, j]
                    for l in range(nx):
                        v += AB[k, l, nx + i] * PG[l, j]
                    Hdd[i, j] += v
                v = pv[nx + i]
                for l in range(nx):
                    v += AB[k, l, nx + i] * pv[l]
                hd[i] += v
        # free inputs of the stage: d_f = Kk xi + kk
        nf = 0
        for j in range(m):
            if isfree[k * m + j]:
                idx[nf] = j
                nf += 1
        for a in range(nf):
            for b in range(nf):
                Lf[a, b] = Hdd[idx[a], idx[b]]
        if nf and not chol_factor(Lf, nf):
            return False
        # kk = -Hff^-1 (h_f + H_fW d_W)
        for a in range(nf):
            v = hd[idx[a]]
            for j in range(m):
                if not isfree[k * m + j]:
                    v += Hdd[idx[a], j] * d[k * m + j]
            bf[a] = -v
        chol_solve(Lf, bf, nf)
        for a in range(nf):
            kst[k, a] = bf[a]
        # Kk = -Hff^-1 H_f,xi (column by column)
        for c in range(nxi):
            for a in range(nf):
                bf[a] = -Hxd[c, idx[a]]
            chol_solve(Lf, bf, nf)
            for a in range(nf):
                Kst[k, a, c] = bf[a]
        # P_k = Hxx + H_xi,f Kk, p_k = hx + H_xi,W d_W + H_xi,f kk
        for i in range(nxi):
            for j in range(nxi):
                v = Hxx[i, j]
                for a in range(nf):
                    v += Hxd[i, idx[a]] * Kst[k, a, j]
                Pm[i, j] = v
            v = hx[i]
            for j in range(m):
                if not isfree[k * m + j]:
                    v += Hxd[i, j] * d[k * m + j]
            for a in range(nf):
                v += Hxd[i, idx[a]] * kst[k, a]
            pv[i] = v
        for i in range(nxi):
            for j in range(i):
                v = 0.5 * (Pm[i, j] + Pm[j, i])
                Pm[i, j] = v
                Pm[j, i] = v
    # forward: xi_0 = 0
    for i in range(nxi):
        xi[i] = 0.0
    for k in range(K):
        nf = 0
        for j in range(m):
            if isfree[k * m + j]:
                idx[nf] = j
                nf += 1
        for a in range(nf):
            v = kst[k, a]
            for c in range(nxi):
                v += Kst[k, a, c] * xi[c]
            d[k * m + idx[a]] = v
        if k < K - 1:
            for i in range(nx):
                v = 0.0
                for j in range(nx):
                    v += AB[k, i, j] * xi[j]
                for j in range(m):
                    v += AB[k, i, nx + j] * d[k * m + j]
                xn[i] = v
            for i in range(nx):
                xi[i] = xn[i]
            for j in range(m):
                xi[nx + j] = d[k * m + j]
    return True


@_jit
def box_qp_stages(AB, Jy, order, ptr, gorder, gptr, block, dest, w_r, gn, lmw, Qall, c, shift, rho, lo, hi, sets,
                  max_iter, s_out, dm_out, iters_out, settled_out):
    """:func:`neuroplan.solvers.kernels.box_qp` for B = gn J_r^T J_r + rho J_h^T J_h + lmw I in stage
    form, in place (same arguments after the stage data; see the module docstring).

    AB (M, K-1, nx, nx+m): A_k, B_k; Jy (M, R, ny): the rows in stage variables (J_r's scaled
    by w_r (M,)), ``block`` 0 (J_r), 1 (J_g), 2 (J_h) (``order`` must hold these blocks only: any
    other row in it is taken for a J_g row; :func:`stage_rows`' "all"); ``dest`` a J_g row's row
    of g; ``order``/``ptr`` the rows of blocks 0-2 by stage, ``gorder``/``gptr`` those of J_g;
    Qall (M, K, ny, ny) the stages' fixed weights from :func:`qp_setup_stages`. A model whose data
    are not all finite returns s = 0 (dm 0, not settled): it stays put, and the neurodynamic
    model marks it diverged (NeurodynamicModel.run)."""
    M, n = c.shape
    ng = shift.shape[1]
    R = Jy.shape[1]
    ny = Jy.shape[2]
    K = ptr.shape[0] - 1
    m = n // K
    nx = ny - 2 * m
    nxi = nx + m
    s = np.empty(n)
    st = np.empty(n)
    d = np.empty(n)
    gr = np.empty(n)
    Bs = np.empty(n)
    Bd = np.empty(n)
    t = np.empty(ng)
    act = np.empty(ng, np.bool_)
    act_row = np.zeros(R, np.bool_)
    u_ = np.empty(ng)
    isfree = np.empty(n, np.bool_)
    free = np.empty(n, np.int64)
    vals = np.zeros(R)
    wrow = np.zeros(R)
    dz = np.empty(nx)
    yv = np.empty(ny)
    mu = np.empty(nx)
    tmp = np.empty(nx)
    gy = np.empty(ny)
    Pm = np.empty((nxi, nxi))
    pv = np.empty(nxi)
    Kst = np.empty((K, m, nxi))
    kst = np.empty((K, m))
    Q = np.empty((ny, ny))
    Hxx = np.empty((nxi, nxi))
    Hxd = np.empty((nxi, m))
    Hdd = np.empty((m, m))
    hx = np.empty(nxi)
    hd = np.empty(m)
    PA = np.empty((nxi, nx))
    PG = np.empty((nxi, m))
    Lf = np.empty((m, m))
    bf = np.empty(m)
    xi = np.empty(nxi)
    xn = np.empty(nx)
    idx = np.empty(m, np.int64)
    for k in range(M):
        r = rho[k]
        w = lmw[k]
        wr2 = gn * w_r[k] * w_r[k]
        ABk = AB[k]
        Jyk = Jy[k]
        Qres = Qall[k]
        fin = np.isfinite(w) and np.isfinite(wr2)
        for a in range(n):
            if not (np.isfinite(c[k, a]) and np.isfinite(lo[k, a]) and np.isfinite(hi[k, a])):
                fin = False
        for i in range(ng):
            if not np.isfinite(shift[k, i]):
                fin = False
        for q in range(K):
            for i in range(ny):
                for j in range(ny):
                    if not np.isfinite(Qres[q, i, j]):
                        fin = False
        if not (fin and stage_data_finite(ABk, Jyk, order, ptr, nx, m, K)):
            for a in range(n):
                s_out[k, a] = 0.0
            dm_out[k] = 0.0
            iters_out[k] = 0
            settled_out[k] = False
            continue
        for a in range(n):
            s[a] = 0.0
            Bs[a] = 0.0
        for i in range(ng):
            t[i] = shift[k, i]
        m_cur = 0.0
        settled = False
        it = 0
        prev_full = False
        while it < max_iter:
            it += 1
            changed = penalty_set(t, ng, sets[k], act)
            # gradient at s: c + B s + rho J_A^T t_A (one adjoint sweep)
            for p in range(gptr[K]):
                row = gorder[p]
                q = dest[row]
                act_row[row] = act[q]
                wrow[row] = r * t[q] if act[q] else 0.0
            _adjoint(ABk, Jyk, gorder, gptr, wrow, nx, m, K, gr, mu, tmp, gy)
            for a in range(n):
                gr[a] += c[k, a] + Bs[a]
            pg, gmax, nF, moved = bound_sets(s, gr, lo[k], hi[k], n, ng, sets[k], free)
            changed = changed or moved
            if (prev_full and not changed) or pg <= 1e-15 * (1.0 + gmax):
                settled = True
                break
            ok = True
            for _rep in range(n + 1):
                for a in range(n):
                    d[a] = 0.0
                    isfree[a] = False
                    if sets[k, ng + a]:
                        d[a] = hi[k, a] - s[a]
                    elif sets[k, ng + n + a]:
                        d[a] = lo[k, a] - s[a]
                for i in range(nF):
                    isfree[free[i]] = True
                if not _riccati(ABk, Jyk, Qres, gorder, gptr, act_row, r, w, gr, d, isfree, nx, m, K,
                                Pm, pv, Kst, kst, Q, Hxx, Hxd, Hdd, hx, hd, PA, PG, Lf, bf, xi, xn, idx):
                    ok = False
                    break
                nF2 = drop_crossing(s, d, lo[k], hi[k], free, nF)
                if nF2 == nF:
                    break
                nF = nF2
            if not ok:
                break
            tmax = step_limit(s, d, lo[k], hi[k], n)
            # J d for every row (one forward sweep): u = J_g d, d'Bd from J_r d and J_h d
            _forward(ABk, Jyk, order, ptr, d, nx, m, K, vals, dz, yv)
            gd = 0.0
            dd2 = 0.0
            for a in range(n):
                gd += gr[a] * d[a]
                dd2 += d[a] * d[a]
            qr = 0.0
            qh = 0.0
            for p in range(ptr[K]):
                row = order[p]
                b = block[row]
                v = vals[row]
                if b == 0:
                    qr += v * v
                elif b == 2:
                    qh += v * v
                else:
                    u_[dest[row]] = v
            dBd = wr2 * qr + r * qh + w * dd2
            if not gd < 0.0:
                break
            tt = line_step(t, u_, ng, r, gd, dBd, tmax)
            for a in range(n):
                v = s[a] + tt * d[a]
                st[a] = min(max(v, lo[k, a]), hi[k, a])
            m_new = line_value(t, u_, ng, r, gd, dBd, tt, m_cur)
            if not m_new <= m_cur:
                break
            # B d (one adjoint sweep of the residual and h rows' values)
            for p in range(ptr[K]):
                row = order[p]
                b = block[row]
                wrow[row] = wr2 * vals[row] if b == 0 else (r * vals[row] if b == 2 else 0.0)
            _adjoint(ABk, Jyk, order, ptr, wrow, nx, m, K, Bd, mu, tmp, gy)
            for a in range(n):
                s[a] = st[a]
                Bs[a] += tt * (Bd[a] + w * d[a])
            for i in range(ng):
                t[i] += tt * u_[i]
            m_cur = m_new
            prev_full = tt == 1.0
        if m_cur > 0.0:
            m_cur = 0.0
            for a in range(n):
                s[a] = 0.0
        for a in range(n):
            s_out[k, a] = s[a]
        dm_out[k] = m_cur
        iters_out[k] = it
        settled_out[k] = settled


@_jit
def _stage_weights(Jyk, order, ptr, block, wr2, r, nx, m, K, Q):
    """Q[k] = wr2 Jy'Jy of stage k's residual rows + r Jy'Jy of its J_h rows (ny x ny)."""
    ny = nx + 2 * m
    for q in range(K):
        for i in range(ny):
            for j in range(ny):
                Q[q, i, j] = 0.0
        for p in range(ptr[q], ptr[q + 1]):
            row = order[p]
            b = block[row]
            if b == 0 or b == 2:
                wt = wr2 if b == 0 else r
                for i in range(ny):
                    ji = wt * Jyk[row, i]
                    if ji != 0.0:
                        for j in range(ny):
                            Q[q, i, j] += ji * Jyk[row, j]


@_jit
def qp_setup_stages(grad_f, AB, Jy, order, ptr, gorder, gptr, horder, hptr, block, dest, w_r, g, h, lam, mu, rho, lm,
                    gn, c, grad, shift, lmw, Qall):
    """:func:`neuroplan.solvers.kernels.qp_setup` in stage form, without J_r, J_g, J_h or B:
    c = grad f + J_h^T (mu + rho h), grad = c + J_g^T (lam + rho g)^+ (adjoint sweeps), shift =
    lam / rho + g, the stages' fixed weights Qall (gn w_r^2 Jy'Jy of the residual rows + rho Jy'Jy
    of J_h's) and the Levenberg-Marquardt weight lmw = lm x the largest diagonal entry of
    gn J_r^T J_r + rho J_h^T J_h + rho J_A^T J_A (A = {lam + rho g > 0}), exact, by the backward
    recursion L_k = Q_k,zz + A_k^T L_{k+1} A_k: input j of stage k moves y_k by e_xj, y_{k+1} by
    (B_k e_j, 0, e_j) and the later states by their transition, so its diagonal entry is
    Q_k[xj, xj] + b'L_{k+1} b + 2 b'Q_{k+1}[z, pj] + Q_{k+1}[pj, pj], b = B_k e_j."""
    M, n = grad_f.shape
    ng = g.shape[1]
    R = Jy.shape[1]
    ny = Jy.shape[2]
    K = ptr.shape[0] - 1
    m = n // K
    nx = ny - 2 * m
    W = np.zeros(R)
    out = np.empty(n)
    mu_ = np.empty(nx)
    tmp = np.empty(nx)
    gy = np.empty(ny)
    Lk = np.zeros((nx, nx))
    Ln = np.empty((nx, nx))
    LA = np.empty((nx, nx))
    Q = np.empty((ny, ny))
    Qn = np.empty((ny, ny))
    for k in range(M):
        r = rho[k]
        ABk = AB[k]
        Jyk = Jy[k]
        # c = grad f + J_h^T (mu + rho h)
        for p in range(hptr[K]):
            row = horder[p]
            q = dest[row]
            W[row] = mu[k, q] + r * h[k, q]
        _adjoint(ABk, Jyk, horder, hptr, W, nx, m, K, out, mu_, tmp, gy)
        for a in range(n):
            c[k, a] = grad_f[k, a] + out[a]
        # grad = c + J_g^T (lam + rho g)^+
        for p in range(gptr[K]):
            row = gorder[p]
            q = dest[row]
            v = lam[k, q] + r * g[k, q]
            W[row] = v if v > 0.0 else (v if v != v else 0.0)
        _adjoint(ABk, Jyk, gorder, gptr, W, nx, m, K, out, mu_, tmp, gy)
        for a in range(n):
            grad[k, a] = c[k, a] + out[a]
        for i in range(ng):
            shift[k, i] = lam[k, i] / r + g[k, i]
        wr2 = gn * w_r[k] * w_r[k]
        _stage_weights(Jyk, order, ptr, block, wr2, r, nx, m, K, Qall[k])
        # the largest diagonal entry, backward over the stages (Qn: stage k+1's weight with its active rows)
        scale = 1e-12
        for i in range(nx):
            for j in range(nx):
                Lk[i, j] = 0.0
        for q in range(K - 1, -1, -1):
            for i in range(ny):
                for j in range(ny):
                    Q[i, j] = Qall[k, q, i, j]
            for p in range(gptr[q], gptr[q + 1]):
                row = gorder[p]
                qq = dest[row]
                if lam[k, qq] + r * g[k, qq] > 0.0:
                    for i in range(ny):
                        ji = r * Jyk[row, i]
                        if ji != 0.0:
                            for j in range(ny):
                                Q[i, j] += ji * Jyk[row, j]
            for j in range(m):
                e = Q[nx + j, nx + j]
                if q < K - 1:  # Lk = L_{q+1}, Qn = Q_{q+1}
                    v = 0.0
                    for i in range(nx):
                        bi = ABk[q, i, nx + j]
                        w2 = 0.0
                        for l in range(nx):
                            w2 += Lk[i, l] * ABk[q, l, nx + j]
                        v += bi * w2
                        v += 2.0 * bi * Qn[i, nx + m + j]
                    e += v + Qn[nx + m + j, nx + m + j]
                if e > scale:
                    scale = e
                elif e != e:
                    scale = e
            # L_q = Q_q,zz + A_q^T L_{q+1} A_q
            if q < K - 1:
                for i in range(nx):
                    for j in range(nx):
                        v = 0.0
                        for l in range(nx):
                            v += Lk[i, l] * ABk[q, l, j]
                        LA[i, j] = v
                for i in range(nx):
                    for j in range(nx):
                        v = Q[i, j]
                        for l in range(nx):
                            v += ABk[q, l, i] * LA[l, j]
                        Ln[i, j] = v
            else:
                for i in range(nx):
                    for j in range(nx):
                        Ln[i, j] = Q[i, j]
            for i in range(nx):
                for j in range(nx):
                    Lk[i, j] = Ln[i, j]
            for i in range(ny):
                for j in range(ny):
                    Qn[i, j] = Q[i, j]
        lmw[k] = lm[k] * scale


@_jit
def qp_multipliers_stages(AB, Jy, ghorder, ghptr, block, dest, g, h, lam, mu, rho, s, lam_p, mu_p):
    """:func:`neuroplan.solvers.kernels.qp_multipliers` in stage form: lam^+ = (lam + rho (g + J_g s))^+,
    mu^+ = mu + rho (h + J_h s), J_g s and J_h s by one forward sweep."""
    M, n = s.shape
    K = ghptr.shape[0] - 1
    m = n // K
    nx = Jy.shape[2] - 2 * m
    vals = np.zeros((M, Jy.shape[1]))
    forward_rows(AB, Jy, ghorder, ghptr, s, nx, m, K, vals)
    for k in range(M):
        r = rho[k]
        for p in range(ghptr[K]):
            row = ghorder[p]
            q = dest[row]
            if block[row] == 1:
                lam_p[k, q] = max(lam[k, q] + r * (g[k, q] + vals[k, row]), 0.0)
            else:
                mu_p[k, q] = mu[k, q] + r * (h[k, q] + vals[k, row])


@_jit
def kkt_parts_stages(grad_f, AB, Jy, ghorder, ghptr, block, dest, g, h, X, lam, mu, nat, viol, comp):
    """:func:`neuroplan.solvers.kernels.kkt_parts` in stage form (grad L = grad f + J_g^T lam + J_h^T mu
    by one adjoint sweep); a model whose stage data are not all finite gets a NaN natural residual
    (stricter than the dense kernel, whose Jacobians drop the columns the chain never uses: stage
    0's state and previous input, A_0; as there, NaN in a model's data gives NaN)."""
    M, n = X.shape
    R = Jy.shape[1]
    ny = Jy.shape[2]
    K = ghptr.shape[0] - 1
    m = n // K
    nx = ny - 2 * m
    W = np.zeros(R)
    gl = np.empty(n)
    mu_ = np.empty(nx)
    tmp = np.empty(nx)
    gy = np.empty(ny)
    for k in range(M):
        bad = not stage_data_finite(AB[k], Jy[k], ghorder, ghptr, nx, m, K)
        for p in range(ghptr[K]):
            row = ghorder[p]
            q = dest[row]
            W[row] = lam[k, q] if block[row] == 1 else mu[k, q]
        _adjoint(AB[k], Jy[k], ghorder, ghptr, W, nx, m, K, gl, mu_, tmp, gy)
        v = 0.0
        for a in range(n):
            yv = X[k, a] - (grad_f[k, a] + gl[a])
            yv = min(max(yv, -1.0), 1.0)
            e = abs(X[k, a] - yv)
            if e != e:
                bad = True
            elif e > v:
                v = e
        nat[k] = np.nan if bad else v
        viol_comp(g, h, lam, k, viol, comp)


def stage_rows(row_stage: np.ndarray, row_block: np.ndarray, K: int) -> dict:
    """The row groups the stage-form kernels sweep, each (order, ptr) grouped by stage (stable):
    "all" (J_r, J_g, J_h: blocks 0-2), "g" (J_g), "h" (J_h), "gh" (J_g and J_h)."""
    return {"all": row_groups(row_stage, row_block, K, (0, 1, 2)), "g": row_groups(row_stage, row_block, K, (1,)),
            "h": row_groups(row_stage, row_block, K, (2,)), "gh": row_groups(row_stage, row_block, K, (1, 2))}


def warm_up() -> None:
    """Compile (or load from the cache) the kernels before any clock starts."""
    K, m, nx, ng, nh = 2, 1, 1, 1, 1
    ny, n = nx + 2 * m, K * m
    block = np.array([0, 0, 1, 2], np.int64)
    stage = np.array([0, 1, 1, 1], np.int64)
    dest = np.array([0, 1, 0, 0], np.int64)
    G = stage_rows(stage, block, K)
    M = 1
    z = np.zeros((M, n))
    AB, Jy = np.ones((M, K - 1, nx, nx + m)), np.ones((M, 4, ny))
    one, lmw, Q = np.ones(M), np.ones(M), np.zeros((M, K, ny, ny))
    g, h, lam, mu = np.zeros((M, ng)), np.zeros((M, nh)), np.zeros((M, ng)), np.zeros((M, nh))
    c, shift = z.copy(), np.zeros((M, ng))
    qp_setup_stages(z, AB, Jy, *G["all"], *G["g"], *G["h"], block, dest, one, g, h, lam, mu, one, one, 2.0, c, z.copy(),
                    shift, lmw, Q)
    box_qp_stages(AB, Jy, *G["all"], *G["g"], block, dest, one, 2.0, lmw, Q, c, shift, one, -np.ones((M, n)),
                  np.ones((M, n)), np.zeros((M, ng + 2 * n), np.bool_), 5, z.copy(), np.zeros(M), np.zeros(M, np.int64),
                  np.zeros(M, np.bool_))
    qp_multipliers_stages(AB, Jy, *G["gh"], block, dest, g, h, lam, mu, one, z, lam.copy(), mu.copy())
    kkt_parts_stages(z, AB, Jy, *G["gh"], block, dest, g, h, z, lam, mu, np.zeros(M), np.zeros(M), np.zeros(M))


__all__ = ["box_qp_stages", "kkt_parts_stages", "qp_multipliers_stages", "qp_setup_stages", "stage_rows", "warm_up"]
