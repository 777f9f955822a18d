"""The closed-loop runner (issue 37 item 0): the one time loop of every run.

The split do-mpc makes between model, controller and simulator: the runner owns time, the
plant (:mod:`neuroplan.sim.plant`: the vehicle plus whatever the experiment's ``plant:``
section adds), the measurement, the recording (trajectory rows, steps.csv rows, plans.npz)
and the waypoint and phase bookkeeping; a :class:`Planner` (Procedure 1 with any horizon
solver, DSP, a plugin) gives the next input sequence for the measured state.

Every Tc, at t = j Tc:

1. measure: y = the plant's state plus its measurement noise (the state itself by default);
2. ``planner.observe(t, y)``: the planner takes in the measurement (Procedure 1 re-rolls its
   backup from y when y is not the state it predicted, and checks it);
3. switching, decided by the runner with the planner's predicates: the previous step's
   waypoint switch (``planner.switch_ready(i, y)``, i <= N - 2), then the terminal phase
   (``planner.terminal_ready(i, y)`` at the last waypoint); in the terminal phase the run
   stops when the SPEC §3 success test holds for y at two consecutive steps;
4. ``planner.plan(obs)`` returns a :class:`PlanStep`: inputs from t on (at least Tc/h rows)
   and the step's records;
5. the plant executes the first Tc/h inputs (after its input delay, if any); the executed
   rows are the history, ``planner.executed(n)`` tells the planner; t <- t + Tc.

The run ends at Tp or at the goal. trajectory.csv rows are the plant's states at the sub-steps
with the input that acted on [t_k, t_k+1) (the last row's input 0).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..config import Terrain, terrain_from_resolved, vehicle_from_resolved
from ..vehicles import Vehicle, make_vehicle
from ..world.gridpath import Route, plan_route
from ..world.switching import switch_ready, terminal_ready
from .plant import make_plant
from .recorder import PlanRecorder
from .records import PHASE_NAVIGATION, PHASE_TERMINAL, RunOutput, StepRecord, steps_frame, success


@dataclass
class World:
    """What a planner is given once, before the first step."""

    resolved: dict  #: the case's resolved run config (plain data)
    terrain: Terrain
    vehicle: Vehicle  #: the planner's model (the plant may differ from it)
    route: Route  #: grid path, waypoints, radii and corridor cells from the start
    rng: np.random.Generator  #: the planner's random stream (the plant has its own)


@dataclass
class Observation:
    """What a planner sees at each step."""

    t: float  #: time (s)
    z: np.ndarray  #: the measured state (nx,)
    waypoint: int  #: index (0-based) of the waypoint the vehicle heads for
    phase: str  #: "navigation" or "terminal"


@dataclass
class PlanStep:
    """A planner's answer at one step.

    ``tau`` (n, m), n >= Tc/h: the inputs from t on, of which the first Tc/h are executed.
    ``record``: the steps.csv row. ``plan``: what plans.npz keeps of the step, a tuple
    (plan_z, plan_tau, backup_z, backup_tau, cells), any of the arrays None; None records
    nothing. ``progress_waypoint``: what the progress bar shows (default: the record's).
    """

    tau: np.ndarray
    record: StepRecord
    plan: tuple | None = None
    progress_waypoint: int | None = None


class Planner:
    """The planner protocol, with the switching rule of a planner that commits to nothing.

    A planner plugin subclasses this and implements :meth:`plan`; :meth:`reset` gets the
    :class:`World`. ``neurons`` (neurons.npz arrays) and ``extra`` (diagnostics) are read
    once the run ends. The default switching predicates are DSP's: the present position
    is the only node of the committed trajectory (SPEC §4.3's rule with p(t) in place of
    the backup).
    """

    name = "planner"

    def reset(self, world: World) -> None:
        """Before the first step: keep the :class:`World` (``self.world``); clear ``neurons`` and ``extra``."""
        self.world = world
        self.neurons: dict = {}
        self.extra: dict = {}

    def observe(self, t: float, z: np.ndarray) -> None:
        """The measurement at time t, before the runner's switching decisions."""

    def switch_ready(self, i: int, z: np.ndarray) -> bool:
        """May the runner switch from waypoint ``i`` to ``i + 1``? (default: the present position decides)"""
        w = self.world
        return switch_ready(w.route, i, z, np.asarray(z, float)[None, :2], float(w.resolved["geometry"]["beta"]))

    def terminal_ready(self, i: int, z: np.ndarray) -> bool:
        """May the runner enter the terminal phase at the last waypoint ``i``? (default: the present position decides)"""
        w = self.world
        return terminal_ready(w.route, i, z, np.asarray(z, float)[:2], float(w.resolved["geometry"]["beta"]))

    def plan(self, obs: Observation) -> PlanStep:  # pragma: no cover - the protocol
        """The inputs from ``obs.t`` on (at least Tc/h rows) and the step's records: implement this."""
        raise NotImplementedError

    def executed(self, n: int) -> None:
        """The first ``n`` inputs of the last :class:`PlanStep` were executed."""


def run_closed_loop(resolved: dict, planner: Planner, rng: np.random.Generator, progress=None) -> RunOutput:
    """Run ``planner`` in closed loop with the case's plant from the start to the goal or Tp.

    ``progress(t, waypoint, solve_time_s)`` is called after every step.
    """
    t_wall = time.perf_counter()
    terrain = terrain_from_resolved(resolved)
    V = make_vehicle(vehicle_from_resolved(resolved))
    route = plan_route(terrain, V, resolved["geometry"], int(resolved["run"]["start"]))
    plant = make_plant(resolved, V)
    planner.reset(World(resolved, terrain, V, route, rng))
    prc = resolved["procedure"]
    ne = V.n_exec
    N, goal = route.n_waypoints, route.goal
    recorder = PlanRecorder(V, route, resolved["run"]["planner"])

    z = V.rest_state(*route.start)  # the plant's (true) state
    t, j, i = 0.0, 0, 0
    phase = PHASE_NAVIGATION
    success_prev = False
    hist_z, hist_tau = [z.copy()], []
    steps: list[StepRecord] = []
    eps_t = 1e-9
    while t < V.Tp - eps_t:
        y = plant.measure(j, z)
        planner.observe(t, y)
        if j > 0 and phase == PHASE_NAVIGATION and i <= N - 2 and planner.switch_ready(i, y):
            i += 1
        if phase == PHASE_NAVIGATION and planner.terminal_ready(i, y):
            phase = PHASE_TERMINAL
        if phase == PHASE_TERMINAL:
            ok_now = success(y, goal, V, prc)
            if ok_now and success_prev:
                break
            success_prev = ok_now
        step = planner.plan(Observation(t, y, i, phase))
        rec = step.record
        steps.append(rec)
        if step.plan is not None:
            recorder.add(t, rec.phase, rec.waypoint, rec.accepted, rec.recovering, *step.plan, rec.solve_time_s)
        tau = np.asarray(step.tau, float)
        if tau.ndim != 2 or tau.shape[0] < ne or tau.shape[1] != V.m:
            raise ValueError(f"planner {resolved['run']['planner']!r} returned inputs of shape {tau.shape}, "
                             f"expected at least ({ne}, {V.m})")
        zs, applied = plant.execute(z, tau[:ne], j * ne)
        planner.executed(ne)
        hist_tau.extend(applied)
        hist_z.extend(zs[1:])
        z = zs[-1].copy()
        t += V.Tc
        j += 1
        if progress is not None:
            st = rec.solve_time_s
            progress(t, rec.waypoint if step.progress_waypoint is None else step.progress_waypoint,
                     0.0 if not np.isfinite(st) else st)
    Z = np.array(hist_z)
    U = np.vstack([np.array(hist_tau).reshape(-1, V.m), np.zeros((1, V.m))])
    tt = np.arange(len(Z)) * V.h
    traj = pd.DataFrame(np.column_stack([tt, Z, U]), columns=["t", *V.state_names, *V.input_names])
    return RunOutput(traj, steps_frame(steps), dict(getattr(planner, "neurons", {}) or {}), route,
                     time.perf_counter() - t_wall, extra=dict(getattr(planner, "extra", {}) or {}),
                     plans=recorder.arrays(), plant=plant.arrays())


__all__ = ["World", "Observation", "PlanStep", "Planner", "run_closed_loop"]

