"""Planners: Procedure 1 with a horizon-problem solver (``ndp``, ``ipopt``) and the
discrete sampling baseline (``dsp``). :func:`run_planner` runs one resolved case."""

from __future__ import annotations

import numpy as np

from .common import RunOutput, StepRecord


def run_planner(resolved: dict, rng: np.random.Generator, progress=None) -> RunOutput:
    """Run the case's planner (``resolved['run']['planner']``) from start to goal."""
    planner = resolved["run"]["planner"]
    if planner == "dsp":
        from .dsp import run_dsp
        return run_dsp(resolved, rng, progress)
    from ..solvers import make_solver_factory
    from .procedure import run_procedure
    return run_procedure(resolved, make_solver_factory(resolved), rng, progress)


__all__ = ["RunOutput", "StepRecord", "run_planner"]
