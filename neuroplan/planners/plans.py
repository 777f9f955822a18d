"""``PlanRecorder`` lives in :mod:`neuroplan.sim.recorder` (the closed-loop runner records
plans.npz); this name stays for the planners and tests that import it from here."""

from ..sim.recorder import PlanRecorder

__all__ = ["PlanRecorder"]
