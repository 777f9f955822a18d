"""Compiled per-step linear algebra of the neurodynamic model (numba).

One call advances the linear algebra of all M models of a population by one Euler step:
for every model the metric projection (the box-constrained piecewise quadratic of
:mod:`neuroplan.solvers.neurodynamics`) is solved by a semismooth-Newton (primal-dual
active-set) iteration until its active set settles, with a dense Cholesky factorisation of
the free block per pass. numba was chosen over C generated with CasADi because the
iteration is data dependent (active sets change the size of the factorised block), which
CasADi's static expression graphs cannot express without a dense ``if_else`` of every
possible set; measured on this machine the kernel replaces ~100-200 small numpy calls
per Euler step (see ``neuroplan bench --profile``). The step's other per-model arithmetic is
compiled too: the projection's data (:func:`qp_setup`), the multipliers it implies
(:func:`qp_multipliers`), the KKT parts (:func:`kkt_parts`) and the merit (:func:`merit`), so
a step makes a few calls instead of a few dozen numpy operations on small arrays (with the
incremental projection below, CNO 1.25-1.4x faster on the bench's problems, measured side by
side with the numpy version on this machine). ``cache=True`` keeps the machine code
in ``__pycache__`` so only the first process on a machine pays the compile (a few seconds).

Everything here is plain double-precision arithmetic with a fixed order of operations,
so results do not depend on the population size or on which models are active.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_jit = nb.njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
#: the pieces the dense and the stage-form kernels share, inlined into their callers (numba IR
#: inlining: no call per pass; measured 2-3 % of a CNO solve as calls)
_inline = nb.njit(cache=True, nogil=True, fastmath=False, boundscheck=False, inline="always")


@_inline
def chol_factor(A, nF):
    """The Cholesky factor of A[:nF, :nF] in place (lower triangle); False if A is not
    numerically positive definite."""
    for j in range(nF):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, nF):
            v = A[i, j]
            for k in range(j):
                v -= A[i, k] * A[j, k]
            A[i, j] = v / d
    return True


@_inline
def chol_solve(L, b, nF):
    """Solve (L L^T) y = b[:nF] in place, L from :func:`chol_factor`."""
    for i in range(nF):  # forward: L y = b
        v = b[i]
        for k in range(i):
            v -= L[i, k] * b[k]
        b[i] = v / L[i, i]
    for i in range(nF - 1, -1, -1):  # back: L^T x = y
        v = b[i]
        for k in range(i + 1, nF):
            v -= L[k, i] * b[k]
        b[i] = v / L[i, i]


@_jit
def _chol_solve(A, b, nF):
    """Solve A[:nF,:nF] y = b[:nF] in place (A overwritten by its Cholesky factor).
    Returns False if A is not numerically positive definite."""
    if not chol_factor(A, nF):
        return False
    chol_solve(A, b, nF)
    return True


@_inline
def penalty_set(t, ng, sets_k, act):
    """The projection's penalty set A = {t > 0} into act and sets_k[:ng]; True if it changed."""
    changed = False
    for i in range(ng):
        ai = t[i] > 0.0
        if ai != sets_k[i]:
            changed = True
        act[i] = ai
        sets_k[i] = ai
    return changed


@_inline
def bound_sets(s, gr, lo, hi, n, ng, sets_k, free):
    """The projected gradient (stationarity over the box), the bound set W (epsilon-active bounds,
    Bertsekas: no zigzag along the box) into sets_k[ng:] and the free variables into free:
    (max |projected gradient|, max |gradient|, number free, whether W changed)."""
    pg = 0.0
    gmax = 0.0
    nF = 0
    changed = False
    for a in range(n):
        q = min(max(s[a] - gr[a], lo[a]), hi[a]) - s[a]
        pg = max(pg, abs(q))
        gmax = max(gmax, abs(gr[a]))
    eps_w = min(1e-3, pg)
    for a in range(n):
        up = s[a] >= hi[a] - eps_w and gr[a] < 0.0
        dn = s[a] <= lo[a] + eps_w and gr[a] > 0.0
        if up != sets_k[ng + a] or dn != sets_k[ng + n + a]:
            changed = True
        sets_k[ng + a] = up
        sets_k[ng + n + a] = dn
        if not (up or dn):
            free[nF] = a
            nF += 1
    return pg, gmax, nF, changed


