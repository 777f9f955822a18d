"""The conformance battery (SPEC §10, issue 36 item 3): checks any solver, planner or vehicle
plugin can run on itself, in the spirit of optuna's ``testing/pytest_samplers.py``.

:mod:`neuroplan.testing.battery` holds the checks as plain functions (each raises
:class:`~neuroplan.testing.battery.BatteryFailure`, an AssertionError with one clear line,
when the plugin breaks the contract); :mod:`neuroplan.testing.pytest_battery` wraps them in
test classes a plugin's test suite subclasses::

    from neuroplan.testing.pytest_battery import SolverBattery

    class TestMySolver(SolverBattery):
        solver = "mysolver"                      # its registered name (or: factory = MySolver)
        budget_settings = {"mysolver.budget_s"}  # where its budget is set (optional)
"""

from .battery import (
    BUDGET_MULTIPLE,
    BUDGET_SLACK_S,
    WAIT_MULTIPLE,
    BatteryFailure,
    HorizonCase,
    Took,
    check_planner_budget,
    check_planner_degenerate,
    check_planner_deterministic,
    check_planner_nan,
    check_planner_safe,
    check_solver_budget,
    check_solver_degenerate,
    check_solver_deterministic,
    check_solver_honest,
    check_vehicle_auxiliary,
    check_vehicle_bounds,
    check_vehicle_inverse,
    check_vehicle_rk4,
    horizon_cases,
    over_budget,
    planner_run,
    tiny_case,
    wall_case,
)

__all__ = [n for n in dir() if not n.startswith("_")]
