"""The conformance battery (issue 36 item 3, SPEC §10): every built-in passes it, and it fails,
with a clear message, on broken plugins.

The built-ins run the battery's pytest classes (neuroplan.testing.pytest_battery) exactly as
a plugin's own tests would: solvers cno and ipopt, planners ndp, ipopt and dsp, vehicles uwv
and asv, on the battery's tiny cases (terrain quick, Tp 6 s, CNO with 4 particles and 2
iterations; NEUROPLAN_JIT=0, so IPOPT runs interpreted and compiles nothing).

Three broken solver plugins each break one contract and only that one (they pass the other
checks): ``Jittery`` draws from an unseeded generator (not deterministic), ``Flattering``
reports violation 0 and feasible for whatever it returns (under-reports its violation),
``Dawdler`` works past its budget (ignores it). A broken planner plugin (``Wobbly``,
registered through a faked distribution as in tests/test_plugins.py) jitters its inputs from
the wall clock: the planner battery's byte-identity check fails on it.

The budget checks judge a call by its CPU time (and by its wall time only past 10 x the limit),
so that a loaded machine cannot fail a call that keeps its budget: a solver and a planner that
work past their budgets fail them, one that sleeps far past fails, and one that is merely slow
in wall time (sleeps 1 s, as a call waiting for a CPU on a loaded machine would) passes.
"""

from __future__ import annotations

import importlib
import sys
import time

import numpy as np
import pytest

from neuroplan.api import Planner, PlanStep, SolveResult, StepRecord
from neuroplan.config import registry
from neuroplan.testing import battery as B
from neuroplan.testing.pytest_battery import PlannerBattery, SolverBattery, VehicleBattery

#: heavy (minutes on 2 cores): run by `make test-all`, left out of `make test`, which stays under 10 min
pytestmark = pytest.mark.slow


# ============================================================================ the built-ins pass
class TestCNO(SolverBattery):
    solver = "cno"


class TestIpoptSolver(SolverBattery):
    solver = "ipopt"
    budget_settings = ("ipopt.budget_s",)  # IPOPT's max_wall_time comes from its settings


class TestNDP(PlannerBattery):
    planner = "ndp"


class TestIpoptPlanner(PlannerBattery):
    planner = "ipopt"
    vehicles = ("uwv",)  # the ASV's interpreted IPOPT runs are the slow part; the solver battery covers both


class TestDSP(PlannerBattery):
    planner = "dsp"


class TestUWV(VehicleBattery):
    vehicle = "uwv"


class TestASV(VehicleBattery):
    vehicle = "asv"


# ============================================================================ broken plugins fail
class Honest:
    """A correct minimal solver: the best of its warm starts, honestly reported."""

    reads = ("cno.feas_tol",)

    def __init__(self, problem, resolved):
        self.problem, self.feas_tol = problem, float(resolved["cno"]["feas_tol"])

    def candidates(self, warm, rng):
        return np.clip(np.array([np.asarray(w, float).ravel() for w in warm]), -1, 1)

    def solve(self, pvec, warm, rng, budget_s=None, record=False):
        X = self.candidates(warm, rng)
        f, g, h = self.problem.fgh(X, np.asarray(pvec, float))
        viol = self.problem.violation(g, h)
        i = int(np.argmin(np.where(np.isfinite(viol), viol, np.inf)))
        return self.result(X[i], float(f[i]), float(viol[i]))

    def result(self, x, f, viol):
        ok = bool(viol <= self.feas_tol)
        return SolveResult(x.copy(), f, ok, viol, 1, 1, 0.0, 0.0, False, None, "" if ok else "infeasible")


class Jittery(Honest):
    """Not deterministic: perturbs its starts from a generator that is not the run's."""

    def candidates(self, warm, rng):
        X = super().candidates(warm, rng)
        return np.clip(X + np.random.default_rng().normal(0, 1e-3, X.shape), -1, 1)