@_inline
def drop_crossing(s, d, lo, hi, free, nF):
    """Fix (d = 0) the free variables sitting on a bound that d would cross; the others stay in
    free[:returned count]."""
    nF2 = 0
    for i in range(nF):
        a = free[i]
        if (d[a] > 0.0 and s[a] >= hi[a]) or (d[a] < 0.0 and s[a] <= lo[a]):
            d[a] = 0.0
        else:
            free[nF2] = a
            nF2 += 1
    return nF2


@_inline
def step_limit(s, d, lo, hi, n):
    """The largest t >= 0 with s + t d inside the box."""
    tmax = 1e300
    for a in range(n):
        if d[a] > 0.0:
            tmax = min(tmax, (hi[a] - s[a]) / d[a])
        elif d[a] < 0.0:
            tmax = min(tmax, (lo[a] - s[a]) / d[a])
    if tmax < 0.0:
        tmax = 0.0
    return tmax


@_inline
def line_step(t, u_, ng, r, gd, dBd, tmax):
    """The exact step along the projection's direction d (box_qp, and stageqp.box_qp_stages):
    phi(t) = m(s + t d) is a convex piecewise quadratic on [0, tmax], phi'(t) = gd + t dBd +
    rho sum_i [(t_i + t u_i)^+ - (t_i)^+] u_i with phi'(0) = gd < 0 (t the penalty rows' values
    shift + J_g s, u = J_g d); its root by a safeguarded Newton iteration on the breakpoints,
    keeping a bracket [t_lo, t_hi] with phi'(t_lo) <= 0 < phi'(t_hi). Returns t_lo."""
    t_lo = 0.0
    t_hi = tmax
    tt = min(1.0, tmax)
    for _n in range(100):
        dp = gd + tt * dBd
        dpp = dBd
        for i in range(ng):
            w = t[i] + tt * u_[i]
            if w > 0.0:
                dp += r * w * u_[i]
                dpp += r * u_[i] * u_[i]
            if t[i] > 0.0:
                dp -= r * t[i] * u_[i]
        if dp <= 0.0:
            t_lo = tt
            if tt >= tmax or dp >= -1e-14 * abs(gd):
                break
        else:
            t_hi = tt
        if t_hi - t_lo <= 1e-14 * t_hi:
            break
        tn = tt - dp / dpp if dpp > 0.0 else -1.0
        if not (t_lo < tn < t_hi):
            tn = 0.5 * (t_lo + t_hi) if t_hi < 1e299 else 2.0 * t_lo + 1.0
        tt = tn
    return t_lo


@_inline
def line_value(t, u_, ng, r, gd, dBd, tt, m_cur):
    """m after the step tt along d, from its value m_cur before: phi(tt) - phi(0) = tt gd +
    tt^2 dBd / 2 + rho/2 sum [((t + tt u)^+)^2 - (t^+)^2] (gd holds the penalty's slope
    rho sum_{t > 0} t u, which the sum accounts for), exact for the piecewise quadratic."""
    pen = 0.0
    slope = 0.0
    for i in range(ng):
        w = t[i] + tt * u_[i]
        if w > 0.0:
            pen += w * w
        if t[i] > 0.0:
            pen -= t[i] * t[i]
            slope += t[i] * u_[i]
    return m_cur + tt * (gd - r * slope) + 0.5 * tt * tt * dBd + 0.5 * r * pen


