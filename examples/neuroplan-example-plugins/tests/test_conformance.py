"""neuroplan's conformance battery on this package's plugins (run: pytest tests/ with the
package installed, e.g. pip install -e .)."""

from neuroplan.testing.pytest_battery import PlannerBattery, SolverBattery


class TestTrustConstr(SolverBattery):
    solver = "trustconstr"
    vehicles = ("uwv",)


class TestPursuit(PlannerBattery):
    planner = "pursuit"
    vehicles = ("uwv", "asv")
    Tp = 20.0