class Flattering(Honest):
    """Under-reports its violation: whatever it returns is "feasible, violation 0"."""

    def result(self, x, f, viol):
        return SolveResult(x.copy(), f, True, 0.0, 1, 1, 0.0, 0.0, False, None, "")


def spin(cpu_s: float) -> None:
    """Work (burn CPU time) for ``cpu_s`` seconds of this process's CPU time, however loaded the machine."""
    end = time.process_time() + cpu_s
    while time.process_time() < end:
        pass


class Dawdler(Honest):
    """Ignores its budget: always works 1.5 s of CPU time."""

    def solve(self, pvec, warm, rng, budget_s=None, record=False):
        spin(1.5)
        return super().solve(pvec, warm, rng, budget_s, record)


class Sleeper(Honest):
    """Ignores its budget without working: sleeps past WAIT_MULTIPLE x the limit of a 0.01 s budget."""

    def solve(self, pvec, warm, rng, budget_s=None, record=False):
        time.sleep(B.WAIT_MULTIPLE * (B.BUDGET_MULTIPLE * 0.01 + B.BUDGET_SLACK_S) + 0.3)
        return super().solve(pvec, warm, rng, budget_s, record)


class Queued(Honest):
    """Keeps its budget but returns late in wall time (1 s, of which little is CPU time), as a
    call that waits for a CPU on a loaded machine does."""

    def solve(self, pvec, warm, rng, budget_s=None, record=False):
        time.sleep(1.0)
        return super().solve(pvec, warm, rng, budget_s, record)


@pytest.fixture(scope="module")
def uwv_cases():
    return B.horizon_cases(B.tiny_case("ndp", "uwv"))


CHECKS = {
    "deterministic": B.check_solver_deterministic,
    "honest": B.check_solver_honest,
    "budget": B.check_solver_budget,
    "degenerate": B.check_solver_degenerate,
}


def test_a_correct_minimal_solver_passes(uwv_cases):
    for check in CHECKS.values():
        check(Honest, uwv_cases, "honest")


@pytest.mark.parametrize("broken, check, message", [
    (Jittery, "deterministic", r"solver 'jittery' is not deterministic: two solves of problem 'start' with the "
                               r"same warm starts and seed 7 returned different points \(max \|dx\| = "),
    (Flattering, "honest", r"solver 'flattering' on problem 'infeasible' under-reports its violation: it reports 0, "
                           r"the problem recomputes \d"),
    (Dawdler, "budget", r"solver 'dawdler' ignores its wall-clock budget: a solve of problem 'start' given 0.1 s "
                        r"took \d+\.\d{3} s of wall time and 1\.5\d\d s of CPU time \(limit 2 x budget \+ 0.5 s = 0.7 s of CPU and "
                        r"wall time, or 7 s of wall time\)"),
])
def test_the_battery_fails_a_broken_solver_with_a_clear_message(uwv_cases, broken, check, message):
    name = broken.__name__.lower()
    with pytest.raises(B.BatteryFailure, match=message) as err:
        CHECKS[check](broken, uwv_cases, name)
    assert "\n" not in str(err.value)
    print(err.value)
    # it breaks that contract only: the battery's other checks pass it (Flattering's calling an
    # infeasible point feasible is also caught by the degenerate check; Dawdler's slow ones skipped)
    for other in {Jittery: ("honest", "budget", "degenerate"), Flattering: ("deterministic", "budget"),
                  Dawdler: ()}[broken]:
        CHECKS[other](broken, uwv_cases, name)


def test_a_solver_that_sleeps_far_past_its_budget_fails_and_one_slow_in_wall_time_passes(uwv_cases):
    start = {"start": uwv_cases["start"]}
    with pytest.raises(B.BatteryFailure, match=r"solver 'sleeper' ignores its wall-clock budget: a solve of problem "
                                               r"'start' given 0.01 s took 5\.\d{3} s of wall time and 0\.\d{3} s of CPU time "
                                               r"\(limit .* = 0.52 s of CPU and wall time, or 5.2 s of wall time\)"):
        B.check_solver_budget(Sleeper, start, "sleeper", budget_s=0.01)
    B.check_solver_budget(Queued, uwv_cases, "queued")  # 1 s of wall time against a 0.7 s limit: passes


