"""Horizon problems (4) and (5) (SPEC §3) for batches of candidate input sequences.

Decision variable: x = normalised inputs, x[k*m + j] = tau_{k,j} / tau_max_j, k = 0..K-1,
so Omega = [-1, 1]^{mK}. The states p_k, nu_k (k = 1..K) follow by RK4 at the sub-step h
from the current state z(t) (4a). Both problems are instances of the general problem (2):

    min f(x)  s.t.  g(x) <= 0,  h(x) = 0,  x in Omega

with every constraint scaled to unit size:

* (4c) velocity bounds: (nu_kj - nu_max_j)/s_j <= 0 and (nu_min_j - nu_kj)/s_j <= 0,
  s_j = max(|nu_min_j|, |nu_max_j|), SPEC's bounds, at the nodes k = 1..K with the feasibility
  tolerance taken inside every non-zero bound (``problem.bound_tolerance`` = 1e-6 =
  ``cno.feas_tol``, of s_j: a point feasible to the tolerance keeps the exact bound at the
  nodes, which the Procedure and the verifier check to 1e-9); the rows of the velocities that
  (4e) sets to zero at k = K are left out there (the equality implies them). Between the nodes
  (SPEC §3 rev. 2; the Procedure's dense check samples there, 10 points per sub-step) a
  velocity whose rate depends on the input alone (the UWV's wheel speeds with its centre of
  mass on the axle, ``params.d = 0`` as shipped: the torques set it; with d != 0 the rates
  depend on the state and the UWV is treated like the ASV) is affine in time under the zero-order-hold input, so its node rows bound the whole
  sub-step and it needs nothing more. A velocity whose rate depends on the state (all three
  of the ASV's) is also constrained at ``problem.between_samples`` - 1 interior samples of
  every sub-step (default 3: at h/3 and 2h/3), RK4 steps of h / between_samples from node k
  sharing its first stage (``problem.between_bounds``: all (default), unactuated, none), by
  one row per bound side and sub-step, the smooth max of the samples' rows (:meth:`_mid_rows`,
  ``problem.between_sharpness``); at those samples the ASV's actuated ones (surge, yaw rate)
  are held ``problem.bound_margin`` =
  1e-3 of the scale inside their non-zero bounds (SPEC §3 rev. 2: "by a margin"), while the
  nodes keep SPEC's exact bounds. Why a margin: their rate jumps with the input at every node,
  so a velocity that rides its bound at a node bulges above it within a neighbouring
  sub-step, before or after the node, where the dense check's 10 samples see it. Measured
  with CNO on the bank's 64 ASV problems (the 40 of the main set and the 24 hard ones;
  docs/guide/design.md, "Velocity bounds at and between the nodes"): with the node rows exact, the
  midpoint rows alone (between_samples = 2) let the surge overshoot by up to 5e-4 of its
  scale with a midpoint margin of 1e-4 and 4.2e-4 with 3e-4 (the peak lay between the
  midpoint and the next node, on d-asv-away1-k006), and the former design (a margin of 6e-4
  at the nodes too, half of it at the midpoint) by 1.1e-4 on the same problem; two interior
  samples with the margin 1e-3 kept every dense sample within the bound on all 64, at 1.5x
  CNO's time with a row per sample and 1.1x with the smooth max, against the former design
  run beside them. The margin only tightens rows between the nodes, which
  SPEC's (4c) leaves to the implementer; what gets executed, the nodes, keeps the exact
  bounds. It is still a relaxation of SPEC's exact bounds between the nodes (unfinished work). A zero bound (the ASV's u >= 0,
  where rest must stay feasible) has neither a tolerance inside (the feasibility test,
  :meth:`HorizonProblem.violation`, weighs its rows by bound_tolerance / ZERO_BOUND_TOL instead,
  so a point feasible to the tolerance crosses it by at most ZERO_BOUND_TOL = 1e-9 of its scale,
  the node check's allowance) nor rows between the nodes
  (the auxiliary control's turns in place dip below it between the nodes by ~2e-5 m/s, and
  the extended backup must stay a feasible point); the Procedure's dense check does not
  sample it between the nodes either (it checks what the problem constrains);
* (4d) obstacle avoidance: G(p_k)/obstacle_scale <= 0, k = 1..K, with the smooth conservative
  cell-membership function of SPEC §2.1;
* (4e) rest at the end: nu_Kj / s_j = 0 for the actuated velocities (equalities h) and
  |nu_Kj| <= tol_j for the others (ASV sway), as two inequalities; an actuated velocity
  whose rest value is one of its bounds (the ASV's u >= 0) is at rest one-sided instead,
  0 <= nu_Kj / s_j <= ``problem.rest_band``, so that a point within the tolerance never
  crosses the bound;
* (4f) (revision 2) the plan's end sees the anchor: (G_f(p_K) - f_rhs)/obstacle_scale <= 0,
  G_f the function of (4d) over the cells of ``f_mask`` (those containing the anchor);
* (4g) (revision 2) progress: (V_s(z_K) - v_ref)/obstacle_scale <= 0, V_s the smooth
  progress measure (:meth:`HorizonProblem._V`), v_ref its value at the extended backup's end.
  (4f) and (4g) are the last two rows of g (``i_gf``, ``i_gv``); a 0 flag in the parameters
  switches them off (constant -1). neuroplan/acceptance.py sets them per step.

J gains the input-rate term h sum_k ||x_k - x_{k-1}||^2_S (``problem.S``, x_{-1} the input
executed last, a parameter) as Gauss-Newton residuals.

The objective is divided by a per-solve positive scale ``f_scale`` (a parameter), which
does not move the minimiser; :meth:`HorizonProblem.objective` reports unscaled values.

All functions are CasADi SX functions built once per (vehicle, horizon, weights) and reused
across receding-horizon steps; the current state, the waypoint, the free-space cells and the
objective scale are parameters. Derivatives are exact (algorithmic differentiation);
nothing here uses finite differences. ``problem.derivatives`` chooses how they are evaluated:
``stages`` (default) from one stage's functions and the rollout's chain rule
(:mod:`neuroplan.problems.shooting_derivatives`, generated code independent of K), ``single`` from the
whole rollout differentiated as one expression (built on first use); the same numbers to 1e-12. Batches: ``map(M)`` evaluates M candidates in one
call; numpy arrays are (M, n) with candidates along axis 0.

For the Gauss-Newton metric of the neurodynamic model the objective is exposed as
``f = ||r(x)||^2 + f_rest(x)``: r stacks the weighted quadratic terms (position, velocity,
input, terminal position and, for problem (5), the heading written as
2(1 - cos(a - b)) = (cos a - cos b)^2 + (sin a - sin b)^2), f_rest is the heading part
of the navigation function of (4) (not a sum of squares).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..vehicles.base import Vehicle
from .codegen import FAST_FLAGS, compiled, compiled_nlpsol, jit_enabled
from .primitives import _rk4_and_samples, buffered_call  # a leaf (re-exported)

#: padding for unused facets / cells of the free-space description
_PAD = 1.0e3


@dataclass(frozen=True)
class ProblemData:
    """Numerical data of one horizon problem instance (the CasADi parameters)."""

    z0: np.ndarray  # (nx,) current state z(t)
    target: np.ndarray  # (3,) waypoint p_i (x, y) and, for problem (5), psi_d
    cells_A: list  # per cell, (F_k, 2) unit facet normals (or one (C, F, 2) array)
    cells_b: list  # per cell, (F_k,) offsets
    n_cells: int
    f_scale: float = 1.0
    # revision 2 (SPEC §3 "Acceptance inside the problem"); the defaults switch (4f)/(4g) off
    x_prev: np.ndarray | None = None  # (m,) normalised input executed last (input-rate term); None = 0
    f_mask: np.ndarray | None = None  # (n_cells,) 1 for the cells of (4f) (those containing the anchor)
    f_rhs: float | None = None  # (4f): G_f(p_K) <= f_rhs (m); None switches (4f) off (g = -1)
    anchor: np.ndarray | None = None  # (2,) point of (4f)/(4g): the waypoint (or p_{i-1} while recovering)
    v_ref: float | None = None  # (4g): V_s(z_K) <= v_ref (m), the extended backup's value; None: off
    kappa: float = 0.0  # heading weight of V_s (procedure.kappa, or procedure.kappa_terminal for (5))


class HorizonProblem:
    """Problem (4) (``kind='navigate'``) or (5) (``kind='terminal'``) for one vehicle."""

    def __init__(self, vehicle: Vehicle, problem_cfg: dict, beta: float, kind: str = "navigate",
                 max_cells: int = 3, max_facets: int = 8):
        if kind not in ("navigate", "terminal"):
            raise ValueError(f"unknown problem kind {kind!r}")
        self.vehicle, self.kind, self.beta = vehicle, kind, float(beta)
        self.cfg = dict(problem_cfg)
        self.max_cells, self.max_facets = int(max_cells), int(max_facets)
        V = vehicle
        self.K, self.m, self.nx, self.nv = V.K, V.m, V.nx, V.nv
        self.n = self.m * self.K
        # NEUROPLAN_JIT=0 forces interpreted functions (the test suite sets it: a cold
        # compile costs minutes on a fresh machine); results agree to rounding
        self.jit = jit_enabled(self.cfg["jit"])
        self._build()

    # ------------------------------------------------------------------ parameters
    #: parameters of revision 2 after the cells: x_prev (m), f_mask (C), f_rhs, anchor (2), v_ref, kappa,
    #: and the on/off flags of (4f), (4g)
    @property
    def i_f_scale(self) -> int:
        """Index of f_scale in the parameter vector (the layout of :meth:`pack`); x_prev follows it."""
        return self.nx + 3 + self.max_cells * self.max_facets * 3 + 1

    def n_param_extra(self) -> int:
        return self.m + self.max_cells + 7

    @property
    def n_param(self) -> int:
        return self.nx + 3 + self.max_cells * self.max_facets * 3 + 2 + self.n_param_extra()

    def pack(self, data: ProblemData) -> np.ndarray:
        """ProblemData -> the CasADi parameter vector (padding unused facets and cells)."""
        C, F = self.max_cells, self.max_facets
        A = np.zeros((C, F, 2))
        b = np.full((C, F), _PAD)
        nc = int(data.n_cells)
        if not 1 <= nc <= C:
            raise ValueError(f"need 1..{C} cells, got {nc}")
        for k in range(C):
            if k < nc:
                nf = data.cells_A[k].shape[0]
                if nf > F:
                    raise ValueError(f"cell with {nf} facets > max_facets {F}")
                A[k, :nf] = data.cells_A[k]
                b[k, :nf] = data.cells_b[k]
                # unused facets: 0.p - PAD = -PAD, never the max
            else:
                b[k, :] = -_PAD  # unused cell: 0.p + PAD = +PAD, never the min
        xp = np.zeros(self.m) if data.x_prev is None else np.asarray(data.x_prev, float).reshape(self.m)
        fm = np.zeros(C)
        fm[:nc] = 1.0 if data.f_mask is None else np.asarray(data.f_mask, float).reshape(nc)
        if not fm.any():
            raise ValueError("(4f) needs at least one cell")
        anc = np.asarray(data.target, float)[:2] if data.anchor is None else np.asarray(data.anchor, float).reshape(2)
        return np.concatenate([np.asarray(data.z0, float), np.asarray(data.target, float), A.ravel(), b.ravel(),
                               [float(nc), float(data.f_scale)], xp, fm,
                               [0.0 if data.f_rhs is None else float(data.f_rhs)], anc,
                               [0.0 if data.v_ref is None else float(data.v_ref), float(data.kappa),
                                float(data.f_rhs is not None), float(data.v_ref is not None)]])

    def _setup(self) -> None:
        """The constants of the problem's rows and residuals (shared by the single-shooting
        functions here and the stage-wise form of :mod:`neuroplan.problems.multiple_shooting`)."""
        V, c = self.vehicle, self.cfg
        self.h = V.h
        self.bm, self.btol = float(c["bound_margin"]), float(c["bound_tolerance"])
        self.S_rate = float(c["S_terminal"] if self.kind == "terminal" else c["S"])
        mode = str(c["between_bounds"])
        if mode not in ("none", "unactuated", "all"):
            raise ValueError(f"problem.between_bounds must be none, unactuated or all, got {mode!r}")
        self.n_between = int(c["between_samples"])
        self.between_beta = float(c["between_sharpness"])
        if self.n_between < 1:
            raise ValueError(f"problem.between_samples must be at least 1, got {self.n_between}")
        # (4c) between the nodes: only for a velocity whose rate depends on the state; one whose
        # rate depends on the input alone (the UWV's wheel speeds when params.d = 0) is affine in time under the
        # zero-order-hold input, so its node rows bound it on the whole sub-step
        on_state = self._rates_depend_on_state()
        self.mid_j = [j for j in range(self.nv) if self.n_between > 1 and on_state[j]
                      and (mode == "all" or (mode == "unactuated" and j not in V.tracked))]
        #: RK4 steps per sub-step that the rows between the nodes sample (1: none)
        self.n_sub = self.n_between if self.mid_j else 1
        # at the nodes: SPEC's bounds with the feasibility tolerance inside every non-zero one; at
        # the samples between them, an actuated velocity whose rate depends on the state (the
        # ASV's surge and yaw rate) is held bound_margin inside (the module docstring says why)
        self.margin_j = [self.btol] * self.nv
        self.mid_margin_j = [self.bm if (j in V.tracked and on_state[j]) else 0.0 for j in range(self.nv)]
        # (4e) for a velocity whose rest value lies on one of its bounds (the ASV's surge,
        # u >= 0): an equality u_K = 0 met to a tolerance lands on either side of the bound,
        # so it is written one-sided instead: the bound row at K stays and the rest becomes
        # u_K / s <= rest_band (the Procedure's rest test allows twice the feasibility tolerance)
        self.on_bound = tuple(j for j in V.rest_equal if V.nu_min[j] == 0.0 or V.nu_max[j] == 0.0)
        self.rest_eq = tuple(j for j in V.rest_equal if j not in self.on_bound)
        self.band = float(c["rest_band"])

    def _unpack(self, p) -> dict:
        """The parameter vector's parts, as symbols (the layout of :meth:`pack`)."""
        nx, m = self.nx, self.m
        C, F = self.max_cells, self.max_facets
        q = {"z0": p[0:nx], "tgt": p[nx:nx + 3]}
        o = nx + 3
        q["A"] = ca.reshape(p[o:o + C * F * 2], 2, C * F).T  # row-major (C*F, 2)
        o += C * F * 2
        q["b"] = p[o:o + C * F]
        o += C * F
        q["n_c"], q["f_scale"] = p[o], p[o + 1]
        o += 2
        q["x_prev"] = p[o:o + m]
        o += m
        q["f_mask"] = p[o:o + C]
        o += C
        q["f_rhs"], q["anchor"], q["v_ref"], q["kappa"] = p[o], p[o + 1:o + 3], p[o + 3], p[o + 4]
        q["on_f"], q["on_v"] = p[o + 5], p[o + 6]
        return q

    def _rates_depend_on_state(self) -> list[bool]:
        """Per velocity, whether its rate depends on the state (structurally, in the vehicle's model)."""
        V = self.vehicle
        z, tau = ca.SX.sym("z", V.nx), ca.SX.sym("tau", V.m)
        rates = V.rhs([z[i] for i in range(V.nx)], [tau[i] for i in range(V.m)], ca)[3:]
        return [bool(ca.depends_on(ca.SX(r), z)) for r in rates]

    def _mid_rows(self, samples: list) -> list:
        """(4c) between the nodes of a sub-step, over its ``between_samples - 1`` interior samples
        (the states ``samples``, lists of components; RK4 steps of h / between_samples from the
        node, as the Procedure's dense check integrates; 2 is the midpoint, 3 the default).

        One row per velocity and bound side and sub-step: the smooth max (sharpness
        ``problem.between_sharpness`` = beta, of the scaled rows) of its rows at the samples. It
        is at least their max, so it keeps every sample inside (by at most ln(n)/beta more, n
        samples); one row where several would be active together on a ridden bound (the samples
        of one sub-step share one input, so their rows are nearly dependent there and the
        multipliers are not unique: CNO's polish crept without settling). beta = 0, or a
        single sample: one row per sample.
        An unactuated velocity (the ASV's sway) is smooth across the nodes and peaks between them
        by ~|v''| h^2 / 8 (up to ~1% of its scale): its rows are SPEC's bounds (the smooth max
        lies up to ln(n)/beta inside them, 3.5e-4 of the scale by default). An actuated
        one is held ``bound_margin`` inside its bounds (the module docstring says why). Not at a zero bound (the
        ASV's u >= 0): the auxiliary control's turns in place dip below it between the nodes by
        ~2e-5 m/s through the m22 v r coupling of the ASV's surge, so the extended backup would
        not be a feasible point."""
        V, s = self.vehicle, self.vehicle.nu_scale
        per_sample = []
        for zs in samples:
            rows = []
            for j in self.mid_j:
                bmid = self.mid_margin_j[j]
                if V.nu_max[j] != 0.0:
                    rows.append((zs[3 + j] - V.nu_max[j]) / s[j] + bmid)
                if V.nu_min[j] != 0.0:
                    rows.append((V.nu_min[j] - zs[3 + j]) / s[j] + bmid)
            per_sample.append(rows)
        if len(per_sample) <= 1 or self.between_beta <= 0:
            return [r for rows in per_sample for r in rows]
        return [_smax([rows[i] for rows in per_sample], self.between_beta) for i in range(len(per_sample[0]))]

    def _node_residuals(self, z, tgt) -> list:
        """J's position and velocity residuals at a node k = 1..K (weight h)."""
        V, c, h = self.vehicle, self.cfg, self.h
        Q, R = c["Q"], c["R"]
        s = V.nu_scale
        px, py = z[0], z[1]
        nu = z[3:]
        res = [math.sqrt(h * Q) * (px - tgt[0]), math.sqrt(h * Q) * (py - tgt[1])]
        return res + [math.sqrt(h * R) * nu[j] / s[j] for j in range(self.nv)]

    def _input_residuals(self, xk: list, xkm1: list) -> list:
        """J's input and input-rate residuals of the inputs x_k after x_{k-1} (normalised)."""
        h, m = self.h, self.m
        res = [math.sqrt(h * self.cfg["P"]) * xk[j] for j in range(m)]
        if self.S_rate > 0:
            # input rate h ||x_k - x_{k-1}||^2_S, x_{-1} the input executed last (SPEC §3, revision 2)
            res += [math.sqrt(h * self.S_rate) * (xk[j] - xkm1[j]) for j in range(m)]
        return res

    def _heading_residuals(self, psi, tgt, weight: float) -> list:
        """Problem (5)'s heading residuals, 2(1 - cos(psi - psi_d)) written as a sum of squares."""
        qp = math.sqrt(weight * self.cfg["q_psi"])
        return [qp * (ca.cos(psi) - ca.cos(tgt[2])), qp * (ca.sin(psi) - ca.sin(tgt[2]))]

    def _node_sides(self, last: bool) -> list[tuple[int, bool, float]]:
        """The rows of (4c) at a node k = 1..K, in order: (velocity j, upper side, its bound).
        At ``last`` (k = K) the velocities that (4e) sets to zero are left out: the equality
        implies their bound rows."""
        V = self.vehicle
        return [(j, up, float(V.nu_max[j] if up else V.nu_min[j]))
                for j in range(self.nv) if not (last and j in self.rest_eq) for up in (True, False)]

    def _node_rows(self, z, last: bool) -> list:
        """(4c) at a node k = 1..K (:meth:`_node_sides`), with the feasibility tolerance inside
        every non-zero bound (bound_tolerance, relative to s_j), so that a candidate accepted at
        that tolerance still keeps SPEC's exact bound; a zero bound (the ASV's u >= 0) has none,
        so that rest stays feasible (:meth:`violation` holds it to ZERO_BOUND_TOL instead)."""
        s, nu = self.vehicle.nu_scale, z[3:]
        return [((nu[j] - b) if up else (b - nu[j])) / s[j] + (self.margin_j[j] if b != 0 else 0.0)
                for j, up, b in self._node_sides(last)]

    def _obstacle_row(self, z, q):
        """(4d) at a node: G(p_k) / obstacle_scale."""
        return self._G(z[0], z[1], q["A"], q["b"], q["n_c"]) / self.cfg["obstacle_scale"]

    def _terminal(self, z, q) -> tuple:
        """At node K: J's terminal residuals and f_rest, and the rows of (4e), (4f), (4g):
        (res, f_rest, g_term, h_eq, g_f, g_v)."""
        V, c = self.vehicle, self.cfg
        s = V.nu_scale
        tgt = q["tgt"]
        xi, Q = c["xi"], c["Q"]
        pxK, pyK, psiK = z[0], z[1], z[2]
        res = [math.sqrt(xi * Q) * (pxK - tgt[0]), math.sqrt(xi * Q) * (pyK - tgt[1])]
        if self.kind == "terminal":
            res += self._heading_residuals(psiK, tgt, xi)
            f_rest = ca.SX(0)
        else:
            # heading part of the navigation function: xi_h (sqrt(|d|^2 + eps^2) - d.[cos, sin])
            dx, dy = tgt[0] - pxK, tgt[1] - pyK
            f_rest = c["xi_h"] * (ca.sqrt(dx * dx + dy * dy + c["eps_h"] ** 2) - (dx * ca.cos(psiK) + dy * ca.sin(psiK)))
        g_term = []
        for j, tol in V.terminal_tol:
            # (4e) |nu_Kj| <= tol with the feasibility tolerance inside (bound_tolerance, of s_j,
            # like the node rows of (4c)): a point feasible to it keeps SPEC's |v_K| <= 0.005
            # exactly, which the Procedure's rest test checks (measured on world w069, ASV: a
            # plan feasible to 6.3e-7 ended at |v_K| = 0.0050001 and was rejected "not at rest")
            bt = self.btol if tol > 0 else 0.0
            g_term += [(z[3 + j] - tol) / s[j] + bt, (-z[3 + j] - tol) / s[j] + bt]
        band = self.band
        for j in self.on_bound:
            g_term.append((z[3 + j] / s[j] - band) if V.nu_min[j] == 0.0 else (-z[3 + j] / s[j] - band))
        h_eq = [z[3 + j] / s[j] for j in self.rest_eq]
        # (4f) the plan's end sees the anchor: p_K in a cell that contains it (smooth like (4d),
        # over the cells of f_mask), relative to f_rhs (0, or the extended backup's own value)
        # (switched off by a 0 flag: the constant -1)
        on_f, on_v = q["on_f"], q["on_v"]
        g_f = on_f * (self._G(pxK, pyK, q["A"], q["b"], ca.sum1(q["f_mask"]), mask=q["f_mask"]) - q["f_rhs"]) \
            / c["obstacle_scale"] - (1 - on_f)
        # (4g) progress: smooth V at the plan's end no worse than the extended backup's
        g_v = on_v * (self._V(pxK, pyK, psiK, q["anchor"], tgt, q["kappa"], c["eps_h"]) - q["v_ref"]) \
            / c["obstacle_scale"] - (1 - on_v)
        return res, f_rest, g_term, h_eq, g_f, g_v

    # ------------------------------------------------------------------ symbolic
    def _build(self) -> None:
        V, K, m, nx = self.vehicle, self.K, self.m, self.nx
        self._setup()
        x = ca.SX.sym("x", self.n)
        p = ca.SX.sym("p", self.n_param)
        q = self._unpack(p)
        f_scale = q["f_scale"]
        tau_max = V.tau_max
        z = [q["z0"][i] for i in range(nx)]
        res = []  # Gauss-Newton residuals
        g_vel, g_obs = [], []
        exact = []  # per row of g_vel: a zero bound's row (see violation)
        zs = [ca.vertcat(*z)]
        x_prev = [q["x_prev"][j] for j in range(m)]
        for k in range(K):
            xk = [x[k * m + j] for j in range(m)]
            tau = [xk[j] * tau_max[j] for j in range(m)]
            z, z_mid = _rk4_and_samples(V, z, tau, self.h, self.n_sub)
            zs.append(ca.vertcat(*z))
            rows_mid = self._mid_rows(z_mid)  # (4c) between the nodes (SPEC §3 rev. 2)
            g_vel += rows_mid
            exact += [False] * len(rows_mid)
            res += self._node_residuals(z, q["tgt"]) + self._input_residuals(xk, x_prev)
            if self.kind == "terminal":
                res += self._heading_residuals(z[2], q["tgt"], self.h)
            g_vel += self._node_rows(z, k == K - 1)
            exact += [b == 0.0 for _, _, b in self._node_sides(k == K - 1)]
            g_obs.append(self._obstacle_row(z, q))
            x_prev = xk
        res_K, f_rest, g_term, h_eq, g_f, g_v = self._terminal(z, q)
        res += res_K

        r = ca.vertcat(*res)
        self.r_sym = r
        f_raw = ca.sumsqr(r) + f_rest
        f = f_raw / f_scale
        g = ca.vertcat(*g_vel, *g_obs, *g_term, g_f, g_v)
        heq = ca.vertcat(*h_eq)
        self.n_r, self.n_g, self.n_h = r.numel(), g.numel(), heq.numel()
        self.n_gvel, self.n_gobs = len(g_vel), len(g_obs)
        #: rows of g that are zero bounds (the ASV's u >= 0 at the nodes), and the weight of every
        #: row in :meth:`violation`: bound_tolerance / ZERO_BOUND_TOL for those, 1 for the others
        self.exact_g = np.array(exact + [False] * (self.n_g - len(exact)), bool)
        self.violation_weight = np.where(self.exact_g, max(1.0, self.btol / ZERO_BOUND_TOL), 1.0)
        #: indices into g of (4f) and (4g) (the last two rows)
        self.i_gf, self.i_gv = self.n_g - 2, self.n_g - 1
        self.f_progress = ca.Function("progress", [x, p], [g_f, g_v])
        self.x_sym, self.p_sym = x, p
        self.f_sym, self.f_raw_sym, self.g_sym, self.h_sym = f, f_raw, g, heq
        dn = ca.densify
        self.f_fgh = ca.Function("fgh", [x, p], [f, dn(g), dn(heq)], ["x", "p"], ["f", "g", "h"])
        self.f_raw = ca.Function("f_raw", [x, p], [f_raw])
        self.f_states = ca.Function("states", [x, p], [ca.horzcat(*zs).T])
        #: the rollout (nx, K+1) per candidate, for the stage-wise derivatives
        self.f_rollout = ca.Function("rollout", [x, p], [ca.horzcat(*zs)])
        self._maps: dict = {}
        if self.jit:
            self.f_fgh = compiled(self.f_fgh, FAST_FLAGS)
            self.f_rollout = compiled(self.f_rollout, FAST_FLAGS, comments=False)
        # the derivatives (problem.derivatives): 'stages' assembles them from one stage's functions
        # (neuroplan/problems/shooting_derivatives.py, generated code independent of K); 'single' differentiates
        # the whole rollout as one expression (C growing like K^2: K = 20, 4 MB of derivatives and
        # 9.5 MB of Hessian for the UWV; K = 80, 154 MB), built on first use
        mode = str(self.cfg.get("derivatives", "stages"))
        if mode not in ("stages", "single"):
            raise ValueError(f"problem.derivatives must be stages or single, got {mode!r}")
        self.derivatives = mode
        self._single = None
        self._stagewise = None
        self._nlpsols: dict = {}  # nlpsol(): one solver per name and options

    def _single_functions(self) -> None:
        """The single-shooting derivative functions (derivs, lag_hessian), built on first use.

        The derivatives are compiled when built (problem.jit); the Hessian (metric 'newton': CNO's
        polish) on its first call (K = 20: 9.5 MB of C for the UWV, 20 MB, at -O1, for the ASV;
        interpreted it took 2.4 and 5.5 ms per call)."""
        if self._single is not None:
            return
        x, p, f, g, heq = self.x_sym, self.p_sym, self.f_sym, self.g_sym, self.h_sym
        dn = ca.densify
        inv_fs = 1.0 / self._unpack(p)["f_scale"]
        grad_f = ca.gradient(f, x)
        J_r = ca.jacobian(self.r_sym, x) * ca.sqrt(inv_fs)  # residuals of the scaled objective
        f_derivs = ca.Function(
            "derivs", [x, p],
            [f, dn(grad_f), dn(J_r), dn(g), dn(ca.jacobian(g, x)), dn(heq), dn(ca.jacobian(heq, x))],
            ["x", "p"], ["f", "grad_f", "J_r", "g", "J_g", "h", "J_h"],
        )
        # Hessian of the Lagrangian f + w.g + v.h (for the regularised-Newton metric)
        w = ca.SX.sym("w", self.n_g)
        v = ca.SX.sym("v", self.n_h)
        hess = ca.hessian(f + ca.dot(w, g) + (ca.dot(v, heq) if self.n_h else 0), x)[0]
        f_hess = ca.Function("lag_hessian", [x, p, w, v], [dn(hess)], ["x", "p", "w", "v"], ["H"])
        if self.jit:
            f_derivs = compiled(f_derivs, FAST_FLAGS)
        self._single = {"derivs": f_derivs, "hess": f_hess, "hess_compiled": not self.jit}

    def stagewise_derivatives(self):
        """The :class:`~neuroplan.problems.shooting_derivatives.StageDerivatives` of this problem (built once)."""
        if self._stagewise is None:
            from .shooting_derivatives import StageDerivatives
            self._stagewise = StageDerivatives(self)
        return self._stagewise

    def nlpsol(self, name: str, opts: dict, plugin: str = "ipopt") -> ca.Function:
        """``nlpsol`` of this problem, min f s.t. vertcat(g, h) (bounds are the caller's), x in the
        box: compiled C where the problem's own functions are (``problem.jit``; the same numbers,
        see :func:`~neuroplan.problems.codegen.compiled_nlpsol`), built once per name and options
        and kept with the problem (a process reuses its problems)."""
        key = (name, plugin, json.dumps(opts, sort_keys=True, default=str))
        if key not in self._nlpsols:
            nlp = {"x": self.x_sym, "p": self.p_sym, "f": self.f_sym, "g": ca.vertcat(self.g_sym, self.h_sym)}
            self._nlpsols[key] = (compiled_nlpsol(name, plugin, nlp, opts) if self.jit
                                  else ca.nlpsol(name, plugin, nlp, opts))
        return self._nlpsols[key]

    def _G(self, px, py, A, b, n_c, mask=None):
        """Constraint (4d): G(p) = smin_k smax_j (a_kj.p - b_kj) + ln(n_c)/beta (SPEC §2.1).

        With ``mask`` (C,) of 0/1 only the cells with mask 1 take part (the others are moved
        _PAD outside); n_c is then the number of those cells. (4f) uses this.
        """
        beta = self.beta
        C, F = self.max_cells, self.max_facets
        vals = []
        for k in range(C):
            a = [A[k * F + j, 0] * px + A[k * F + j, 1] * py - b[k * F + j] for j in range(F)]
            v = _smax(a, beta)
            vals.append(v if mask is None else v + (1 - mask[k]) * _PAD)
        return -_smax([-v for v in vals], beta) + ca.log(n_c) / beta

    def _V(self, px, py, psi, anchor, tgt, kappa, eps):
        """Smooth progress measure V_s of (4g) at the plan's end (metres).

        Problem (4): V_s = D + kappa (D - d.[cos psi, sin psi]), d = anchor - p, D = sqrt(|d|^2 + eps^2):
        the distance plus kappa times the heading part of the navigation function (the same
        smoothing as J's heading term). Unlike |bearing - psi| it vanishes at the anchor, so
        it stays well conditioned beside a waypoint. Problem (5): V_s = D + 2 kappa (1 - cos(psi - psi_d)),
        d = p_d - p (see :func:`progress_value`, the same formula in numpy).
        """
        if self.kind == "terminal":
            dx, dy = tgt[0] - px, tgt[1] - py
            D = ca.sqrt(dx * dx + dy * dy + eps ** 2)
            return D + 2 * kappa * (1 - ca.cos(psi - tgt[2]))
        dx, dy = anchor[0] - px, anchor[1] - py
        D = ca.sqrt(dx * dx + dy * dy + eps ** 2)
        return D + kappa * (D - (dx * ca.cos(psi) + dy * ca.sin(psi)))

    # ------------------------------------------------------------------ numeric, batched
    def _call(self, fun: ca.Function, args: list[np.ndarray], shapes: list[tuple]) -> list[np.ndarray]:
        """Evaluate ``fun.map(M)`` through a zero-copy buffer (CasADi is column-major).

        ``args`` are (M, k) arrays (candidates along axis 0), which is exactly the memory
        layout of the mapped (k, M) inputs; output j is returned as an array of shape
        (M, *shapes[j]) in CasADi's column-major order (callers transpose matrices).
        """
        M = args[0].shape[0]
        return buffered_call(self._maps, (fun.name(), M), lambda: fun.map(M), M, args, shapes)

    def fgh(self, X: np.ndarray, pvec: np.ndarray):
        """Scaled f (M,), g (M, n_g), h (M, n_h) for candidates X (M, n)."""
        X = np.atleast_2d(X)
        Pm = np.broadcast_to(pvec, (X.shape[0], pvec.size))
        f, g, h = self._call(self.f_fgh, [X, Pm], [(), (self.n_g,), (self.n_h,)])
        return f, g, h

    def derivs(self, X: np.ndarray, pvec: np.ndarray, mode: str | None = None, dense: bool = True) -> dict:
        """f, grad f, J_r, g, J_g, h, J_h for candidates X (M, n), batched along axis 0, by
        ``problem.derivatives`` (or ``mode``: 'stages' | 'single'; the same numbers to rounding).
        The stage mode adds the stage form of the Jacobians, and with ``dense=False`` returns it
        instead of J_r, J_g, J_h (:meth:`StageDerivatives.derivs`); the single mode ignores ``dense``."""
        if (mode or self.derivatives) == "stages":
            return self.stagewise_derivatives().derivs(X, pvec, dense=dense)
        self._single_functions()
        X = np.atleast_2d(X)
        Pm = np.broadcast_to(pvec, (X.shape[0], pvec.size))
        n = self.n
        f, gf, Jr, g, Jg, h, Jh = self._call(
            self._single["derivs"], [X, Pm],
            [(), (n,), (n, self.n_r), (self.n_g,), (n, self.n_g), (self.n_h,), (n, self.n_h)])
        return {"f": f, "grad_f": gf, "J_r": Jr.transpose(0, 2, 1), "g": g, "J_g": Jg.transpose(0, 2, 1),
                "h": h, "J_h": Jh.transpose(0, 2, 1)}

    def hessian(self, X: np.ndarray, pvec: np.ndarray, W: np.ndarray, Vh: np.ndarray,
                mode: str | None = None) -> np.ndarray:
        """Hessian of f + w.g + v.h, (M, n, n), for candidates X (M, n) and weights W, Vh."""
        X = np.atleast_2d(X)
        if (mode or self.derivatives) == "stages":
            return self.stagewise_derivatives().hessian(X, pvec, W, Vh)
        self._single_functions()
        sf = self._single
        Pm = np.broadcast_to(pvec, (X.shape[0], pvec.size))
        if not sf["hess_compiled"]:
            sf["hess"], sf["hess_compiled"] = compiled(sf["hess"], FAST_FLAGS), True
        (H,) = self._call(sf["hess"], [X, Pm, W, Vh], [(self.n, self.n)])
        return H.transpose(0, 2, 1)

    def rollout(self, X: np.ndarray, pvec: np.ndarray) -> np.ndarray:
        """States (M, K+1, nx) of candidates X (M, n) (the RK4 rollout of the problem's expressions)."""
        X = np.atleast_2d(X)
        Pm = np.broadcast_to(pvec, (X.shape[0], pvec.size))
        (Z,) = self._call(self.f_rollout, [X, Pm], [(self.K + 1, self.nx)])
        return Z

    def objective(self, x: np.ndarray, pvec: np.ndarray) -> float:
        """Unscaled objective J of one candidate."""
        return float(self.f_raw(x, pvec))

    def states(self, x: np.ndarray, pvec: np.ndarray) -> np.ndarray:
        """Planned states (K+1, nx) of one candidate (CasADi RK4, same as Vehicle.rollout)."""
        return np.asarray(self.f_states(x, pvec).full())

    def taus(self, x: np.ndarray) -> np.ndarray:
        """Normalised decision vector(s) -> inputs (..., K, m) in SI units."""
        x = np.asarray(x)
        return x.reshape(x.shape[:-1] + (self.K, self.m)) * self.vehicle.tau_max

    def to_x(self, taus: np.ndarray) -> np.ndarray:
        """Inputs (..., K, m) -> normalised decision vector(s) (..., m*K)."""
        taus = np.asarray(taus, float) / self.vehicle.tau_max
        return taus.reshape(taus.shape[:-2] + (self.n,))

    def violation(self, g: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Max scaled violation per candidate: max(max w g+, max |h|), the weight w 1 on every row
        but a zero bound's (``exact_g``: the ASV's u >= 0 at the nodes), where it is
        bound_tolerance / ZERO_BOUND_TOL = 1e3. Every non-zero bound has the feasibility
        tolerance inside its row, so a point with violation <= ``cno.feas_tol`` keeps the exact
        bound; a zero bound's row has none (rest must stay feasible), and the weight makes the
        same test hold it to ZERO_BOUND_TOL, the Procedure's node check (before, CNO's best point
        of a step of d-asv start 1 crossed u >= 0 by 9.6e-7 of its scale, feasible to the
        tolerance, and the node check rejected it)."""
        if self.exact_g.any():
            g = g * self.violation_weight
        v = np.maximum(g, 0).max(axis=-1) if g.shape[-1] else np.zeros(g.shape[:-1])
        if h.shape[-1]:
            v = np.maximum(v, np.abs(h).max(axis=-1))
        return v


#: a zero bound (the ASV's u >= 0) holds to this fraction of its velocity's scale in the
#: feasibility test of :meth:`HorizonProblem.violation`: the rounding allowance of the
#: Procedure's node check and of the verifier (planners.procedure.NODE_BOUND_TOL; a test checks
#: they agree). Its rows have no tolerance inside them (rest must stay feasible), so a point
#: feasible to ``cno.feas_tol`` on them could otherwise cross the bound by up to 1e-6 of its
#: scale, which the node check rejects
ZERO_BOUND_TOL = 1e-9


def _smax(a: list, beta: float):
    """Smooth max (1/beta) ln sum exp(beta a_j), shifted by the max for stability (exact)."""
    v = ca.vertcat(*a)
    mx = ca.mmax(v)
    return mx + ca.log(ca.sum1(ca.exp(beta * (v - mx)))) / beta
