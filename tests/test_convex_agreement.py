"""IPOPT and NDP's CNO reach the same objective on a (nearly) convex horizon problem.

The UWV at rest at the origin facing its target 0.5 m straight ahead, one big cell
([-5, 5]^2, so the obstacle constraint (4d) is inactive), the default horizon (T = 2 s,
K = 20): with d = 0 the wheel dynamics are linear, the rest constraint (4e) and the
velocity bounds (4c) are linear in the inputs, and the only nonconvexity is the heading
inside the position terms, which stays near 0 on the way straight ahead (and the periodic
heading term of (5)). Evidence of a unique minimum near the solution: IPOPT started from
random points around rest finds the same objective as from rest. Problems (4) (navigate) and (5) (terminal, goal heading 0) are both checked, with the
project's default neurodynamic and CNO settings (M = 10, k_max = 10) and the Procedure's
objective scaling (the extended backup, here "stay at rest", has scaled objective 1).

Measured (2-core machine): relative difference of the unscaled objectives below 5e-7 for
both problems (2.3e-7 navigating: CNO 0.2870504 vs IPOPT 0.2870505; 4.7e-7 terminal: 0.2844643 vs 0.2844644
terminal; CNO is lower by less than its feasibility tolerance allows); CNO 0.6 s, IPOPT 0.5 s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from neuroplan.config import (
    Experiment,
    load_terrain,
    load_vehicle,
    resolve_case,
    vehicle_from_resolved,
)
from neuroplan.planners.procedure import cells_data
from neuroplan.problems import HorizonProblem, ProblemData
from neuroplan.solvers.cno import CNO
from neuroplan.solvers.ipopt import IpoptSolver
from neuroplan.vehicles import make_vehicle
from neuroplan.world.geometry import Cell

TARGET = np.array([0.5, 0.0, 0.0])  # 0.5 m straight ahead; goal heading 0 for problem (5)
REL_TOL = 1e-3


@pytest.fixture(scope="module")
def setup():
    terr, veh = load_terrain("quick"), load_vehicle("uwv")
    exp = Experiment("convex", (terr,), ("quick",), (veh,), ("ndp",), None, (0,), Path("/tmp"), {})
    resolved = resolve_case(exp, terr, veh, "ndp", 0, 0)
    V = make_vehicle(vehicle_from_resolved(resolved))
    A, b, nc = cells_data([Cell.from_vertices([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])])
    z0 = V.rest_state(0.0, 0.0, 0.0)
    return resolved, V, z0, (A, b, nc)


@pytest.fixture(scope="module", params=["navigate", "terminal"])
def solved(request, setup):
    resolved, V, z0, (A, b, nc) = setup
    P = HorizonProblem(V, resolved["problem"], resolved["geometry"]["beta"], request.param)
    p1 = P.pack(ProblemData(z0, TARGET, A, b, nc, 1.0))
    rest = np.zeros(P.n)  # stay at rest: feasible, the "extended backup" here
    f_scale = max(1.0, P.objective(rest, p1))
    pvec = P.pack(ProblemData(z0, TARGET, A, b, nc, f_scale))
    ip = IpoptSolver(P, resolved).solve(pvec, [rest], np.random.default_rng(0), 30.0)
    cno = CNO(P, resolved["neuro"], resolved["cno"]).solve(pvec, [rest], np.random.default_rng(0), 60.0)
    return resolved, P, p1, pvec, ip, cno


def test_both_feasible(solved):
    resolved, P, p1, pvec, ip, cno = solved
    tol = float(resolved["cno"]["feas_tol"])
    assert ip.feasible and cno.feasible
    assert ip.violation <= tol and cno.violation <= tol
    for x in (ip.x, cno.x):
        assert np.all(np.abs(x) <= 1.0)
        zs = P.states(x, pvec)
        assert np.hypot(*(zs[-1, :2] - TARGET[:2])) < 0.1  # both drove to the target


def test_problem_has_a_unique_minimum_nearby(solved):
    """IPOPT from random starts in [-0.5, 0.5]^n reaches the objective it reaches from rest.

    Only nearly convex: from the whole box, 1 of 30 starts of problem (5) ends at a
    stationary point where the vehicle has spun in place to psi = 5.56 rad (J = 12.27);
    problem (4) reached the same minimum from all 30.
    """
    resolved, P, p1, pvec, ip, cno = solved
    J_ip = P.objective(ip.x, p1)
    solver = IpoptSolver(P, resolved)
    rng = np.random.default_rng(1)
    for _ in range(3):
        res = solver.solve(pvec, [rng.uniform(-0.5, 0.5, P.n)], np.random.default_rng(0), 60.0)
        assert res.feasible
        assert P.objective(res.x, p1) == pytest.approx(J_ip, rel=1e-6)


def test_cno_matches_ipopt_objective(solved):
    resolved, P, p1, pvec, ip, cno = solved
    J_ip, J_cno = P.objective(ip.x, p1), P.objective(cno.x, p1)
    rel = abs(J_cno - J_ip) / abs(J_ip)
    assert rel <= REL_TOL, f"{P.kind}: CNO J = {J_cno:.9g}, IPOPT J = {J_ip:.9g}, relative difference {rel:.3g}"
