"""Planners: Procedure 1 with a horizon-problem solver (``ndp``, ``ipopt``, ``fatrop``) and the
discrete sampling baseline (``dsp``), looked up by name in the plugin registry
(:mod:`neuroplan.config.registry`, entry-point group ``neuroplan.planners``: the built-ins
below are registered in neuroplan's pyproject.toml like any plugin). :func:`run_planner`
runs one resolved case.

A planner entry point is a factory, ``factory(resolved) -> Planner`` (neuroplan.sim's
protocol), with what it reads declared on it (``reads``, ``settings``; ``solver`` for a
Procedure 1 planner, ``bounds_reported`` for one that does not keep the bounds).
"""

from __future__ import annotations

import numpy as np

from ..config.registry import planner as registered_planner
from .common import RunOutput, StepRecord


class ProcedurePlanner1:
    """The factory of a Procedure 1 planner with the registered solver ``solver``: what
    Procedure 1 itself reads is the registry's ``PROCEDURE_READS``, added to the solver's."""

    reads: tuple[str, ...] = ()

    def __init__(self, solver: str):
        self.solver = solver

    def __call__(self, resolved: dict):
        from ..solvers import make_solver_factory
        from .procedure import ProcedurePlanner
        return ProcedurePlanner(resolved, make_solver_factory(resolved))

    def __repr__(self) -> str:
        return f"Procedure 1 with solver {self.solver}"


class DSPFactory:
    """The factory of the discrete sampling baseline (SPEC §4.4), which breaks bounds by
    design: the verifier reports its bound ratios instead of failing them."""

    reads = ("geometry", "problem", "procedure", "dsp")
    bounds_reported = True

    def __call__(self, resolved: dict):
        from .dsp import DSPPlanner
        return DSPPlanner(resolved)

    def __repr__(self) -> str:
        return "DSP"


#: the built-in planners (entry points neuroplan.planners: ndp, ipopt, fatrop, dsp)
NDP = ProcedurePlanner1("cno")
IPOPT = ProcedurePlanner1("ipopt")
FATROP = ProcedurePlanner1("fatrop")  # SPEC §4.5 revision 3: the structured local MPC
DSP = DSPFactory()


def make_planner(resolved: dict):
    """The case's planner, ``factory(resolved)`` of its registered name: a planner plugin, or
    Procedure 1 with the solver of that name."""
    entry = registered_planner(resolved["run"]["planner"])
    if entry.planner is None:
        return ProcedurePlanner1(entry.solver.name)(resolved)
    return entry.planner.load()(resolved)


def run_planner(resolved: dict, rng: np.random.Generator, progress=None) -> RunOutput:
    """Run the case's planner (``resolved['run']['planner']``) from start to goal, in closed
    loop with the case's plant (:func:`neuroplan.sim.run_closed_loop`)."""
    from ..sim import run_closed_loop
    return run_closed_loop(resolved, make_planner(resolved), rng, progress)


__all__ = ["RunOutput", "StepRecord", "run_planner", "make_planner", "ProcedurePlanner1", "DSPFactory",
           "NDP", "IPOPT", "FATROP", "DSP"]
