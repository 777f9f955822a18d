"""The stage-wise (multiple-shooting) form of problems (4) and (5): FATROP's and the IPOPT planner's.

The same problem as :class:`~neuroplan.problems.horizon.HorizonProblem` (the same rows, residuals,
weights, RK4 sub-steps and parameter vector: the rows and residuals come from that class's own
helpers), with the states as variables and the dynamics as equalities, so that every constraint
of stage k involves that stage's state and input only:

    w = [z~_0, u_0, z~_1, u_1, ..., u_{K-1}, z~_K],   z~_k = (z_k, u_{k-1}),

z~ carrying the input executed before (the input-rate term of J couples u_k with u_{k-1}).
z~_0 = (z(t), x_prev) is fixed by its bounds, u_k in [-1, 1]^m (the box Omega), and

* stage k = 0..K-1: the gap z~_{k+1} - (RK4(z_k, u_k), u_k) = 0, the rows of (4c) between
  the nodes (from z_k, u_k) and, for k >= 1, the node rows of (4c), (4d) at z_k;
* stage K: the node rows at z_K (without those (4e)'s equalities imply), (4e), (4f), (4g);
* J the sum of the same squared residuals (stage k: the inputs' and, for k >= 1, node k's;
  stage K: node K's and the terminal ones) plus f_rest, divided by f_scale.

The generic stages k = 1..K-1 are one CasADi function mapped over the horizon (an MX graph
whose generated code holds the stage once, as a loop), so the generated C grows only with the
number of distinct stages, not with K. CasADi's FATROP interface detects the stage structure
(``structure_detection: auto``) from the Jacobian's sparsity.

A point of this form maps to the single-shooting one by its inputs (``inputs``), and its
path multipliers to the single-shooting rows (``ss_multipliers``), so the bench judges FATROP's
points, and their KKT residuals, by the same single-shooting test as every other solver.
"""

from __future__ import annotations

import json
import weakref

import casadi as ca
import numpy as np

from .codegen import FAST_FLAGS, compiled_nlpsol
from .horizon import HorizonProblem, _rk4_and_samples


