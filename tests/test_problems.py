"""Horizon problems (4)/(5): exact derivatives against finite differences, packing, G."""

from __future__ import annotations

import numpy as np
import pytest

from neuroplan.config import load_defaults, load_vehicle
from neuroplan.planners.procedure import cells_data
from neuroplan.problems import HorizonProblem, ProblemData
from neuroplan.vehicles import make_vehicle
from neuroplan.world.geometry import Cell, G_numpy

D = load_defaults()


def _cells():
    c1 = Cell.from_vertices([[0.3, 0.3], [3.0, 0.3], [3.0, 1.5], [0.3, 1.5]])
    c2 = Cell.from_vertices([[2.0, 0.3], [3.0, 0.3], [3.0, 4.0], [2.0, 4.0]])
    return [c1, c2]


def _pack(P, V, cells, target=(2.5, 2.0, 0.5), fs=1.0):
    A, b, nc = cells_data(cells)
    return P.pack(ProblemData(V.rest_state(1.0, 1.0, 0.3), np.array(target), A, b, nc, fs))


@pytest.fixture(scope="module", params=[("uwv", "navigate"), ("uwv", "terminal"), ("asv", "navigate"), ("asv", "terminal")])
def problem(request):
    vname, kind = request.param
    cfg = dict(D["problem"], jit=False)
    V = make_vehicle(load_vehicle(vname))
    return V, HorizonProblem(V, cfg, D["geometry"]["beta"], kind)


