"""Independent re-check of finished runs (SPEC §5): ``neuroplan verify RUN_DIR...``.

Nothing here reuses the planner's feasibility code (no geometry/problems/procedure modules,
no smooth constraint G, no inflated obstacles, no corridors).  From the run folder alone
(config.yaml + trajectory.csv, read by :func:`neuroplan.results.read_run`) it rebuilds the
terrain and the vehicle model and checks:

(a) **dynamics** — every row k < n−1 is integrated with its input τ_k over [t_k, t_{k+1})
    by a classical RK4 written here, with :data:`FINE_SUBSTEPS` = 10 equal sub-steps per row
    and the model's ODE right-hand side ``vehicle.f``; the result must match row k+1 within
    :data:`DYNAMICS_TOL` = 1e-4 of the state scale (positions per 1 m, heading per 1 rad,
    wrapped, velocities per nu_scale = max(|nu_min|, |nu_max|)).  Times must increase
    strictly, and row 0 must be the configured start (``terrain.starts[run.start]``) at rest
    (ν(0) = 0, SPEC §4.3), within the same tolerance.
(b) **collisions** — at the 10 fine-integration points of every row interval (the row's
    own state and 9 interior points) and at the final row, the footprint disc is outside
    every *uninflated* obstacle and inside the box (shapely distances; the signed clearance
    must be ≥ −:data:`COLLISION_TOL_M`).  On a terrain made from an occupancy-grid map the
    disc must also clear the map's own cells, not only the polygons made from them: the
    blocked cells (occupied, and unknown ones under ``unknown: occupied``), decoded from the
    map embedded in config.yaml, are indexed by their centres in a k-d tree; for every
    point the cells whose centre lies within (distance to the nearest centre + half a cell
    diagonal) are taken, and the exact distance from the point to each cell's square
    (negative inside) minus the footprint radius enters the minimum
    (:func:`_map_clearances_m`).  Specks the terrain dropped (``speck_area``) are still
    checked this way.
(c) **bounds** — the largest |τ_j|/τ_max_j over the executed rows (the last row's input is
    never executed and is ignored) and the largest one-sided velocity ratio over all rows
    (positive values per nu_max, negative per |nu_min|; where nu_min = 0 any negative value
    is a violation, reported as 1 + |value|/nu_scale).  A ratio above 1 + :data:`BOUND_TOL`
    fails — except for runs of planner ``dsp``, the paper's baseline that is *known* to break
    bounds (SPEC §4.4): there the ratios are reported and the check is marked
    ``reported``, not failed, so that its violations are shown rather than hidden.
(d) **arrival** — the SPEC §3 success test on the final row: ‖p − p_d‖ ≤
    procedure.success_pos, |wrap(ψ − ψ_d)| ≤ procedure.success_psi and every |ν_j| ≤
    procedure.rest_frac · nu_scale_j.
(e) **honesty** — what the run folder's metrics.json reports (success, the two bound
    ratios, the smallest clearance) agrees with the values recomputed here.

Verdict (SPEC §5, revision 2): a run *fails* if it breaks the dynamics, collides, reports
dishonest metrics, or (every planner that promises the bounds: ndp, ipopt, fatrop and any plugin without
``bounds_reported = True``) breaks a bound. A
missed goal, and DSP's bound violations, are results: shown in the table, not failures.

Under a plant that differs from the model (SPEC §11, a run folder with ``plant.npz``), (a)
integrates the plant, not the model: the vehicle with the recorded mismatch factors, the
recorded current, force and slip of each row's sub-step (``neuroplan.sim.plant.plant_rhs``),
and the inputs that acted (trajectory.csv records them after any input delay). The
nominal model's drift is reported beside it: how far (m) the model alone, integrated from
the start with the same inputs, would have gone from the executed positions (largest over
the rows). A collision, and a velocity beyond its bound, under such a plant are results
(reported, the check marked ``reported``), not failures, unless ``strict``; the input bounds,
which every planner but DSP promises whatever the plant does, still fail. ``model="nominal"``
checks a disturbed run against the planner's model instead (its dynamics then fail: the
disturbance really acts).

Velocity bounds are checked at the rows (the sub-step samples, where (4c) is imposed), not
at the fine points in between.  :func:`verify_command` prints one table row per run and
returns 1 if any run fails (see the verdict above), else 0; a path that is not a run or experiment
folder raises :class:`~neuroplan.config.ConfigError` (the CLI exits 2).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

from .config import ConfigError, terrain_from_resolved, vehicle_from_resolved
from .config.registry import bounds_reported
from .results import COMPLETE_MARKER, Run, complete_run_dirs, is_complete, read_run

#: max dynamics error relative to the state scale (SPEC §5)
DYNAMICS_TOL = 1e-4
#: RK4 sub-steps per trajectory row for the fine integration, and dense points per row
FINE_SUBSTEPS = 10
#: a bound ratio above 1 + BOUND_TOL fails the bound check
BOUND_TOL = 1e-9
#: clearance (m) below −COLLISION_TOL_M is a collision (touching is allowed)
COLLISION_TOL_M = 1e-9


@dataclass
class VerifyResult:
    """Outcome of the four SPEC §5 checks on one run folder."""

    run_id: str
    path: Path
    planner: str
    n_rows: int
    # (a) dynamics
    dynamics_error: float = float("nan")  # max error / state scale over rows
    dynamics_row: int = -1  # row k whose integration misses row k+1 the most
    start_error: float = float("nan")  # row 0 vs configured start at rest, / state scale
    dynamics_ok: bool = False
    # (b) collisions
    min_clearance_m: float = float("nan")
    min_clearance_t_s: float = float("nan")
    polygon_clearance_m: float = float("nan")  # against the terrain's polygons only
    collisions_ok: bool = False
    collision_reported: bool = False  # a collision under a disturbing plant: a result, not a failure
    # the plant (SPEC §11): "model" (the planner's model exactly) or "plant" (plant.npz's realisation)
    against: str = "model"
    nominal_drift_m: float = float("nan")  # the model alone, open loop from the start, vs the executed positions
    # (c) bounds
    max_input_ratio: float = float("nan")
    max_velocity_ratio: float = float("nan")
    bounds_status: str = "fail"  # pass | fail | reported
    # (d) arrival
    final_position_error_m: float = float("nan")
    final_heading_error_rad: float = float("nan")
    final_rest_ratio: float = float("nan")  # max |nu_j| / nu_scale_j on the final row
    arrived: bool = False
    unreachable: bool = False  # metrics.json status "unreachable": no route, nothing ran (issue 38)
    # (e) honesty: the run folder's metrics.json agrees with the recomputed values
    honest: bool = False
    messages: list[str] = field(default_factory=list)

    @property
    def bounds_ok(self) -> bool:
        return self.bounds_status != "fail"

    @property
    def ok(self) -> bool:
        """SPEC §5 (revision 2): a run fails if it collides, breaks the dynamics, reports
        metrics that disagree with the recomputed ones, or (ndp, ipopt) breaks a bound. A
        missed goal, or DSP's bound violations truthfully reported, are results."""
        return self.dynamics_ok and self.collisions_ok and self.bounds_ok and self.honest

    @property
    def verdict(self) -> str:
        failed = [name for name, good in (("dynamics", self.dynamics_ok), ("collisions", self.collisions_ok),
                                          ("bounds", self.bounds_ok), ("honesty", self.honest)) if not good]
        if failed:
            return "FAIL(" + ",".join(failed) + ")"
        notes = [n for n, on in (("collision reported", self.collision_reported),
                                 ("bounds reported", self.bounds_status == "reported"),
                                 ("unreachable", self.unreachable),
                                 ("goal missed", not self.arrived and not self.unreachable)) if on]
        return "PASS(" + ", ".join(notes) + ")" if notes else "PASS"


