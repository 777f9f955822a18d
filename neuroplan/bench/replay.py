"""``neuroplan replay``: a run's own horizon problems solved again by the other planner's solver.

The bench compares solvers on a bank of recorded problems; this compares them along one run.
:func:`replay_run` runs Procedure 1 again from a run folder's resolved ``config.yaml`` with the
run's own solver and random stream, so it executes what the run executed (checked: the
trajectory and the objectives of steps.csv come out identical, ``reproduced``; a run made by
other code may part from them, and then every row still compares the two solvers on the
problems the replay posed). At every step that solves a problem, the other planner's solver
(``ndp``: CNO; ``ipopt``: the IPOPT planner's warm-started IPOPT) solves the same problem
(the same parameter vector and warm starts), with its own budget and a random stream of
its own (so the run's stream is untouched), and its plan is put to Procedure 1's acceptance
test at the same state. Nothing the other solver returns is executed. The other solver's
settings are those of the run's config.yaml (its ``cno`` or ``ipopt`` section, resolved with
the run). Both solvers stop on wall-clock budgets too, each on its own (the run's solver on
the run's, as in the run): a step where the run's solver ran out of its budget (steps.csv
``timed_out``) depends on the machine's speed, and a replay through it may part from the run.

What this tells a user: whether a run's solver found worse plans than the alternative on
the run's own problems, or as good ones and the runs parted for another reason (two local
optima of J, one nearer the goal). ``<run_id>.csv`` of the replay, one row per solving step:
``t, phase, waypoint``, the run's ``accepted, objective, feasible, solve_time_s`` (its own
solve alone, timed in the replay) and the
other solver's ``other_accepted, other_reason, other_objective, other_feasible,
other_solve_time_s``, and ``gap`` = (objective - other_objective) / max(|other_objective|, 1)
where both plans pass the acceptance test (positive: the other solver's plan is better).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConfigError, case_seed, terrain_from_resolved, vehicle_from_resolved
from ..planners.common import PHASE_HOLD
from ..planners.procedure import guarded_solve, plan_verdict, procedure_checker, run_procedure
from ..results.io import Run, read_run
from ..solvers import make_solver_factory
from ..vehicles import make_vehicle

#: the planners whose runs solve horizon problems, and so can be replayed
SOLVING_PLANNERS = ("ndp", "ipopt")
#: relative objective difference below which two plans count as equally good
SAME_REL = 1e-3

STEP_COLUMNS = ("t", "phase", "waypoint", "accepted", "objective", "feasible", "solve_time_s",
                "other_accepted", "other_reason", "other_objective", "other_feasible", "other_solve_time_s", "gap")


@dataclass
class Replay:
    run_id: str
    planner: str
    other: str
    steps: pd.DataFrame  # STEP_COLUMNS
    reproduced: bool  # the replay executed the run's trajectory and objectives exactly

    def summary(self) -> dict:
        """One row of the summary table (counts over the solving steps)."""
        s = self.steps
        both = s["accepted"].to_numpy(bool) & s["other_accepted"].to_numpy(bool)
        gap = s["gap"].to_numpy(float)
        return {"run_id": self.run_id, "planner": self.planner, "other": self.other, "reproduced": self.reproduced,
                "steps": int(len(s)), "accepted": int(s["accepted"].sum()), "other_accepted": int(s["other_accepted"].sum()),
                "other_better": int(np.sum(both & (gap > SAME_REL))), "same": int(np.sum(both & (np.abs(gap) <= SAME_REL))),
                "run_better": int(np.sum(both & (gap < -SAME_REL))),
                "largest_gap": float(np.max(gap[both])) if both.any() else float("nan"),
                "solve_time_median_s": float(np.median(s["solve_time_s"])) if len(s) else float("nan"),
                "other_solve_time_median_s": float(np.median(s["other_solve_time_s"])) if len(s) else float("nan")}


#: the sections of a resolved run config that Procedure 1 and both solvers read
READ_SECTIONS = ("geometry", "problem", "procedure", "neuro", "cno", "ipopt")


def _check_run_config(resolved: dict, cfg_file: Path) -> None:
    """``ConfigError`` naming the first key that today's Procedure or solvers read and the run's
    config.yaml lacks (a run folder made by another version of neuroplan). The ``ipopt`` section
    of a run that is not IPOPT's was not read by the run: its missing keys are taken from
    today's defaults (:func:`_other_config`)."""
    from ..config import load_defaults
    defaults = load_defaults()
    for sec in READ_SECTIONS:
        if sec == "ipopt" and resolved.get("run", {}).get("planner") != "ipopt":
            continue
        have = resolved.get(sec)
        if not isinstance(have, dict):
            raise ConfigError(cfg_file, sec, "missing or not a mapping (a run folder made by another version?)")
        for key in defaults.get(sec, {}):
            if key not in have:
                raise ConfigError(cfg_file, f"{sec}.{key}", "missing (a run folder made by another version?)")


