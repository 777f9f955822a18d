"""``neuroplan animate RUN_DIR``: the receding horizon of one run, step by step (GIF or MP4).

Everything drawn comes from the run folder: ``config.yaml`` (terrain, vehicle; the route's
inflated obstacles and waypoints are recomputed from it by
:func:`neuroplan.plots.tables.routes_for_config`, which is deterministic), ``trajectory.csv``
(the executed trail and the vehicle's pose), ``steps.csv`` (the rejection reasons) and
``plans.npz`` (:mod:`neuroplan.plans`: per step the plan, the extended backup and the cells).

Frames: one per receding-horizon step s, at its start time t_s, showing

* the terrain, its obstacles (dark) and inflated obstacles (light, dashed);
* the corridor cells of the step (constraint (4d), green), the current waypoint and its
  disc (orange), all other waypoints faintly;
* the executed trail up to t_s (black), the vehicle's footprint disc and heading;
* the plan on [t_s, t_s + T]: solid blue when accepted; dashed red when rejected, with the
  extended backup that is executed instead in solid green (the backup is drawn thin and
  dotted when the plan is accepted); the part executed on [t_s, t_s + Tc] is underlaid by
  a broad translucent band;
* a second panel: a window around the vehicle (its side fixed for the run from what the
  plans reach, at most ``animate.zoom_max_fraction`` of the box each way), same layers;
* a clock: t_s, the step number, the phase and waypoint, the step's solve time, and the
  verdict (with the reason of a rejection);

plus one last frame at the end of the trajectory, held ``animate.final_hold_s``. So a GIF
of a run with S steps has exactly S + 1 frames.

Frames are drawn on one ``matplotlib.figure.Figure`` on an Agg canvas (no pyplot state):
the static layers once, then per frame only the moving artists (blitting) and the zoom panel. GIFs are written
by Pillow with one palette for all frames (built from a few representative frames, no
dithering, so that the LZW coder sees flat colours; Pillow stores only the changed
rectangle of each frame). A GIF larger than ``animate.max_bytes`` is redrawn at
``animate.shrink`` times the resolution, at most twice. An ``.mp4`` output needs ffmpeg on
PATH (H.264, frames piped raw). Defaults: ``configs/plots.yaml`` (section ``animate``).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from matplotlib.patches import Polygon as MplPolygon

from ..config import ConfigError, data_root, read_yaml
from ..config.registry import PLANNER_LABELS
from ..results import read_run
from ..results.io import PHASE_HOLD
from ..results.plans import read_plans
from .tables import routes_for_config
from .terrains import INFLATED_COLOR, OBSTACLE_COLOR, check_output_file, draw_terrain

PLOTS_CONFIG = data_root() / "configs" / "plots.yaml"
DEFAULT_NAME = "animation.gif"
FORMATS = (".gif", ".mp4")

TRAIL_COLOR = "0.1"
PLAN_COLOR = "tab:blue"
REJECTED_COLOR = "tab:red"
BACKUP_COLOR = "tab:green"
CELL_COLOR = "tab:green"
WAYPOINT_COLOR = "tab:orange"
VEHICLE_COLOR = "gold"
VEHICLE_LABEL = {"uwv": "UWV", "asv": "ASV"}
PLANNER_LABEL = PLANNER_LABELS  # the registry's


def plots_config(section: str) -> dict:
    """A section of configs/plots.yaml (drawing defaults)."""
    cfg = read_yaml(PLOTS_CONFIG)
    if not isinstance(cfg, dict) or not isinstance(cfg.get(section), dict):
        raise ConfigError(PLOTS_CONFIG, section, "missing section")
    return cfg[section]


@dataclass
class AnimationResult:
    path: Path
    frames: int
    steps: int
    bytes: int
    seconds: float
    width: int
    height: int
    dpi: float


# ============================================================================ data
@dataclass
class _RunData:
    run_id: str
    model: str
    planner: str
    terrain: str
    start: int
    route: object
    t: np.ndarray  # trajectory rows
    xy: np.ndarray
    psi: np.ndarray
    plans: dict
    reasons: list[str]
    footprint: float
    n_exec: int
    success: bool
    arrival_s: float
    final_error_m: float


def _load(run_dir: Path) -> _RunData:
    run = read_run(run_dir)
    plans = read_plans(run_dir)
    cfg = run.config
    rk = cfg["run"]
    start = int(rk["start"])
    routes = routes_for_config(cfg)
    if not 0 <= start < len(routes):
        raise ConfigError(run_dir / "config.yaml", "run.start", f"start {start} not among the terrain's starts")
    tr = run.trajectory
    S = len(plans["t"])
    reasons = [""] * S
    if "reason" in run.steps.columns and len(run.steps) == S:
        reasons = ["" if (isinstance(r, float) and math.isnan(r)) else str(r) for r in run.steps["reason"]]
    h, Tc = float(plans["h"]), float(plans["Tc"])
    m = run.metrics
    return _RunData(run_dir.name, str(cfg["vehicle"]["model"]), str(rk["planner"]), str(rk["terrain"]), start,
                    routes[start], tr["t"].to_numpy(float), tr[["x", "y"]].to_numpy(float), tr["psi"].to_numpy(float),
                    plans, reasons, float(cfg["vehicle"]["footprint"]), int(round(Tc / h)),
                    bool(m.get("success")), float(m.get("arrival_time_s", float("nan"))),
                    float(m.get("final_position_error_m", float("nan"))))


def _row_at(t: np.ndarray, ts: float) -> int:
    return int(np.clip(np.searchsorted(t, ts - 1e-9), 0, len(t) - 1))


# ============================================================================ drawing
class _Layer:
    """The moving artists of one axes (map or zoom): cells, waypoint, trail, plan, backup, vehicle."""

    def __init__(self, ax, d: _RunData, n_cells: int, animated: bool, scale: float = 1.0):
        kw = dict(animated=animated)
        lw = scale
        self.cells = [ax.add_patch(MplPolygon(np.zeros((3, 2)), closed=True, facecolor=CELL_COLOR, alpha=0.12,
                                              edgecolor="none", zorder=2.6, **kw)) for _ in range(n_cells)]
        self.cell_edges = [ax.add_patch(MplPolygon(np.zeros((3, 2)), closed=True, fill=False, edgecolor=CELL_COLOR,
                                                   lw=0.9, zorder=2.7, **kw)) for _ in range(n_cells)]
        self.wp_disc = ax.add_patch(Circle((0, 0), 1.0, facecolor=WAYPOINT_COLOR, alpha=0.35, edgecolor=WAYPOINT_COLOR,
                                           lw=1.2, zorder=4.5, **kw))
        (self.wp_dot,) = ax.plot([], [], "o", color=WAYPOINT_COLOR, mec="k", mew=0.6, ms=5, zorder=4.6, **kw)
        self.body = ax.add_patch(Circle((0, 0), d.footprint, facecolor=VEHICLE_COLOR, edgecolor="k", lw=0.9,
                                        alpha=0.6, zorder=5.5, **kw))
        (self.heading,) = ax.plot([], [], color="k", lw=1.6, zorder=5.6, **kw)
        (self.trail,) = ax.plot([], [], color=TRAIL_COLOR, lw=1.4 * lw, zorder=6, **kw)
        (self.backup,) = ax.plot([], [], color=BACKUP_COLOR, lw=1.6 * lw, zorder=6.5, **kw)
        (self.plan,) = ax.plot([], [], color=PLAN_COLOR, lw=1.6 * lw, zorder=6.6, **kw)
        (self.executed,) = ax.plot([], [], lw=4.0 * lw, solid_capstyle="round", zorder=6.4, alpha=0.45, **kw)
        (self.plan_end,) = ax.plot([], [], "o", ms=3.5 * lw, zorder=6.8, **kw)
        self.lw = lw
        self.order = [*self.cells, *self.cell_edges, self.wp_disc, self.wp_dot, self.body, self.heading, self.trail,
                      self.executed, self.backup, self.plan, self.plan_end]

    def update(self, d: _RunData, s: int, row: int, k_wp: int, arrow: float) -> None:
        P = d.plans
        final = s >= len(P["t"])
        if final:
            for a in (*self.cells, *self.cell_edges, self.backup, self.plan, self.executed, self.plan_end):
                a.set_visible(False)
        else:
            idx = [int(k) for k in P["step_cells"][s] if k >= 0]
            for j, (face, edge) in enumerate(zip(self.cells, self.cell_edges, strict=True)):
                if j < len(idx):
                    nf = int(P["cell_n_facets"][idx[j]])
                    v = P["cell_vertices"][idx[j], :nf]
                    face.set_xy(v)
                    edge.set_xy(v)
                face.set_visible(j < len(idx))
                edge.set_visible(j < len(idx))
            acc = bool(P["accepted"][s])
            has_plan, has_backup = bool(P["has_plan"][s]), bool(P["has_backup"][s])
            pz, bz = P["plan_z"][s], P["backup_z"][s]
            self.plan.set_visible(has_plan)
            if has_plan:
                self.plan.set_data(pz[:, 0], pz[:, 1])
                self.plan.set_color(PLAN_COLOR if acc else REJECTED_COLOR)
                self.plan.set_linestyle("-" if acc else "--")
            self.backup.set_visible(has_backup)
            if has_backup:
                self.backup.set_data(bz[:, 0], bz[:, 1])
                self.backup.set_linestyle(":" if acc else "-")
                self.backup.set_linewidth((0.9 if acc else 1.6) * self.lw)
            chosen = pz if acc else bz
            ok = has_plan if acc else has_backup
            self.executed.set_visible(ok)
            self.plan_end.set_visible(ok)
            if ok:
                ex = chosen[: d.n_exec + 1]
                col = PLAN_COLOR if acc else BACKUP_COLOR
                self.executed.set_data(ex[:, 0], ex[:, 1])
                self.executed.set_color(col)
                self.plan_end.set_data([chosen[-1, 0]], [chosen[-1, 1]])
                self.plan_end.set_color(col)
        wps, radii = d.route.waypoints, d.route.radii
        self.wp_disc.set_center(tuple(wps[k_wp]))
        self.wp_disc.set_radius(float(radii[k_wp]))
        self.wp_dot.set_data([wps[k_wp, 0]], [wps[k_wp, 1]])
        self.trail.set_data(d.xy[: row + 1, 0], d.xy[: row + 1, 1])
        x, y, psi = d.xy[row, 0], d.xy[row, 1], d.psi[row]
        self.body.set_center((x, y))
        L = max(arrow, 1.6 * d.footprint)
        self.heading.set_data([x, x + L * math.cos(psi)], [y, y + L * math.sin(psi)])


def _zoom_half_width(d: _RunData, frac: float) -> float:
    """Half side (m) of the zoom window: what the plans and backups reach from the vehicle
    (95th percentile over steps), plus a footprint, at least 3 footprints, at most half the box."""
    P = d.plans
    reach = []
    for s in range(len(P["t"])):
        p0 = d.xy[_row_at(d.t, float(P["t"][s]))]
        for key, have in (("plan_z", "has_plan"), ("backup_z", "has_backup")):
            if bool(P[have][s]):
                reach.append(float(np.nanmax(np.abs(P[key][s][:, :2] - p0))))
    box = d.route.terrain.box
    cap = frac * max(box[1] - box[0], box[3] - box[2])
    r = float(np.percentile(reach, 95)) if reach else 0.0
    return float(min(max(r + d.footprint, 3.0 * d.footprint), cap))


class _Animator:
    """One figure; ``frame(s)`` draws step s (or the end for s = S) and returns RGB pixels.

    Left the whole terrain, right a window around the vehicle (its side fixed for the run,
    from what the plans reach), where plan, backup and footprint are large enough to see."""

    def __init__(self, d: _RunData, cfg: dict, dpi: float):
        self.d, self.cfg = d, cfg
        fig = Figure(figsize=tuple(float(v) for v in cfg["figsize"]), dpi=dpi)
        self.canvas = FigureCanvasAgg(fig)
        self.fig = fig
        ax = fig.add_axes((0.06, 0.15, 0.48, 0.68))
        zax = fig.add_axes((0.585, 0.15, 0.40, 0.68))
        self.ax, self.zax = ax, zax
        for a in (ax, zax):
            draw_terrain(a, d.route, show=("box", "inflated", "obstacles", "waypoints", "starts", "goal"),
                         label_waypoints=a is ax)
            for p in a.patches:  # static waypoint discs faint: the current one is drawn on top
                if isinstance(p, Circle):
                    p.set_alpha(0.07)
            a.tick_params(labelsize=8)
            a.xaxis.label.set_size(9)
            a.yaxis.label.set_size(9)
        box = d.route.terrain.box
        self.arrow = float(cfg["heading_length"]) * max(box[1] - box[0], box[3] - box[2])
        self.half = _zoom_half_width(d, float(cfg["zoom_max_fraction"]))
        zax.set_ylabel("")
        zax.set_title(f"around the vehicle ({2 * self.half:.1f} m × {2 * self.half:.1f} m)", fontsize=9)
        zax.set_animated(True)  # redrawn whole every frame (its limits move)
        veh = VEHICLE_LABEL.get(d.model, d.model.upper())
        fig.suptitle(f"{PLANNER_LABEL.get(d.planner, d.planner)} {veh}, terrain ({d.terrain}), start {d.start}",
                     fontsize=10, y=0.985)
        handles = [
            Line2D([], [], color=TRAIL_COLOR, lw=1.4, label="executed"),
            Line2D([], [], color=PLAN_COLOR, lw=1.6, label="plan (accepted)"),
            Line2D([], [], color=REJECTED_COLOR, lw=1.6, ls="--", label="plan (rejected)"),
            Line2D([], [], color=BACKUP_COLOR, lw=1.6, label="backup (executed)"),
            Line2D([], [], color=BACKUP_COLOR, lw=0.9, ls=":", label="backup (not used)"),
            Line2D([], [], color="0.45", lw=4.0, alpha=0.45, label="executed next (Tc)"),
            Patch(facecolor=CELL_COLOR, alpha=0.25, edgecolor=CELL_COLOR, label="corridor cells"),
            Patch(facecolor=WAYPOINT_COLOR, alpha=0.4, edgecolor=WAYPOINT_COLOR, label="waypoint disc"),
            Patch(facecolor=VEHICLE_COLOR, alpha=0.6, edgecolor="k", label="footprint"),
            Patch(facecolor=OBSTACLE_COLOR, label="obstacle"),
            Patch(facecolor=INFLATED_COLOR, edgecolor="0.55", ls="--", label="inflated"),
        ]
        fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=7.5, frameon=False, handlelength=1.8,
                   columnspacing=1.2)
        C = d.plans["step_cells"].shape[1]
        self.main = _Layer(ax, d, C, animated=True)
        self.zoom = _Layer(zax, d, C, animated=False, scale=1.5)
        self.clock = fig.text(0.06, 0.855, "", fontsize=9, family="monospace", va="bottom", ha="left", animated=True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)
        w, h = self.canvas.get_width_height()
        self.size = (w, h)

    # -- one frame ---------------------------------------------------------------------
    def frame(self, s: int) -> np.ndarray:
        d, P = self.d, self.d.plans
        S = len(P["t"])
        wps = d.route.waypoints
        if s >= S:
            row, wp = len(d.t) - 1, len(wps)
        else:
            row, wp = _row_at(d.t, float(P["t"][s])), int(P["waypoint"][s])
        k = min(max(wp, 1), len(wps)) - 1
        for layer in (self.main, self.zoom):
            layer.update(d, s, row, k, self.arrow)
        x, y = d.xy[row]
        self.zax.set_xlim(x - self.half, x + self.half)
        self.zax.set_ylim(y - self.half, y + self.half)
        self.clock.set_text(self._clock(s, row, wp))
        self.canvas.restore_region(self.background)
        for a in self.main.order:
            if a.get_visible():
                self.ax.draw_artist(a)
        self.fig.draw_artist(self.zax)
        self.fig.draw_artist(self.clock)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def _clock(self, s: int, row: int, wp: int) -> str:
        d, P = self.d, self.d.plans
        S, N = len(P["t"]), len(d.route.waypoints)
        if s >= S:
            t_end = float(d.t[row])
            verdict = (f"arrived at {d.arrival_s:.1f} s" if d.success and d.arrival_s == d.arrival_s
                       else f"goal NOT reached (final position error {d.final_error_m:.2f} m)")
            n_rej = int(np.sum(~P["accepted"]))
            return (f"t = {t_end:6.1f} s   end of run ({S} steps, {n_rej} rejected)\n"
                    f"{verdict}")
        t = float(P["t"][s])
        phase = str(P["phase"][s])
        where = f"waypoint {wp}/{N}" if phase == "navigation" else "terminal (goal)"
        solve = "no solve" if phase == PHASE_HOLD else f"solve {float(P['solve_time_s'][s]):.3f} s"
        line1 = f"t = {t:6.1f} s   step {s + 1}/{S}   {where}   {solve}"
        if phase == PHASE_HOLD:
            line2 = "the backup rests at the goal: held, (5) not solved again"
        elif bool(P["accepted"][s]):
            line2 = ("chosen rollout (admissible)" if d.planner == "dsp" else
                     "plan accepted" + ("  (backup was recovering)" if bool(P["recovering"][s]) else ""))
        else:
            why = d.reasons[s] or "rejected"
            instead = "backup executed" if d.planner != "dsp" else "braking executed"
            line2 = f"plan REJECTED ({why}): {instead}"
        return f"{line1}\n{line2}"


# ============================================================================ encoding
def _palette(frames: list[np.ndarray], colors: int):
    from PIL import Image

    pal = Image.fromarray(np.vstack(frames)).quantize(colors=int(colors), method=Image.Quantize.MEDIANCUT,
                                                      dither=Image.Dither.NONE)
    return pal


def _to_p(frame: np.ndarray, pal):
    from PIL import Image

    return Image.fromarray(frame).quantize(palette=pal, dither=Image.Dither.NONE)


def _sample_steps(P: dict) -> list[int]:
    """Steps whose frames build the palette: first, one rejected, one accepted, end."""
    S = len(P["t"])
    picks = [0, S]
    acc = np.asarray(P["accepted"], bool)
    for sel in (np.flatnonzero(~acc), np.flatnonzero(acc)):
        if sel.size:
            picks.append(int(sel[len(sel) // 2]))
    return sorted(set(min(p, S) for p in picks))


def _tmp_beside(out: Path, suffix: str) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}-", suffix=suffix, dir=out.parent)
    os.close(fd)
    return Path(tmp)


def _publish(tmp: Path, out: Path) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, out)


def _draw_gif(d: _RunData, cfg: dict, fps: int, dpi: float, out: Path, progress) -> tuple[int, tuple[int, int]]:
    anim = _Animator(d, cfg, dpi)
    S = len(d.plans["t"])
    pal = _palette([anim.frame(s) for s in _sample_steps(d.plans)], cfg["colors"])
    frames = []
    task = progress.add_task(f"animate {d.run_id} ({anim.size[0]}x{anim.size[1]})", total=S + 1)
    for s in range(S + 1):
        frames.append(_to_p(anim.frame(s), pal))
        progress.advance(task)
    step_ms = int(round(1000.0 / fps))
    durations = [step_ms] * S + [max(step_ms, int(round(1000.0 * float(cfg["final_hold_s"]))))]
    tmp = _tmp_beside(out, ".gif")
    try:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=durations, loop=0,
                       optimize=False, disposal=1)
        _publish(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    progress.remove_task(task)
    return len(frames), anim.size


def _draw_mp4(d: _RunData, cfg: dict, fps: int, dpi: float, out: Path, progress) -> tuple[int, tuple[int, int]]:
    ffmpeg = shutil.which("ffmpeg")
    anim = _Animator(d, cfg, dpi)
    S = len(d.plans["t"])
    w, h = anim.size
    hold = max(1, int(round(float(cfg["final_hold_s"]) * fps)))
    tmp = _tmp_beside(out, ".mp4")
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
           "-r", str(fps), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
           "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4", str(tmp)]
    task = progress.add_task(f"animate {d.run_id} ({w}x{h}, mp4)", total=S + 1)
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            for s in range(S + 1):
                f = anim.frame(s).tobytes()
                for _ in range(hold if s == S else 1):
                    proc.stdin.write(f)
                progress.advance(task)
        finally:
            proc.stdin.close()
            err = proc.stderr.read().decode(errors="replace")
            rc = proc.wait()
        if rc != 0:
            raise RuntimeError(f"ffmpeg failed ({rc}): {err.strip()[:300]}")
        _publish(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    progress.remove_task(task)
    return S + hold, (w, h)


# ============================================================================ command
def check_out_path(out: Path) -> Path:
    """A .gif or .mp4 path in an existing writable folder (ConfigError otherwise)."""
    p = check_output_file(out, FORMATS, ".gif or .mp4")
    if p.suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        raise ConfigError(p, "--out", "MP4 needs ffmpeg on PATH, which is not installed; use a .gif name")
    return p


def animate_run(run_dir: str | os.PathLike, out: str | os.PathLike | None = None, fps: int | None = None,
                quiet: bool = False) -> AnimationResult:
    """Draw the animation of one run folder; see the module docstring. Bad input raises
    :class:`~neuroplan.config.ConfigError` before anything is written."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    cfg = plots_config("animate")
    src, key = (run_dir, "--fps") if fps is not None else (PLOTS_CONFIG, "animate.fps")
    fps = cfg["fps"] if fps is None else fps
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 60:
        raise ConfigError(src, key, f"expected an integer from 1 to 60, got {fps!r}")
    d = _load(run_dir)  # ConfigError for a missing / malformed run folder or plans.npz
    out = check_out_path(Path(out) if out is not None else run_dir / DEFAULT_NAME)
    if len(d.plans["t"]) == 0:
        raise ConfigError(run_dir / "plans.npz", "t", "the run has no receding-horizon steps to animate")
    dpi = float(cfg["dpi"])
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  disable=quiet, transient=False) as progress:
        if out.suffix.lower() == ".mp4":
            n, size = _draw_mp4(d, cfg, fps, dpi, out, progress)
        else:
            for attempt in range(3):
                n, size = _draw_gif(d, cfg, fps, dpi, out, progress)
                if out.stat().st_size <= int(cfg["max_bytes"]) or attempt == 2:
                    break
                dpi *= float(cfg["shrink"])
    nbytes = out.stat().st_size
    if out.suffix.lower() == ".gif" and nbytes > int(cfg["max_bytes"]):
        print(f"neuroplan: note: {out} is {nbytes} bytes, above animate.max_bytes = {cfg['max_bytes']}",
              file=sys.stderr)
    return AnimationResult(out, n, len(d.plans["t"]), nbytes, time.perf_counter() - t0, size[0], size[1], dpi)


__all__ = ["animate_run", "AnimationResult", "check_out_path", "plots_config", "DEFAULT_NAME"]
