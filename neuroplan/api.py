"""neuroplan's public plugin API (SPEC §10): what a planner, solver or vehicle plugin needs, and nothing else.

Import from here, not from neuroplan's inner modules (which may move)::

    from neuroplan.api import Planner, PlanStep, StepRecord          # a planner plugin
    from neuroplan.api import HorizonSolver, ProblemView, SolveResult  # a solver plugin
    from neuroplan.api import Vehicle                                  # a vehicle plugin

A plugin is registered by its distribution under one of three entry-point groups, in its
``pyproject.toml``::

    [project.entry-points."neuroplan.planners"]
    pursuit = "my_package.pursuit:PursuitPlanner"     # factory(resolved) -> Planner
    [project.entry-points."neuroplan.solvers"]
    mysolver = "my_package.solver:MySolver"           # factory(problem, resolved) -> HorizonSolver
    [project.entry-points."neuroplan.vehicles"]
    boat = "my_package.boat:Boat"                     # a Vehicle subclass

``neuroplan plugins`` lists what is installed. A name is lower-case letters, digits and ``_``.

**What a factory declares** (class attributes of the class, or attributes of the function):

* ``settings = {"mysection": {"key": default, ...}}``: sections of its own (bool, int, float,
  str or lists of them). They appear in the resolved config (``resolved["mysection"]``), an
  experiment's ``overrides: {mysection.key: value}`` is checked against the defaults' types,
  and they enter the case identity with the distribution's name and version;
* ``reads = ("geometry", "cno.feas_tol")``: the sections or keys of neuroplan's
  ``configs/defaults.yaml`` it reads (only these, and what the runner and Procedure 1 read
  themselves, enter its case identity: read nothing else);
* planners only: ``bounds_reported = True`` if it does not keep the velocity and input bounds
  (then ``neuroplan verify`` reports its bound ratios instead of failing them), ``label`` (what
  figures call it).

**A planner plugin** runs its own loop, as DSP does: subclass :class:`Planner`, implement
:meth:`Planner.plan`. The closed-loop runner (neuroplan's, the same for every planner) calls,
every ``Tc``: ``observe(t, z)`` with the measured state, its ``switch_ready`` /
``terminal_ready`` predicates (the default rule looks at the present position), then
``plan(obs) -> PlanStep`` whose first ``Tc / h`` input rows the plant executes. It gets the
:class:`World` (resolved config, terrain, vehicle model, route with waypoints and corridor
cells, a seeded ``numpy.random.Generator``: the only randomness allowed) in ``reset``.

**A solver plugin** solves the horizon problems (4) and (5) inside Procedure 1, which gives
it the backup, the acceptance test and the dense check: whatever it returns, every executed
step is safe. A planner name that is a registered solver's name runs Procedure 1 with it.
Its factory gets the problem (:class:`ProblemView`) and the resolved config and returns a
:class:`HorizonSolver`. Give it a ``budget_s`` attribute (from its own settings) for the
wall-clock budget Procedure 1 passes to each solve; without one, the budget is Tc.

**A vehicle plugin** subclasses :class:`Vehicle`: ``state_names`` (x, y, psi, then body
velocities), ``input_names``, ``tracked``, :meth:`Vehicle.rhs` (continuous dynamics written
against an ``ops`` namespace: numpy, casadi or math), :meth:`Vehicle.inverse_dynamics` and
:meth:`Vehicle.motion_mode` (the scalar models the auxiliary control uses). Bounds, footprint
and horizon come from its vehicle YAML (``model: <entry-point name>``).

**The conformance battery** (:mod:`neuroplan.testing`) checks a plugin against all of this:
same seed, same bytes; the wall-clock budget; honest violation and objective; degenerate
problems; a vehicle's RK4 and inverse dynamics. Run it in your plugin's tests.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .problems import HorizonProblem
from .sim import Observation, Planner, PlanStep, StepRecord, World
from .sim.records import PHASE_NAVIGATION, PHASE_TERMINAL
from .solvers.base import SolveResult
from .vehicles.base import MotionMode, Vehicle, wrap_angle


@runtime_checkable
class ProblemView(Protocol):
    """What a solver may use of a horizon problem (a :class:`HorizonProblem`).

    The problem is the scaled problem (2) of SPEC §3: minimise ``f(x)`` subject to
    ``g(x) <= 0`` (``n_g`` rows), ``h(x) = 0`` (``n_h`` rows) and ``-1 <= x <= 1`` (the box
    Omega: ``x`` is the normalised input sequence, ``x[k*m + j] = tau_kj / tau_max_j``,
    ``n = m K`` entries). Every row is scaled to unit size. ``pvec`` is the step's parameter
    vector (state, waypoint, cells, objective scale); a solver passes it on, never builds it.
    Arrays of candidates are batched along axis 0: ``X`` is (M, n).
    """

    n: int  #: number of decision variables (m K)
    n_g: int  #: number of inequality rows
    n_h: int  #: number of equality rows
    K: int  #: horizon steps
    m: int  #: inputs per step
    n_param: int  #: length of the parameter vector pvec

    def fgh(self, X: np.ndarray, pvec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Scaled objective f (M,), inequalities g (M, n_g), equalities h (M, n_h)."""

    def violation(self, g: np.ndarray, h: np.ndarray) -> np.ndarray:
        """The feasibility measure (M,): max(max weighted g+, max |h|). A point is feasible
        when it is at most ``cno.feas_tol`` (the one tolerance every solver and the
        acceptance test share); report this value, at the point you return."""

    def derivs(self, X: np.ndarray, pvec: np.ndarray) -> dict:
        """Exact derivatives at X: ``f`` (M,), ``grad_f`` (M, n), ``J_r`` (M, n_r, n), ``g``,
        ``J_g`` (M, n_g, n), ``h``, ``J_h`` (M, n_h, n)."""

    def hessian(self, X: np.ndarray, pvec: np.ndarray, W: np.ndarray, Vh: np.ndarray) -> np.ndarray:
        """Exact Hessian (M, n, n) of the Lagrangian f + W.g + Vh.h."""

    def objective(self, x: np.ndarray, pvec: np.ndarray) -> float:
        """Unscaled objective J of one point (what steps.csv reports)."""

    def states(self, x: np.ndarray, pvec: np.ndarray) -> np.ndarray:
        """The planned states (K+1, nx) of one point (RK4 from the step's state)."""

    def taus(self, x: np.ndarray) -> np.ndarray:
        """Normalised point(s) -> inputs (..., K, m) in SI units."""

    def to_x(self, taus: np.ndarray) -> np.ndarray:
        """Inputs (..., K, m) -> normalised point(s) (..., n)."""