def _other_config(resolved: dict, other: str) -> dict:
    from ..config import load_defaults
    out = copy.deepcopy(resolved)
    out["run"]["planner"] = other
    if other == "ipopt":  # keys the run did not read (an ndp run of an older version): today's defaults
        out["ipopt"] = {**load_defaults()["ipopt"], **(out.get("ipopt") or {})}
    return out


def _checked(run: Run, other: str | None) -> str:
    """The other solver for ``run`` (default: the planner it did not use); ``ConfigError`` for
    a run that solves no horizon problems, an unknown solver or a config.yaml lacking a key."""
    cfg_file = run.path / "config.yaml"
    planner = str(run.config["run"].get("planner"))
    if planner not in SOLVING_PLANNERS:
        raise ConfigError(cfg_file, "run.planner", f"{planner!r} solves no horizon problems (replay needs ndp or ipopt)")
    other = other if other is not None else ("ipopt" if planner == "ndp" else "ndp")
    if other not in SOLVING_PLANNERS:
        raise ConfigError(None, "--solver", f"{other!r} is not a horizon-problem solver (expected ndp or ipopt)")
    _check_run_config(run.config, cfg_file)
    return other


def replay_run(run_dir: str | Path | Run, other: str | None = None) -> Replay:
    """Replay one complete run folder (or a :class:`Run` read from one) of an ``ndp`` or
    ``ipopt`` run with ``other`` (default: the other of the two) beside its own solver (module
    docstring). ``ConfigError`` for a folder that is not such a run or an unknown solver."""
    run = run_dir if isinstance(run_dir, Run) else read_run(run_dir)
    other = _checked(run, other)
    resolved = run.config
    other_cfg = _other_config(resolved, other)
    own, alt = make_solver_factory(resolved), make_solver_factory(other_cfg)
    alt_budget = float(other_cfg["cno"]["budget_s"] if other == "ndp" else other_cfg["ipopt"]["budget_s"])
    # the other solver's stream: its own, seeded by the case (the run's stream stays the run's)
    alt_rng = np.random.default_rng(np.random.SeedSequence(case_seed(resolved).entropy, spawn_key=(1,)))
    problems: dict = {}
    pending: list = []

    class Pair:
        def __init__(self, prob):
            problems[prob.kind] = prob
            self.own, self.alt = own(prob), alt(prob)

        @property
        def budget_s(self):
            # the Procedure's budget per solve is the run's solver's own (cno.budget_s,
            # ipopt.budget_s), as in the run; without it the Procedure falls back on one control
            # period (Tc), and the run's solver, cut short on a loaded machine, parts from the run
            return self.own.budget_s  # AttributeError: the Procedure's fallback, as in the run

        def solve(self, pvec, warm, rng, budget_s, record=False):
            # the other solver first, on copies of the warm starts and with its own stream: the
            # run's solver then gets exactly what it got in the run
            t0 = time.perf_counter()
            o = guarded_solve(self.alt, np.array(pvec, float), [np.array(w, float) for w in warm], alt_rng,
                              alt_budget, False)
            entry = {"res": o, "time": time.perf_counter() - t0, "own_feasible": False, "own_time": float("nan")}
            pending.append(entry)
            t1 = time.perf_counter()
            out = self.own.solve(pvec, warm, rng, budget_s, record)
            entry["own_time"] = time.perf_counter() - t1  # the Procedure's clock holds both solves
            entry["own_feasible"] = bool(out.feasible)
            return out

    V = make_vehicle(vehicle_from_resolved(resolved))
    checker = procedure_checker(resolved, V, terrain_from_resolved(resolved))
    pcfg, beta = resolved["problem"], float(resolved["geometry"]["beta"])
    feas_tol = float(resolved["cno"]["feas_tol"])
    rows: list[dict] = []

    def hook(info):
        e = pending.pop()
        prob = problems[info["ctx"].kind]
        x, _, _, reason = plan_verdict(e["res"], prob, V, info["z"], info["ctx"], checker, pcfg, beta, feas_tol)
        # J does not depend on the parameters' f_scale: the objective steps.csv reports
        obj = float(prob.objective(x, info["pvec"])) if x is not None else float("nan")
        rows.append({"other_accepted": not reason, "other_reason": reason, "other_objective": obj,
                     "other_feasible": bool(e["res"].feasible), "other_solve_time_s": e["time"],
                     "feasible": e["own_feasible"], "own_time": e["own_time"]})

    out = run_procedure(resolved, Pair, np.random.default_rng(case_seed(resolved)), step_hook=hook)
    st = out.steps[out.steps["phase"].astype(str) != PHASE_HOLD].reset_index(drop=True)
    cols = ["other_accepted", "other_reason", "other_objective", "other_feasible", "other_solve_time_s", "feasible",
            "own_time"]
    steps = pd.concat([st[["t", "phase", "waypoint", "accepted", "objective"]], pd.DataFrame(rows, columns=cols)], axis=1)
    steps["solve_time_s"] = steps.pop("own_time")
    both = steps["accepted"].to_numpy(bool) & steps["other_accepted"].to_numpy(bool)
    j, jo = steps["objective"].to_numpy(float), steps["other_objective"].to_numpy(float)
    steps["gap"] = np.where(both, (j - jo) / np.maximum(np.abs(jo), 1.0), np.nan)
    steps = steps[list(STEP_COLUMNS)]
    saved = run.steps
    same_traj = (out.trajectory.shape == run.trajectory.shape
                 and np.array_equal(out.trajectory.to_numpy(float), run.trajectory.to_numpy(float), equal_nan=True))
    a = pd.to_numeric(saved["objective"], errors="coerce").to_numpy(float)
    b = pd.to_numeric(out.steps["objective"], errors="coerce").to_numpy(float)
    same_obj = a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    return Replay(run.run_id, str(resolved["run"]["planner"]), other, steps, same_traj and same_obj)