class StagewiseProblem:
    """Multiple-shooting form of one :class:`HorizonProblem` (same parameters ``pvec``)."""

    def __init__(self, P: HorizonProblem):
        self.P = P
        K, m, nx = P.K, P.m, P.nx
        self.K, self.m, self.nx = K, m, nx
        self.nz = nz = nx + m  # state and the input executed before
        p = ca.MX.sym("p", P.n_param)
        self._stage_fns = self._stage_functions()
        F0, Fk, FK = self._stage_fns
        n_w = (K + 1) * nz + K * m
        W = ca.MX.sym("w", n_w)
        ns = nz + m  # one stage's variables
        z0, u0, zK = W[0:nz], W[nz:ns], W[n_w - nz:]
        # the generic stages k = 1..K-1 as the columns of one matrix (no per-stage graph nodes,
        # so the generated code does not grow with K beyond the sparsity patterns)
        nxt0, r0, c0 = F0(z0, u0, p)
        rK, fK, cK = FK(zK, p)
        nK = cK.numel()
        n_eq = len(P.rest_eq)
        g = [zK - nxt0 if K == 1 else W[ns:ns + nz] - nxt0, c0]  # stage 0: the gap first (FATROP's order)
        r_all = [r0]
        if K > 1:
            B = ca.reshape(W[ns:ns + (K - 1) * ns], ns, K - 1)
            Zk, Uk = B[:nz, :], B[nz:, :]
            nxt, rk, ck = Fk.map(K - 1, "serial")(Zk, Uk, p)
            Znext = ca.horzcat(B[:nz, 1:], zK) if K > 2 else zK
            g.append(ca.vec(ca.vertcat(Znext - nxt, ck)))  # per stage: its gap, then its path rows
            r_all.append(ca.vec(rk))
        g.append(cK)
        r_all.append(rK)
        ss_index = self._ss_index()
        n_mid, n_path = self.n_mid, Fk.size1_out(2)
        lbg, ubg, pos_ss = [], [], []  # bounds; (position in g, single-shooting row) of the path rows
        pos = 0
        for k in range(K + 1):
            if k < K:  # the gap
                lbg += [0.0] * nz
                ubg += [0.0] * nz
                pos += nz
            n_k = n_mid if k == 0 else (n_path if k < K else nK)
            eq = [False] * n_k if k < K else [False] * (nK - n_eq) + [True] * n_eq
            lbg += [0.0 if e else -np.inf for e in eq]
            ubg += [0.0] * n_k  # the inequalities' upper bound is set per solve (bounds(): -margin)
            pos_ss += list(zip(range(pos, pos + n_k), ss_index[k], strict=True))
            pos += n_k
        f = (ca.sumsqr(ca.vertcat(*r_all)) + fK) / P._unpack(p)["f_scale"]
        self.w_sym, self.p_sym, self.f_sym, self.g_sym = W, p, f, ca.vertcat(*g)
        self.n_w, self.n_c = self.w_sym.numel(), self.g_sym.numel()
        self.lbg0, self.ubg0 = np.array(lbg), np.array(ubg)
        self.is_ineq = np.isinf(self.lbg0)
        assert pos == self.n_c
        self.path_pos = np.array([a for a, _ in pos_ss], int)
        self.path_ss = np.array([b for _, b in pos_ss], int)
        # where the inputs and the states sit in w
        self.iu = np.array([k * (nz + m) + nz + j for k in range(K) for j in range(m)], int)
        self.iz = np.array([[k * (nz + m) + i for i in range(nz)] for k in range(K + 1)], int)
        self._solvers: dict = {}

    # ------------------------------------------------------------------ stages
    def _stage_functions(self):
        """(F0, Fk, FK): stage 0 (z~_0, u_0, p) -> (z~_1, residuals, rows), the generic stage
        k = 1..K-1 (the same with node k's terms), and stage K (z~_K, p) -> (residuals, f_rest, rows)."""
        P, V = self.P, self.P.vehicle
        m, nx, nz = P.m, P.nx, self.nz
        zt = ca.SX.sym("zt", nz)
        u = ca.SX.sym("u", m)
        p = ca.SX.sym("p", P.n_param)
        q = P._unpack(p)
        z = [zt[i] for i in range(nx)]
        up = [zt[nx + j] for j in range(m)]
        uk = [u[j] for j in range(m)]
        tau = [uk[j] * V.tau_max[j] for j in range(m)]
        z1, z_mid = _rk4_and_samples(V, z, tau, P.h, P.n_sub)
        nxt = ca.vertcat(*z1, u)
        res_u = P._input_residuals(uk, up)
        rows_mid = P._mid_rows(z_mid)
        F0 = ca.Function("stage0", [zt, u, p], [nxt, ca.vertcat(*res_u), ca.vertcat(*rows_mid)])
        res_n = P._node_residuals(z, q["tgt"])
        if P.kind == "terminal":
            res_n += P._heading_residuals(z[2], q["tgt"], P.h)
        rows_n = P._node_rows(z, False) + [P._obstacle_row(z, q)]
        Fk = ca.Function("stage", [zt, u, p], [nxt, ca.vertcat(*res_n, *res_u), ca.vertcat(*rows_n, *rows_mid)])
        res_K, f_rest, g_term, h_eq, g_f, g_v = P._terminal(z, q)
        rK = P._node_residuals(z, q["tgt"])
        if P.kind == "terminal":
            rK += P._heading_residuals(z[2], q["tgt"], P.h)
        rows_K = P._node_rows(z, True) + [P._obstacle_row(z, q)] + g_term + [g_f, g_v] + h_eq
        FK = ca.Function("stageK", [zt, p], [ca.vertcat(*rK, *res_K), f_rest, ca.vertcat(*rows_K)])
        self.n_mid = len(rows_mid)
        return F0, Fk, FK

    def _ss_index(self) -> list[list[int]]:
        """Per stage k = 0..K, the index into the single-shooting vertcat(g, h) of each of the
        stage's path rows, in the order the stage function returns them."""
        P = self.P
        K, nv = P.K, P.nv
        n_mid = self.n_mid  # counted when the stage functions were built
        n_node = 2 * nv
        n_last = 2 * (nv - len(P.rest_eq))
        # g = [mid_0, node_1, mid_1, node_2, ..., mid_{K-1}, node_K], obstacles 1..K, terminal rows, g_f, g_v; then h
        vel_start = []  # (start of mid_k, start of node_{k+1}) in g
        o = 0
        for k in range(K):
            vel_start.append((o, o + n_mid))
            o += n_mid + (n_last if k == K - 1 else n_node)
        n_vel = o
        obs0 = n_vel
        term0 = obs0 + K
        n_term = P.n_g - term0  # g_term, g_f, g_v
        out = []
        for k in range(K + 1):
            rows = []
            if 1 <= k <= K - 1:
                a = vel_start[k - 1][1]
                rows += list(range(a, a + n_node)) + [obs0 + k - 1]
            if k < K:
                a = vel_start[k][0]
                rows += list(range(a, a + n_mid))
            else:
                a = vel_start[K - 1][1]
                rows += list(range(a, a + n_last)) + [obs0 + K - 1]
                rows += list(range(term0, term0 + n_term)) + [P.n_g + i for i in range(P.n_h)]
            out.append(rows)
        return out

    # ------------------------------------------------------------------ numeric
    def bounds(self, pvec: np.ndarray, margin: float) -> dict:
        """lbx, ubx, lbg, ubg of a solve: z~_0 fixed at (z(t), x_prev), u in [-1, 1], the
        inequalities aimed at g <= -margin (as IPOPT's and CNO's), equalities = 0."""
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        lbx[self.iu], ubx[self.iu] = -1.0, 1.0
        lbx[self.iz[0]] = ubx[self.iz[0]] = self.start_state(pvec)
        ubg = np.where(self.is_ineq, -float(margin), 0.0)
        return {"lbx": lbx, "ubx": ubx, "lbg": self.lbg0, "ubg": ubg}

    def start_state(self, pvec: np.ndarray) -> np.ndarray:
        """z~_0 = (z(t), x_prev) from a parameter vector."""
        P = self.P
        pvec = np.asarray(pvec, float)
        o = P.i_f_scale + 1
        return np.concatenate([pvec[:P.nx], pvec[o:o + P.m]])

    def lift(self, x: np.ndarray, pvec: np.ndarray) -> np.ndarray:
        """The stage-wise point of single-shooting inputs x: the states rolled out by RK4."""
        P = self.P
        Z = P.states(np.asarray(x, float), pvec)  # (K+1, nx)
        xs = np.asarray(x, float).reshape(self.K, self.m)
        prev = np.vstack([self.start_state(pvec)[P.nx:], xs])  # the input before each node
        w = np.empty(self.n_w)
        w[self.iz] = np.hstack([Z, prev])
        w[self.iu] = xs.ravel()
        return w

    def inputs(self, w: np.ndarray) -> np.ndarray:
        """The single-shooting decision vector (the inputs) of a stage-wise point, in Omega."""
        return np.clip(np.asarray(w, float)[self.iu], -1.0, 1.0)

    def ss_multipliers(self, lam_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The multipliers of the path rows as the single-shooting (lam of g <= 0, mu of h = 0)."""
        P = self.P
        full = np.zeros(P.n_g + P.n_h)
        full[self.path_ss] = np.asarray(lam_c, float)[self.path_pos]
        return full[:P.n_g], full[P.n_g:]

    def nlpsol(self, name: str, plugin: str, opts: dict, flags: tuple[str, ...] = FAST_FLAGS) -> ca.Function:
        """nlpsol of this form (compiled C with gcc ``flags`` where the problem's functions are),
        kept per name, options and flags."""
        key = (name, plugin, json.dumps(opts, sort_keys=True, default=str), flags)
        if key not in self._solvers:
            nlp = {"x": self.w_sym, "p": self.p_sym, "f": self.f_sym, "g": self.g_sym}
            if plugin == "fatrop":  # its structure detection needs to know the equalities
                opts = {**opts, "equality": [bool(e) for e in ~self.is_ineq]}
            self._solvers[key] = (compiled_nlpsol(name, plugin, nlp, opts, flags=flags, comments=False) if self.P.jit
                                  else ca.nlpsol(name, plugin, nlp, opts))
        return self._solvers[key]


#: the stage-wise form of each HorizonProblem of this process (built once: its generated code,
#: and the solvers it keeps per options), shared by the IPOPT and FATROP solvers of a problem
_STAGEWISE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def stagewise(P: HorizonProblem) -> StagewiseProblem:
    """The stage-wise form of ``P``, built once per problem object."""
    sw = _STAGEWISE.get(P)
    if sw is None:
        sw = _STAGEWISE[P] = StagewiseProblem(P)
    return sw


#: FATROP's options (the stage structure detected from the Jacobian's sparsity; the caller adds
#: its tolerance and iteration limit)
FATROP_OPTS = {"structure_detection": "auto", "print_time": False, "error_on_fail": False, "debug": False,
               "fatrop.print_level": 0}


__all__ = ["FATROP_OPTS", "StagewiseProblem", "stagewise"]
