"""Acceptance inside problem (4) (SPEC §3 revision 2): (4f), (4g), recovery, switching, the
input-rate term, and the metrics of SPEC §6 revision 2.

The main test replays recorded steps of real runs (tests/data/accept_steps.npz, written by
tests/data/make_accept_steps.py from IPOPT-planner runs of both vehicles on terrains a, c, d,
e) through the code under test and checks the rule of SPEC §3:

* the extended backup satisfies (4a)-(4g) of its step's problem to 1e-9, except for what it
  inherits from the previous plan (IPOPT leaves violations up to its tol, 1e-8: measured
  1.9e-9 on one of the recorded steps);
* every point that satisfies them to the feasibility tolerance passes Procedure 1's
  acceptance test (dense check, (4f), (4g)): the IPOPT optimum from the extended backup,
  and the feasible points on the segment between the two (points near the constraint
  boundaries, where the dense check and the nodes could disagree);

recovery steps included: besides the recorded ones, every recorded navigation step whose
backup lies in the next waypoint's cells but whose end does not see that waypoint is
replayed as a step toward it (what an early switch would have produced).
"""

from __future__ import annotations

import copy
import functools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from neuroplan.config import load_experiment, terrain_from_resolved, vehicle_from_resolved
from neuroplan.experiments.driver import expand_cases
from neuroplan.planners.acceptance import (
    G_f,
    acceptance_reason,
    anchor_mask,
    navigation_context,
    problem_vectors,
    progress_value,
    terminal_context,
)
from neuroplan.planners.procedure import SafetyChecker, rest_tolerance
from neuroplan.problems import HorizonProblem, ProblemData
from neuroplan.results import compute_metrics
from neuroplan.solvers.ipopt import IpoptSolver
from neuroplan.vehicles import make_vehicle
from neuroplan.world.geometry import Cell, G_numpy, cells_for_waypoint
from neuroplan.world.gridpath import plan_route, prune_waypoints

ROOT = Path(__file__).resolve().parents[1]
BANK = ROOT / "tests" / "data" / "accept_steps.npz"


@functools.lru_cache(maxsize=None)
def _cases():
    exp = load_experiment(ROOT / "configs" / "ipopt.yaml")
    return {(c["run"]["terrain"], c["run"]["vehicle"], int(c["run"]["start"])): c
            for c in expand_cases(exp, {"problem.jit": False})}


@functools.lru_cache(maxsize=None)
def _setup(terrain: str, vehicle: str, start: int):
    c = _cases()[(terrain, vehicle, start)]
    T = terrain_from_resolved(c)
    V = make_vehicle(vehicle_from_resolved(c))
    route = plan_route(T, V, c["geometry"], start)
    checker = SafetyChecker(V, T, c["procedure"]["dense_samples"], rest_tol=rest_tolerance(c),
                            bound_tol=float(c["cno"]["feas_tol"]))
    return c, V, route, checker


@functools.lru_cache(maxsize=None)
def _problem(vehicle: str, kind: str, max_facets: int):
    c = next(c for k, c in _cases().items() if k[1] == vehicle)
    V = make_vehicle(vehicle_from_resolved(c))
    P = HorizonProblem(V, c["problem"], c["geometry"]["beta"], kind, max_facets=max_facets)
    return P, IpoptSolver(P, c)


def _steps():
    if not BANK.exists():  # committed with the repository: a missing file fails, never skips
        pytest.fail(f"{BANK} is missing (git restores the committed one; or record it again: "
                    ".venv/bin/python tests/data/make_accept_steps.py)", pytrace=False)
    d = np.load(BANK, allow_pickle=True)
    for k in range(len(d["terrain"])):
        yield {key: d[key][k] for key in d.files}


def _context(c, V, route, rec, i):
    beta, pc, prc = float(c["geometry"]["beta"]), c["problem"], c["procedure"]
    bt, bz = np.asarray(rec["backup_tau"], float), np.asarray(rec["backup_z"], float)
    if str(rec["phase"]) == "terminal":
        return terminal_context(V, route, bt, bz, pc, prc, beta)
    return navigation_context(V, route, i, bt, bz, pc, prc, beta, float(c["cno"]["feas_tol"]) * float(pc["obstacle_scale"]))