# ============================================================================ checks
def _wrap(a):
    return (np.asarray(a, float) + math.pi) % (2 * math.pi) - math.pi


def _rk4(vehicle, z: np.ndarray, tau: np.ndarray, h: np.ndarray, rhs=None) -> np.ndarray:
    """One classical RK4 step of ``vehicle.f`` (or ``rhs``) per row (z (n, nx), tau (n, m), h (n, 1))."""
    f = vehicle.f if rhs is None else rhs
    k1 = f(z, tau)
    k2 = f(z + 0.5 * h * k1, tau)
    k3 = f(z + 0.5 * h * k2, tau)
    k4 = f(z + h * k3, tau)
    return z + h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0


def _state_scale(vehicle) -> np.ndarray:
    nu_scale = np.maximum(np.abs(np.asarray(vehicle.nu_min, float)), np.abs(np.asarray(vehicle.nu_max, float)))
    return np.concatenate([[1.0, 1.0, 1.0], nu_scale])


def _state_error(vehicle, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-row max |a − b| / scale (heading difference wrapped); NaN -> inf."""
    d = np.abs(a - b)
    d[:, 2] = np.abs(_wrap(a[:, 2] - b[:, 2]))
    e = np.max(d / _state_scale(vehicle), axis=1)
    return np.where(np.isnan(e), np.inf, e)


def _fine_integration(vehicle, t: np.ndarray, z: np.ndarray, tau: np.ndarray,
                      rhs=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(end states of every row interval (n−1, nx), dense points (N, nx), their times (N,)).
    ``rhs(z, tau)`` (batched over rows) in place of ``vehicle.f``: the plant's."""
    n = len(t)
    if n < 2:
        return np.empty((0, z.shape[1])), z.copy(), t.copy()
    dt = np.diff(t)
    h = (dt / FINE_SUBSTEPS)[:, None]
    zk = z[:-1].copy()
    uk = tau[:-1]
    pts = np.empty((n - 1, FINE_SUBSTEPS, z.shape[1]))
    for j in range(FINE_SUBSTEPS):
        pts[:, j] = zk
        zk = _rk4(vehicle, zk, uk, h, rhs)
    times = t[:-1, None] + np.arange(FINE_SUBSTEPS)[None, :] * h
    dense = np.vstack([pts.reshape(-1, z.shape[1]), z[-1:]])
    dense_t = np.concatenate([times.reshape(-1), t[-1:]])
    return zk, dense, dense_t


def _clearances_m(terrain, footprint_m: float, xy: np.ndarray) -> np.ndarray:
    """Signed distance from the footprint disc to the uninflated obstacles and the box edges."""
    x, y = xy[:, 0], xy[:, 1]
    pts = shapely.points(x, y)
    xmin, xmax, ymin, ymax = terrain.box
    box = shapely.box(xmin, ymin, xmax, ymax)
    in_box = shapely.contains_xy(box, x, y)
    to_edge = shapely.distance(box.exterior, pts)
    clear = np.where(in_box, to_edge, -to_edge)
    for verts in terrain.obstacles:
        obstacle = shapely.Polygon(verts)
        outside = shapely.distance(obstacle, pts)
        inside = shapely.contains_xy(obstacle, x, y)
        if np.any(inside):
            outside = np.where(inside, -shapely.distance(obstacle.boundary, pts), outside)
        clear = np.minimum(clear, outside)
    return clear - footprint_m


def _map_clearances_m(occupancy, footprint_m: float, xy: np.ndarray) -> np.ndarray:
    """Signed clearance of the footprint disc from the map's blocked cells (squares), m.

    Exact: with d0 the distance from a point to the nearest cell centre, every square nearer
    than that centre's square has its centre within d0 + (half diagonal) of the point, so
    those cells are the candidates. inf only for a map without blocked cells.
    """
    from scipy.spatial import cKDTree

    out = np.full(len(xy), math.inf)
    ys, xs = np.nonzero(occupancy.blocked)
    if xs.size == 0 or len(xy) == 0:
        return out
    r = float(occupancy.resolution)
    x0, y0 = occupancy.origin
    centres = np.column_stack([x0 + (xs + 0.5) * r, y0 + (ys + 0.5) * r])
    tree = cKDTree(centres)
    d0, _ = tree.query(xy)
    near = tree.query_ball_point(xy, d0 + 0.5 * math.sqrt(2.0) * r * (1 + 1e-9) + 1e-12)
    counts = np.fromiter((len(n) for n in near), dtype=int, count=len(near))
    if counts.sum() == 0:
        return out
    pi = np.repeat(np.arange(len(xy)), counts)
    ci = np.fromiter((c for n in near for c in n), dtype=int, count=int(counts.sum()))
    d = np.abs(xy[pi] - centres[ci]) - 0.5 * r  # per axis: > 0 outside the square's slab
    outside = np.hypot(np.maximum(d[:, 0], 0.0), np.maximum(d[:, 1], 0.0))
    signed = np.where(np.all(d <= 0, axis=1), np.max(d, axis=1), outside)
    np.minimum.at(out, pi, signed - footprint_m)
    return out


def _velocity_ratio(nu: np.ndarray, nu_min: np.ndarray, nu_max: np.ndarray) -> float:
    """Largest one-sided velocity bound ratio (see the module docstring)."""
    worst = 0.0
    for j in range(nu.shape[1]):
        col = nu[:, j]
        if np.any(np.isnan(col)):
            return float("nan")
        scale = max(abs(nu_min[j]), abs(nu_max[j]))
        pos = col[col > 0]
        neg = -col[col < 0]
        if pos.size:
            worst = max(worst, float(pos.max()) / nu_max[j])
        if neg.size:
            if nu_min[j] < 0:
                worst = max(worst, float(neg.max()) / -nu_min[j])
            else:
                worst = max(worst, 1.0 + float(neg.max()) / scale)
    return worst


def _open_loop_drift_m(vehicle, t: np.ndarray, z: np.ndarray, tau: np.ndarray) -> float:
    """Largest distance (m) between the executed positions and the model's own rollout of the
    executed inputs from the first row (FINE_SUBSTEPS RK4 steps per row)."""
    if len(t) < 2:
        return 0.0
    zk = z[:1].copy()
    worst = 0.0
    for k in range(len(t) - 1):
        h = np.array([[(t[k + 1] - t[k]) / FINE_SUBSTEPS]])
        for _ in range(FINE_SUBSTEPS):
            zk = _rk4(vehicle, zk, tau[k:k + 1], h)
        d = float(np.hypot(zk[0, 0] - z[k + 1, 0], zk[0, 1] - z[k + 1, 1]))
        worst = max(worst, d) if math.isfinite(d) else math.inf
    return worst


def verify_run(run: str | os.PathLike | Run, model: str = "plant", strict: bool = False) -> VerifyResult:
    """Run the four SPEC §5 checks on one complete run folder (path or :class:`Run`).

    ``model``: "plant" integrates the run's plant (plant.npz, when the folder has one), or
    "nominal" the planner's model whatever the plant was. ``strict``: a collision or a
    velocity bound broken under a disturbing plant fails instead of being reported."""
    from .sim.plant import plant_rhs, plant_vehicle, row_disturbances
    from .vehicles import make_vehicle

    if not isinstance(run, Run):
        run = read_run(run)
    cfg = run.config
    terrain = terrain_from_resolved(cfg)
    vehicle = make_vehicle(vehicle_from_resolved(cfg))
    planner = str(cfg["run"]["planner"])
    res = VerifyResult(run.run_id, run.path, planner, len(run.trajectory))
    cols = ["t", *vehicle.state_names, *vehicle.input_names]
    if list(run.trajectory.columns) != cols:
        raise ConfigError(run.path / "trajectory.csv", "columns", f"expected exactly {','.join(cols)} for {vehicle.model}")
    arr = run.trajectory.to_numpy(float)
    t, z, tau = arr[:, 0], arr[:, 1:1 + vehicle.nx], arr[:, 1 + vehicle.nx:]
    nu_min, nu_max = np.asarray(vehicle.nu_min, float), np.asarray(vehicle.nu_max, float)
    tau_max = np.asarray(vehicle.tau_max, float)
    nu_scale = np.maximum(np.abs(nu_min), np.abs(nu_max))
    real = _read_plant(run.path)
    rhs = None
    if real is not None and model == "plant":
        res.against = "plant"
        vp = plant_vehicle(cfg, real)
        dist = row_disturbances(real, max(len(t) - 1, 0))

        def rhs(zz, uu):  # the rows' own disturbance values (each row is one sub-step)
            return plant_rhs(vp, zz, uu, dist)
    disturbed = real is not None and bool(str(np.asarray(real.get("settings", "{}"))) not in ("{}", ""))

    # (a) dynamics ------------------------------------------------------------------
    start = np.asarray(cfg["terrain"]["starts"][int(cfg["run"]["start"])], float)
    z0 = np.concatenate([start, np.zeros(vehicle.nv)])
    res.start_error = float(_state_error(vehicle, z[:1], z0[None])[0])
    finite_times = bool(np.all(np.isfinite(t)))
    increasing = bool(np.all(np.diff(t) > 0)) if finite_times else False
    if not increasing:
        res.messages.append("dynamics: times are not finite and strictly increasing")
        res.dynamics_error = math.inf
        dense, dense_t = z.copy(), t.copy()
    else:
        z_end, dense, dense_t = _fine_integration(vehicle, t, z, tau, rhs)
        if real is not None:
            res.nominal_drift_m = _open_loop_drift_m(vehicle, t, z, tau)
        if len(t) >= 2:
            err = _state_error(vehicle, z_end, z[1:])
            k = int(np.argmax(err))
            res.dynamics_error, res.dynamics_row = float(err[k]), k
        else:
            res.dynamics_error = 0.0
    res.dynamics_ok = bool(increasing and res.dynamics_error <= DYNAMICS_TOL and res.start_error <= DYNAMICS_TOL)
    if increasing and not res.dynamics_error <= DYNAMICS_TOL:
        res.messages.append(f"dynamics: row {res.dynamics_row} integrated over its interval misses row "
                            f"{res.dynamics_row + 1} by {res.dynamics_error:.3g} (tolerance {DYNAMICS_TOL:g})")
    if not res.start_error <= DYNAMICS_TOL:
        res.messages.append(f"dynamics: row 0 is not the configured start at rest (error {res.start_error:.3g})")

    # (b) collisions ----------------------------------------------------------------
    finite = np.all(np.isfinite(dense[:, :2]), axis=1)
    if not np.all(finite):
        res.messages.append("collisions: non-finite positions")
        res.min_clearance_m = -math.inf
    else:
        clear = _clearances_m(terrain, vehicle.footprint, dense[:, :2])
        res.polygon_clearance_m = float(np.min(clear))  # what metrics.json reports (honesty)
        if getattr(terrain, "occupancy", None) is not None:  # the map's own cells too
            clear = np.minimum(clear, _map_clearances_m(terrain.occupancy, vehicle.footprint, dense[:, :2]))
        i = int(np.argmin(clear))
        res.min_clearance_m, res.min_clearance_t_s = float(clear[i]), float(dense_t[i])
    res.collisions_ok = bool(res.min_clearance_m >= -COLLISION_TOL_M)
    if not res.collisions_ok and disturbed and not strict and math.isfinite(res.min_clearance_m):
        res.collisions_ok, res.collision_reported = True, True  # a result under disturbance (SPEC §11)
    if not res.collisions_ok and math.isfinite(res.min_clearance_m):
        res.messages.append(f"collisions: footprint overlaps an obstacle or the box edge by "
                            f"{-res.min_clearance_m:.3g} m at t = {res.min_clearance_t_s:.4g} s")

    # (c) bounds --------------------------------------------------------------------
    executed = tau[:-1]
    if executed.size == 0:
        res.max_input_ratio = 0.0
    elif np.any(np.isnan(executed)):
        res.max_input_ratio = math.nan
    else:
        res.max_input_ratio = float(np.max(np.abs(executed) / tau_max))
    res.max_velocity_ratio = _velocity_ratio(z[:, 3:], nu_min, nu_max)
    within = res.max_input_ratio <= 1.0 + BOUND_TOL and res.max_velocity_ratio <= 1.0 + BOUND_TOL
    if within:
        res.bounds_status = "pass"
    elif bounds_reported(planner) or (disturbed and not strict and res.max_input_ratio <= 1.0 + BOUND_TOL):
        res.bounds_status = "reported"
        res.messages.append(f"bounds (reported, planner {planner}): max input ratio {res.max_input_ratio:.4g}, "
                            f"max velocity ratio {res.max_velocity_ratio:.4g}")
    else:
        res.bounds_status = "fail"
        res.messages.append(f"bounds: max input ratio {res.max_input_ratio:.6g}, "
                            f"max velocity ratio {res.max_velocity_ratio:.6g} (limit 1)")

    # (d) arrival -------------------------------------------------------------------
    proc = cfg["procedure"]
    goal = np.asarray(cfg["terrain"]["goal"], float)
    zf = z[-1]
    res.final_position_error_m = float(math.hypot(zf[0] - goal[0], zf[1] - goal[1]))
    res.final_heading_error_rad = float(abs(_wrap(zf[2] - goal[2])))
    res.final_rest_ratio = float(np.max(np.abs(zf[3:]) / nu_scale))
    res.arrived = bool(res.final_position_error_m <= float(proc["success_pos"])
                       and res.final_heading_error_rad <= float(proc["success_psi"])
                       and res.final_rest_ratio <= float(proc["rest_frac"]))
    if not res.arrived:
        res.messages.append(f"arrival: final position error {res.final_position_error_m:.3g} m "
                            f"(<= {proc['success_pos']:g}), heading error {res.final_heading_error_rad:.3g} rad "
                            f"(<= {proc['success_psi']:g}), speed {res.final_rest_ratio:.3g} of bound "
                            f"(<= {proc['rest_frac']:g})")
        if run.metrics.get("status") == "unreachable":  # the driver's folder of a start with no route
            res.unreachable = True
            res.messages[-1] = f"unreachable: {run.metrics.get('reason', 'no route from the start to the goal')}"

    # (e) honesty -------------------------------------------------------------------
    res.honest = _check_honesty(run.metrics, res)
    return res


#: relative tolerance of the honesty check on reported ratios (both sides compute them in
#: double precision from the same rows; they differ only by rounding)
HONESTY_RTOL = 1e-9
#: absolute tolerance (m) on the reported clearance: the run's and the verifier's fine
#: integrations sample the same instants but may differ by rounding
HONESTY_CLEARANCE_M = 1e-6


def _check_honesty(metrics: dict, res: VerifyResult) -> bool:
    """Whether the reported metrics (success, bound ratios, clearance) agree with ``res``."""
    bad = []
    if bool(metrics.get("success")) != res.arrived:
        bad.append(f"success reported {metrics.get('success')}, recomputed {res.arrived}")
    for key, mine in (("max_input_ratio", res.max_input_ratio), ("max_velocity_ratio", res.max_velocity_ratio)):
        theirs = metrics.get(key)
        if theirs is None or not (math.isfinite(mine) and abs(float(theirs) - mine) <= HONESTY_RTOL * max(1.0, abs(mine))):
            bad.append(f"{key} reported {theirs}, recomputed {mine:.9g}")
    theirs = metrics.get("min_clearance_m")  # the run's metrics measure to the terrain's polygons
    mine = res.polygon_clearance_m if math.isfinite(res.polygon_clearance_m) else res.min_clearance_m
    if theirs is None or not abs(float(theirs) - mine) <= HONESTY_CLEARANCE_M:
        bad.append(f"min_clearance_m reported {theirs}, recomputed {mine:.9g}")
    for b in bad:
        res.messages.append(f"honesty: {b}")
    return not bad


# ============================================================================ command
def collect_run_dirs(paths: list[Path]) -> list[Path]:
    """Run folders named by ``paths``: a run folder itself, or every complete run folder
    directly inside an experiment folder.  ``ConfigError`` for anything else."""
    out: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise ConfigError(p, "run_dir", "does not exist")
        if not p.is_dir():
            raise ConfigError(p, "run_dir", "not a folder (expected a run folder or an experiment folder)")
        if is_complete(p):
            out.append(p)
            continue
        inside = complete_run_dirs(p)
        if not inside:
            if (p / COMPLETE_MARKER).exists():
                raise ConfigError(p, "run_dir", "a temporary folder (name starts with '.'), not a run folder")
            raise ConfigError(p, "run_dir", "not a run folder (no COMPLETE marker) and no complete run folders inside")
        out.extend(inside)
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


def _fmt(v: float, spec: str) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def format_table(results: list[VerifyResult]) -> str:
    """The verify table: run id, dynamics error, min clearance, bound ratios, arrived, verdict."""
    head = ("run", "dyn_err", "min_clear_m", "max_in_ratio", "max_vel_ratio", "arrived", "verdict")
    rows = [(r.run_id, _fmt(r.dynamics_error, ".2e"), _fmt(r.min_clearance_m, ".4f"), _fmt(r.max_input_ratio, ".4f"),
             _fmt(r.max_velocity_ratio, ".4f"), "yes" if r.arrived else "no", r.verdict) for r in results]
    if any(r.against == "plant" for r in results):  # the plant's columns only where a plant acted
        head = (*head[:-1], "against", "drift_m", head[-1])
        rows = [(*row[:-1], r.against, _fmt(r.nominal_drift_m, ".3f"), row[-1]) for row, r in zip(rows, results, strict=True)]
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in (head, *rows)]
    return "\n".join(lines)


def _read_plant(run_dir: Path) -> dict | None:
    """plant.npz's arrays, or None when the folder has none (the plant was the model)."""
    from .results.io import PLANT_FILE

    path = Path(run_dir) / PLANT_FILE
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise ConfigError(path, "-", f"unreadable plant realisation: {exc}") from None


def verify_command(paths: list[Path], model: str = "plant", strict: bool = False) -> int:
    """``neuroplan verify``: check every run named by ``paths``, print the table (and the
    reason of every failure or reported violation), return 1 on any failure, else 0."""
    dirs = collect_run_dirs(list(paths))
    runs = [read_run(d) for d in dirs]  # malformed folders raise before anything is printed
    results = [verify_run(r, model=model, strict=strict) for r in runs]
    print(format_table(results))
    for r in results:
        for m in r.messages:
            print(f"{r.run_id}: {m}")
    n_bad = sum(not r.ok for r in results)
    n_missed = sum(not r.arrived for r in results)
    n_reported = sum(r.bounds_status == "reported" for r in results)
    print(f"{len(results)} run(s) verified, {n_bad} failed; results: {n_missed} missed the goal, "
          f"{n_reported} broke bounds (reported, dsp)")
    return 1 if n_bad else 0
