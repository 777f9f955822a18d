"""Procedure 1 (SPEC §4.3): the backup keeps every executed step safe whatever the solver does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from neuroplan.config import Experiment, load_terrain, load_vehicle, resolve_case
from neuroplan.planners.procedure import run_procedure
from neuroplan.results import compute_metrics, write_run_folder
from neuroplan.solvers.base import SolveResult
from neuroplan.verify import verify_run


def _resolved(terrain="quick", vehicle="uwv", planner="ndp", overrides=None, tmp=Path("/tmp")):
    t, v = load_terrain(terrain), load_vehicle(vehicle)
    exp = Experiment("t", (t,), (terrain,), (v,), (planner,), None, (0,), tmp, dict(overrides or {}))
    return resolve_case(exp, t, v, planner, 0, 0)


class FailingSolver:
    """Always fails: returns a non-finite point."""

    def __init__(self, problem):
        self.problem = problem

    def solve(self, pvec, warm, rng, budget_s, record=False):
        x = np.full(self.problem.n, np.nan)
        return SolveResult(x, np.nan, False, np.inf, 0, 0, 0.0, 0.0, False, None, "forced failure")


class StaySolver:
    """Returns 'stay': zero input, a feasible plan that never makes progress."""

    def __init__(self, problem):
        self.problem = problem

    def solve(self, pvec, warm, rng, budget_s, record=False):
        return SolveResult(np.zeros(self.problem.n), 0.0, True, 0.0, 1, 1, 0.0, 0.0, False, None, "")


@pytest.mark.parametrize("vehicle", ["uwv", "asv"])
def test_backup_carries_vehicle_when_solver_fails(vehicle, tmp_path):
    r = _resolved(vehicle=vehicle, overrides={"horizon.Tp": 40.0 if vehicle == "uwv" else 90.0})
    out = run_procedure(r, FailingSolver, np.random.default_rng(0))
    solved = out.steps[out.steps["phase"] != "hold"]  # a hold (at the goal, by the backup) solves nothing
    assert not solved["accepted"].any()
    assert set(solved["reason"]) == {"solver failed"}
    # progress: the vehicle moved toward the goal along the route
    z0, z1 = out.trajectory.iloc[0], out.trajectory.iloc[-1]
    goal = out.route.goal
    assert np.hypot(z1.x - goal[0], z1.y - goal[1]) < 0.5 * np.hypot(z0.x - goal[0], z0.y - goal[1])
    # every executed step is safe: the independent verifier finds no collision, no bound
    # violation and consistent dynamics
    m = compute_metrics(r, out.trajectory, out.steps, out.wall_time_s)
    d = write_run_folder(tmp_path / "run", r, out.trajectory, out.steps, out.neurons, m)
    v = verify_run(d)
    assert v.dynamics_ok and v.collisions_ok and v.bounds_status == "pass"
    assert v.max_input_ratio <= 1.0 and v.max_velocity_ratio <= 1.0


def test_stalled_at_rest_makes_progress_through_backup():
    # at rest facing away (psi = pi) from the first waypoint; the solver always says "stay"
    r = _resolved(overrides={"horizon.Tp": 6.0})
    r["terrain"]["starts"][0][2] = float(np.pi)
    out = run_procedure(r, StaySolver, np.random.default_rng(0))
    traj = out.trajectory
    w = out.route.waypoints[0]
    bearing0 = np.arctan2(w[1] - traj.y.iloc[0], w[0] - traj.x.iloc[0])
    err = lambda row: abs((bearing0 - row.psi + np.pi) % (2 * np.pi) - np.pi)  # noqa: E731
    assert err(traj.iloc[-1]) < err(traj.iloc[0]) - 1.0  # turned toward the waypoint
    d0 = np.hypot(w[0] - traj.x.iloc[0], w[1] - traj.y.iloc[0])
    d1 = np.hypot(w[0] - traj.x.iloc[-1], w[1] - traj.y.iloc[-1])
    assert d1 < d0 - 0.1  # and drove toward it
    assert (~out.steps["accepted"]).sum() >= 1
    assert set(out.steps.loc[~out.steps["accepted"], "reason"]) <= {"no progress"}


class NaNSolver:
    """A neurodynamic model that blows up: every derivative evaluation returns NaN."""

    def __init__(self, problem):
        from neuroplan.solvers.cno import CNO
        D = __import__("neuroplan.config", fromlist=["load_defaults"]).load_defaults()
        self.problem = problem
        self.cno = CNO(problem, D["neuro"], dict(D["cno"], particles=3, max_iterations=2))
        real = problem.derivs

        def poisoned(X, pvec):
            d = real(X, pvec)
            d["grad_f"] = d["grad_f"] * np.nan
            return d
        self._poisoned = poisoned

    def solve(self, pvec, warm, rng, budget_s, record=False):
        orig = self.problem.derivs
        self.problem.derivs = self._poisoned
        try:
            return self.cno.solve(pvec, warm, rng, budget_s, record)
        finally:
            self.problem.derivs = orig


class RaisingSolver(FailingSolver):
    def solve(self, pvec, warm, rng, budget_s, record=False):
        raise np.linalg.LinAlgError("singular matrix")


@pytest.mark.parametrize("solver", [NaNSolver, RaisingSolver])
def test_numerical_faults_fall_back_to_backup(solver, tmp_path):
    r = _resolved(overrides={"horizon.Tp": 3.0})
    r["problem"]["jit"] = False
    out = run_procedure(r, solver, np.random.default_rng(0))
    assert len(out.steps) == 6 and not out.steps["accepted"].any()
    assert out.steps["reason"].str.len().min() > 0  # steps.csv records why
    m = compute_metrics(r, out.trajectory, out.steps, out.wall_time_s)
    v = verify_run(write_run_folder(tmp_path / "run", r, out.trajectory, out.steps, out.neurons, m))
    assert v.dynamics_ok and v.collisions_ok and v.bounds_status == "pass"


def test_a_process_builds_each_horizon_problem_once():
    """shared_problem: the same vehicle and settings give the same HorizonProblem object (a
    sweep worker does not rebuild it, nor look its compiled functions up again, per run); a
    change of kind, vehicle or problem setting gives another."""
    from neuroplan.config import vehicle_from_resolved
    from neuroplan.planners.procedure import shared_problem
    from neuroplan.vehicles import make_vehicle
    r = _resolved()
    V = make_vehicle(vehicle_from_resolved(r))
    nav = shared_problem(r, V, "navigate", 8)
    assert shared_problem(_resolved(), V, "navigate", 8) is nav
    assert shared_problem(r, V, "terminal", 8) is not nav
    r2 = _resolved(overrides={"problem.S": 1.0})
    assert shared_problem(r2, make_vehicle(vehicle_from_resolved(r2)), "navigate", 8) is not nav
    ra = _resolved(vehicle="asv")
    Pa = shared_problem(ra, make_vehicle(vehicle_from_resolved(ra)), "navigate", 8)
    assert Pa is not nav and Pa.vehicle.m == 2 and Pa.nx != nav.nx
