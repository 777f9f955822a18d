"""Horizon problems (4) and (5) for batches of candidates (``horizon``), and the compile
cache of their CasADi functions (``codegen``)."""

from .codegen import cache_dir, compiled, compiled_nlpsol
from .horizon import HorizonProblem, ProblemData

__all__ = ["HorizonProblem", "ProblemData", "cache_dir", "compiled", "compiled_nlpsol"]
