"""Discrete sampling planner (DSP, SPEC §4.4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

from neuroplan.config import (
    Experiment,
    load_terrain,
    load_vehicle,
    resolve_case,
    vehicle_from_resolved,
)
from neuroplan.planners.dsp import CommandModel, horizon_cost, kinematic_rollout, run_dsp
from neuroplan.planners.procedure import cells_data
from neuroplan.problems import HorizonProblem, ProblemData
from neuroplan.vehicles import make_vehicle
from neuroplan.world.geometry import Cell


def _resolved(tmp: Path, terrain: str, vehicle: str, start: int = 0, Tp: float | None = None) -> dict:
    terr, veh = load_terrain(terrain), load_vehicle(vehicle)
    exp = Experiment("t", (terr,), (terrain,), (veh,), ("dsp",), None, (start,), tmp, {})
    resolved = resolve_case(exp, terr, veh, "dsp", start, 0)
    if Tp is not None:
        resolved["horizon"]["Tp"] = float(Tp)
    return resolved


def _clearance(terrain, footprint: float, xy: np.ndarray) -> float:
    """Smallest distance of the footprint disc to the obstacles and box edges (m)."""
    b = terrain.box
    edge = np.minimum.reduce([xy[:, 0] - b[0], b[1] - xy[:, 0], xy[:, 1] - b[2], b[3] - xy[:, 1]])
    obst = shapely.union_all([shapely.Polygon(o) for o in terrain.obstacles])
    pts = shapely.points(xy)
    d = np.where(shapely.contains(obst, pts), -1.0, shapely.distance(obst, pts))
    return float(np.min(np.minimum(edge, d)) - footprint)


def _check_run(out, resolved, terrain=None):
    V = make_vehicle(vehicle_from_resolved(resolved))
    terrain = load_terrain(resolved["run"]["terrain"]) if terrain is None else terrain
    tr = out.trajectory
    assert list(tr.columns) == ["t", *V.state_names, *V.input_names]
    arr = tr.to_numpy(float)
    Z, tau = arr[:, 1:1 + V.nx], arr[:-1, 1 + V.nx:]
    assert np.all(arr[-1, 1 + V.nx:] == 0.0)
    assert np.allclose(np.diff(arr[:, 0]), V.h)
    assert np.allclose(Z[0], V.rest_state(*terrain.starts[resolved["run"]["start"]]))
    # the rows obey the dynamics exactly under the (unclipped) inputs
    zs = V.rollout(Z[0], tau)
    assert np.max(np.abs(zs - Z)) <= 1e-9
    # collision-free at 10 points per sub-step
    fine = V.rollout(Z[:-1], np.repeat(tau[:, None, :], 10, axis=1), V.h / 10)
    assert _clearance(terrain, V.footprint, fine[:, :, :2].reshape(-1, 2)) >= 0.0
    st = out.steps
    assert len(tr) == len(st) * V.n_exec + 1
    assert set(st["phase"]) <= {"navigation", "terminal"}
    nav = st["phase"] == "navigation"  # terminal steps sample each command held for 1..Tc sub-steps
    n2 = resolved["dsp"]["n"] ** 2
    assert (st["iterations"] == 1).all() and (st.loc[nav, "evaluations"] == n2).all()
    assert (st.loc[~nav, "evaluations"] == n2 * V.n_exec).all()
    assert np.all(np.isfinite(st.loc[st["accepted"], "objective"]))
    return V, Z, tau


def test_dsp_uwv_terrain_a_breaks_bounds(tmp_path):
    resolved = _resolved(tmp_path, "a", "uwv", 0, Tp=10.0)
    out = run_dsp(resolved, np.random.default_rng(0))
    V, Z, tau = _check_run(out, resolved)
    assert out.trajectory["t"].iloc[-1] == pytest.approx(10.0)
    assert np.max(np.abs(tau) / V.tau_max) > 1.0  # velocity jumps exceed the torque bounds
    assert np.hypot(*(Z[-1, :2] - Z[0, :2])) > 1.0  # it went somewhere
    assert out.steps["accepted"].all()
    # the ratios in metrics.json are what `neuroplan verify` recomputes from trajectory.csv
    from neuroplan.results import compute_metrics, write_run_folder
    from neuroplan.verify import verify_run
    m = compute_metrics(resolved, out.trajectory, out.steps, out.wall_time_s)
    v = verify_run(write_run_folder(tmp_path / "dsp-run", resolved, out.trajectory, out.steps, out.neurons, m))
    assert m["max_input_ratio"] > 1.0
    assert v.max_input_ratio == pytest.approx(m["max_input_ratio"], rel=1e-12)
    assert v.max_velocity_ratio == pytest.approx(m["max_velocity_ratio"], rel=1e-12)
    assert v.bounds_status == "reported" and v.dynamics_ok and v.collisions_ok


def test_dsp_asv_terrain_d_runs(tmp_path):
    resolved = _resolved(tmp_path, "d", "asv", 0, Tp=30.0)
    out = run_dsp(resolved)
    V, Z, tau = _check_run(out, resolved)
    assert np.hypot(*(Z[-1, :2] - Z[0, :2])) > 1.0
    assert np.all(Z[:, 3] >= -1e-9)  # u >= 0 in the command box (no reversing)


def test_dsp_deterministic(tmp_path):
    resolved = _resolved(tmp_path, "a", "uwv", 1, Tp=3.0)
    a = run_dsp(resolved, np.random.default_rng(0))
    b = run_dsp(resolved, np.random.default_rng(5))
    assert a.trajectory.equals(b.trajectory)


@pytest.mark.parametrize("vehicle", ["uwv", "asv"])
def test_command_window_and_profile(vehicle):
    V = make_vehicle(load_vehicle(vehicle))
    cm = CommandModel(V, 1.0)
    z = V.rest_state(0.0, 0.0, 0.0)
    cmds = cm.grid(cm.command_of(z[3:]), V.h, 9)
    assert cmds.shape == (81, 2)
    assert np.any(np.all(cmds == 0.0, axis=1))  # at rest the stop command is sampled
    assert np.all(cmds >= cm.lo - 1e-15) and np.all(cmds <= cm.hi + 1e-15)
    assert np.allclose(np.abs(cmds).max(axis=0), np.minimum(cm.acc * V.h, cm.hi))
    if vehicle == "uwv":  # box of SPEC §4.4: v_max = r w_max, omega_max = r w_max / b
        assert np.allclose(cm.hi, [0.5, 0.5 / 0.15])
    else:
        assert np.allclose(cm.lo, [0.0, -0.5]) and np.allclose(cm.hi, [0.5, 0.5])
    # the inverse-dynamics inputs realise the profile on the true dynamics
    S = 10
    z1 = z.copy()
    z1[3:] = 0.5 * V.nu_max * np.array([1.0, 0.2, 0.5][:V.nv])
    if vehicle == "asv":
        z1[4] = 0.0
    c0 = cm.command_of(z1[3:])
    cmds = cm.grid(c0, V.h, 5)
    nu = cm.profile(z1[3:], np.repeat(cmds[:, None], V.K + 1, axis=1), V.h, S)
    taus = cm.inputs(nu, V.h, S)
    zs = V.rollout(np.repeat(z1[None], len(cmds), axis=0), taus)
    pts, psi = kinematic_rollout(cm, z1, nu, V.h, S)
    tol_v, tol_p = (1e-12, 1e-4) if vehicle == "uwv" else (2e-3, 2e-3)
    assert np.max(np.abs(zs[:, :, 3:] - nu[:, ::S])) <= tol_v * max(1.0, float(V.nu_scale.max()))
    assert np.max(np.abs(zs[:, :, :2] - pts[:, ::S])) <= tol_p
    assert np.max(np.abs(zs[:, :, 2] - psi[:, ::S])) <= tol_p
    # braking ends at rest
    nu_b = cm.profile(z1[3:], cm.brake(c0, V.h, V.K)[None], V.h, S)
    assert np.all(nu_b[0, -1, list(V.tracked)] == 0.0)


@pytest.mark.parametrize("vehicle", ["uwv", "asv"])
@pytest.mark.parametrize("kind", ["navigate", "terminal"])
def test_cost_is_the_horizon_objective(vehicle, kind, tmp_path):
    """DSP's J is the objective of problem (4) / (5) evaluated on the same samples, input-rate
    term included: (4) with problem.S, (5) with problem.S_terminal (distinct values here)."""
    resolved = _resolved(tmp_path, "d", vehicle)
    resolved["problem"]["S"], resolved["problem"]["S_terminal"] = 1.0, 3.0
    V = make_vehicle(vehicle_from_resolved(resolved))
    P = HorizonProblem(V, resolved["problem"], resolved["geometry"]["beta"], kind)
    A, b, nc = cells_data([Cell.from_vertices([[-5, -5], [5, -5], [5, 5], [-5, 5]])])
    x_prev = np.linspace(-0.5, 0.5, V.m)
    pvec = P.pack(ProblemData(V.rest_state(0.2, -0.1, 0.4), np.array([1.5, 0.5, 0.3]), A, b, nc, 1.0, x_prev=x_prev))
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (4, P.n))
    states = np.array([P.states(x, pvec) for x in X])[:, 1:]
    J = horizon_cost(V, resolved["problem"], kind, np.array([1.5, 0.5, 0.3]), states[..., :2], states[..., 2],
                     states[..., 3:], X.reshape(4, V.K, V.m), x_prev)
    ref = np.array([P.objective(x, pvec) for x in X])
    assert np.allclose(J, ref, rtol=1e-10)


def test_dsp_safe_stop_keeps_the_asv_clear_in_world_w005(tmp_path):
    """Issue #18, item 4: on world w005 the ASV under DSP found no admissible rollout at
    t = 54 s and braked straight (SPEC §4.4's baseline checks no stop), its unactuated sway
    carrying it 0.054 m into a wall, where it stayed. With ``dsp.safe_stop`` (the dynamic
    window's admissible velocities: a command is kept only if braking after it is free) the
    same run stays clear and reaches the goal."""
    world = str(Path(__file__).resolve().parents[1] / "terrains" / "worlds" / "w005-rooms.yaml")
    resolved = _resolved(tmp_path, world, "asv", 0)
    resolved["dsp"]["safe_stop"] = True
    out = run_dsp(resolved)
    V, Z, tau = _check_run(out, resolved, load_terrain(world))  # collision-free at 10 points per sub-step
    goal = out.route.goal
    assert np.hypot(*(Z[-1, :2] - goal[:2])) <= resolved["procedure"]["success_pos"]


def test_dsp_asv_stall_in_world_w021_no_moving_command_is_admissible(tmp_path):
    """Issue #18, item 4: 23 of the DSP ASV misses on the 100 worlds are "stalled", at rest
    mid-route with every step accepted and J constant. Explained on w021 (still from 40.5 s,
    1.5 m short of waypoint 2, heading within 0.05 rad of it): with its constant commands
    held for the whole horizon, every command of the window that moves (u > 0) leaves the
    corridor cells, even on a 41 x 41 grid (20x DSP's 81 commands); only turns in place are
    admissible, and none of them lowers J by more than 1 %. No sampling of DSP's command
    window moves it on."""
    from neuroplan.planners.dsp import FreeSpace
    from neuroplan.world.geometry import cells_for_waypoint
    world = str(Path(__file__).resolve().parents[1] / "terrains" / "worlds" / "w021-rooms.yaml")
    resolved = _resolved(tmp_path, world, "asv", 0, Tp=60.0)
    out = run_dsp(resolved)
    V = make_vehicle(vehicle_from_resolved(resolved))
    z = out.trajectory.iloc[-1][list(V.state_names)].to_numpy(float)
    i = int(out.steps["waypoint"].iloc[-1]) - 1
    wp = out.route.waypoints[i]
    assert np.hypot(*(z[:2] - wp)) > 1.0 and V.at_rest(z, resolved["procedure"]["rest_frac"])
    cm = CommandModel(V, float(resolved["dsp"]["accel_factor"]))
    S, K, h = int(resolved["procedure"]["dense_samples"]), V.K, V.h
    cmds = cm.grid(cm.command_of(z[3:]), h, 41)
    nu = cm.profile(z[3:], np.repeat(cmds[:, None, :], K + 1, axis=1), h, S)
    pts, psi = kinematic_rollout(cm, z, nu, h, S)
    ok = FreeSpace(load_terrain(world), V.footprint).admissible(pts, cells_for_waypoint(out.route.cells, i))
    assert ok.any() and not ok[cmds[:, 0] > 1e-9].any()  # admissible: turns in place only
    pcfg = dict(resolved["problem"], S=0.0, S_terminal=0.0)
    J = horizon_cost(V, pcfg, "navigate", np.array([wp[0], wp[1], 0.0]), pts[:, S::S], psi[:, S::S], nu[:, S::S],
                     cm.inputs(nu, h, S) / V.tau_max)
    stay = int(np.argmin(np.abs(cmds).sum(axis=1)))
    assert ok[stay]
    assert J[ok].min() >= J[stay] - 1e-2 * abs(J[stay])  # no admissible turn lowers J by more than 1 %