@runtime_checkable
class HorizonSolver(Protocol):
    """A solver of one horizon problem, built by its factory ``factory(problem, resolved)``
    once per problem and run (by Procedure 1) at every step.

    Contract (the conformance battery checks it):

    * deterministic: the same ``pvec``, ``warm`` and generator state give the same result,
      bit for bit; draw randomness from ``rng`` only;
    * within budget: return within ``budget_s`` seconds of wall clock (plus one iteration),
      with the best point found so far and ``timed_out=True`` when it expires;
    * honest: ``SolveResult.f`` and ``.violation`` are ``problem.fgh`` and
      ``problem.violation`` at the returned ``x`` (inside the box [-1, 1]^n), and ``feasible``
      is ``violation <= cno.feas_tol`` (declare ``reads = ("cno.feas_tol",)``);
    * robust: an infeasible problem, or NaN from the model, gives ``feasible=False`` (a point
      or ``x=None``), never an exception other than a numerical one (ArithmeticError,
      LinAlgError, RuntimeError, ValueError, which Procedure 1 turns into a failed solve).

    Procedure 1 accepts the point only if it is feasible and passes the dense check; else it
    executes the extended backup. ``warm`` are starting points (the extended backup first,
    then the shifted previous plan when there is one). ``record``: keep a trace of the
    solver's transient states in ``SolveResult.trace`` (optional, dict of arrays).
    Optional attribute ``budget_s`` (seconds): the budget Procedure 1 passes to every solve
    (default Tc). Return ``SolveResult(x, f, feasible, violation, iterations, evaluations,
    neuronal_time, wall_time_s, timed_out, trace=None, failure="")`` (``failure``: why no
    usable point was found, e.g. "infeasible").
    """

    def solve(self, pvec: np.ndarray, warm: list[np.ndarray], rng: np.random.Generator,
              budget_s: float | None = None, record: bool = False) -> SolveResult:
        """Solve the problem of this step (see the class docstring)."""


__all__ = [
    # planners
    "Planner", "PlanStep", "Observation", "World", "StepRecord", "PHASE_NAVIGATION", "PHASE_TERMINAL",
    # solvers
    "HorizonSolver", "ProblemView", "SolveResult", "HorizonProblem",
    # vehicles
    "Vehicle", "MotionMode", "wrap_angle",
]
