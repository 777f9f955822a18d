"""Solvers of the horizon problems, one per planner (SPEC §4).

``make_solver_factory(resolved)`` returns ``factory(problem) -> solver`` whose
``solve(pvec, warm, rng, budget_s, record) -> SolveResult`` the Procedure calls.
"""

from __future__ import annotations

from .base import Solver, SolveResult
from .cno import CNO


class NDPSolver:
    """NDP: problems (4)/(5) solved by collaborative neurodynamic optimisation."""

    def __init__(self, problem, resolved: dict):
        self.cno = CNO(problem, resolved["neuro"], resolved["cno"])

    def solve(self, pvec, warm, rng, budget_s, record=False) -> SolveResult:
        return self.cno.solve(pvec, warm, rng, budget_s, record)


def make_solver_factory(resolved: dict):
    planner = resolved["run"]["planner"]
    if planner == "ndp":
        return lambda problem: NDPSolver(problem, resolved)
    if planner == "ipopt":
        from .ipopt import IpoptSolver
        return lambda problem: IpoptSolver(problem, resolved)
    raise ValueError(f"planner {planner!r} has no horizon-problem solver (dsp runs its own loop)")


__all__ = ["CNO", "SolveResult", "Solver", "NDPSolver", "make_solver_factory"]
