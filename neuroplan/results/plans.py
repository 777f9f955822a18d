"""``plans.npz``: the receding horizon step by step (SPEC §6, revision 2).

``trajectory.csv`` holds what was executed; ``plans.npz`` holds what the planner looked at
in every receding-horizon step: the plan on [t, t+T], the extended backup on [t, t+T] that
is executed instead when the plan is rejected, whether the plan was accepted, and the
free-space cells the horizon problem used. It is what ``neuroplan animate`` draws, and it
is written for drawing: states and inputs in float32, ``np.savez_compressed``, no pickles.

Keys (S receding-horizon steps, K sub-steps per horizon, nx states, m inputs, F the most
facets of any cell; time runs along axis 1 of the per-step arrays)::

    planner          ()             'ndp' | 'ipopt' | 'dsp'
    state_names      (nx,)          trajectory.csv state columns (x, y, psi, velocities)
    input_names      (m,)           trajectory.csv input columns
    h, Tc, T         ()             sub-step, executed part and horizon (s)
    waypoints        (N, 2)         the route's waypoints (m); radii (N,) their discs
    t                (S,)           step start time (s), = steps.csv t
    phase            (S,)           'navigation' | 'terminal' | 'hold' (plan: the executed backup)
    waypoint         (S,)           1-based waypoint of the step, = steps.csv waypoint
    accepted         (S,)           the plan was executed (else the backup was)
    recovering       (S,)           the backup headed for the previous waypoint (SPEC §4.3)
    has_plan         (S,)           a plan exists (False: the solver returned no point, or
                                    DSP found no admissible rollout)
    plan_z           (S, K+1, nx)   the plan's states on [t, t+T] (NaN where no plan)
    plan_tau         (S, K, m)      its inputs, tau_k held on [t_k, t_k + h)
    has_backup       (S,)           a backup exists
    backup_z         (S, K+1, nx)   the extended backup's states on [t, t+T] (NaN where none)
    backup_tau       (S, K, m)      its inputs
    solve_time_s     (S,)           = steps.csv solve_time_s
    step_cells       (S, C)         indices into the cell_* arrays of the cells used in the
                                    step (constraint (4d)), -1 padded
    cell_vertices    (n_cells, F, 2)  CCW vertices of every corridor cell (NaN padded)
    cell_A           (n_cells, F, 2)  unit facet normals, cell_b (n_cells, F) offsets:
                                    cell = {p : A p <= b} over its first cell_n_facets rows
    cell_n_facets    (n_cells,)

For NDP and IPOPT (Procedure 1) the plan is the solver's point rolled out from z(t) (also
when the acceptance test rejects it: that is what a rejected plan looks like), and the
backup is the extended backup (tau^, z^) of SPEC §4.3. DSP has no backup: its plan is the
chosen kinematic rollout; when no rollout is admissible it has no plan, and its "backup"
is the braking profile it executes instead (kinematic rollout as well).

The planners record it (:class:`neuroplan.sim.recorder.PlanRecorder`); this module
writes and reads it. Recording reads the planner's arrays and never feeds anything back:
trajectory.csv and steps.csv are the same with or without it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..config import ConfigError
from .npz import npz_bytes

PLANS_FILE = "plans.npz"
#: per-step keys that must share the step axis
STEP_KEYS = ("t", "phase", "waypoint", "accepted", "recovering", "has_plan", "plan_z", "plan_tau", "has_backup",
             "backup_z", "backup_tau", "solve_time_s", "step_cells")
REQUIRED_KEYS = STEP_KEYS + ("planner", "state_names", "input_names", "h", "Tc", "T", "waypoints", "radii",
                             "cell_vertices", "cell_A", "cell_b", "cell_n_facets")


def plans_bytes(plans: dict[str, np.ndarray]) -> bytes:
    """plans.npz's bytes (compressed, no object arrays)."""
    return npz_bytes(plans, "plans")


def read_plans(run_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    """plans.npz of a run folder; ConfigError when missing or malformed."""
    path = Path(run_dir) / PLANS_FILE
    if not path.is_file():
        raise ConfigError(path, None, "file not found (run folders written before plans.npz existed have none: rerun "
                                      "the case with --force)")
    try:
        with np.load(path, allow_pickle=False) as z:
            plans = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise ConfigError(path, None, f"cannot read: {exc}") from None
    missing = [k for k in REQUIRED_KEYS if k not in plans]
    if missing:
        raise ConfigError(path, missing[0], "missing key")
    S = len(plans["t"])
    for k in STEP_KEYS:
        if plans[k].shape[:1] != (S,):
            raise ConfigError(path, k, f"expected {S} steps along axis 0, got shape {plans[k].shape}")
    return plans