def _replay(rec, i):
    """(extended backup violation, [(candidate violation, acceptance reason)], recovering) of one step."""
    terrain, vehicle, start = str(rec["terrain"]), str(rec["vehicle"]), int(rec["start"])
    c, V, route, checker = _setup(terrain, vehicle, start)
    ctx = _context(c, V, route, rec, i)
    P, solver = _problem(vehicle, ctx.kind, max(8, max(cl.n_facets for cl in route.cells)))
    z = np.asarray(rec["z"], float)
    _, pvec, x_bk = problem_vectors(P, z, ctx, np.asarray(rec["x_last"], float))
    feas_tol = float(c["cno"]["feas_tol"])
    _, g, h = P.fgh(x_bk[None], pvec)
    v_bk = float(P.violation(g, h)[0])
    x_opt, _, _ = solver._run(x_bk, pvec)
    X = np.array([x_bk, x_opt] + [(1 - s) * x_bk + s * x_opt for s in (0.25, 0.5, 0.75, 0.9)])
    _, g, h = P.fgh(X, pvec)
    viol = P.violation(g, h)
    out = []
    for x, v in zip(X, viol, strict=True):
        if v <= feas_tol:
            taus = P.taus(x)
            zs = V.rollout(z, taus)
            out.append((float(v), acceptance_reason(ctx, checker, z, taus, zs, c["problem"], float(c["geometry"]["beta"]),
                                                    feas_tol)))
    return v_bk, out, ctx.recovering


def test_recorded_steps_backup_feasible_and_feasible_points_accepted():
    n_steps, n_points, n_recovery, vehicles, terrains = 0, 0, 0, set(), set()
    failures = []
    for rec in _steps():
        i = int(rec["i"])
        c, V, route, _ = _setup(str(rec["terrain"]), str(rec["vehicle"]), int(rec["start"]))
        todo = [i]
        if str(rec["phase"]) == "navigation" and i <= route.n_waypoints - 2:
            # an early switch: the backup in the next waypoint's cells, its end not seeing that waypoint
            nodes = np.asarray(rec["backup_z"], float)[1:, :2]
            cells = cells_for_waypoint(route.cells, i + 1)
            beta = float(c["geometry"]["beta"])
            if np.max(G_numpy(nodes, cells, beta)) <= 0 and G_f(nodes[-1], cells, anchor_mask(cells, route.waypoints[i + 1], beta), beta) > 0:
                todo.append(i + 1)
        for j in todo:
            v_bk, pts, rec_flag = _replay(rec, j)
            n_steps += 1
            n_recovery += rec_flag
            vehicles.add(str(rec["vehicle"]))
            terrains.add(str(rec["terrain"]))
            key = f"{rec['terrain']}-{rec['vehicle']}-s{rec['start']} t-state {np.round(rec['z'][:3], 3)} waypoint {j}"
            # the extension and (4f)/(4g) hold to rounding; the part on [t, t + dT] is the previous
            # plan, which keeps the violation IPOPT left in it (below its tol, 1e-8)
            if v_bk > max(1e-9, float(c["ipopt"]["tol"])):
                failures.append(f"{key}: extended backup violates the problem by {v_bk:.3g}")
            for v, reason in pts:
                n_points += 1
                if reason:
                    failures.append(f"{key}: a point with violation {v:.2g} was rejected ({reason})")
    print(f"replayed {n_steps} steps ({n_recovery} recovering), {n_points} feasible points, terrains {sorted(terrains)}")
    assert not failures, "\n".join(failures[:20])
    assert vehicles == {"uwv", "asv"} and len(terrains) >= 3
    assert n_recovery >= 2, f"only {n_recovery} recovery steps replayed"
    assert n_points >= 2 * n_steps


def test_G_f_star_shaped_about_the_anchor():
    """Along a segment toward a point deep in every masked cell, G_f never exceeds its larger end value."""
    rng = np.random.default_rng(3)
    beta = 50.0
    cells = [Cell.from_vertices([[0, 0], [4, 0], [4, 1], [0, 1]]), Cell.from_vertices([[3, 0], [4, 0], [4, 4], [3, 4]])]
    anchor = np.array([3.5, 0.5])
    mask = anchor_mask(cells, anchor, beta)
    assert mask.tolist() == [1.0, 1.0]
    for _ in range(200):
        p = rng.uniform(-0.5, 4.5, 2)
        s = np.linspace(0, 1, 101)[:, None]
        vals = G_f(p[None] * (1 - s) + anchor[None] * s, cells, mask, beta)
        assert np.all(vals <= max(vals[0], vals[-1]) + 1e-12)