@_jit
def box_qp(B, c, Jg, shift, rho, lo, hi, sets, max_iter, s_out, dm_out, iters_out, settled_out):
    """The metric projection of every model, in place.

    For model k: s minimises over lo <= s <= hi (lo <= 0 <= hi) the convex, continuously
    differentiable piecewise quadratic
        m(s) = c.s + s'Bs/2 + rho/2 ||(shift + Jg s)^+||^2            (B positive definite)
    by a projected Newton method (Bertsekas, SIAM J. Control Optim. 20(2), 1982) from s = 0:
    per pass the penalty set A = {shift + Jg s > 0} and the bound set W (at a bound with the
    gradient pointing outward) are read off the iterate, the Newton direction on the free
    variables solves (B + rho J_A^T J_A)_FF d_F = -grad_F - (B + rho J_A^T J_A)_FW d_W (dense
    Cholesky; d_W moves the bound set onto its bounds), and the step
    along d is exact (m is a convex piecewise quadratic along it). The sets settle when a
    full step changes neither; then s is the exact minimiser (m is quadratic on that piece).
    ``sets`` (penalty set, upper, lower) returns the final sets; m(s) - m(0) <= 0 goes to dm_out.

    Per pass the iteration keeps t = shift + Jg s, B s and B + rho J_A^T J_A up to date (by the
    step's t u, B d and the rows that entered or left A) instead of forming them again, and it
    takes m's value along the line from its slope, curvature and the penalty's breakpoints: m
    recomputed from s at a large rho (1e3 and more, where the multipliers' shift is large) lost
    the pass's decrease to rounding, so the pass was refused and the iteration stopped before
    its sets settled (``tests/test_kernels.py``; measured on 1347 recorded projections of the
    bank's problems: settled 74 % -> 98 % (UWV), 80 % -> 94 % (ASV), 1.5-1.7x faster).
    """
    M, n = c.shape
    ng = shift.shape[1]
    H = np.empty((n, n))
    Df = np.empty((n, n))
    rhs = np.empty(n)
    s = np.empty(n)
    st = np.empty(n)
    d = np.empty(n)
    gr = np.empty(n)
    t = np.empty(ng)
    act = np.empty(ng, np.bool_)
    u_ = np.empty(ng)
    free = np.empty(n, np.int64)
    Bs = np.empty(n)
    Bd = np.empty(n)
    inH = np.empty(ng, np.bool_)
    for k in range(M):
        r = rho[k]
        for a in range(n):
            s[a] = 0.0
            Bs[a] = 0.0
        for i in range(ng):
            t[i] = shift[k, i]
            inH[i] = False
        # H = B (lower triangle); the penalty rows are added as they enter the set, removed as they leave
        for a in range(n):
            for b in range(a + 1):
                H[a, b] = B[k, a, b]
        m_cur = 0.0
        settled = False
        it = 0
        prev_full = False
        while it < max_iter:
            it += 1
            # penalty set and gradient at s
            changed = penalty_set(t, ng, sets[k], act)
            for a in range(n):
                gr[a] = c[k, a] + Bs[a]
            for i in range(ng):
                if act[i]:
                    ri = r * t[i]
                    for a in range(n):
                        gr[a] += ri * Jg[k, i, a]
            # projected gradient (stationarity over the box) and the bound set W
            pg, gmax, nF, moved = bound_sets(s, gr, lo[k], hi[k], n, ng, sets[k], free)
            changed = changed or moved
            if (prev_full and not changed) or pg <= 1e-15 * (1.0 + gmax):
                settled = True
                break
            # Newton direction on the free variables; a free variable sitting on a bound that
            # the direction would cross is fixed there and the direction recomputed
            ok = True
            # H = B + rho J_A^T J_A (lower triangle), once per pass
            for q in range(ng):
                if act[q] != inH[q]:
                    sg = r if act[q] else -r
                    inH[q] = act[q]
                    for a in range(n):
                        ja = Jg[k, q, a]
                        if ja != 0.0:
                            rja = sg * ja
                            for b in range(a + 1):
                                H[a, b] += rja * Jg[k, q, b]
            for _rep in range(n + 1):
                # the bound set moves onto its bounds (d_W), and the free variables' Newton step
                # accounts for that move: H_FF d_F = -grad_F - H_FW d_W (without the coupling
                # term, a full step that moved an epsilon-active variable onto its bound left the
                # free ones off the face's minimiser, and the next pass, seeing no set change,
                # took it as settled)
                for a in range(n):
                    d[a] = 0.0
                    if sets[k, ng + a]:
                        d[a] = hi[k, a] - s[a]
                    elif sets[k, ng + n + a]:
                        d[a] = lo[k, a] - s[a]
                for i in range(nF):
                    a = free[i]
                    v = -gr[a]
                    for b in range(n):
                        db = d[b]
                        if db != 0.0:
                            v -= (H[a, b] if b <= a else H[b, a]) * db
                    rhs[i] = v
                    for j in range(i + 1):
                        Df[i, j] = H[a, free[j]]
                if not _chol_solve(Df, rhs, nF):
                    ok = False
                    break
                for i in range(nF):
                    d[free[i]] = rhs[i]
                nF2 = drop_crossing(s, d, lo[k], hi[k], free, nF)
                if nF2 == nF:
                    break
                nF = nF2
            if not ok:
                break
            # exact line search along d inside the box: phi(t) = m(s + t d) is a convex
            # piecewise quadratic; its derivative is monotone, its root found by a
            # safeguarded Newton iteration on the breakpoints
            tmax = step_limit(s, d, lo[k], hi[k], n)
            gd = 0.0
            dBd = 0.0
            for a in range(n):
                gd += gr[a] * d[a]
                q = 0.0
                for b in range(n):
                    q += B[k, a, b] * d[b]
                Bd[a] = q
                dBd += d[a] * q
            if not gd < 0.0:
                break
            for i in range(ng):
                v = 0.0
                for a in range(n):
                    v += Jg[k, i, a] * d[a]
                u_[i] = v
            tt = line_step(t, u_, ng, r, gd, dBd, tmax)
            for a in range(n):
                v = s[a] + tt * d[a]
                st[a] = min(max(v, lo[k, a]), hi[k, a])
            m_new = line_value(t, u_, ng, r, gd, dBd, tt, m_cur)
            if not m_new <= m_cur:
                break
            for a in range(n):
                s[a] = st[a]
                Bs[a] += tt * Bd[a]
            for i in range(ng):
                t[i] += tt * u_[i]
            m_cur = m_new
            prev_full = tt == 1.0
        if m_cur > 0.0:  # rounding: never worse than s = 0
            m_cur = 0.0
            for a in range(n):
                s[a] = 0.0
        for a in range(n):
            s_out[k, a] = s[a]
        dm_out[k] = m_cur
        iters_out[k] = it
        settled_out[k] = settled