def test_over_budget_judges_cpu_time_and_wall_time_only_grossly():
    limit = 0.7
    assert not B.over_budget(B.Took(0.3, 0.3), limit)
    assert not B.over_budget(B.Took(3.0, 0.3), limit)  # waited for a CPU: not its work
    assert not B.over_budget(B.Took(0.5, 1.0), limit)  # two threads within the limit
    assert B.over_budget(B.Took(0.8, 0.8), limit)  # worked past it
    assert B.over_budget(B.Took(7.01, 0.0), limit)  # slept far past it


class Stepper(Planner):
    """Rolls forward slowly; ``stall(t)`` is what it does first in the step at time t."""

    def __init__(self, stall):
        self.stall = stall

    def plan(self, obs):
        self.stall(obs.t)
        V = self.world.vehicle
        tau = np.full((V.n_exec, V.m), 1e-3)
        return PlanStep(tau, StepRecord(obs.t, obs.phase, obs.waypoint, True, 0.0, 0.0, 1, 1, 0.0))


def test_the_planner_battery_fails_a_planner_that_works_past_its_budget(tmp_path, monkeypatch):
    resolved = B.tiny_case("dsp", "uwv", Tp=1.0)  # two steps of Tc = 0.5 s: limit 2 x 0.5 + 0.5 = 1.5 s
    monkeypatch.setattr(B, "make_planner", lambda r: Stepper(lambda t: spin(1.7) if t == 0.0 else None))
    run = B.planner_run(resolved, tmp_path / "spin")
    assert len(run.step_times) == 2 and run.step_times[0].cpu >= 1.7 and run.step_times[1].cpu < 0.5
    with pytest.raises(B.BatteryFailure, match=r"planner 'stepper' ignores its wall-clock budget: step 0 took "
                                               r"\d+\.\d{3} s of wall time and 1\.7\d\d s of CPU time, its budget is 0.5 s \(limit "
                                               r"2 x budget \+ 0.5 s = 1.5 s of CPU and wall time, or 15 s of wall "
                                               r"time; 1 of 2 steps over\)"):
        B.check_planner_budget(run, "stepper")
    # slow in wall time only (2 s asleep, as a step waiting for a CPU): within its budget
    monkeypatch.setattr(B, "make_planner", lambda r: Stepper(lambda t: time.sleep(2.0) if t == 0.0 else None))
    run = B.planner_run(resolved, tmp_path / "sleep")
    assert run.step_times[0].wall >= 2.0
    B.check_planner_budget(run, "stepper")


def test_flattering_is_caught_calling_nan_feasible(uwv_cases):
    with pytest.raises(B.BatteryFailure, match="'nan' under-reports its violation: it reports 0, the problem "
                                               "recomputes nan"):
        B.check_solver_honest(Flattering, {"nan": uwv_cases["nan"]}, "flattering")
    with pytest.raises(B.BatteryFailure, match="calls a point of problem 'infeasible' feasible"):
        B.check_solver_degenerate(Flattering, uwv_cases, "flattering")


def test_a_solver_that_raises_on_nan_crashes_the_run_and_the_battery_says_so(uwv_cases):
    class Brittle(Honest):
        def solve(self, pvec, warm, rng, budget_s=None, record=False):
            if not np.all(np.isfinite(pvec)):
                raise KeyError("state")  # not a numerical fault: Procedure 1 would not catch it
            return super().solve(pvec, warm, rng, budget_s, record)

    with pytest.raises(B.BatteryFailure, match="crashes the run on degenerate problem 'nan': KeyError"):
        B.check_solver_degenerate(Brittle, uwv_cases, "brittle")


