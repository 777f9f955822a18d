"""Metrics of an executed trajectory (SPEC §6): bound ratios, success, arrival, clearance,
fallbacks, solve times; computed from the written trajectory only, never from planner
internals.

The helpers :func:`input_ratios`, :func:`velocity_ratios`, :func:`success_mask`,
:func:`dense_states` and :func:`clearance_m` are public so that figures and tests can reuse
them; :mod:`neuroplan.verify` deliberately re-implements its checks instead (an independent
second computation, cross-checked in the tests).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import shapely

from ..config import N_INPUT, terrain_from_resolved, vehicle_from_resolved
from .io import DENSE_PER_ROW, PHASE_NAVIGATION, PHASE_TERMINAL, trajectory_columns


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def split_trajectory(config: dict, trajectory: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """trajectory -> (t (n,), z (n, nx), tau (n, m)) in the vehicle's state/input order."""
    cols = trajectory_columns(config)
    arr = trajectory[list(cols)].to_numpy(float)
    n_in = N_INPUT[config["vehicle"]["model"]]
    return arr[:, 0], arr[:, 1:-n_in], arr[:, -n_in:]


def _bounds(config: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    b = config["vehicle"]["bounds"]
    return np.asarray(b["tau_max"], float), np.asarray(b["nu_min"], float), np.asarray(b["nu_max"], float)


def input_ratios(tau: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
    """|tau_j| / tau_max_j, elementwise."""
    return np.abs(np.asarray(tau, float)) / np.asarray(tau_max, float)


def velocity_ratios(nu: np.ndarray, nu_min: np.ndarray, nu_max: np.ndarray) -> np.ndarray:
    """One-sided bound ratios of velocities, elementwise (> 1 means a bound is broken).

    Positive values are divided by nu_max, negative ones by |nu_min|.  Where nu_min = 0 (the
    ASV's surge, no reversing) any negative value breaks the bound; its ratio is reported as
    1 + |value| / nu_scale with nu_scale = max(|nu_min|, |nu_max|).
    """
    nu = np.asarray(nu, float)
    nu_min = np.asarray(nu_min, float)
    nu_max = np.asarray(nu_max, float)
    scale = np.maximum(np.abs(nu_min), np.abs(nu_max))
    lower = np.abs(nu_min)
    safe_lower = np.where(lower > 0, lower, 1.0)
    neg = np.where(lower > 0, -nu / safe_lower, 1.0 + np.abs(nu) / scale)
    return np.where(nu > 0, nu / nu_max, np.where(nu < 0, neg, 0.0))


def _max_or(a: np.ndarray, default: float = 0.0) -> float:
    a = np.asarray(a, float)
    if a.size == 0:
        return default
    if np.any(np.isnan(a)):
        return float("nan")
    return float(a.max())


def success_mask(config: dict, z: np.ndarray) -> np.ndarray:
    """SPEC §3 success test per row: ‖p − p_d‖ ≤ success_pos, |wrap(ψ − ψ_d)| ≤ success_psi and
    every velocity within rest_frac of nu_scale (= the larger magnitude of its two bounds)."""
    z = np.atleast_2d(np.asarray(z, float))
    proc = config["procedure"]
    goal = np.asarray(config["terrain"]["goal"], float)
    _, nu_min, nu_max = _bounds(config)
    scale = np.maximum(np.abs(nu_min), np.abs(nu_max))
    pos_ok = np.hypot(z[:, 0] - goal[0], z[:, 1] - goal[1]) <= proc["success_pos"]
    psi_ok = np.abs(wrap_angle(z[:, 2] - goal[2])) <= proc["success_psi"]
    rest_ok = np.all(np.abs(z[:, 3:]) <= proc["rest_frac"] * scale, axis=1)
    return pos_ok & psi_ok & rest_ok


def arrival_time_s(t: np.ndarray, ok: np.ndarray) -> float:
    """First time from which the success test holds on every remaining row; NaN if never."""
    ok = np.asarray(ok, bool)
    if ok.size == 0 or not ok[-1]:
        return float("nan")
    bad = np.flatnonzero(~ok)
    k = 0 if bad.size == 0 else int(bad[-1]) + 1
    return float(t[k])


def dense_states(vehicle, t: np.ndarray, z: np.ndarray, tau: np.ndarray, per_row: int = DENSE_PER_ROW) -> np.ndarray:
    """States at ``per_row`` equally spaced points of every row interval (RK4 with step
    (t_{k+1} − t_k)/per_row from each row's state and input), plus the final row: shape
    ((n − 1)·per_row + 1, nx)."""
    n = len(t)
    if n < 2:
        return np.asarray(z, float).copy()
    h = (np.diff(t) / per_row)[:, None]
    zk = np.asarray(z[:-1], float).copy()
    tk = np.asarray(tau[:-1], float)
    out = np.empty((n - 1, per_row, z.shape[1]))
    for j in range(per_row):
        out[:, j] = zk
        zk = vehicle.rk4_step(zk, tk, h)
    return np.vstack([out.reshape(-1, z.shape[1]), z[-1:]])


def clearance_m(terrain, footprint_m: float, xy: np.ndarray) -> np.ndarray:
    """Signed clearance of the footprint disc at positions ``xy`` (n, 2): distance from the
    centre to the nearest uninflated obstacle or box edge minus the footprint radius
    (negative inside an obstacle or outside the box)."""
    xy = np.atleast_2d(np.asarray(xy, float))
    x, y = xy[:, 0], xy[:, 1]
    xmin, xmax, ymin, ymax = terrain.box
    d = np.minimum.reduce([x - xmin, xmax - x, y - ymin, ymax - y])
    pts = shapely.points(xy)
    for verts in terrain.obstacles:
        poly = shapely.Polygon(verts)
        dist = shapely.distance(poly, pts)
        inside = shapely.contains_xy(poly, x, y)
        if np.any(inside):
            dist = np.where(inside, -shapely.distance(poly.exterior, pts), dist)
        d = np.minimum(d, dist)
    return d - float(footprint_m)


def _bool_series(s: pd.Series) -> np.ndarray:
    def conv(v):
        if isinstance(v, str):
            return v.strip().lower() in ("true", "1", "yes")
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return False
        return bool(v)
    return np.array([conv(v) for v in s], dtype=bool)


# ============================================================================ metrics
def compute_metrics(config: dict, trajectory: pd.DataFrame, steps: pd.DataFrame, wall_time_s: float,
                    plant: dict | None = None) -> dict:
    """Metrics of an executed trajectory (SPEC §6), from the written data only.

    * ``success``: the SPEC §3 success test on the final row;
    * ``arrival_time_s``: first time from which the test holds to the end (NaN if never);
    * ``path_length_m``: sum of row-to-row position increments;
    * ``min_clearance_m``: minimum over :func:`dense_states` samples of :func:`clearance_m`
      (uninflated obstacles and box edges);
    * ``max_input_ratio``: max |tau_j| / tau_max_j over executed rows (all but the last);
    * ``max_velocity_ratio``: max of :func:`velocity_ratios` over all rows;
    * ``fallbacks``: steps with ``accepted`` false in phases navigation/terminal;
      ``fallback_rate`` = fallbacks / steps of those phases (0 without steps) and
      ``rejections``: {reason: count} of those steps (steps.csv ``reason``; "unknown" when
      a steps.csv has no reason column) (SPEC §6, revision 2);
    * ``input_tv_per_s``: total variation of the normalised executed inputs,
      sum over inputs and executed rows of |tau_{k+1} - tau_k| / tau_max, divided by the
      duration t_final (rows k, k+1 both executed: the last row's placeholder input 0 is not
      an input; NaN for a run of zero duration);
    * ``n_steps``, ``solve_time_{median,p95,max}_s`` (NaN if no steps), ``wall_time_s``;
    * run keys ``planner, terrain, vehicle, start, seed``; and the final errors
      ``final_position_error_m``, ``final_heading_error_rad``, ``t_final_s``;
    * ``collided``: the footprint touched an obstacle or left the box (min clearance < 0);
      under a plant that differs from the model a collision is a result, not an error;
    * ``backup_breaks``: steps at which the backup, re-rolled from the measured state, failed
      the dense check (steps.csv ``backup``; 0 when the plant is the model) and
      ``first_backup_break_s`` the time of the first (NaN if none).

    ``plant`` (plant.npz's arrays, :mod:`neuroplan.sim.plant`): the dense samples between the
    rows then come from the plant's dynamics with the recorded disturbance, not the model's.
    """
    from ..vehicles import make_vehicle

    terrain = terrain_from_resolved(config)
    vehicle = make_vehicle(vehicle_from_resolved(config))
    t, z, tau = split_trajectory(config, trajectory)
    tau_max, nu_min, nu_max = _bounds(config)
    ok = success_mask(config, z)
    goal = np.asarray(config["terrain"]["goal"], float)
    if plant:
        from ..sim.plant import plant_dense_states, plant_vehicle

        dense = plant_dense_states(plant_vehicle(config, plant), plant, t, z, tau, DENSE_PER_ROW)
    else:
        dense = dense_states(vehicle, t, z, tau)
    clear = clearance_m(terrain, vehicle.footprint, dense[:, :2])
    path_length = float(np.sum(np.hypot(np.diff(z[:, 0]), np.diff(z[:, 1]))))
    st = steps
    if len(st):
        phase = st["phase"].astype(str).to_numpy()
        accepted = _bool_series(st["accepted"])
        in_phase = np.isin(phase, [PHASE_NAVIGATION, PHASE_TERMINAL])
        rejected = in_phase & ~accepted
        fallbacks = int(np.sum(rejected))
        n_phase = int(np.sum(in_phase))
        if "reason" in st.columns:
            reasons = st["reason"].fillna("").astype(str).to_numpy()[rejected]
        else:
            reasons = np.array(["unknown"] * fallbacks)
        reasons = np.where(reasons == "", "unknown", reasons)
        rejections = {str(k): int(v) for k, v in zip(*np.unique(reasons, return_counts=True), strict=True)}
        stime = pd.to_numeric(st["solve_time_s"], errors="coerce").to_numpy(float)
        stime = stime[np.isfinite(stime)]
    else:
        fallbacks, n_phase, rejections, stime = 0, 0, {}, np.array([])
    if len(st) and "backup" in st.columns:
        broke = st["backup"].fillna("").astype(str).to_numpy() != ""
        breaks = int(np.sum(broke))
        first_break = float(pd.to_numeric(st["t"], errors="coerce").to_numpy(float)[broke][0]) if breaks else float("nan")
    else:
        breaks, first_break = 0, float("nan")
    dtau = np.abs(np.diff(tau[:-1], axis=0)) / tau_max if len(tau) > 2 else np.zeros((0, len(tau_max)))
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    run = config["run"]
    return {
        "success": bool(ok[-1]),
        "arrival_time_s": arrival_time_s(t, ok),
        "path_length_m": path_length,
        "min_clearance_m": float(np.min(clear)),
        "max_input_ratio": _max_or(input_ratios(tau[:-1], tau_max)),
        "max_velocity_ratio": _max_or(velocity_ratios(z[:, 3:], nu_min, nu_max)),
        "fallbacks": fallbacks,
        "fallback_rate": fallbacks / n_phase if n_phase else 0.0,
        "rejections": rejections,
        "input_tv_per_s": float(dtau.sum() / duration) if duration > 0 else float("nan"),
        "n_steps": int(len(st)),
        "solve_time_median_s": float(np.median(stime)) if stime.size else float("nan"),
        "solve_time_p95_s": float(np.percentile(stime, 95)) if stime.size else float("nan"),
        "solve_time_max_s": float(np.max(stime)) if stime.size else float("nan"),
        "wall_time_s": float(wall_time_s),
        "planner": run["planner"],
        "terrain": run["terrain"],
        "vehicle": run["vehicle"],
        "start": int(run["start"]),
        "seed": int(run["seed"]),
        "final_position_error_m": float(np.hypot(z[-1, 0] - goal[0], z[-1, 1] - goal[1])),
        "final_heading_error_rad": float(abs(wrap_angle(z[-1, 2] - goal[2]))),
        "t_final_s": float(t[-1]),
        "collided": bool(np.min(clear) < 0.0),
        "backup_breaks": breaks,
        "first_backup_break_s": first_break,
    }