@_jit
def qp_setup(B, grad_f, Jg, g, Jh, h, lam, mu, rho, lm, c, grad, shift):
    """The projection's data of every model, in place (NeurodynamicModel.step): B += rho J_h^T J_h,
    c = grad f + J_h^T (mu + rho h), grad = c + J_g^T (lam + rho g)^+ (the gradient of L_rho),
    the Levenberg-Marquardt weight lm x the largest diagonal entry of B + rho J_A^T J_A
    (A = {lam + rho g > 0}) added to B's diagonal, non-finite entries of B set to 0, and
    shift = lam / rho + g."""
    M, n = grad_f.shape
    ng = g.shape[1]
    nh = h.shape[1]
    diag = np.empty(n)
    for k in range(M):
        r = rho[k]
        for a in range(n):
            c[k, a] = grad_f[k, a]
        for q in range(nh):
            wq = mu[k, q] + r * h[k, q]
            for a in range(n):  # no skip of zero entries: an inf or NaN elsewhere in the row spreads as in numpy
                ja = Jh[k, q, a]
                c[k, a] += wq * ja
                rja = r * ja
                for b in range(n):
                    B[k, a, b] += rja * Jh[k, q, b]
        for a in range(n):
            grad[k, a] = c[k, a]
            diag[a] = B[k, a, a]
        for i in range(ng):
            shift[k, i] = lam[k, i] / r + g[k, i]
            ai = lam[k, i] + r * g[k, i]
            if ai > 0.0:
                for a in range(n):
                    ja = Jg[k, i, a]
                    grad[k, a] += ai * ja
                    diag[a] += r * ja * ja
            elif ai != ai:  # NaN: (lam + rho g)^+ is NaN, and so is the gradient (numpy's maximum)
                for a in range(n):
                    grad[k, a] += ai * Jg[k, i, a]
        scale = 1e-12
        for a in range(n):
            if diag[a] != diag[a]:  # NaN
                scale = diag[a]
                break
            if diag[a] > scale:
                scale = diag[a]
        w = lm[k] * scale
        for a in range(n):
            B[k, a, a] += w
            for b in range(n):
                if not np.isfinite(B[k, a, b]):
                    B[k, a, b] = 0.0


@_jit
def qp_multipliers(Jg, g, Jh, h, lam, mu, rho, s, lam_p, mu_p):
    """The multipliers the projection s implies: lam^+ = (lam + rho (g + J_g s))^+, mu^+ = mu + rho (h + J_h s)."""
    M, n = s.shape
    ng = g.shape[1]
    nh = h.shape[1]
    for k in range(M):
        r = rho[k]
        for i in range(ng):
            v = g[k, i]
            for a in range(n):
                v += Jg[k, i, a] * s[k, a]
            lam_p[k, i] = max(lam[k, i] + r * v, 0.0)
        for q in range(nh):
            v = h[k, q]
            for a in range(n):
                v += Jh[k, q, a] * s[k, a]
            mu_p[k, q] = mu[k, q] + r * v