WOBBLY = '''
import time
import numpy as np
from neuroplan.api import Planner, PlanStep, StepRecord


class Wobbly(Planner):
    """Rolls forward slowly, its torque jittered by the wall clock (not reproducible)."""
    reads = ("geometry",)

    def __init__(self, resolved):
        pass

    def plan(self, obs):
        V = self.world.vehicle
        tau = np.full((V.n_exec, V.m), 1e-3 + 1e-6 * (time.perf_counter_ns() % 997))
        return PlanStep(tau, StepRecord(obs.t, obs.phase, obs.waypoint, True, 0.0, 0.0, 0, 0, 0.0))
'''


def test_the_planner_battery_fails_a_planner_that_is_not_deterministic(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    (site / "np_wobbly.py").write_text(WOBBLY)
    info = site / "np_wobbly-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: np-wobbly\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[neuroplan.planners]\nwobbly = np_wobbly:Wobbly\n")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    registry.reset()
    try:
        resolved = B.tiny_case("wobbly", "uwv", Tp=2.0)
        with pytest.raises(B.BatteryFailure, match=r"planner 'wobbly' is not deterministic: two runs of case "
                                                   r"quick-uwv-wobbly-s0-.* wrote different trajectory.csv "
                                                   r"\(first difference at line 2 ") as err:
            B.check_planner_deterministic(resolved, tmp_path / "runs")
        print(err.value)
    finally:
        sys.modules.pop("np_wobbly", None)
        registry.reset()


def test_the_planner_battery_fails_a_planner_that_executes_nan():
    class Naive(Planner):  # steers by the measured heading: NaN in, NaN out
        def plan(self, obs):
            V = self.world.vehicle
            tau = np.full((V.n_exec, V.m), 0.01 * np.cos(obs.z[2] + obs.z[0]))
            return PlanStep(tau, StepRecord(obs.t, obs.phase, obs.waypoint, True, 0.0, 0.0, 0, 0, 0.0))

    resolved = B.tiny_case("dsp", "uwv")
    with pytest.raises(B.BatteryFailure, match="planner 'naive' returns non-finite inputs for a NaN measurement"):
        B.check_planner_nan(resolved, "naive", Naive())
    assert B.check_planner_nan(resolved) == "returned"  # dsp brakes


def test_the_vehicle_battery_fails_a_vehicle_whose_inverse_dynamics_is_wrong():
    from neuroplan.config import load_vehicle
    from neuroplan.vehicles import UWV

    class Sloppy(UWV):
        def inverse_dynamics(self, nu, nu_dot):
            return 0.9 * super().inverse_dynamics(nu, nu_dot)  # forgets 10 % of the inertia

    with pytest.raises(B.BatteryFailure, match="vehicle 'uwv': inverse_dynamics does not invert its dynamics"):
        B.check_vehicle_inverse(Sloppy(load_vehicle("uwv")))

    class Euler(UWV):
        def rk4_step(self, z, tau, h=None):
            h = self.h if h is None else h
            return z + h * self.f(z, tau)

    with pytest.raises(B.BatteryFailure, match="its RK4 step misses its continuous dynamics by"):
        B.check_vehicle_rk4(Euler(load_vehicle("uwv")))


def test_the_api_exports_what_a_plugin_needs_and_nothing_else():
    import neuroplan.api as api
    assert set(api.__all__) == {"Planner", "PlanStep", "Observation", "World", "StepRecord", "PHASE_NAVIGATION",
                                "PHASE_TERMINAL", "HorizonSolver", "ProblemView", "SolveResult", "HorizonProblem",
                                "Vehicle", "MotionMode", "wrap_angle"}
    assert Planner is api.Planner and PlanStep is api.PlanStep and StepRecord is api.StepRecord
    # the built-ins satisfy the protocols
    cases = B.horizon_cases(B.tiny_case("ndp", "uwv"))
    prob = cases["start"].problem
    assert isinstance(prob, api.ProblemView)
    from neuroplan.solvers import NDPSolver
    assert isinstance(NDPSolver(prob, cases["start"].resolved), api.HorizonSolver)
    assert not isinstance(object(), api.HorizonSolver)
