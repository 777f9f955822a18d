"""The bank of horizon problems recorded from closed-loop runs of Procedure 1 (see the
package docstring): recording, selection of steps, saving and loading."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError, vehicle_from_resolved

#: runs the bank is recorded from: (terrain, vehicle, start, problems kept)
BANK_RUNS = (("a", "uwv", 0, 10), ("a", "uwv", 1, 10), ("b", "uwv", 0, 10), ("b", "uwv", 1, 10),
             ("d", "asv", 0, 20), ("d", "asv", 1, 20))


QUICK_RUNS = (("a", "uwv", 0, 4), ("d", "asv", 0, 4))


@dataclass
class BankProblem:
    problem: str
    vehicle: str
    terrain: str
    start: int
    step: int
    kind: str  # navigate | terminal
    tag: str  # first | switch | terminal | regular
    run: int  # index into Bank.runs
    pvec: np.ndarray
    warm: np.ndarray  # (n_warm, n)


#: layout of the recorded parameter vectors: 2 since problem (4) gained (4f), (4g) and the
#: input rate (issue 13); a bank of another layout is recorded again
BANK_LAYOUT = 2


@dataclass
class Bank:
    runs: list  # resolved run configs the problems came from
    problems: list
    layout: int = BANK_LAYOUT


def _resolved_case(terrain: str, vehicle: str, start: int, planner: str = "ipopt", overrides: dict | None = None) -> dict:
    from ..config import Experiment, load_defaults, load_terrain, load_vehicle, resolve_case
    exp = Experiment(name="bench", terrains=(load_terrain(terrain),), terrain_refs=(terrain,),
                     vehicles=(load_vehicle(vehicle),), planners=(planner,), starts=(start,), seeds=(0,),
                     output=Path("results"), overrides=dict(overrides or {}), source="<bench>")
    return resolve_case(exp, exp.terrains[0], exp.vehicles[0], planner, start, 0, None, load_defaults())


def record_run(resolved: dict) -> list[dict]:
    """Run Procedure 1 with ``resolved``'s planner and return every horizon problem it posed."""
    from ..config import case_seed
    from ..planners.procedure import run_procedure
    from ..solvers import make_solver_factory

    inner = make_solver_factory(resolved)
    rec: list[dict] = []

    class Recorder:
        def __init__(self, prob):
            self.prob, self.solver = prob, inner(prob)

        def solve(self, pvec, warm, rng, budget_s, record=False):
            rec.append({"kind": self.prob.kind, "pvec": np.array(pvec, float),
                        "warm": np.array([np.asarray(w, float) for w in warm])})
            return self.solver.solve(pvec, warm, rng, budget_s, record)

    run_procedure(resolved, Recorder, np.random.default_rng(case_seed(resolved)))
    return rec


def select_steps(rec: list[dict], nx: int, quota: int) -> list[tuple[int, str]]:
    """Indices (and tags) of the problems kept from one run: the first step, the steps right
    after a waypoint switch, the first terminal step, then evenly spaced others."""
    chosen: dict[int, str] = {0: "first"}
    prev_target = rec[0]["pvec"][nx:nx + 2]
    for k in range(1, len(rec)):
        tgt = rec[k]["pvec"][nx:nx + 2]
        if rec[k]["kind"] == "terminal" and rec[k - 1]["kind"] != "terminal":
            chosen.setdefault(k, "terminal")
        elif rec[k]["kind"] == "navigate" and not np.allclose(tgt, prev_target):
            chosen.setdefault(k, "switch")
        prev_target = tgt
    keep = sorted(chosen)
    if len(keep) > quota:  # too many switches: keep the first, the terminal, every other switch
        must = [k for k in keep if chosen[k] in ("first", "terminal")]
        rest = [k for k in keep if k not in must]
        idx = np.linspace(0, len(rest) - 1, quota - len(must)).round().astype(int) if quota > len(must) else []
        keep = sorted(set(must) | {rest[i] for i in idx})
    others = [k for k in range(len(rec)) if k not in keep]
    if len(keep) < quota and others:
        idx = np.linspace(0, len(others) - 1, min(quota - len(keep), len(others))).round().astype(int)
        keep = sorted(set(keep) | {others[i] for i in idx})
    return [(k, chosen.get(k, "regular")) for k in keep]


def build_bank(runs=BANK_RUNS, log=print) -> Bank:
    from ..vehicles import make_vehicle
    bank = Bank([], [])
    for terrain, vehicle, start, quota in runs:
        resolved = _resolved_case(terrain, vehicle, start)
        t0 = time.perf_counter()
        rec = record_run(resolved)
        nx = make_vehicle(vehicle_from_resolved(resolved)).nx
        sel = select_steps(rec, nx, quota)
        ri = len(bank.runs)
        bank.runs.append(resolved)
        for k, tag in sel:
            r = rec[k]
            pid = f"{terrain}-{vehicle}-s{start}-k{k:03d}"
            bank.problems.append(BankProblem(pid, vehicle, terrain, start, k, r["kind"], tag, ri, r["pvec"], r["warm"]))
        log(f"bank: {terrain}-{vehicle}-s{start}: {len(rec)} horizon problems in {time.perf_counter() - t0:.1f} s, kept {len(sel)}")
    return bank


def save_bank(bank: Bank, path: Path) -> None:
    arrays = {}
    meta = []
    for i, p in enumerate(bank.problems):
        arrays[f"pvec_{i}"] = p.pvec
        arrays[f"warm_{i}"] = p.warm
        meta.append({k: getattr(p, k) for k in ("problem", "vehicle", "terrain", "start", "step", "kind", "tag", "run")})
    arrays["meta"] = np.array(json.dumps({"runs": bank.runs, "problems": meta, "layout": bank.layout}, default=float))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def load_bank(path: Path) -> Bank:
    try:
        z = np.load(path, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        probs = [BankProblem(**m, pvec=z[f"pvec_{i}"], warm=z[f"warm_{i}"]) for i, m in enumerate(meta["problems"])]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ConfigError(path, "bank", f"unreadable ({type(exc).__name__}: {exc}); rebuild it with --rebuild-bank") from None
    return Bank(meta["runs"], probs, int(meta.get("layout", 1)))


def primary_start(warm: np.ndarray) -> np.ndarray:
    """The start a warm-started solver uses: the shifted previous solution if given, else the backup."""
    return warm[-1] if len(warm) > 1 else warm[0]


def _quick_subset(bank: Bank) -> Bank:
    keep, seen = [], {}
    for p in bank.problems:
        if seen.get(p.vehicle, 0) < 4:
            keep.append(p)
            seen[p.vehicle] = seen.get(p.vehicle, 0) + 1
    return Bank(bank.runs, keep, bank.layout)
