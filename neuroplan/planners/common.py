"""What every planner shares: step records, run output, progress measures, the success test.

Procedure 1 (NDP, IPOPT; ``procedure``) and DSP (``dsp``) both return a :class:`RunOutput`
whose ``steps`` frame has one :class:`StepRecord` row per receding-horizon step, so that the
run folders, metrics and figures treat every planner alike.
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


@dataclass
class StepRecord:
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


@dataclass
class RunOutput:
    trajectory: pd.DataFrame
    steps: pd.DataFrame
    neurons: dict
    route: Route
    wall_time_s: float
    extra: dict = field(default_factory=dict)
    plans: dict = field(default_factory=dict)  # plans.npz content (neuroplan.planners.plans)


def progress_measure(z: np.ndarray, p: np.ndarray, kappa: float) -> float:
    """V_i(z) = ||p_i - p|| + kappa |wrap(bearing(p -> p_i) - psi)| (SPEC §4.3)."""
    d = np.asarray(p[:2]) - z[:2]
    dist = float(np.hypot(*d))
    if dist < 1e-9:
        return 0.0
    return dist + kappa * abs(wrap_angle(float(np.arctan2(d[1], d[0]) - z[2])))


def terminal_measure(z: np.ndarray, goal: np.ndarray, kappa: float) -> float:
    """||p - p_d|| + kappa |wrap(psi - psi_d)|: progress of the terminal phase.

    kappa (``procedure.kappa_terminal``) is small (0.01 m/rad): reaching the goal position
    counts for more than its heading, so that driving into the goal and then turning in
    place (the terminal auxiliary control) is progress, while resting beside the goal with
    the right heading is not.
    """
    return float(np.hypot(*(z[:2] - goal[:2]))) + kappa * abs(wrap_angle(float(z[2] - goal[2])))


def success(z: np.ndarray, goal: np.ndarray, V: Vehicle, pc: dict) -> bool:
    """SPEC §3 success test: position, heading and rest."""
    return (float(np.hypot(*(z[:2] - goal[:2]))) <= pc["success_pos"]
            and abs(wrap_angle(float(z[2] - goal[2]))) <= pc["success_psi"]
            and V.at_rest(z, pc["rest_frac"]))