def test_derivatives_match_finite_differences(problem):
    V, P = problem
    pv = _pack(P, V, _cells(), fs=3.0)
    rng = np.random.default_rng(1)
    X = rng.uniform(-0.8, 0.8, (3, P.n))
    d = P.derivs(X, pv)
    eps = 1e-6
    for i in range(3):
        x = X[i]
        E = np.eye(P.n) * eps
        fp, gp, hp = P.fgh(x + E, pv)
        fm, gm, hm = P.fgh(x - E, pv)
        np.testing.assert_allclose(d["grad_f"][i], (fp - fm) / (2 * eps), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(d["J_g"][i], ((gp - gm) / (2 * eps)).T, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(d["J_h"][i], ((hp - hm) / (2 * eps)).T, rtol=1e-5, atol=1e-6)
    # batch results equal single evaluations
    for i in range(3):
        di = P.derivs(X[i:i + 1], pv)
        for k in d:
            np.testing.assert_allclose(d[k][i], di[k][0], rtol=0, atol=1e-12)


def test_states_match_vehicle_rollout(problem):
    V, P = problem
    pv = _pack(P, V, _cells())
    x = np.random.default_rng(2).uniform(-1, 1, P.n)
    np.testing.assert_allclose(P.states(x, pv), V.rollout(V.rest_state(1.0, 1.0, 0.3), P.taus(x)), atol=1e-12)
    np.testing.assert_allclose(P.to_x(P.taus(x)), x)


def test_objective_scale_does_not_move_minimiser(problem):
    V, P = problem
    x = np.random.default_rng(3).uniform(-1, 1, (2, P.n))
    f1 = P.fgh(x, _pack(P, V, _cells(), fs=1.0))[0]
    f7 = P.fgh(x, _pack(P, V, _cells(), fs=7.0))[0]
    np.testing.assert_allclose(f1, 7.0 * f7, rtol=1e-12)
    assert P.objective(x[0], _pack(P, V, _cells(), fs=7.0)) == pytest.approx(f1[0], rel=1e-12)


def test_obstacle_constraint_matches_geometry_and_padding():
    V = make_vehicle(load_vehicle("uwv"))
    P = HorizonProblem(V, dict(D["problem"], jit=False), D["geometry"]["beta"], "navigate")
    cells = _cells()
    x = np.random.default_rng(4).uniform(-1, 1, (5, P.n))
    pv2 = _pack(P, V, cells)
    g = P.fgh(x, pv2)[1]
    obs = g[:, P.n_gvel:P.n_gvel + P.n_gobs] * D["problem"]["obstacle_scale"]
    for i in range(5):
        pos = P.states(x[i], pv2)[1:, :2]
        np.testing.assert_allclose(obs[i], G_numpy(pos, cells, D["geometry"]["beta"]), atol=1e-9)
        # conservative: G <= 0 implies the point lies in some cell
        inside = np.array([any(c.contains(p) for c in cells) for p in pos])
        assert np.all(inside[obs[i] <= 0])


def test_rest_plan_is_feasible_and_ends_at_rest():
    for vname in ("uwv", "asv"):
        V = make_vehicle(load_vehicle(vname))
        P = HorizonProblem(V, dict(D["problem"], jit=False), D["geometry"]["beta"], "navigate")
        f, g, h = P.fgh(np.zeros((1, P.n)), _pack(P, V, _cells()))
        assert P.violation(g, h)[0] == 0.0


def test_compiled_functions_agree(tmp_path, monkeypatch):
    """The gcc-compiled problem functions (problem.jit) agree with the interpreted ones."""
    import shutil

    import casadi as ca

    from neuroplan.problems import compiled
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("NEUROPLAN_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    fn = ca.Function("toy", [x], [ca.densify(ca.jacobian(ca.vertcat(ca.sin(x[0]) * x[1], x[2] ** 3), x))])
    fc = compiled(fn)
    assert list(tmp_path.glob("toy-*.so")), "nothing compiled"
    v = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(np.asarray(fc(v)), np.asarray(fn(v)), rtol=1e-14)
    assert compiled(fn).name() == "toy"  # second call loads the cached library


def test_fast_flags_give_bitwise_the_interpreted_numbers(tmp_path, monkeypatch):
    """The hot functions' flags (-O3 -march=native) must not change a single bit: no fused
    multiply-adds (-ffp-contract=off), so results do not depend on the machine's CPU."""
    import shutil

    import casadi as ca

    from neuroplan.problems.codegen import FAST_FLAGS, compiled
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("NEUROPLAN_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    e = x[0] * x[1] + x[1] * x[2] - x[2] * x[0] + 0.1 * x[0]
    fn = ca.Function("dots", [x], [ca.vertcat(e, ca.gradient(e * e, x))])
    V = np.random.default_rng(0).uniform(-1.0, 1.0, (3, 2000))
    ref = np.asarray(fn.map(2000)(V))
    got = np.asarray(compiled(fn, FAST_FLAGS).map(2000)(V))
    assert np.array_equal(got, ref)


def test_compiled_nlpsol_gives_the_interpreted_solve(tmp_path, monkeypatch):
    """IPOPT on compiled C of its functions (compiled_nlpsol, used where problem.jit is on)
    takes the same iterates as IPOPT on CasADi's interpreter: the same solution bit for bit,
    the same iteration count, and its functions come from the library."""
    import shutil

    import casadi as ca

    from neuroplan.problems import compiled_nlpsol
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("NEUROPLAN_CACHE", str(tmp_path))
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    nlp = {"x": x, "p": p, "f": (x[0] - p[0]) ** 2 + ca.sin(x[1]) * x[2] + x[2] ** 4,
           "g": ca.vertcat(x[0] * x[1] - p[1], ca.sumsqr(x) - 2.0)}
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10}
    ref = ca.nlpsol("toy", "ipopt", nlp, opts)
    from neuroplan.problems import codegen
    n0 = len(codegen.GENERATED)
    fast = compiled_nlpsol("toy", "ipopt", nlp, opts)
    assert list(tmp_path.glob("nlpsol-ipopt-*.so")), "nothing compiled"
    made = {f: b for owner, f, b in codegen.GENERATED[n0:] if owner == "toy"}  # what the bench's codegen.csv reads
    assert {"nlp", "nlp_hess_l", "nlp_jac_g"} <= set(made) and min(made.values()) > 0
    assert fast.get_function("nlp_hess_l").class_name() == "External"
    args = dict(x0=[0.5, 0.5, 0.5], p=[0.7, 0.2], lbx=-1, ubx=1, lbg=[-ca.inf, -ca.inf], ubg=[0, 0])
    a, b = ref(**args), fast(**args)
    assert np.array_equal(np.asarray(a["x"]), np.asarray(b["x"]))
    assert np.array_equal(np.asarray(a["lam_g"]), np.asarray(b["lam_g"]))
    assert ref.stats()["iter_count"] == fast.stats()["iter_count"]
    assert compiled_nlpsol("toy", "ipopt", nlp, opts).get_function("nlp_f").class_name() == "External"  # cached


def _short(vname: str, K: int = 3, **params):
    spec = load_vehicle(vname)
    d = spec.to_dict()
    d["params"].update(params)
    d["horizon"]["T"] = K * float(d["horizon"]["h"])
    d["horizon"]["Tc"] = float(d["horizon"]["h"])
    from neuroplan.config import vehicle_from_dict
    return make_vehicle(vehicle_from_dict(d, "test"))


@pytest.mark.parametrize("samples,sharpness", [(2, None), (3, None), (4, None), (3, 0.0), (4, 0.0)])
def test_rows_between_the_nodes_are_the_dense_checks_samples(samples, sharpness):
    """(4c) between the nodes: none for the UWV (wheel-speed rates set by the torques alone, so
    affine in time within a sub-step: the dense samples stay between the nodes' values), and for
    the ASV exactly the states the Procedure's dense check integrates (RK4 steps of h / samples
    from each node), with problem.bound_margin inside the actuated ones' bounds there (the nodes
    keep SPEC's bounds, the feasibility tolerance inside): one row per sample with
    problem.between_sharpness = 0, else per sub-step one row per velocity and side, the smooth
    max of the samples' rows (at least their max, by at most ln(n)/beta more)."""
    from neuroplan.planners.procedure import SafetyChecker
    rng = np.random.default_rng(3)
    for vname in ("uwv", "asv"):
        V = _short(vname)
        cfg = dict(D["problem"], jit=False, between_samples=samples)
        if sharpness is not None:
            cfg["between_sharpness"] = sharpness
        beta = float(cfg["between_sharpness"])
        joined = beta > 0 and samples > 2  # one smooth-max row per velocity and side per sub-step
        P = HorizonProblem(V, cfg, D["geometry"]["beta"], "navigate")
        P0 = HorizonProblem(V, dict(cfg, between_bounds="none"), D["geometry"]["beta"], "navigate")
        pv = _pack(P, V, _cells())
        X = rng.uniform(-1, 1, (2, P.n))
        ch = SafetyChecker.__new__(SafetyChecker)
        ch.V, ch.samples = V, samples
        s = V.nu_scale
        if vname == "uwv":
            assert P.mid_j == [] and P.n_g == P0.n_g
            assert P.margin_j == [D["problem"]["bound_tolerance"]] * V.nv
            for x in X:
                zs = V.rollout(V.rest_state(1.0, 1.0, 0.3), P.taus(x))
                d = ch.dense_positions(zs[0], P.taus(x), zs)[:-1, 3:].reshape(P.K, samples, V.nv)
                lo = np.minimum(zs[:-1, None, 3:], zs[1:, None, 3:]) - 1e-12
                hi = np.maximum(zs[:-1, None, 3:], zs[1:, None, 3:]) + 1e-12
                assert np.all((d >= lo) & (d <= hi))  # affine between the nodes
            continue
        assert P.mid_j == [0, 1, 2]
        # the nodes keep SPEC's bounds, with the feasibility tolerance inside (no margin there)
        assert P.margin_j == [D["problem"]["bound_tolerance"]] * V.nv
        assert P.mid_margin_j == [D["problem"]["bound_margin"], 0.0, D["problem"]["bound_margin"]]
        # per sample: u (upper only: u >= 0 is a zero bound), v (both), r (both)
        per = 5
        rows_k = per if joined else (samples - 1) * per
        assert P.n_g - P0.n_g == P.K * rows_k
        _, g, _ = P.fgh(X, pv)
        bm = D["problem"]["bound_margin"]
        for x, gi in zip(X, g, strict=True):
            taus = P.taus(x)
            zs = V.rollout(pv[:V.nx], taus)
            d = ch.dense_positions(pv[:V.nx], taus, zs)[:-1, 3:].reshape(P.K, samples, V.nv)[:, 1:]
            want, largest = [], []
            for k in range(P.K):
                at = np.array([[(u - V.nu_max[0]) / s[0] + bm, (v - V.nu_max[1]) / s[1], (V.nu_min[1] - v) / s[1],
                                (r - V.nu_max[2]) / s[2] + bm, (V.nu_min[2] - r) / s[2] + bm]
                               for u, v, r in d[k]])  # (samples - 1, per)
                if joined:
                    mx = at.max(axis=0)
                    want += list(mx + np.log(np.exp(beta * (at - mx)).sum(axis=0)) / beta)
                    largest += list(mx)
                else:
                    want += list(at.ravel())
            # the rows of sub-step k precede node k+1's (2 per velocity) in g (HorizonProblem._build's order)
            got = np.concatenate([gi[k * (rows_k + 2 * V.nv):k * (rows_k + 2 * V.nv) + rows_k] for k in range(P.K)])
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
            if joined:  # the problem's joined rows keep every sample inside, by at most ln(n)/beta more
                assert np.all(got >= np.array(largest) - 1e-12)
                assert np.all(got <= np.array(largest) + np.log(samples - 1) / beta + 1e-12)


def test_a_uwv_with_its_centre_of_mass_off_the_axle_gets_rows_between_the_nodes():
    """With params.d != 0 the UWV's wheel-speed rates depend on the state (the c psi' w coupling),
    so they are no longer affine within a sub-step: the rows between the nodes, with the margin of
    the ASV's actuated velocities there, apply to them too."""
    cfg = dict(D["problem"], jit=False)
    P0 = HorizonProblem(_short("uwv"), cfg, D["geometry"]["beta"], "navigate")
    V = _short("uwv", d=0.03)
    P = HorizonProblem(V, cfg, D["geometry"]["beta"], "navigate")
    assert P0.mid_j == [] and P.mid_j == [0, 1]
    assert P.margin_j == [D["problem"]["bound_tolerance"]] * 2
    assert P.mid_margin_j == [D["problem"]["bound_margin"]] * 2
    # one smooth-max row per wheel speed and side per sub-step (problem.between_sharpness > 0)
    assert P.n_g - P0.n_g == P.K * 4


@pytest.mark.parametrize("kind", ["navigate", "terminal"])
def test_zero_bounds_are_held_to_the_node_checks_allowance(kind):
    """The rows of a zero bound (the ASV's u >= 0 at the nodes k = 1..K; the UWV has none) have
    no tolerance inside them, so :meth:`HorizonProblem.violation` weighs them by
    bound_tolerance / ZERO_BOUND_TOL: a point within the feasibility tolerance then crosses such
    a bound by at most ZERO_BOUND_TOL of its scale, the Procedure's node check's allowance.
    The marked rows are exactly -u_k / s_u; every other row keeps weight 1."""
    from neuroplan.planners.procedure import NODE_BOUND_TOL
    from neuroplan.problems.horizon import ZERO_BOUND_TOL
    assert ZERO_BOUND_TOL == NODE_BOUND_TOL
    rng = np.random.default_rng(5)
    for vname in ("uwv", "asv"):
        V = _short(vname, K=4)
        cfg = dict(D["problem"], jit=False)
        P = HorizonProblem(V, cfg, D["geometry"]["beta"], kind)
        if vname == "uwv":
            assert not P.exact_g.any() and np.all(P.violation_weight == 1.0)
            continue
        assert P.exact_g.sum() == P.K
        pv = _pack(P, V, _cells())
        X = rng.uniform(-1, 1, (3, P.n))
        _, g, h = P.fgh(X, pv)
        for i, x in enumerate(X):
            u = P.states(x, pv)[1:, 3]
            np.testing.assert_allclose(g[i, P.exact_g], -u / V.nu_scale[0], rtol=0, atol=1e-15)
        w = float(cfg["bound_tolerance"]) / ZERO_BOUND_TOL
        assert np.all(P.violation_weight[P.exact_g] == w) and np.all(P.violation_weight[~P.exact_g] == 1.0)
        tol = float(D["cno"]["feas_tol"])
        g0 = np.full((1, P.n_g), -1.0)
        h0 = np.zeros((1, P.n_h))
        for cross, feasible in ((0.5 * tol, False), (0.5 * ZERO_BOUND_TOL, True)):
            gg = g0.copy()
            gg[0, np.flatnonzero(P.exact_g)[1]] = cross  # u_2 = -cross * s_u
            assert (P.violation(gg, h0)[0] <= tol) == feasible
        gg = g0.copy()
        gg[0, np.flatnonzero(~P.exact_g)[0]] = 0.5 * tol  # a tolerance-inside row: weight 1
        assert P.violation(gg, h0)[0] == pytest.approx(0.5 * tol)


@pytest.mark.parametrize("kind", ["navigate", "terminal"])
def test_end_rows_feasible_to_the_tolerance_pass_the_rest_test(kind):
    """(4e) at node K, as the problem writes it (equalities, the surge's one-sided band, the
    sway's |v_K| <= 0.005 of SPEC): every end state whose rows hold to cno.feas_tol passes the
    Procedure's rest test (SPEC §3 rev. 2: a point feasible to the tolerance is accepted), and
    the state just beyond each bound does not hold them. Measured before the tolerance was
    taken inside the sway's rows: world w069, ASV, a plan feasible to 6.3e-7 ended at
    |v_K| = 0.0050001 m/s and was rejected "not at rest"."""
    import casadi as ca

    from neuroplan.config import load_terrain
    from neuroplan.planners.procedure import SafetyChecker, rest_tolerance
    tol = float(D["cno"]["feas_tol"])
    resolved = {"cno": D["cno"], "problem": D["problem"]}
    for vname in ("uwv", "asv"):
        V = _short(vname, K=4)
        P = HorizonProblem(V, dict(D["problem"], jit=False), D["geometry"]["beta"], kind)
        z = ca.SX.sym("z", V.nx)
        q = P._unpack(ca.SX.sym("p", P.n_param))
        _, _, g_term, h_eq, _, _ = P._terminal([z[i] for i in range(V.nx)], q)
        # with the node row of a zero bound (the ASV's u_K >= 0), held to ZERO_BOUND_TOL
        zero_j = [j for j in range(V.nv) if V.nu_min[j] == 0.0]
        rows = ca.Function("rows", [z], [ca.vertcat(*g_term, *[-z[3 + j] / V.nu_scale[j] for j in zero_j]),
                                         ca.vertcat(*h_eq)])
        checker = SafetyChecker(V, load_terrain("quick"), 2, rest_tol=rest_tolerance(resolved), bound_tol=tol)
        s = V.nu_scale
        # candidate end velocities: each velocity at, just inside and just beyond every value
        # where a row or the rest test switches (0, rest_band, feas_tol, the sway's 0.005)
        edges = sorted({0.0, float(D["problem"]["rest_band"]), tol, 2 * tol, 2.5 * tol}
                       | {t / s[j] for j, t in V.terminal_tol})
        vals = sorted({e * f for e in edges for f in (1 - 1e-6, 1.0, 1 + 1e-6)} | {-e for e in edges} | {e + tol for e in edges})
        n_feasible = 0
        rng = np.random.default_rng(0)
        for _ in range(400):
            nu = rng.choice(vals, V.nv) * s
            g, h = (np.asarray(a, float).ravel() for a in rows(np.concatenate([np.zeros(3), nu])))
            zero = np.arange(g.size) >= len(g_term)
            ok = np.all(g[~zero] <= tol) and np.all(g[zero] <= 1e-9) and np.all(np.abs(h) <= tol)
            if ok:
                n_feasible += 1
                assert checker.rest_reason(nu) == "", (vname, kind, nu / s)
        assert n_feasible >= 5
