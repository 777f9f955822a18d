"""Vehicle models (SPEC §1), inverse dynamics and the auxiliary control τ̃ (SPEC §4.3)."""

from __future__ import annotations

import dataclasses
import math

import casadi
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neuroplan.config import load_vehicle
from neuroplan.vehicles import make_vehicle

UWV = make_vehicle(load_vehicle("uwv"))
ASV = make_vehicle(load_vehicle("asv"))
VEHICLES = {"uwv": UWV, "asv": ASV}
#: durations long enough to turn by π and drive 4 m (UWV turn ≈ 1.2 s, ASV ≈ 8 s)
LONG_S = {"uwv": 14.0, "asv": 30.0}
#: a bound on the time any turn takes (s)
TURN_S = {"uwv": 1.5, "asv": 9.0}

SETTINGS = settings(deadline=None, max_examples=12, derandomize=True)


def random_state(veh, rng):
    nu = rng.uniform(veh.nu_min, veh.nu_max)
    return np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi, 1), nu])


def random_input(veh, rng):
    return rng.uniform(-veh.tau_max, veh.tau_max)


def segment_metrics(states, pa, pt):
    """(largest projection on the segment, segment length, largest distance to the segment)."""
    d = pt - pa
    L = float(np.linalg.norm(d))
    e = d / L
    rel = states[:, :2] - pa
    proj = rel @ e
    foot = np.clip(proj, 0.0, L)[:, None] * e
    dist = np.linalg.norm(rel - foot, axis=1)
    return float(proj.max()), L, float(dist.max())


def check_feasible(veh, taus, states, *, tol=1e-12):
    assert np.all(np.abs(taus) <= veh.tau_max * (1 + 1e-12))
    nu = states[:, 3:]
    assert np.all(nu <= veh.nu_max + tol)
    assert np.all(nu >= veh.nu_min - tol)


def check_rest(veh, z, *, eq_tol=1e-10):
    nu = z[3:]
    for j in veh.rest_equal:
        assert abs(nu[j]) <= eq_tol, (veh.vel_names[j], nu[j])
    for j, tol in veh.terminal_tol:
        assert abs(nu[j]) <= tol, (veh.vel_names[j], nu[j])


# ----------------------------------------------------------------------------- models
def test_uwv_derived_constants():
    assert UWV.m11 == pytest.approx(4.625e-3, rel=1e-12)
    assert UWV.m12 == pytest.approx(1.375e-3, rel=1e-12)
    assert UWV.c == 0.0
    assert UWV.K == 20 and UWV.n_exec == 5
    assert ASV.K == 20 and ASV.n_exec == 5
    assert UWV.rest_equal == (0, 1) and ASV.rest_equal == (0, 2)
    assert ASV.terminal_tol == ((1, 0.005),)