@_inline
def viol_comp(g, h, lam, k, viol, comp):
    """Model k's violation max(max g^+, max |h|) and complementarity max |min(lam, -g)| into
    viol[k], comp[k] (NaN where its g, h or lam hold a NaN)."""
    ng = g.shape[1]
    nh = h.shape[1]
    bad = False
    v = 0.0
    w = 0.0
    for i in range(ng):
        gi = g[k, i]
        ci = abs(min(lam[k, i], -gi))
        if gi != gi or ci != ci:
            bad = True
        else:
            if gi > v:
                v = gi
            if ci > w:
                w = ci
    for q in range(nh):
        e = abs(h[k, q])
        if e != e:
            bad = True
        elif e > v:
            v = e
    viol[k] = np.nan if bad else v
    comp[k] = np.nan if bad else w


@_jit
def kkt_parts(grad_f, Jg, Jh, g, h, X, lam, mu, nat, viol, comp):
    """Per model: the natural residual ||x - P_Omega(x - grad_x L)||_inf of L = f + lam.g + mu.h
    (Omega = [-1, 1]^n), the violation max(max g^+, max |h|) and the complementarity
    max |min(lam, -g)|, into nat, viol, comp (NaN anywhere in a model's data gives NaN)."""
    M, n = X.shape
    ng = g.shape[1]
    nh = h.shape[1]
    gl = np.empty(n)
    for k in range(M):
        for a in range(n):
            gl[a] = grad_f[k, a]
        for i in range(ng):  # every row, zero multipliers too: a NaN in J_g gives NaN, as in numpy
            li = lam[k, i]
            for a in range(n):
                gl[a] += li * Jg[k, i, a]
        for q in range(nh):
            mq = mu[k, q]
            for a in range(n):
                gl[a] += mq * Jh[k, q, a]
        bad = False
        v = 0.0
        for a in range(n):
            y = X[k, a] - gl[a]
            y = min(max(y, -1.0), 1.0)
            e = abs(X[k, a] - y)
            if e != e:
                bad = True
            elif e > v:
                v = e
        nat[k] = np.nan if bad else v
        viol_comp(g, h, lam, k, viol, comp)


@_jit
def merit(f, g, h, lam, mu, rho, out):
    """L_rho(x, lam, mu) = f + (||(lam + rho g)^+||^2 - ||lam||^2) / (2 rho) + mu.h + rho/2 ||h||^2 per model."""
    M = f.shape[0]
    ng = g.shape[1]
    nh = h.shape[1]
    for k in range(M):
        r = rho[k]
        p = 0.0
        q = 0.0
        for i in range(ng):
            v = lam[k, i] + r * g[k, i]
            if v > 0.0:
                p += v * v
            elif v != v:
                p += v
            q += lam[k, i] * lam[k, i]
        e = 0.0
        e2 = 0.0
        for j in range(nh):
            e += mu[k, j] * h[k, j]
            e2 += h[k, j] * h[k, j]
        out[k] = f[k] + (p - q) / (2.0 * r) + e + 0.5 * r * e2


def warm_up() -> None:
    """Compile (or load from the cache) the kernel before any clock starts."""
    M, n, ng = 1, 2, 1
    B = np.eye(n)[None].copy()
    box_qp(B, np.ones((M, n)), np.ones((M, ng, n)), np.zeros((M, ng)), np.ones(M), -np.ones((M, n)),
           np.ones((M, n)), np.zeros((M, ng + 2 * n), np.bool_), 5, np.zeros((M, n)), np.zeros(M),
           np.zeros(M, np.int64), np.zeros(M, np.bool_))
    z = np.zeros((M, n))
    qp_setup(B, z, np.ones((M, ng, n)), np.zeros((M, ng)), np.ones((M, 1, n)), np.zeros((M, 1)), np.zeros((M, ng)),
             np.zeros((M, 1)), np.ones(M), np.ones(M), z.copy(), z.copy(), np.zeros((M, ng)))
    kkt_parts(z, np.ones((M, ng, n)), np.ones((M, 1, n)), np.zeros((M, ng)), np.zeros((M, 1)), z, np.zeros((M, ng)),
              np.zeros((M, 1)), np.zeros(M), np.zeros(M), np.zeros(M))
    merit(np.zeros(M), np.zeros((M, ng)), np.zeros((M, 1)), np.zeros((M, ng)), np.zeros((M, 1)), np.ones(M), np.zeros(M))
    qp_multipliers(np.ones((M, ng, n)), np.zeros((M, ng)), np.ones((M, 1, n)), np.zeros((M, 1)), np.zeros((M, ng)),
                   np.zeros((M, 1)), np.ones(M), z, np.zeros((M, ng)), np.zeros((M, 1)))
