"""The bank of horizon problems recorded from closed-loop runs of Procedure 1 (see the
package docstring): recording, selection of steps, saving and loading.

Each problem keeps its parameter vector, the warm starts the Procedure gave the solver
(extended backup, shifted previous solution) and, since layout 3, the multipliers of the
previous step's solve, shifted like the inputs (``lam_g0``, ``lam_x0``; empty where there
are none). How they are recorded, without touching the planners: the run is the IPOPT
planner's (``solvers.ipopt.IpoptSolver`` decides every step, so the bank does not depend on
the bench); after each step the recorder solves the same NLP once more from the same
primary start through :class:`neuroplan.bench.ipopt.BenchIpopt` (the planner's own NLP
object and bounds, so the same point, bit for bit), which also returns IPOPT's
multipliers ``lam_g`` (of g <= 0 and h = 0) and ``lam_x`` (of the box). They are kept for
the next step only if that point is the one the Procedure went on with: the next step's
shifted previous solution must equal the shift of that point exactly (not so after a
fallback to the backup, or when a warm start beat IPOPT's point). The shift
(:func:`shift_duals`) is the inputs' one: the stage-wise multipliers ((4c) rows at the nodes
and between them, (4d) rows, the box) move ne = Tc/h sub-steps forward, the new last ne
sub-steps get 0 (the shifted inputs there are 0, off their bounds), and the end-of-horizon
rows ((4e), (4f), (4g), h) keep theirs. The first step of a run has none. Whatever fails
in this bookkeeping leaves the multipliers empty and never the Procedure's run.

A recorded bank fits today's code when every parameter vector has today's length and every
recorded set of multipliers today's number of rows (``harness.bank_misfit``); the rows of
(2) can change without the parameters changing (e.g. new between-node rows), so
``neuroplan bench`` checks this besides :data:`BANK_LAYOUT` and records the bank again when
it does not fit.

Two sets of problems (``BankProblem.set``):

* ``main``: the runs of :data:`BANK_RUNS` (the paper's terrains and starts); from each run
  the first step, every step right after a waypoint switch, the first terminal step and
  evenly spaced steps to fill its quota;
* ``hard``: where local minima matter (:data:`HARD_RUNS`), recorded the same way from runs
  whose start is made hard: inside the U-trap of terrain (b) facing its closed end (the
  vehicle must turn about and leave the trap backwards along its route), and the paper's
  starts turned by pi so that the vehicle faces away from its path (turning left or right
  are two local minima). From each of these runs the first :data:`HARD_EARLY` steps (the
  turn about), every step right after a waypoint switch, the first terminal step, then
  evenly spaced steps to fill its quota.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError, vehicle_from_resolved

#: runs the bank is recorded from: (terrain, vehicle, start, problems kept)
BANK_RUNS = (("a", "uwv", 0, 10), ("a", "uwv", 1, 10), ("b", "uwv", 0, 10), ("b", "uwv", 1, 10),
             ("d", "asv", 0, 20), ("d", "asv", 1, 20))


QUICK_RUNS = (("a", "uwv", 0, 4), ("d", "asv", 0, 4))


#: the harder set: (terrain, vehicle, label, start pose [x, y, psi] or (start index, heading
#: turn), problems kept). ``trap``: inside terrain (b)'s U-trap (x 4.0-6.3, y 3.0-7.0, open
#: to the west) facing its closed end; ``awayN``: the terrain's start N turned by pi
HARD_RUNS = (("b", "uwv", "trap", (5.0, 5.0, 0.0), 8),
             ("b", "asv", "trap", (5.0, 5.0, 0.0), 8),
             ("a", "uwv", "away0", (0, math.pi), 8),
             ("b", "uwv", "away1", (1, math.pi), 8),
             ("d", "asv", "away0", (0, math.pi), 8),
             ("d", "asv", "away1", (1, math.pi), 8))


#: steps kept from the start of a hard run (the turn about)
HARD_EARLY = 3


@dataclass
class BankProblem:
    problem: str
    vehicle: str
    terrain: str
    start: int  # the terrain's start index (-1: a pose of HARD_RUNS that is none of them)
    step: int
    kind: str  # navigate | terminal
    tag: str  # first | early | switch | terminal | regular
    run: int  # index into Bank.runs
    pvec: np.ndarray
    warm: np.ndarray  # (n_warm, n)
    set: str = "main"  # main | hard
    lam_g0: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n_g + n_h,) or empty
    lam_x0: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n,) or empty


#: layout of the recorded problems: 2 since problem (4) gained (4f), (4g) and the input rate
#: (issue 13); 3 since the bank records the previous step's multipliers and the hard set
#: (issue 14); a bank of another layout is recorded again
BANK_LAYOUT = 3


@dataclass
class Bank:
    runs: list  # resolved run configs the problems came from
    problems: list
    layout: int = BANK_LAYOUT


def _resolved_case(terrain: str, vehicle: str, start: int, planner: str = "ipopt", overrides: dict | None = None,
                   pose=None) -> dict:
    """The resolved config of one case; with ``pose`` [x, y, psi] the terrain's starts are
    replaced by that one pose (start 0)."""
    from ..config import (
        Experiment,
        load_defaults,
        load_terrain,
        load_vehicle,
        resolve_case,
        terrain_from_dict,
    )
    t = load_terrain(terrain)
    if pose is not None:
        d = t.to_dict()
        d["starts"] = [[float(v) for v in pose]]
        t = terrain_from_dict(d, t.source)
        start = 0
    # the bank's IPOPT runs solve the single-shooting form (the problem CNO solves), so that the
    # bench's replica (BenchIpopt, single-shooting) gives their points and multipliers bit for bit
    ov = {"ipopt.form": "single", **dict(overrides or {})}
    exp = Experiment(name="bench", terrains=(t,), terrain_refs=(terrain,),
                     vehicles=(load_vehicle(vehicle),), planners=(planner,), starts=(start,), seeds=(0,),
                     output=Path("results"), overrides=ov, source="<bench>")
    return resolve_case(exp, exp.terrains[0], exp.vehicles[0], planner, start, 0, None, load_defaults())


def gvel_stages(P) -> np.ndarray:
    """The sub-step k (0..K-1) of every (4c) row of g (the first ``P.n_gvel`` rows): the last
    input it depends on (from the sparsity of the Jacobian: a velocity at node k + 1, or at
    a sample inside sub-step k, depends on the inputs 0..k)."""
    import casadi as ca
    sp = ca.jacobian_sparsity(P.g_sym[:P.n_gvel], P.x_sym)
    rows, cols = np.array(sp.get_triplet()[0]), np.array(sp.get_triplet()[1])
    last = np.full(P.n_gvel, -1)
    np.maximum.at(last, rows, cols)
    return np.where(last >= 0, last // P.m, P.K - 1)


def shift_duals(P, lam_g: np.ndarray, lam_x: np.ndarray, ne: int,
                stages: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """IPOPT's multipliers of one step moved to the next, like the inputs (module docstring).

    ``lam_g`` of vertcat(g, h) in HorizonProblem's row order: the (4c) rows sub-step by
    sub-step (``stages``, default :func:`gvel_stages`), K obstacle rows, then the
    end-of-horizon rows and h, which keep theirs; ``lam_x`` (K m,) of the box. The rows of
    sub-step k take those of sub-step k + ne when it has as many rows (else, as for the last
    ne sub-steps, 0: e.g. the last sub-step, where (4e)'s equalities replace bound rows)."""
    K, m = P.K, P.m
    lam_g = np.asarray(lam_g, float)
    st = gvel_stages(P) if stages is None else np.asarray(stages)
    vel_old = lam_g[:P.n_gvel]
    vel = np.zeros(P.n_gvel)
    for k in range(K - ne):
        new, old = np.flatnonzero(st == k), np.flatnonzero(st == k + ne)
        if new.size == old.size:
            vel[new] = vel_old[old]
    obs = lam_g[P.n_gvel:P.n_gvel + P.n_gobs]
    rest = lam_g[P.n_gvel + P.n_gobs:]
    obs = np.concatenate([obs[ne:], np.zeros(ne)])
    lx = np.asarray(lam_x, float).reshape(K, m)
    lx = np.vstack([lx[ne:], np.zeros((ne, m))]).ravel()
    return np.concatenate([vel, obs, rest]), lx


def record_run(resolved: dict) -> list[dict]:
    """Run Procedure 1 with ``resolved``'s planner and return every horizon problem it posed,
    with the shifted multipliers of the previous step's IPOPT solve where it has them
    (module docstring)."""
    from ..config import case_seed
    from ..planners.procedure import run_procedure
    from ..solvers import make_solver_factory
    from .ipopt import BenchIpopt

    inner = make_solver_factory(resolved)
    rec: list[dict] = []
    replicate = resolved["run"]["planner"] == "ipopt"
    state: dict = {"prev": None}  # (x, lam_g, lam_x, problem) of the previous step's IPOPT point
    stages: dict = {}  # id(problem) -> gvel_stages(problem)

    class Recorder:
        def __init__(self, prob):
            self.prob, self.solver = prob, inner(prob)
            self.replica = BenchIpopt(prob, resolved) if replicate else None

        @property
        def budget_s(self):  # the Procedure's budget is the planner's solver's, as in the run
            return self.solver.budget_s

        def solve(self, pvec, warm, rng, budget_s, record=False):
            # the bench's own bookkeeping never reaches the Procedure: whatever fails in it
            # (the recorded multipliers then stay empty), the planner's solve runs as without it
            warm_a = np.array([np.asarray(w, float) for w in warm])
            lam_g0, lam_x0 = np.zeros(0), np.zeros(0)
            prev, state["prev"] = state["prev"], None
            try:
                if prev is not None and len(warm_a) > 1:
                    x_p, lg, lx, P_p = prev
                    ne, m = P_p.vehicle.n_exec, P_p.m
                    if np.array_equal(np.concatenate([x_p[ne * m:], np.zeros(ne * m)]), warm_a[-1]):
                        if id(P_p) not in stages:
                            stages[id(P_p)] = gvel_stages(P_p)
                        lam_g0, lam_x0 = shift_duals(P_p, lg, lx, ne, stages[id(P_p)])
            except Exception:  # noqa: BLE001 - see above
                lam_g0, lam_x0 = np.zeros(0), np.zeros(0)
            rec.append({"kind": self.prob.kind, "pvec": np.array(pvec, float), "warm": warm_a,
                        "lam_g0": lam_g0, "lam_x0": lam_x0})
            out = self.solver.solve(pvec, warm, rng, budget_s, record)
            try:
                if self.replica is not None and out.x is not None and np.all(np.isfinite(out.x)):
                    with np.errstate(all="ignore"):
                        r = self.replica.run(primary_start(np.clip(warm_a, -1.0, 1.0)), pvec)
                    if np.array_equal(r.x, np.clip(out.x, -1.0, 1.0)) \
                            and np.all(np.isfinite(r.lam_g)) and np.all(np.isfinite(r.lam_x)):
                        state["prev"] = (r.x, r.lam_g, r.lam_x, self.prob)
            except Exception:  # noqa: BLE001 - see above
                state["prev"] = None
            return out

    run_procedure(resolved, Recorder, np.random.default_rng(case_seed(resolved)))
    return rec


def select_steps(rec: list[dict], nx: int, quota: int, early: int = 1) -> list[tuple[int, str]]:
    """Indices (and tags) of the problems kept from one run: the first ``early`` steps, the
    steps right after a waypoint switch, the first terminal step, then evenly spaced others."""
    chosen: dict[int, str] = {0: "first"}
    for k in range(1, min(early, len(rec))):
        chosen[k] = "early"
    prev_target = rec[0]["pvec"][nx:nx + 2]
    for k in range(1, len(rec)):
        tgt = rec[k]["pvec"][nx:nx + 2]
        if rec[k]["kind"] == "terminal" and rec[k - 1]["kind"] != "terminal":
            chosen.setdefault(k, "terminal")
        elif rec[k]["kind"] == "navigate" and not np.allclose(tgt, prev_target):
            chosen.setdefault(k, "switch")
        prev_target = tgt
    keep = sorted(chosen)
    if len(keep) > quota:  # too many switches: keep the first (early), the terminal, every other switch
        must = [k for k in keep if chosen[k] in ("first", "early", "terminal")]
        rest = [k for k in keep if k not in must]
        idx = np.linspace(0, len(rest) - 1, quota - len(must)).round().astype(int) if quota > len(must) else []
        keep = sorted(set(must) | {rest[i] for i in idx})
    others = [k for k in range(len(rec)) if k not in keep]
    if len(keep) < quota and others:
        idx = np.linspace(0, len(others) - 1, min(quota - len(keep), len(others))).round().astype(int)
        keep = sorted(set(keep) | {others[i] for i in idx})
    return [(k, chosen.get(k, "regular")) for k in keep]


def _hard_pose(terrain: str, spec) -> tuple[list[float], int]:
    """(pose, start index or -1) of a HARD_RUNS start: a pose, or (start index, heading turn)."""
    from ..config import load_terrain
    if len(spec) == 2:
        s = int(spec[0])
        x, y, psi = (float(v) for v in load_terrain(terrain).starts[s])
        psi = math.atan2(math.sin(psi + float(spec[1])), math.cos(psi + float(spec[1])))
        return [x, y, psi], s
    return [float(v) for v in spec], -1


def build_bank(runs=BANK_RUNS, log=print, hard_runs=()) -> Bank:
    """Record the bank: the main runs (terrain, vehicle, start, quota) and the hard runs of
    :data:`HARD_RUNS` form."""
    from ..vehicles import make_vehicle
    bank = Bank([], [])
    jobs = [("main", terrain, vehicle, f"s{start}", start, None, quota, 1) for terrain, vehicle, start, quota in runs]
    for terrain, vehicle, label, spec, quota in hard_runs:
        pose, s = _hard_pose(terrain, spec)
        jobs.append(("hard", terrain, vehicle, label, s, pose, quota, HARD_EARLY))
    for set_, terrain, vehicle, label, start, pose, quota, early in jobs:
        resolved = _resolved_case(terrain, vehicle, max(start, 0), pose=pose)
        t0 = time.perf_counter()
        rec = record_run(resolved)
        nx = make_vehicle(vehicle_from_resolved(resolved)).nx
        sel = select_steps(rec, nx, quota, early)
        ri = len(bank.runs)
        bank.runs.append(resolved)
        for k, tag in sel:
            r = rec[k]
            pid = f"{terrain}-{vehicle}-{label}-k{k:03d}"
            bank.problems.append(BankProblem(pid, vehicle, terrain, start, k, r["kind"], tag, ri, r["pvec"], r["warm"],
                                             set_, r["lam_g0"], r["lam_x0"]))
        n_d = sum(1 for r in rec if r["lam_g0"].size)
        log(f"bank: {terrain}-{vehicle}-{label}: {len(rec)} horizon problems in {time.perf_counter() - t0:.1f} s "
            f"({n_d} with the previous step's multipliers), kept {len(sel)}")
    return bank


def save_bank(bank: Bank, path: Path) -> None:
    arrays = {}
    meta = []
    for i, p in enumerate(bank.problems):
        arrays[f"pvec_{i}"] = p.pvec
        arrays[f"warm_{i}"] = p.warm
        arrays[f"lamg_{i}"] = np.asarray(p.lam_g0, float)
        arrays[f"lamx_{i}"] = np.asarray(p.lam_x0, float)
        meta.append({k: getattr(p, k) for k in ("problem", "vehicle", "terrain", "start", "step", "kind", "tag", "run", "set")})
    arrays["meta"] = np.array(json.dumps({"runs": bank.runs, "problems": meta, "layout": bank.layout}, default=float))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def load_bank(path: Path) -> Bank:
    try:
        z = np.load(path, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        probs = []
        for i, m in enumerate(meta["problems"]):
            extra = {}
            if f"lamg_{i}" in z.files:  # layout 3
                extra = {"lam_g0": z[f"lamg_{i}"], "lam_x0": z[f"lamx_{i}"]}
            probs.append(BankProblem(**m, pvec=z[f"pvec_{i}"], warm=z[f"warm_{i}"], **extra))
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ConfigError(path, "bank", f"unreadable ({type(exc).__name__}: {exc}); rebuild it with --rebuild-bank") from None
    return Bank(meta["runs"], probs, int(meta.get("layout", 1)))


def primary_start(warm: np.ndarray) -> np.ndarray:
    """The start a warm-started solver uses: the shifted previous solution if given, else the backup."""
    return warm[-1] if len(warm) > 1 else warm[0]


#: problems per vehicle and set that ``--quick`` keeps from a recorded bank
QUICK_KEEP = {"main": 4, "hard": 2}


def _quick_subset(bank: Bank) -> Bank:
    keep, seen = [], {}
    for p in bank.problems:
        key = (p.set, p.vehicle)
        if seen.get(key, 0) < QUICK_KEEP.get(p.set, 0):
            keep.append(p)
            seen[key] = seen.get(key, 0) + 1
    return Bank(bank.runs, keep, bank.layout)
