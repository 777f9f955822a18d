"""Conformance battery every planner must pass (SPEC §4–§6), parametrised over planners.

In the manner of optuna's sampler test battery: one module-scoped fixture builds (and
caches) a planner run for a given planner, vehicle and variant, and many small tests check
one contract each on it:

(a) output shape: trajectory.csv has exactly the SPEC §6 columns, one row per sub-step h,
    times strictly increasing by h from 0, the first row the configured start at rest;
    steps.csv has the required columns, one row per receding-horizon step;
(b) safety: the independent verifier (``verify_run`` on the written run folder) finds
    consistent dynamics and no collision for every planner; bounds pass for ndp and ipopt
    and are reported (never failed) for dsp (SPEC §4.4);
(c) determinism: the same seed gives a byte-identical trajectory.csv;
(d) wall-clock budget: with a per-solve budget of 1 ms the run of ndp and of ipopt (dsp has no
    budget) still completes safely, and every solve stops on its budget after less work than
    any solve of the same planner's run without it (counted in iterations and evaluations, not
    timed: a count does not stretch on a loaded machine);
(e) progress toward the goal.

Runs are on terrain ``quick`` with a short Tp (UWV 6 s, ASV 15 s) and a small CNO
(4 particles, 2 iterations), each run once per module (16 runs: 3 planners x 2 vehicles,
a repeat of each, and ndp / ipopt with a tiny budget).
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from neuroplan.config import (
    Experiment,
    case_seed,
    load_terrain,
    load_vehicle,
    resolve_case,
    run_id,
    vehicle_from_resolved,
)
from neuroplan.planners import procedure
from neuroplan.planners.dsp import run_dsp
from neuroplan.planners.procedure import RunOutput, run_procedure
from neuroplan.problems import HorizonProblem
from neuroplan.results import (
    STEPS_COLUMNS,
    TRAJECTORY_COLUMNS,
    compute_metrics,
    read_run,
    to_plain,
    write_run_folder,
)
from neuroplan.solvers import make_solver_factory
from neuroplan.vehicles import Vehicle, make_vehicle
from neuroplan.verify import VerifyResult, verify_run

#: 16 closed-loop runs (3 planners x 2 vehicles, repeats, tiny budgets): make test-slow, which CI runs
#: after make test
pytestmark = pytest.mark.slow

PLANNERS = ["ndp", "dsp", "ipopt"]
VEHICLES = ["uwv", "asv"]
#: planners that solve horizon problems within a wall-clock budget (dsp has none)
BUDGETED = ("ndp", "ipopt")
TP = {"uwv": 6.0, "asv": 15.0}
OVERRIDES = {"cno.particles": 4, "cno.max_iterations": 2}
TINY_BUDGET_S = 1e-3


@dataclass
class PlannerRun:
    planner: str
    vehicle_name: str
    variant: str
    resolved: dict
    out: RunOutput
    run_dir: Path
    metrics: dict
    verify: VerifyResult
    V: Vehicle
    seconds: float

    @property
    def traj(self) -> pd.DataFrame:
        return self.out.trajectory

    @property
    def steps(self) -> pd.DataFrame:
        return self.out.steps


def _resolved(planner: str, vehicle: str) -> dict:
    t, v = load_terrain("quick"), load_vehicle(vehicle)
    ov = {**OVERRIDES, "horizon.Tp": TP[vehicle]}
    exp = Experiment("contract", (t,), ("quick",), (v,), (planner,), None, (0,), Path("/tmp"), ov)
    return resolve_case(exp, t, v, planner, 0, 0)


def _execute(planner: str, vehicle: str, variant: str, tmp: Path) -> PlannerRun:
    resolved = _resolved(planner, vehicle)
    if variant == "tiny":
        resolved = copy.deepcopy(resolved)
        resolved["cno"]["budget_s"] = TINY_BUDGET_S
        resolved["ipopt"]["budget_s"] = TINY_BUDGET_S
        # the input-rate term (revision 2) measures the jump from the input executed last, so J
        # is no longer monotone along the backups; the J-decrease check below is for S = 0
        resolved["problem"]["S"] = 0.0
        resolved["problem"]["S_terminal"] = 0.0
    # the generator exactly as runner.run_case seeds it
    rng = np.random.default_rng(case_seed(resolved))
    t0 = time.perf_counter()
    if planner == "dsp":
        out = run_dsp(resolved, rng)
    else:
        out = run_procedure(resolved, make_solver_factory(resolved), rng)
    seconds = time.perf_counter() - t0
    metrics = compute_metrics(resolved, out.trajectory, out.steps, out.wall_time_s)
    run_dir = write_run_folder(tmp / run_id(resolved), resolved, out.trajectory, out.steps, out.neurons, metrics)
    V = make_vehicle(vehicle_from_resolved(resolved))
    return PlannerRun(planner, vehicle, variant, resolved, out, Path(run_dir), metrics, verify_run(run_dir), V, seconds)


@pytest.fixture(scope="module")
def planner_runs(tmp_path_factory):
    """``get(planner, vehicle, variant='base'|'repeat'|'tiny') -> PlannerRun``, each built once.

    Building the two horizon problems of a run (CasADi graphs, Hessian, loading the compiled
    functions) costs 3 s (UWV) to 7 s (ASV), far more than solving them here, so while this
    module runs the Procedure's ``HorizonProblem`` is memoised on (vehicle spec, problem
    config, beta, kind, sizes): a problem is a pure function of those and keeps no per-run
    state. The first run of each vehicle builds its problems afresh; the repeat and tiny-budget
    runs reuse them, so the determinism test also shows that reuse changes nothing.
    """
    cache: dict[tuple[str, str, str], PlannerRun] = {}
    problems: dict[tuple, HorizonProblem] = {}

    def shared_problem(vehicle, problem_cfg, beta, kind="navigate", **sizes):
        key = (json.dumps(to_plain(vehicle.spec.to_dict()), sort_keys=True), json.dumps(to_plain(problem_cfg), sort_keys=True),
               float(beta), kind, tuple(sorted(sizes.items())))
        if key not in problems:
            problems[key] = HorizonProblem(vehicle, problem_cfg, beta, kind, **sizes)
        return problems[key]

    def get(planner: str, vehicle: str, variant: str = "base") -> PlannerRun:
        key = (planner, vehicle, variant)
        if key not in cache:
            cache[key] = _execute(planner, vehicle, variant, tmp_path_factory.mktemp(f"{planner}-{vehicle}-{variant}"))
        return cache[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(procedure, "HorizonProblem", shared_problem)
        yield get


@pytest.fixture(params=PLANNERS)
def planner(request) -> str:
    return request.param


@pytest.fixture(params=VEHICLES)
def vehicle(request) -> str:
    return request.param


@pytest.fixture
def run(planner_runs, planner, vehicle) -> PlannerRun:
    return planner_runs(planner, vehicle)


def _goal_distance(r: PlannerRun, row: int) -> float:
    goal = np.asarray(r.resolved["terrain"]["goal"], float)
    z = r.traj.iloc[row]
    return float(np.hypot(z.x - goal[0], z.y - goal[1]))


def _check_output_shape(r: PlannerRun) -> None:
    cols = TRAJECTORY_COLUMNS[r.V.model]
    assert tuple(r.traj.columns) == cols
    header = (r.run_dir / "trajectory.csv").read_text().splitlines()[0]
    assert header == ",".join(cols)
    t = r.traj["t"].to_numpy(float)
    assert t[0] == 0.0
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(np.diff(t), r.V.h, rtol=0, atol=1e-9)
    # one row per executed sub-step (+ the final state), Tc / h sub-steps per step
    assert len(r.traj) == len(r.steps) * r.V.n_exec + 1
    assert t[-1] <= r.V.Tp + 1e-9


# ============================================================================ (a) output shape
def test_trajectory_has_exactly_the_spec_columns(run):
    cols = TRAJECTORY_COLUMNS[run.V.model]
    assert tuple(run.traj.columns) == cols
    assert (run.run_dir / "trajectory.csv").read_text().splitlines()[0] == ",".join(cols)
    back = read_run(run.run_dir).trajectory
    assert tuple(back.columns) == cols
    pd.testing.assert_frame_equal(back, run.traj, check_dtype=False)
    assert np.all(np.isfinite(run.traj.iloc[:-1].to_numpy(float)))


def test_one_row_per_substep_times_increase_by_h(run):
    _check_output_shape(run)


def test_first_row_is_the_start_at_rest(run):
    start = np.asarray(run.resolved["terrain"]["starts"][0], float)
    row = run.traj.iloc[0].to_numpy(float)
    np.testing.assert_allclose(row[1:4], start, rtol=0, atol=1e-12)
    assert np.all(row[4:4 + run.V.nv] == 0.0)


def test_steps_csv_one_row_per_step(run):
    steps = read_run(run.run_dir).steps
    assert tuple(steps.columns[:len(STEPS_COLUMNS)]) == STEPS_COLUMNS
    assert len(steps) == len(run.steps) >= 1
    # one row per receding-horizon step, at t = k Tc
    np.testing.assert_allclose(steps["t"].to_numpy(float), np.arange(len(steps)) * run.V.Tc, rtol=0, atol=1e-9)
    assert set(steps["phase"]) <= {"navigation", "terminal", "hold"}
    phase = steps["phase"].to_numpy(str)
    terminal = phase != "navigation"
    assert not np.any(terminal[:-1] & ~terminal[1:]), "the terminal phase, once entered, is never left"
    hold = phase == "hold"
    if hold.any():  # only Procedure 1 holds (procedure.hold_at_goal): at the goal, or on the way to rest there at Tp
        assert run.planner != "dsp"
        assert run.metrics["success"] or float(run.traj["t"].iloc[-1]) >= run.V.Tp - 1e-9
        assert steps["accepted"][hold].astype(str).eq("True").all()
        assert steps["solve_time_s"][hold].isna().all() and (steps["iterations"][hold] == 0).all()
    wp = steps["waypoint"].to_numpy()
    assert np.all(wp >= 1) and np.all(np.diff(wp) >= 0)
    solved = steps[~hold]
    assert np.all(np.isfinite(solved["solve_time_s"])) and np.all(solved["solve_time_s"] >= 0)
    assert np.all(solved["iterations"] >= 1) and np.all(solved["evaluations"] >= 1)
    assert set(steps["accepted"].astype(str)) <= {"True", "False"}


def test_run_ends_at_tp_or_on_success(run):
    t_end = float(run.traj["t"].iloc[-1])
    assert t_end <= run.V.Tp + 1e-9
    if t_end < run.V.Tp - 1e-9:
        assert run.metrics["success"], "a run may stop before Tp only at the goal"


def test_metrics_count_fallbacks(run):
    assert run.metrics["n_steps"] == len(run.steps)
    assert run.metrics["fallbacks"] == int((~run.steps["accepted"].astype(bool)).sum())


# ============================================================================ (b) safety
def test_dynamics_consistent(run):
    v = run.verify
    assert v.dynamics_ok, v.messages
    assert v.start_error <= 1e-12


def test_collision_free(run):
    v = run.verify
    assert v.collisions_ok, v.messages
    assert v.min_clearance_m >= 0.0


def test_bounds(run):
    v = run.verify
    if run.planner == "dsp":
        # DSP does not enforce bounds and never clips its inputs (SPEC §4.4): on quick it breaks
        # them (measured max input ratio 1.25 UWV, 1.37 ASV), and they are reported, not failed
        over = max(v.max_input_ratio, v.max_velocity_ratio) > 1.0 + 1e-9
        assert over and v.bounds_status == "reported", v.messages
    else:
        assert v.bounds_status == "pass", v.messages
        assert v.max_input_ratio <= 1.0 and v.max_velocity_ratio <= 1.0


def test_accepted_plans_are_feasible(run):
    s = run.steps
    acc = s["accepted"].astype(bool)
    assert set(s.loc[acc, "reason"]) <= {""}
    assert (s.loc[~acc, "reason"] != "").all()
    if run.planner in BUDGETED:
        feas_tol = float(run.resolved["cno"]["feas_tol"])
        assert (s.loc[acc, "max_violation"] <= feas_tol).all()


# ============================================================================ (c) determinism
def test_same_seed_same_bytes(planner_runs, planner, vehicle):
    a, b = planner_runs(planner, vehicle), planner_runs(planner, vehicle, "repeat")
    assert a.run_dir.name == b.run_dir.name  # same resolved config, same run id
    assert (a.run_dir / "trajectory.csv").read_bytes() == (b.run_dir / "trajectory.csv").read_bytes()
    pd.testing.assert_frame_equal(a.steps.drop(columns=["solve_time_s"]), b.steps.drop(columns=["solve_time_s"]))
    assert a.out.neurons.keys() == b.out.neurons.keys()
    for k in a.out.neurons:
        assert np.array_equal(a.out.neurons[k], b.out.neurons[k]), k


# ============================================================================ (d) budget
@pytest.fixture(params=BUDGETED)
def budgeted(request) -> str:
    return request.param


@pytest.fixture
def tiny(planner_runs, budgeted, vehicle) -> PlannerRun:
    return planner_runs(budgeted, vehicle, "tiny")


def test_tiny_budget_run_completes(tiny):
    _check_output_shape(tiny)
    t_end = float(tiny.traj["t"].iloc[-1])
    assert t_end >= tiny.V.Tp - 1e-9 or tiny.metrics["success"]


def test_tiny_budget_run_is_safe(tiny):
    v = tiny.verify
    assert v.dynamics_ok and v.collisions_ok and v.bounds_status == "pass", v.messages


def test_tiny_budget_accepts_only_feasible_plans(tiny):
    s = tiny.steps
    acc = s["accepted"].astype(bool)
    assert (s.loc[acc, "max_violation"] <= float(tiny.resolved["cno"]["feas_tol"])).all()
    assert set(s.loc[acc, "reason"]) <= {""}
    if tiny.planner == "ndp":
        assert s["timed_out"].astype(bool).any(), "the 1 ms budget never bit"


def test_tiny_budget_cuts_the_work(planner_runs, tiny):
    """Every solve stops on the 1 ms budget (timed_out) after less work than any solve of the
    run with the default budget (20 s, never spent here): ndp after 1 CNO iteration of the 2
    and fewer model evaluations (measured 4-10 against 73-110 on the UWV), ipopt before its
    iterations (0 against 13-38). Counts, not times: on a loaded machine the budget is spent
    after less work, never more, and a planner that ignored its budget would do the base run's."""
    solved = tiny.steps[tiny.steps["phase"] != "hold"]  # a hold solves nothing
    base = planner_runs(tiny.planner, tiny.vehicle_name)
    base = base.steps[base.steps["phase"] != "hold"]
    assert len(solved) and solved["timed_out"].astype(bool).all(), solved[["t", "timed_out", "iterations"]]
    assert not base["timed_out"].astype(bool).any()
    assert solved["iterations"].max() < base["iterations"].min(), (solved["iterations"].tolist(), base["iterations"].tolist())
    if tiny.planner == "ndp":
        assert solved["evaluations"].max() < base["evaluations"].min(), (solved["evaluations"].tolist(),
                                                                          base["evaluations"].tolist())


def test_tiny_budget_still_makes_progress(tiny):
    # the backup's auxiliary control alone carries the vehicle (slowly: UWV 0.4 m in 6 s,
    # ASV 0.9 m in 15 s on quick), and the objective of every step's plan decreases
    d0, d1 = _goal_distance(tiny, 0), _goal_distance(tiny, -1)
    assert d1 < d0 - 0.2, f"distance to the goal {d0:.3f} -> {d1:.3f} m"
    s = tiny.steps[tiny.steps["phase"] != "hold"]  # a hold has no plan, no objective
    same_wp = (s["waypoint"].diff() == 0).to_numpy()[1:]
    dJ = np.diff(s["objective"].to_numpy(float))
    assert np.all(dJ[same_wp] < 0), s[["t", "waypoint", "objective", "accepted", "reason"]]


# ============================================================================ (e) progress
def test_progress_toward_goal(run):
    d0, d1 = _goal_distance(run, 0), _goal_distance(run, -1)
    assert d1 < 0.5 * d0, f"distance to the goal {d0:.3f} -> {d1:.3f} m"
    # and the run moved (no planner may just sit at the start)
    assert run.metrics["path_length_m"] > 0.5 * d0
