"""Reference solver IPOPT (SPEC §4.5) on a horizon problem of the UWV."""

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
from neuroplan.solvers.ipopt import IpoptSolver
from neuroplan.vehicles import make_vehicle
from neuroplan.world.geometry import Cell


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    terr, veh = load_terrain("a"), load_vehicle("uwv")
    exp = Experiment("t", (terr,), ("a",), (veh,), ("ipopt",), None, (0,), Path(tmp_path_factory.mktemp("ip")), {})
    resolved = resolve_case(exp, terr, veh, "ipopt", 0, 0)
    V = make_vehicle(vehicle_from_resolved(resolved))
    cell = Cell.from_vertices([[-1.0, -1.5], [4.0, -1.5], [4.0, 1.5], [-1.0, 1.5]])
    A, b, nc = cells_data([cell])
    z0 = V.rest_state(0.0, 0.0, 0.2)
    probs = {}
    for kind in ("navigate", "terminal"):
        P = HorizonProblem(V, resolved["problem"], resolved["geometry"]["beta"], kind)
        probs[kind] = (P, P.pack(ProblemData(z0, np.array([1.5, 0.0, 0.0]), A, b, nc, 1.0)))
    return resolved, V, z0, probs


def _solver(resolved, P, multistart=0):
    r = {k: (dict(v) if isinstance(v, dict) else v) for k, v in resolved.items()}
    r["ipopt"]["multistart"] = multistart
    return IpoptSolver(P, r)


@pytest.mark.parametrize("kind", ["navigate", "terminal"])
def test_ipopt_solves_feasibly(setup, kind):
    resolved, V, z0, probs = setup
    P, pvec = probs[kind]
    S = _solver(resolved, P)
    x_rest = np.zeros(P.n)  # stays at rest: feasible
    res = S.solve(pvec, [x_rest], np.random.default_rng(0), 20.0)
    assert res.feasible and res.failure == ""
    assert res.violation <= float(resolved["cno"]["feas_tol"])
    assert res.evaluations == 1 and res.iterations > 0 and not res.timed_out
    assert np.all(np.abs(res.x) <= 1.0)
    # better than the (feasible) warm start, and the reported objective is the scaled f
    f_rest = P.fgh(x_rest, pvec)[0][0]
    assert res.f < f_rest
    assert res.f == pytest.approx(P.fgh(res.x, pvec)[0][0], rel=1e-12)
    zs = P.states(res.x, pvec)
    assert np.hypot(*(zs[-1, :2] - [1.5, 0.0])) < 1.0  # it moved toward the target
    assert np.all(np.abs(zs[-1, 3:]) <= 1e-4 * V.nu_scale)  # (4e): ends at rest
    assert np.all(zs[:, 3:] <= V.nu_max + 1e-6) and np.all(zs[:, 3:] >= V.nu_min - 1e-6)


def test_ipopt_warm_start_reproducible(setup):
    resolved, V, z0, probs = setup
    P, pvec = probs["navigate"]
    S = _solver(resolved, P)
    warm = [np.zeros(P.n)]
    a = S.solve(pvec, warm, np.random.default_rng(0), 20.0)
    b = S.solve(pvec, warm, np.random.default_rng(1), 20.0)
    assert np.array_equal(a.x, b.x) and a.iterations == b.iterations
    # warm started from the previous solution (the last warm start is the primary one)
    c = S.solve(pvec, [np.zeros(P.n), a.x], np.random.default_rng(0), 20.0)
    assert c.feasible and c.f <= a.f + 1e-9 * max(1.0, abs(a.f))
    assert c.iterations <= a.iterations


def test_multistart_never_worse(setup):
    resolved, V, z0, probs = setup
    P, pvec = probs["navigate"]
    warm = [np.zeros(P.n)]
    single = _solver(resolved, P).solve(pvec, warm, np.random.default_rng(0), 20.0)
    multi_solver = _solver(resolved, P, multistart=3)
    multi = multi_solver.solve(pvec, warm, np.random.default_rng(0), 20.0)
    assert multi.evaluations == 4 and multi.feasible
    assert multi.f <= single.f + 1e-12 * max(1.0, abs(single.f))
    again = multi_solver.solve(pvec, warm, np.random.default_rng(0), 20.0)
    assert np.array_equal(multi.x, again.x)  # deterministic for a given generator state


def test_warm_starts_are_candidates(setup):
    """A warm start better than anything IPOPT returns within 1 iteration is kept."""
    resolved, V, z0, probs = setup
    P, pvec = probs["navigate"]
    best = _solver(resolved, P).solve(pvec, [np.zeros(P.n)], np.random.default_rng(0), 20.0)
    r = {k: (dict(v) if isinstance(v, dict) else v) for k, v in resolved.items()}
    r["ipopt"]["max_iter"] = 1
    crude = IpoptSolver(P, r).solve(pvec, [best.x, np.zeros(P.n)], np.random.default_rng(0), 20.0)
    assert crude.feasible and crude.f <= best.f + 1e-12
