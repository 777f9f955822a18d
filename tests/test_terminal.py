"""The terminal phase reaches the goal where problem (5) alone stalls (issue #18, item 4).

Found on the generated worlds (`terrains/worlds/`): the ASV under NDP and under the IPOPT
planner missed the goal in 4 of the first 10 worlds (w000, w003, w005, w009), every time at
rest with the goal heading exact but 0.056-0.152 m beside or past p_d (success needs 0.05 m).
Problem (5) weighs heading error against position error, and a vessel that cannot move
sideways (nor backwards: u >= 0) needs to turn away, drive and turn back to remove such an
offset, which within one horizon costs more than the offset: the optimum of (5) is to stay.
Procedure 1 therefore solves (5) in two stages (``planners/procedure.py``): while the
backup's rest point is farther than ``success_pos`` from p_d, toward p_d with the bearing to
it as the target heading, then toward (p_d, psi_d) once within ``procedure.align_within``.

The first test starts the ASV in w009's stalled configuration (at rest, 0.114 m to the side
of the goal, heading psi_d); the second runs w000, whose vessel overshot the goal by
0.055 m, from its start. Both use the IPOPT planner (the failure was the formulation's,
both solvers alike; IPOPT is the quicker to run here).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from neuroplan.config import Experiment, load_terrain, load_vehicle, resolve_case
from neuroplan.planners.common import success
from neuroplan.planners.procedure import run_procedure
from neuroplan.solvers import make_solver_factory
from neuroplan.vehicles import make_vehicle
from neuroplan.vehicles.base import wrap_angle

WORLDS = Path(__file__).resolve().parents[1] / "terrains" / "worlds"


def _resolved(terrain, overrides=None):
    v = load_vehicle("asv")
    exp = Experiment("t", (terrain,), (terrain.name,), (v,), ("ipopt",), None, (0,), Path("/tmp"),
                     dict(overrides or {}))
    return resolve_case(exp, terrain, v, "ipopt", 0, 0)


def _run(resolved, hook=None):
    return run_procedure(resolved, make_solver_factory(resolved), np.random.default_rng(0), step_hook=hook)


def _holds_execute_the_backup(out):
    """From the first hold step on (procedure.hold_at_goal), the executed rows are the plan
    accepted last, held at rest (zero input) past its end, and no problem is solved."""
    st = out.steps
    phases = st["phase"].to_numpy(str)
    first = int(np.argmax(phases == "hold"))
    assert phases[first] == "hold" and (phases[first:] == "hold").all()
    assert st["solve_time_s"].iloc[first:].isna().all()
    P = out.plans
    last = first - 1  # the plan the holds execute
    assert P["phase"][last] == "terminal" and P["accepted"][last] and P["has_plan"][last]
    t0 = float(P["t"][last])
    traj = out.trajectory
    k0 = int(round(t0 / float(P["h"])))
    cols = [c for c in traj.columns if c != "t"]
    n = traj.shape[1] - 1 - P["plan_tau"].shape[2]  # state columns
    rows = traj[cols].to_numpy(float)[k0:]
    plan_z, plan_tau = P["plan_z"][last].astype(float), P["plan_tau"][last].astype(float)
    m = min(len(rows), len(plan_z))
    assert np.allclose(rows[:m, :n], plan_z[:m], rtol=1e-5, atol=1e-6)  # plans.npz keeps float32
    k_in = min(len(rows) - 1, len(plan_tau))
    assert np.allclose(rows[:k_in, n:], plan_tau[:k_in], rtol=1e-5, atol=1e-6)
    assert np.all(rows[len(plan_tau):, n:] == 0.0)  # past the plan's end: held at rest


class _CountingSolver:
    """A solver that finds nothing and counts its calls (the Procedure then falls back)."""

    def __init__(self):
        self.calls = 0

    def solve(self, pvec, warm, rng, budget_s, record=False):
        from neuroplan.solvers.base import SolveResult
        self.calls += 1
        return SolveResult(None, float("nan"), False, float("inf"), 0, 0, 0.0, 0.0, False, None, "found nothing")


@pytest.mark.parametrize("hold", [True, False])
def test_at_rest_inside_the_goal_tolerance_the_vehicle_holds(hold):
    """Inside the success test's tolerance and at rest, the backup (rest) already passes the
    success test: with procedure.hold_at_goal the Procedure holds without solving (5) and the
    run ends after one Tc (success held from 0 to Tc); without it, (5) is solved every Tc."""
    t = load_terrain(str(WORLDS / "w009-rooms.yaml"))
    g = np.asarray(t.goal, float)
    lateral = np.array([-np.sin(g[2]), np.cos(g[2])])
    start = np.array([*(g[:2] + 0.03 * lateral), g[2] + 0.05])  # 0.03 m and 0.05 rad off: success
    t = dataclasses.replace(t, starts=start[None, :])
    r = _resolved(t, {"horizon.Tp": 6.0, "procedure.hold_at_goal": hold})
    solver = _CountingSolver()
    out = run_procedure(r, lambda prob: solver, np.random.default_rng(0))
    V = make_vehicle(load_vehicle("asv"))
    phases = out.steps["phase"].to_numpy(str)
    if hold:
        from neuroplan.planners.common import PHASE_HOLD
        from neuroplan.results.io import PHASE_HOLD as READ_HOLD
        assert PHASE_HOLD == READ_HOLD == "hold"  # the writer's name is the readers'
        assert solver.calls == 0 and (phases == "hold").all() and len(phases) == 1
        z = out.trajectory[list(V.state_names)].to_numpy(float)
        assert np.all(z == z[0])  # at rest, held: not a row moves
        assert float(out.trajectory["t"].iloc[-1]) == pytest.approx(V.Tc)  # success at 0 and Tc
    else:
        assert solver.calls == len(phases) >= 1 and (phases == "terminal").all()


def _final_errors(out):
    z = out.trajectory.iloc[-1]
    g = out.route.goal
    return float(np.hypot(z.x - g[0], z.y - g[1])), abs(wrap_angle(float(z.psi - g[2])))


def test_asv_beside_goal_with_goal_heading_reaches_it():
    t = load_terrain(str(WORLDS / "w009-rooms.yaml"))
    g = np.asarray(t.goal, float)
    lateral = np.array([-np.sin(g[2]), np.cos(g[2])])
    start = np.array([*(g[:2] + 0.114 * lateral), g[2]])  # where (5) alone came to rest
    t = dataclasses.replace(t, starts=start[None, :])
    r = _resolved(t, {"horizon.Tp": 45.0})
    targets = []  # per step: the target heading of problem (5)
    out = _run(r, lambda info: targets.append(float(info["ctx"].target[2])))
    V = make_vehicle(load_vehicle("asv"))
    z = out.trajectory.iloc[-1][list(V.state_names)].to_numpy(float)
    d, e = _final_errors(out)
    assert success(z, out.route.goal, V, r["procedure"]), (d, e)
    # it reached the goal by facing it: the reach stage ran first (target heading the bearing
    # to the goal, here about 90 degrees off psi_d), then the align stage (psi_d)
    phases = out.steps["phase"].to_numpy(str)
    assert set(phases) == {"terminal", "hold"} and (phases[:2] == "terminal").all()
    assert out.steps["accepted"].all()
    _holds_execute_the_backup(out)
    off = np.abs([wrap_angle(a - g[2]) for a in targets])
    assert off[0] > 1.0 and off[-1] == 0.0
    k = int(np.argmax(off == 0.0))
    assert k > 0 and np.all(off[k:] == 0.0)  # reach, then align, without going back


@pytest.mark.parametrize("world", ["w000-clutter"])
def test_asv_overshooting_the_goal_turns_back(world):
    t = load_terrain(str(WORLDS / f"{world}.yaml"))
    r = _resolved(t, {"horizon.Tp": 60.0})
    out = _run(r)
    V = make_vehicle(load_vehicle("asv"))
    z = out.trajectory.iloc[-1][list(V.state_names)].to_numpy(float)
    assert success(z, out.route.goal, V, r["procedure"]), _final_errors(out)
