"""What every solver of the horizon problems shares: its result and its interface.

A solver is built for one :class:`~neuroplan.problems.HorizonProblem` and answers
``solve(pvec, warm, rng, budget_s, record) -> SolveResult``: ``pvec`` the problem's
parameter vector, ``warm`` an (n_warm, n) array of initial points (shifted previous
solution, extended backup), ``rng`` the run's seeded generator, ``budget_s`` a wall-clock
budget, ``record`` whether to keep the transient neuronal states (NDP only).
Procedure 1 (``neuroplan.planners.procedure``) is solver-agnostic: it sees only this.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class SolveResult:
    """One solve's answer: the best point, its scaled objective and violation (at that point,
    honestly), whether it is feasible to ``cno.feas_tol``, counts and times, and why it failed."""

    x: np.ndarray  # (n,) best decision vector (normalised inputs)
    f: float  # scaled objective of x
    feasible: bool
    violation: float
    iterations: int
    evaluations: int
    neuronal_time: float
    wall_time_s: float
    timed_out: bool
    trace: dict | None = field(default=None)  # transient states of the best model's last run
    failure: str = ""  # why no usable point was found ('' if fine)
    lam: np.ndarray | None = None  # multipliers of x (inequalities), where the solver has them
    mu: np.ndarray | None = None  # multipliers of x (equalities)
    kkt: float = float("nan")  # KKT residual of (x, lam, mu) (neurodynamics.kkt_parts)


class Solver(Protocol):
    """The interface Procedure 1 calls (see the module docstring)."""

    def solve(self, pvec: np.ndarray, warm: np.ndarray, rng: np.random.Generator, budget_s: float,
              record: bool = False) -> SolveResult: ...