def replay_command(paths: list[Path], other: str | None, out: Path) -> int:
    """``neuroplan replay``: replay every ndp/ipopt run named by ``paths`` (run or experiment
    folders; DSP runs inside an experiment folder are skipped), write ``out/<run_id>.csv`` per
    run and ``out/summary.csv`` once every replay is done, print the summary."""
    from ..verify import collect_run_dirs
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(out, "--out", "exists and is not a folder")
    dirs = collect_run_dirs(list(paths))
    runs = []
    for d in dirs:  # bad input is refused before anything is solved or written
        r = read_run(d)
        if str(r.config["run"].get("planner")) in SOLVING_PLANNERS or len(dirs) == 1:
            _checked(r, other)
            runs.append(r)
    if not runs:
        raise ConfigError(paths[0], "run_dir", "no ndp or ipopt runs to replay")
    replays = [replay_run(r, other) for r in runs]
    out.mkdir(parents=True, exist_ok=True)
    for rep in replays:
        rep.steps.to_csv(out / f"{rep.run_id}.csv", index=False)
    table = pd.DataFrame([rep.summary() for rep in replays])
    table.to_csv(out / "summary.csv", index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(table.drop(columns=["planner"]).to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print(f"{len(runs)} run(s) replayed; {int((~table['reproduced']).sum())} did not reproduce their run; "
          f"wrote {out}")
    return 0
