"""Closed-loop simulation (SPEC §11, issue 37): the runner that owns time, the plant that may
differ from the planner's model, and what every run records.

:func:`run_closed_loop` runs any :class:`Planner` (Procedure 1 with a horizon solver, DSP, a
plugin) against the case's :class:`~neuroplan.sim.plant.Plant`.
"""

from .plant import Plant, make_plant, plant_rhs
from .records import PHASE_HOLD, PHASE_NAVIGATION, PHASE_TERMINAL, RunOutput, StepRecord, success
from .runner import Observation, Planner, PlanStep, World, run_closed_loop

__all__ = ["run_closed_loop", "Planner", "PlanStep", "Observation", "World", "Plant", "make_plant", "plant_rhs",
           "RunOutput", "StepRecord", "success", "PHASE_HOLD", "PHASE_NAVIGATION", "PHASE_TERMINAL"]
