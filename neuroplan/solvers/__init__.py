"""Solvers of the horizon problems (SPEC §4), looked up by name in the plugin registry
(:mod:`neuroplan.config.registry`, entry-point group ``neuroplan.solvers``; the built-ins
``cno`` and ``ipopt`` are registered in neuroplan's pyproject.toml like any plugin).

A solver entry point is ``factory(problem, resolved) -> solver`` whose
``solve(pvec, warm, rng, budget_s, record) -> SolveResult`` Procedure 1 calls, with the
sections and keys it reads declared on it (``reads``, ``settings``).
``make_solver_factory(resolved)`` returns ``factory(problem) -> solver`` for the case's
planner (Procedure 1's solver).
"""

from __future__ import annotations

from ..config.registry import planner as registered_planner
from .base import Solver, SolveResult
from .cno import CNO


class NDPSolver:
    """NDP: problems (4)/(5) solved by collaborative neurodynamic optimisation."""

    reads = ("neuro", "cno")

    def __init__(self, problem, resolved: dict):
        self.cno = CNO(problem, resolved["neuro"], resolved["cno"])
        self.budget_s = float(resolved["cno"]["budget_s"])  # Procedure 1's wall-clock budget per solve

    def solve(self, pvec, warm, rng, budget_s, record=False) -> SolveResult:
        return self.cno.solve(pvec, warm, rng, budget_s, record)


def ipopt_solver(problem, resolved: dict):
    """The IPOPT planner's solver (SPEC §4.5, :class:`~neuroplan.solvers.ipopt.IpoptSolver`)."""
    from .ipopt import IpoptSolver
    return IpoptSolver(problem, resolved)


#: IpoptSolver reads its own section, CNO's feasibility tolerance (the test every solver
#: shares) and neuro.margin (its inequalities aim at g <= -margin like the neurodynamic model's)
ipopt_solver.reads = ("ipopt", "cno.feas_tol", "neuro.margin")


def make_solver_factory(resolved: dict):
    """``factory(problem) -> solver`` of the case's planner: the registered solver of a
    Procedure 1 planner (ndp: cno, ipopt: ipopt) or the solver a planner name names."""
    name = resolved["run"]["planner"]
    entry = registered_planner(name)
    if entry.solver is None:
        raise ValueError(f"planner {name!r} has no horizon-problem solver (it runs its own loop)")
    factory = entry.solver.load()
    return lambda problem: factory(problem, resolved)


__all__ = ["CNO", "SolveResult", "Solver", "NDPSolver", "ipopt_solver", "make_solver_factory"]