@pytest.mark.parametrize("name", ["uwv", "asv"])
def test_numpy_f_equals_casadi(name):
    veh = VEHICLES[name]
    z, tau = casadi.SX.sym("z", veh.nx), casadi.SX.sym("tau", veh.m)
    F = casadi.Function("f", [z, tau], [casadi.vertcat(*veh.rhs([z[i] for i in range(veh.nx)],
                                                                 [tau[i] for i in range(veh.m)], casadi))])
    rng = np.random.default_rng(1)
    Z = np.array([random_state(veh, rng) for _ in range(20)])
    U = np.array([random_input(veh, rng) for _ in range(20)])
    got = veh.f(Z, U)
    for k in range(20):
        np.testing.assert_allclose(got[k], np.asarray(F(Z[k], U[k])).ravel(), rtol=1e-12, atol=1e-12)
        # the scalar (math) path used by the auxiliary control is the same RK4
        np.testing.assert_allclose(veh.rk4_step_py(list(Z[k]), list(U[k])), veh.rk4_step(Z[k], U[k]),
                                   rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name", ["uwv", "asv"])
def test_rk4_jacobian_matches_finite_differences(name):
    veh = VEHICLES[name]
    z, tau = casadi.SX.sym("z", veh.nx), casadi.SX.sym("tau", veh.m)
    step = casadi.vertcat(*veh.rk4_step_sym(z, tau, veh.h, casadi))
    J = casadi.Function("J", [z, tau], [casadi.jacobian(step, z), casadi.jacobian(step, tau)])
    rng = np.random.default_rng(2)
    for _ in range(5):
        z0, u0 = random_state(veh, rng), random_input(veh, rng)
        Jz, Ju = (np.asarray(a) for a in J(z0, u0))
        fd_z = np.empty((veh.nx, veh.nx))
        for i in range(veh.nx):
            e = np.zeros(veh.nx)
            e[i] = 1e-6
            fd_z[:, i] = (veh.rk4_step(z0 + e, u0) - veh.rk4_step(z0 - e, u0)) / 2e-6
        fd_u = np.empty((veh.nx, veh.m))
        for j in range(veh.m):
            e = np.zeros(veh.m)
            e[j] = 1e-6 * veh.tau_max[j]
            fd_u[:, j] = (veh.rk4_step(z0, u0 + e) - veh.rk4_step(z0, u0 - e)) / (2 * e[j])
        np.testing.assert_allclose(Jz, fd_z, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(Ju, fd_u, rtol=1e-6, atol=1e-7 * np.abs(fd_u).max())


def test_asv_turns_in_place_and_moves_straight():
    z0 = ASV.rest_state(1.0, 2.0, 0.7)
    yaw = ASV.rollout(z0, np.tile([0.0, 0.8], (15, 1)))
    assert np.all(yaw[:, 3] == 0.0) and np.all(yaw[:, 4] == 0.0)   # u, v stay exactly 0
    np.testing.assert_array_equal(yaw[:, :2], np.tile(z0[:2], (16, 1)))
    assert yaw[-1, 5] > 0.1 and yaw[-1, 2] > 0.7 + 0.5
    surge = ASV.rollout(z0, np.tile([6.0, 0.0], (15, 1)))
    assert np.all(surge[:, 5] == 0.0) and np.all(surge[:, 4] == 0.0)  # r, v stay 0
    assert np.all(surge[:, 2] == 0.7)
    d = surge[-1, :2] - z0[:2]
    assert np.linalg.norm(d) > 0.5
    assert abs(d[0] * math.sin(0.7) - d[1] * math.cos(0.7)) < 1e-12   # along the heading


def test_uwv_turns_in_place_and_moves_straight():
    z0 = UWV.rest_state(0.0, 0.0, -0.4)
    turn = UWV.rollout(z0, np.tile([0.05, -0.05], (8, 1)))
    np.testing.assert_allclose(turn[:, :2], 0.0, atol=1e-15)
    assert turn[-1, 2] > -0.4 + 0.5
    fwd = UWV.rollout(z0, np.tile([0.05, 0.05], (8, 1)))
    assert np.all(fwd[:, 2] == -0.4)


@pytest.mark.parametrize("name", ["uwv", "asv"])
def test_inverse_dynamics_round_trip(name):
    veh = VEHICLES[name]
    rng = np.random.default_rng(3)
    Z = np.array([random_state(veh, rng) for _ in range(50)]).reshape(5, 10, veh.nx)
    nu_dot = rng.normal(size=(5, 10, veh.nv))
    tau = veh.inverse_dynamics(Z[..., 3:], nu_dot)
    assert tau.shape == (5, 10, veh.m)
    acc = veh.f(Z, tau)[..., 3:]
    if name == "uwv":
        np.testing.assert_allclose(acc, nu_dot, rtol=1e-10, atol=1e-10)
    else:
        np.testing.assert_allclose(acc[..., [0, 2]], nu_dot[..., [0, 2]], rtol=1e-10, atol=1e-10)
        u, v, r = Z[..., 3], Z[..., 4], Z[..., 5]
        d22 = veh.d22[0] + veh.d22[1] * veh.sabs(v)
        np.testing.assert_allclose(acc[..., 1], (-veh.m11 * u * r - d22 * v) / veh.m22, rtol=1e-12)


def test_uwv_inverse_dynamics_with_coupling():
    spec = load_vehicle("uwv")
    veh = make_vehicle(dataclasses.replace(spec, params={**spec.params, "d": 0.03}))
    assert veh.c > 0
    rng = np.random.default_rng(4)
    Z = np.array([random_state(veh, rng) for _ in range(20)])
    nu_dot = rng.normal(size=(20, 2))
    np.testing.assert_allclose(veh.f(Z, veh.inverse_dynamics(Z[:, 3:], nu_dot))[:, 3:], nu_dot,
                               rtol=1e-10, atol=1e-10)


# ----------------------------------------------------------------------------- auxiliary control
def _aux_case(veh, psi, offset, duration, z_extra=None):
    pa = np.array([1.0, -2.0])
    pt = pa + np.asarray(offset)
    z = veh.rest_state(pa[0], pa[1], psi)
    if z_extra is not None:
        z[3:] = z_extra
    taus, states = veh.auxiliary_control(z, pt, duration)
    n = int(round(duration / veh.h))
    assert taus.shape == (n, veh.m) and states.shape == (n + 1, veh.nx)
    np.testing.assert_array_equal(states, veh.rollout(z, taus))
    return pa, pt, taus, states


headings = st.floats(-math.pi, math.pi)
offsets = st.tuples(st.floats(-4, 4), st.floats(-4, 4)).filter(lambda p: 0.3 <= math.hypot(*p) <= 4.0)


@SETTINGS
@given(name=st.sampled_from(["uwv", "asv"]), psi=headings, offset=offsets)
def test_aux_long_covers_whole_segment(name, psi, offset):
    veh = VEHICLES[name]
    pa, pt, taus, states = _aux_case(veh, psi, offset, LONG_S[name])
    check_feasible(veh, taus, states)
    assert np.abs(taus).max() <= 0.9 * veh.tau_max.max() * (1 + 1e-9)
    check_rest(veh, states[-1])
    proj, L, lat = segment_metrics(states, pa, pt)
    assert lat <= 1e-9
    assert proj <= L
    assert np.linalg.norm(states[-1, :2] - pt) <= 1e-6
    bearing = math.atan2(*(pt - pa)[::-1])
    assert abs(math.remainder(states[-1, 2] - bearing, 2 * math.pi)) <= 1e-9


@SETTINGS
@given(name=st.sampled_from(["uwv", "asv"]), psi=headings, offset=offsets)
def test_aux_short_covers_positive_part(name, psi, offset):
    veh = VEHICLES[name]
    duration = TURN_S[name] + veh.Tc            # turn, then one Tc of straight motion
    pa, pt, taus, states = _aux_case(veh, psi, offset, duration)
    check_feasible(veh, taus, states)
    check_rest(veh, states[-1])
    proj, L, lat = segment_metrics(states, pa, pt)
    assert lat <= 1e-9
    p_end = (states[-1, :2] - pa) @ (pt - pa) / L
    assert 0.0 < p_end < L and proj <= L


@SETTINGS
@given(name=st.sampled_from(["uwv", "asv"]), psi=headings, offset=offsets)
def test_aux_one_tc(name, psi, offset):
    """One Tc from any heading: at rest at the end, on the segment, heading error reduced."""
    veh = VEHICLES[name]
    pa, pt, taus, states = _aux_case(veh, psi, offset, veh.Tc)
    check_feasible(veh, taus, states)
    check_rest(veh, states[-1])
    proj, L, lat = segment_metrics(states, pa, pt)
    assert lat <= 1e-9 and proj <= L
    bearing = math.atan2(*(pt - pa)[::-1])
    err0 = abs(math.remainder(psi - bearing, 2 * math.pi))
    err1 = abs(math.remainder(states[-1, 2] - bearing, 2 * math.pi))
    assert err1 < err0 or err0 < 1e-12
    if err0 < 1e-12:
        assert proj > 0.0


@pytest.mark.parametrize("name", ["uwv", "asv"])
def test_aux_facing_target_and_facing_away(name):
    veh = VEHICLES[name]
    _, _, taus, states = _aux_case(veh, 0.0, (3.0, 0.0), veh.Tc)
    assert 0.01 < states[-1, 0] - 1.0 < 3.0
    np.testing.assert_allclose(states[:, 1:3], np.tile([-2.0, 0.0], (len(states), 1)), atol=1e-11)
    assert np.abs(taus).max(axis=0).max() == pytest.approx(0.9 * veh.tau_max.max(), rel=1e-9)
    _, _, taus, states = _aux_case(veh, math.pi, (3.0, 0.0), veh.Tc)
    np.testing.assert_allclose(states[:, :2], np.tile([1.0, -2.0], (len(states), 1)), atol=1e-11)
    assert abs(math.remainder(states[-1, 2], 2 * math.pi)) < math.pi - 0.1   # turned partway
    check_rest(veh, states[-1])


@SETTINGS
@given(psi=headings, offset=offsets, v0=st.sampled_from([0.004, -0.004, 0.005]),
       long=st.booleans())
def test_aux_asv_residual_sway(psi, offset, v0, long):
    duration = LONG_S["asv"] if long else ASV.Tc
    pa, pt, taus, states = _aux_case(ASV, psi, offset, duration, z_extra=[0.0, v0, 0.0])
    check_feasible(ASV, taus, states)
    assert np.abs(taus[:, 0]).max() <= 0.95 * ASV.tau_max[0]
    check_rest(ASV, states[-1])
    assert np.all(np.abs(states[:, 4]) <= abs(v0) + 1e-12)       # sway only decays
    proj, L, lat = segment_metrics(states, pa, pt)
    assert proj <= L
    assert lat <= ASV.spec.sway_clearance                        # drift ≈ v0 m22/d22 ≈ 0.01 m
    if long:
        assert np.linalg.norm(states[-1, :2] - pt) <= ASV.spec.sway_clearance


def test_aux_edge_cases():
    for veh in VEHICLES.values():
        z = veh.rest_state(0.0, 0.0, 0.3)
        taus, states = veh.auxiliary_control(z, np.array([5e-4, 0.0]), veh.Tc)   # already there
        assert np.all(np.abs(taus) < 1e-9) and np.allclose(states, z, atol=1e-9)
        taus, states = veh.auxiliary_control(z, np.array([3.0, 0.0]), 0.0)
        assert taus.shape == (0, veh.m) and states.shape == (1, veh.nx)
        taus, states = veh.auxiliary_control(z, np.array([3.0, 0.0]), veh.h)    # one step: stay
        assert np.allclose(states[-1], z, atol=1e-9)
        # a tiny heading error is driven straight through, staying within lateral_tol_m
        pt = np.array([3.0 * math.cos(1e-7), 3.0 * math.sin(1e-7)])
        z = veh.rest_state(0.0, 0.0, 0.0)
        taus, states = veh.auxiliary_control(z, pt, LONG_S[veh.model])
        assert np.all(states[:, 2] == 0.0)
        proj, L, lat = segment_metrics(states, np.zeros(2), pt)
        assert proj <= L and lat <= 1e-5 and np.linalg.norm(states[-1, :2] - pt) <= 1e-5
        check_rest(veh, states[-1])


def test_aux_uwv_with_coupling():
    """d != 0: the turn needs a common-mode torque, found by the tracking Newton step.

    The coupling varies inside a sub-step while the torque is constant, so the centre drifts a
    little during the turn (observed ≈ 1e-4 m for d = 0.03 m; exactly 0 for the default d = 0).
    """
    spec = load_vehicle("uwv")
    veh = make_vehicle(dataclasses.replace(spec, params={**spec.params, "d": 0.03}))
    for psi in (2.5, -1.0):
        pa, pt, taus, states = _aux_case(veh, psi, (2.0, 1.0), 14.0)
        check_feasible(veh, taus, states)
        check_rest(veh, states[-1])
        proj, L, lat = segment_metrics(states, pa, pt)
        assert proj <= L and lat <= 1e-3
        assert np.linalg.norm(states[-1, :2] - pt) <= 1e-3
