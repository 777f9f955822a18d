"""What the planners share: progress measures; the step records, run output and success test
(:mod:`neuroplan.sim.records`, what the closed-loop runner records) under their old names."""

from __future__ import annotations

import numpy as np

from ..sim.records import PHASE_HOLD, RunOutput, StepRecord, success
from ..vehicles.base import wrap_angle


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


__all__ = ["PHASE_HOLD", "RunOutput", "StepRecord", "success", "progress_measure", "terminal_measure"]
