"""Model (3) on real recorded horizon problems (results/bench/bank.npz, SPEC §4.1 rev. 2).

The bank holds horizon problems (4) and (5) recorded from closed-loop runs of Procedure 1
(see neuroplan/bench/bank.py). They are rebuilt here as the bench rebuilds them
(``bench.harness.apply_settings``: today's solver defaults and bounds, SPEC's velocity
bounds, the ASV's u >= 0), interpreted (no compile), and solved by CNO: the returned
point must be a KKT point of (2) to 1e-6 (natural residual, violation, complementarity,
with CNO's own multipliers), no worse than warm IPOPT to the bench's 1e-3, and started
there with its multipliers the network must stay put (an equilibrium).
"""

from __future__ import annotations

import numpy as np
import pytest

from neuroplan.bench import harness as H
from neuroplan.config import load_defaults, load_vehicle, vehicle_from_resolved
from neuroplan.solvers.cno import CNO
from neuroplan.solvers.neurodynamics import NeurodynamicModel, kkt_residual
from neuroplan.vehicles import make_vehicle

#: per vehicle two navigation problems (a first step, a step right after a waypoint switch
#: or a regular one), a terminal one, and one of the hard set
CASES = ["a-uwv-s0-k000", "b-uwv-s1-k021", "a-uwv-s0-k054", "b-uwv-trap-k001",
         "d-asv-s0-k020", "d-asv-s1-k004", "d-asv-s1-k026", "d-asv-away0-k000"]
EQUILIBRIA = ["a-uwv-s0-k000", "d-asv-s1-k004"]


@pytest.fixture(scope="module")
def bank(recorded_bank):
    bk = recorded_bank  # (conftest: fails, saying how to re-record it, if missing or of another layout)
    # the problems' parameter vectors must fit today's problems (recorded multipliers that no
    # longer fit the rows are not used here: CNO does not take them, IPOPT then starts primal-only)
    bad = [p.problem for p in bk.problems if p.problem in CASES and p.pvec.size != _problem(bk, p.problem)[1].n_param]
    if bad:
        pytest.fail(f"the bank's parameter vectors do not fit today's problems ({bad[0]}): re-record it "
                    "with `neuroplan bench --rebuild-bank` and commit results/bench/", pytrace=False)
    return bk


_STORE = H._Problems()


def _problem(bank, name):
    bp = next(p for p in bank.problems if p.problem == name)
    res = H.apply_settings(bank.runs[bp.run], {})
    res["problem"]["jit"] = False
    assert res["problem"]["bound_margin"] == load_defaults()["problem"]["bound_margin"]  # today's bounds
    assert res["vehicle"]["bounds"] == load_vehicle(res["vehicle"]["name"]).to_dict()["bounds"]
    nx = make_vehicle(vehicle_from_resolved(res)).nx
    P, res, cache = _STORE.get(res, bp.kind, H._n_facets(nx, bp.pvec))
    return bp, P, res, cache


_SOLVED: dict = {}


def _cno(bank, name):
    if name not in _SOLVED:
        bp, P, res, cache = _problem(bank, name)
        r = CNO(P, res["neuro"], res["cno"]).solve(bp.pvec, list(bp.warm), np.random.default_rng(0), None)
        _SOLVED[name] = (bp, P, res, cache, r)
    return _SOLVED[name]


@pytest.mark.parametrize("name", CASES)
def test_cno_returns_a_kkt_point_of_a_recorded_problem(bank, name):
    bp, P, res, cache, r = _cno(bank, name)
    assert r.feasible and r.violation <= 1e-6, (name, r.violation)
    kkt = kkt_residual(P, r.x[None], bp.pvec, r.lam[None], r.mu[None])[0]
    assert kkt <= 1e-6, (name, kkt)
    assert r.kkt <= 1e-6, (name, r.kkt)  # the model's own residual (of (2) with the margin, see neurodynamics)
    # no worse than warm IPOPT (with the previous solve's multipliers where the bank has them)
    ip = H.solve_ipopt_warm(P, res, cache, bp.pvec, bp.warm, np.random.default_rng(0), duals=H.bank_duals(bp, P))
    J, Ji = P.objective(r.x, bp.pvec), P.objective(ip.x, bp.pvec)
    assert (J - Ji) / max(abs(Ji), 1.0) <= 1e-3, (name, J, Ji)


@pytest.mark.parametrize("name", EQUILIBRIA)
def test_recorded_kkt_point_is_an_equilibrium(bank, name):
    """Started at the KKT point CNO returned (with its multipliers) the network stays there:
    tol = 0 keeps it stepping, and the state moves by no more than rounding amplified by the
    conditioning of the projection."""
    bp, P, res, cache, r = _cno(bank, name)
    assert r.kkt <= 1e-6, (name, r.kkt)
    cfg = dict(res["neuro"], tol=0.0)
    m = NeurodynamicModel(P, cfg)
    out = m.run(r.x[None], bp.pvec, r.lam[None], r.mu[None], max_steps=5, record=True)
    assert np.abs(out.trace["x"][:, 0] - r.x).max() < 1e-4  # a 1e-6 residual, amplified by the conditioning
    assert out.residual[0] <= 1e-4  # tol = 0: rho adapts and the transient wanders at the 1e-5 level
    # and a point that is not a KKT point moves: the warm start (the extended backup) is not one
    far = m.run(bp.warm[:1], bp.pvec, max_steps=3, record=True)
    assert np.abs(far.trace["x"][-1, 0] - bp.warm[0]).max() > 1e-3


@pytest.mark.parametrize("name", ["a-uwv-s0-k000", "b-uwv-s0-k000"])
def test_polished_best_model_settles(bank, name):
    """CNO's polish integrates the best model until its whole state has settled (Figs. 1 and
    6, panel (c)): in the recorded transient the last step of the primal and of the dual
    layer, the model's velocity and its KKT residual at the final state are all within tol
    (before, the polish stopped on the KKT residual and the primal velocity alone, so the
    last recorded step, the one into the final state, was above tol: 1.8e-6 in Fig. 1)."""
    bp, P, res, cache = _problem(bank, name)
    r = CNO(P, res["neuro"], res["cno"]).solve(bp.pvec, list(bp.warm), np.random.default_rng(0), None, record=True)
    tol = float(res["neuro"]["tol"])
    tr = r.trace
    last = [np.abs(np.diff(tr[k], axis=0)).max(axis=1)[-1] for k in ("x", "lam", "mu") if tr[k].shape[1]]
    assert max(last) <= tol, (name, last)
    assert tr["xdot"][-1] <= tol and tr["residual"][-1] <= tol, (name, tr["xdot"][-1], tr["residual"][-1])
    assert np.array_equal(tr["x"][-1], r.x)  # the trace ends at the returned point
