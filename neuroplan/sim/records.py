"""What every run records, whatever its planner: step rows, the run's output, the success test.

The closed-loop runner (:mod:`neuroplan.sim.runner`) builds a :class:`RunOutput` whose
``steps`` frame has one :class:`StepRecord` row per receding-horizon step, so that the run
folders, metrics and figures treat every planner alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..vehicles import Vehicle
from ..vehicles.base import wrap_angle
from ..world.gridpath import Route

#: steps.csv phase of a terminal step that executes the backup without a solve, because the
#: backup already comes to rest at the goal (procedure.hold_at_goal); not a planning step:
#: fallback rates count the navigation and terminal phases only
PHASE_HOLD = "hold"
PHASE_NAVIGATION = "navigation"
PHASE_TERMINAL = "terminal"


@dataclass
class StepRecord:
    """One steps.csv row. ``backup``: under a plant that differs from the model, why the
    backup re-rolled from the measured state failed the dense check ('' if it passed, or
    was not re-rolled because the measured state is the predicted one)."""

    t: float
    phase: str
    waypoint: int
    accepted: bool
    objective: float
    solve_time_s: float
    iterations: int
    evaluations: int
    max_violation: float
    recovering: bool = False
    reason: str = ""
    timed_out: bool = False
    backup: str = ""


@dataclass
class RunOutput:
    trajectory: pd.DataFrame
    steps: pd.DataFrame
    neurons: dict
    route: Route
    wall_time_s: float
    extra: dict = field(default_factory=dict)
    plans: dict = field(default_factory=dict)  # plans.npz content (neuroplan.sim.recorder)
    plant: dict = field(default_factory=dict)  # plant.npz content (neuroplan.sim.plant); {} = the model


def success(z: np.ndarray, goal: np.ndarray, V: Vehicle, pc: dict) -> bool:
    """SPEC §3 success test: position, heading and rest."""
    return (float(np.hypot(*(z[:2] - goal[:2]))) <= pc["success_pos"]
            and abs(wrap_angle(float(z[2] - goal[2]))) <= pc["success_psi"]
            and V.at_rest(z, pc["rest_frac"]))


def steps_frame(steps: list[StepRecord]) -> pd.DataFrame:
    return pd.DataFrame([s.__dict__ for s in steps]) if steps else pd.DataFrame(columns=list(StepRecord.__dataclass_fields__))


__all__ = ["PHASE_HOLD", "PHASE_NAVIGATION", "PHASE_TERMINAL", "StepRecord", "RunOutput", "success", "steps_frame"]
