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
    assert (out.steps["phase"] == "terminal").all()
    assert out.steps["accepted"].all()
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
