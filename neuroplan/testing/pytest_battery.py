"""The conformance battery as pytest test classes (in the manner of optuna's
``testing/pytest_samplers.py``): a plugin's test module subclasses one and sets what it tests.

::

    from neuroplan.testing.pytest_battery import PlannerBattery, SolverBattery, VehicleBattery

    class TestMySolver(SolverBattery):
        solver = "mysolver"                      # registered name (or: factory = MySolver)
        budget_settings = ("mysolver.budget_s",) # keys that hold its budget (optional)

    class TestMyPlanner(PlannerBattery):
        planner = "pursuit"                      # a registered planner or solver name
        vehicles = ("uwv",)

    class TestMyBoat(VehicleBattery):
        vehicle = "path/to/boat.yaml"            # a vehicle YAML whose model is the plugin

Class attributes: ``vehicles`` (names under configs/vehicles or YAML paths, default both
built-ins), ``overrides`` (dotted settings for the tiny cases, e.g. fewer particles), ``Tp``
(the planner runs' time limit, s). Each class builds its cases once (class-scoped fixtures)
and each test checks one contract (:mod:`neuroplan.testing.battery`); a failure is one line
saying what the plugin did wrong.
"""

from __future__ import annotations

import copy

import pytest

from . import battery as B


def _factory_of(cls):
    if getattr(cls, "factory", None) is not None:
        return cls.factory
    if getattr(cls, "solver", None):
        from ..config.registry import get
        return get("solvers", cls.solver).load()
    raise TypeError(f"{cls.__name__}: set factory (a solver factory) or solver (its registered name)")


class SolverBattery:
    """The battery of a horizon-problem solver (``factory(problem, resolved) -> solver``)."""

    factory = None
    solver: str | None = None
    vehicles: tuple = ("uwv", "asv")
    overrides: dict = {}
    budget_settings: tuple = ()
    small_budget_s: float = B.SMALL_BUDGET_S

    @pytest.fixture(scope="class")
    @classmethod
    def solver_cases(cls_, request):
        """``[(vehicle, factory, cases)]``, the horizon problems of every vehicle, built once."""
        cls = request.cls
        factory = _factory_of(cls)
        name = cls.solver or "ndp"
        out = []
        for v in cls.vehicles:
            resolved = B.tiny_case(name if cls.solver else "ndp", v, overrides=cls.overrides)
            for section, values in (getattr(factory, "settings", None) or {}).items():
                resolved.setdefault(section, copy.deepcopy(values))  # an unregistered factory's own settings
            out.append((v, factory, B.horizon_cases(resolved)))
        return out

    def _name(self) -> str:
        return self.solver or getattr(self.factory, "__name__", "solver")

    def test_same_seed_same_result(self, solver_cases):
        for _, factory, cases in solver_cases:
            B.check_solver_deterministic(factory, cases, self._name())

    def test_reports_what_the_problem_recomputes(self, solver_cases):
        for _, factory, cases in solver_cases:
            B.check_solver_honest(factory, cases, self._name())

    def test_respects_the_budget(self, solver_cases):
        for _, factory, cases in solver_cases:
            B.check_solver_budget(factory, cases, self._name(), self.small_budget_s, self.budget_settings)

    def test_survives_degenerate_problems(self, solver_cases):
        for _, factory, cases in solver_cases:
            B.check_solver_degenerate(factory, cases, self._name())


class PlannerBattery:
    """The battery of a planner (a registered planner name, or a solver name: Procedure 1 with
    it), run in closed loop through neuroplan's runner and plant."""

    planner: str = ""
    vehicles: tuple = ("uwv", "asv")
    overrides: dict = {}
    Tp: float = 6.0

    @pytest.fixture(scope="class")
    @classmethod
    def planner_runs(cls_, request, tmp_path_factory):
        """``[(vehicle, resolved, first run)]``: each vehicle's case run twice (the determinism
        check), once per class."""
        cls = request.cls
        if not cls.planner:
            raise TypeError(f"{cls.__name__}: set planner (its registered name)")
        out = []
        for v in cls.vehicles:
            resolved = B.tiny_case(cls.planner, v, overrides=cls.overrides, Tp=cls.Tp)
            folder = tmp_path_factory.mktemp(f"battery-{cls.planner}-{v}")
            try:
                out.append((v, resolved, B.check_planner_deterministic(resolved, folder), None))
            except B.BatteryFailure as exc:
                out.append((v, resolved, None, exc))
        return out

    def test_same_seed_same_bytes(self, planner_runs):
        for _, _, _, exc in planner_runs:
            if exc is not None:
                raise exc

    def test_verified(self, planner_runs):
        for _, resolved, run, _ in planner_runs:
            run = run or B.planner_run(resolved, B.tempfile.mkdtemp(prefix="battery-"))
            B.check_planner_safe(run, self.planner)

    def test_respects_the_budget(self, planner_runs):
        for _, resolved, run, _ in planner_runs:
            run = run or B.planner_run(resolved, B.tempfile.mkdtemp(prefix="battery-"))
            B.check_planner_budget(run, self.planner)

    def test_survives_a_start_against_a_wall(self, planner_runs, tmp_path):
        for v, resolved, _, _ in planner_runs:
            B.check_planner_degenerate(B.wall_case(resolved), tmp_path / v, self.planner)


    def test_survives_a_nan_measurement(self, planner_runs):
        for _, resolved, _, _ in planner_runs:
            B.check_planner_nan(resolved, self.planner)


class VehicleBattery:
    """The battery of a vehicle model (``vehicle``: a name under configs/vehicles or a YAML
    path whose ``model`` is the plugin's registered name)."""

    vehicle: str = ""

    @pytest.fixture(scope="class")
    @classmethod
    def vehicle_model(cls_, request):
        from ..config import load_vehicle
        from ..vehicles import make_vehicle
        cls = request.cls
        if not cls.vehicle:
            raise TypeError(f"{cls.__name__}: set vehicle (a name or a vehicle YAML)")
        return make_vehicle(load_vehicle(cls.vehicle))

    def test_bounds_make_sense(self, vehicle_model):
        B.check_vehicle_bounds(vehicle_model)

    def test_rk4_matches_the_continuous_dynamics(self, vehicle_model):
        B.check_vehicle_rk4(vehicle_model)

    def test_inverse_dynamics_inverts_them(self, vehicle_model):
        B.check_vehicle_inverse(vehicle_model)

    def test_auxiliary_control_is_feasible(self, vehicle_model):
        B.check_vehicle_auxiliary(vehicle_model)


__all__ = ["SolverBattery", "PlannerBattery", "VehicleBattery"]