def test_problem_4f_4g_match_numpy_and_rate_term():
    c = next(iter(_cases().values()))
    V = make_vehicle(vehicle_from_resolved(c))
    pc = dict(c["problem"], S=0.5)
    P = HorizonProblem(V, pc, 50.0, "navigate")
    P0 = HorizonProblem(V, dict(pc, S=0.0), 50.0, "navigate")
    cells = [Cell.from_vertices([[0, 0], [4, 0], [4, 1], [0, 1]]), Cell.from_vertices([[3, 0], [4, 0], [4, 4], [3, 4]])]
    z0 = V.rest_state(0.5, 0.5, 0.2)
    anchor = np.array([3.5, 0.5])
    mask = anchor_mask(cells, anchor, 50.0)
    xp = np.array([0.3, -0.2])
    data = dict(x_prev=xp, f_mask=mask, f_rhs=0.01, anchor=anchor, v_ref=2.0, kappa=0.1)
    pv = P.pack(ProblemData(z0, np.array([3.5, 0.5, 0.0]), [c.A for c in cells], [c.b for c in cells], 2, 1.0, **data))
    pv0 = P0.pack(ProblemData(z0, np.array([3.5, 0.5, 0.0]), [c.A for c in cells], [c.b for c in cells], 2, 1.0, **data))
    x = np.random.default_rng(0).uniform(-1, 1, P.n)
    zs = V.rollout(z0, P.taus(x))
    _, g, _ = P.fgh(x[None], pv)
    sc = float(pc["obstacle_scale"])
    assert g[0, P.i_gf] == pytest.approx((G_f(zs[-1, :2], cells, mask, 50.0) - 0.01) / sc, abs=1e-9)
    v = progress_value(zs[-1], "navigate", anchor, None, 0.1, float(pc["eps_h"]))
    assert g[0, P.i_gv] == pytest.approx((v - 2.0) / sc, abs=1e-9)
    # the input-rate term: exactly h * S * sum ||x_k - x_{k-1}||^2, x_{-1} = x_prev
    xs = np.vstack([xp, x.reshape(P.K, P.m)])
    rate = V.h * 0.5 * float(np.sum(np.diff(xs, axis=0) ** 2))
    assert P.objective(x, pv) - P0.objective(x, pv0) == pytest.approx(rate, rel=1e-10)


def test_prune_waypoints_skips_a_bunched_corner():
    obstacles = [np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]])]
    start = np.array([0.0, 0.6])
    # three waypoints round the corner (2, 1): the middle one is skippable (its neighbours'
    # segment keeps 0.3 m), the others are not (start-(2.5, 0.8) passes 0.24 m from the corner)
    wps = np.array([[2.3, 0.6], [2.5, 0.8], [2.4, 2.5], [0.0, 3.0]])
    out = prune_waypoints(start, wps, obstacles, need_m=0.27)
    assert out.tolist() == [[2.3, 0.6], [2.4, 2.5], [0.0, 3.0]]
    assert prune_waypoints(start, wps, obstacles, need_m=10.0).tolist() == wps.tolist()


def test_metrics_fallback_rate_rejections_and_input_tv():
    c = copy.deepcopy(next(iter(_cases().values())))
    V = make_vehicle(vehicle_from_resolved(c))
    z0 = V.rest_state(*c["terrain"]["starts"][0])
    taus = np.array([[0.05, 0.05], [0.1, -0.1], [0.1, -0.1], [-0.05, 0.0]])
    zs = V.rollout(z0, taus)
    U = np.vstack([taus, np.zeros((1, 2))])
    traj = pd.DataFrame(np.column_stack([np.arange(5) * V.h, zs, U]), columns=["t", *V.state_names, *V.input_names])
    steps = pd.DataFrame({"t": [0.0, 0.5, 1.0, 1.5], "phase": ["navigation"] * 3 + ["terminal"], "waypoint": [1, 1, 2, 2],
                          "accepted": [True, False, False, True], "objective": 1.0, "solve_time_s": 0.1, "iterations": 1,
                          "evaluations": 1, "max_violation": 0.0, "recovering": False,
                          "reason": ["", "no progress", "collision", ""]})
    m = compute_metrics(c, traj, steps, 1.0)
    assert m["fallbacks"] == 2 and m["fallback_rate"] == pytest.approx(0.5)
    assert m["rejections"] == {"collision": 1, "no progress": 1}
    # |0.05-0.1|/0.1 + |0.05+0.1|/0.1 ; 0 ; |0.1+0.05|/0.1 + |-0.1-0|/0.1 over 0.4 s
    assert m["input_tv_per_s"] == pytest.approx((0.5 + 1.5 + 1.5 + 1.0) / 0.4)
    assert math.isfinite(m["input_tv_per_s"])


def test_pruned_routes_keep_their_chain_in_the_corridors():
    """With the default pruning every waypoint segment lies in its corridor and phi decreases."""
    import shapely
    n_pruned = 0
    for (terrain, vehicle, start), c in _cases().items():
        if c["run"]["planner"] != "ipopt":
            continue
        _, V, route, _ = _setup(terrain, vehicle, start)
        g0 = dict(c["geometry"], prune_waypoints=False)
        r0 = plan_route(terrain_from_resolved(c), V, g0, start)
        n_pruned += len(r0.waypoints) - len(route.waypoints)
        assert np.all(np.diff(route.waypoint_phi) < 0) and np.allclose(route.waypoints[-1], route.goal[:2])
        chain = np.vstack([route.start[None, :2], route.waypoints])
        obs = shapely.union_all([shapely.Polygon(o) for o in route.terrain.obstacles])
        for j, (a, b) in enumerate(zip(chain[:-1], chain[1:], strict=True)):
            assert np.all(route.cells[j].contains(np.stack([a, b]), route.corridor_margin))
            assert shapely.distance(shapely.LineString([a, b]), obs) >= route.clearance + route.corridor_margin - 1e-9
    assert n_pruned > 0
