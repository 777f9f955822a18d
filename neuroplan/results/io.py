"""Run folders: atomic writing and reading (SPEC §6); metrics live in :mod:`.metrics`.

A run folder ``results/<experiment>/<run_id>/`` holds::

    config.yaml      resolved run config + ``versions`` block (packages, git commit)
    trajectory.csv   one row per sub-step; UWV ``t,x,y,psi,omega_r,omega_l,tau_r,tau_l``,
                     ASV ``t,x,y,psi,u,v,r,tau_u,tau_r``; the input of row k is held on
                     [t_k, t_{k+1}); the last row's input is never executed and is ignored
                     by every check (write 0 or leave it empty/NaN)
    steps.csv        one row per receding-horizon step: ``t,phase,waypoint,accepted,objective,
                     solve_time_s,iterations,evaluations,max_violation`` (+ optional extras)
    neurons.npz      transient neuronal states (``np.savez_compressed``, no pickles)
    plans.npz        per step the plan and the extended backup on [t, t+T], accepted or not,
                     and the cells used (revision 2; keys in :mod:`neuroplan.results.plans`)
    plant.npz        the plant's disturbance realisation (revision 3, only with a ``plant:``
                     section; keys in :mod:`neuroplan.sim.plant`), the same bytes for every
                     planner of the case
    metrics.json     see :func:`compute_metrics` (NaN/inf stored as JSON ``null``)
    COMPLETE         marker, written last: a folder is complete iff it exists

Everything is written under a hidden temporary sibling ``.<run_id>.tmp-<pid>`` and renamed
into place only once complete, so a reader never sees a half-written run folder and an
interrupted writer leaves no run folder (only, at worst, a hidden temp folder that every
reader ignores).  Floats are written as Python's shortest round-trip repr and
read back with an exact float parser, so a trajectory read back is bit-for-bit the one written.

Phases in ``steps.csv``: the receding-horizon procedure (SPEC §4.3) writes ``navigation``
for problem (4), ``terminal`` for problem (5) and ``hold`` for a terminal step that executes the
backup without a solve because the backup already rests at the goal (``procedure.hold_at_goal``;
no solve time, no objective); fallbacks are counted in the first two phases.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import subprocess
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import shapely
import yaml

from ..config import ConfigError, source_checkout
from ..config.atomic import (  # atomic writes live in config/ (re-exported)
    _fsync_dir,
    atomic_write_bytes,
    atomic_write_text,
)
from .npz import npz_bytes  # a leaf plans.py shares (re-exported)
from .plans import PLANS_FILE, plans_bytes

COMPLETE_MARKER = "COMPLETE"
CONFIG_FILE = "config.yaml"
TRAJECTORY_FILE = "trajectory.csv"
STEPS_FILE = "steps.csv"
NEURONS_FILE = "neurons.npz"
#: the plant's disturbance realisation (neuroplan.sim.plant documents its keys); only in the
#: folders of runs whose experiment has a plant: section
PLANT_FILE = "plant.npz"
METRICS_FILE = "metrics.json"
METRICS_CSV = "metrics.csv"

#: exact trajectory.csv columns per vehicle model (SPEC §6)
TRAJECTORY_COLUMNS: dict[str, tuple[str, ...]] = {
    "uwv": ("t", "x", "y", "psi", "omega_r", "omega_l", "tau_r", "tau_l"),
    "asv": ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r"),
}
#: required leading steps.csv columns (SPEC §6); extra columns may follow
STEPS_COLUMNS: tuple[str, ...] = (
    "t", "phase", "waypoint", "accepted", "objective", "solve_time_s", "iterations", "evaluations", "max_violation",
)
PHASE_NAVIGATION = "navigation"
PHASE_TERMINAL = "terminal"
#: written by the Procedure (planners.common.PHASE_HOLD, the writer's name for it: the verifier
#: and the figures, which read steps.csv, may not import planners; tests/test_terminal.py checks
#: the two agree)
PHASE_HOLD = "hold"
#: fine-integration points per trajectory row interval (SPEC §5)
DENSE_PER_ROW = 10


def format_float(value: float) -> str:
    """CSV float format: Python's shortest repr that reads back to the same double
    (``0.3``, not ``0.29999999999999999``); NaN is written as an empty field by pandas."""
    return repr(float(value))


#: pandas 3 parses floats exactly by default (and deprecates the option); pandas 2 needs it
_READ_CSV_EXACT = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


# ============================================================================ plain data
def to_plain(obj: Any) -> Any:
    """numpy scalars/arrays, tuples and Paths -> plain Python (for YAML and JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _json_safe(obj: Any) -> Any:
    """NaN and infinities -> None (strict JSON has neither)."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


@lru_cache(maxsize=1)
def git_commit() -> str:
    """``git rev-parse HEAD`` of the project checkout, or ``'unknown'``."""
    root = source_checkout()
    if root is None:  # an installed package: no checkout to ask
        return "unknown"
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else "unknown"


def package_versions() -> dict:
    """Versions recorded in every config.yaml (SPEC §6)."""
    import casadi
    import scipy

    from .. import __version__

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "casadi": getattr(casadi, "__version__", "unknown"),
        "shapely": shapely.__version__,
        "pandas": pd.__version__,
        "neuroplan": __version__,
        "git_commit": git_commit(),
    }


# ============================================================================ writing
def trajectory_columns(config: dict) -> tuple[str, ...]:
    """The exact trajectory.csv columns of the run's vehicle model."""
    model = config["vehicle"]["model"]
    if model not in TRAJECTORY_COLUMNS:
        raise ValueError(f"unknown vehicle model {model!r}")
    return TRAJECTORY_COLUMNS[model]


def _check_frames(config: dict, trajectory: pd.DataFrame, steps: pd.DataFrame) -> None:
    cols = trajectory_columns(config)
    if tuple(trajectory.columns) != cols:
        raise ValueError(f"trajectory columns must be exactly {','.join(cols)}, got {','.join(map(str, trajectory.columns))}")
    if len(trajectory) == 0:
        raise ValueError("trajectory is empty")
    lead = tuple(steps.columns[: len(STEPS_COLUMNS)])
    if lead != STEPS_COLUMNS:
        raise ValueError(f"steps columns must start with {','.join(STEPS_COLUMNS)}, got {','.join(map(str, steps.columns))}")


def _neurons_bytes(neurons: dict[str, np.ndarray]) -> bytes:
    return npz_bytes(neurons, "neurons")


def write_run_folder(run_dir: str | os.PathLike, config: dict, trajectory: pd.DataFrame, steps: pd.DataFrame,
                     neurons: dict[str, np.ndarray], metrics: dict, plans: dict[str, np.ndarray] | None = None,
                     plant: dict[str, np.ndarray] | None = None) -> Path:
    """Write a complete run folder atomically (SPEC §6); returns ``run_dir``.

    The folder is built as ``.<name>.tmp-<pid>`` next to ``run_dir``, the ``COMPLETE`` marker
    written last, then renamed into place.  An existing ``run_dir`` is first renamed away to
    ``.<name>.old-<pid>`` and deleted after the new folder is in place.  On any error the temp
    folder is removed and an existing run folder is left untouched.  ``plans`` (the planner's
    :class:`~neuroplan.sim.recorder.PlanRecorder` arrays) is written as ``plans.npz`` when given,
    ``plant`` (the disturbance realisation, :mod:`neuroplan.sim.plant`) as ``plant.npz``.
    """
    run_dir = Path(run_dir)
    _check_frames(config, trajectory, steps)
    parent = run_dir.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = parent / f".{run_dir.name}.tmp-{os.getpid()}"
    old = parent / f".{run_dir.name}.old-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        cfg = to_plain(config)
        cfg["versions"] = package_versions()
        atomic_write_text(tmp / CONFIG_FILE, yaml.safe_dump(cfg, sort_keys=False, default_flow_style=None))
        atomic_write_text(tmp / TRAJECTORY_FILE, trajectory.to_csv(index=False, float_format=format_float))
        atomic_write_text(tmp / STEPS_FILE, steps.to_csv(index=False, float_format=format_float))
        atomic_write_bytes(tmp / NEURONS_FILE, _neurons_bytes(neurons))
        if plans is not None:
            atomic_write_bytes(tmp / PLANS_FILE, plans_bytes(plans))
        if plant:
            atomic_write_bytes(tmp / PLANT_FILE, npz_bytes(plant, "plant"))
        metrics_text = json.dumps(_json_safe(to_plain(metrics)), indent=2, allow_nan=False) + "\n"
        atomic_write_text(tmp / METRICS_FILE, metrics_text)
        atomic_write_text(tmp / COMPLETE_MARKER, "complete\n")
        _fsync_dir(tmp)
        if old.exists():
            shutil.rmtree(old)
        moved_old = False
        if run_dir.exists():
            os.replace(run_dir, old)
            moved_old = True
        try:
            os.replace(tmp, run_dir)
        except BaseException:
            if moved_old:
                os.replace(old, run_dir)
            raise
        _fsync_dir(parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if moved_old:
        shutil.rmtree(old, ignore_errors=True)
    return run_dir


# ============================================================================ reading
def is_complete(run_dir: str | os.PathLike) -> bool:
    """A run folder is complete iff its ``COMPLETE`` marker exists (temp folders never count)."""
    p = Path(run_dir)
    return not p.name.startswith(".") and (p / COMPLETE_MARKER).is_file()


@dataclass
class Run:
    """A complete run folder read back."""

    path: Path
    config: dict
    trajectory: pd.DataFrame
    steps: pd.DataFrame
    metrics: dict
    neurons: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def run_id(self) -> str:
        return self.path.name


def _read_csv(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise ConfigError(path, None, "file not found")
    try:
        return pd.read_csv(path, **_READ_CSV_EXACT)
    except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ConfigError(path, None, f"cannot read CSV: {exc}") from None


def _nan_for_none(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _nan_for_none(v) for k, v in d.items()}
    return float("nan") if d is None else d


def read_run(run_dir: str | os.PathLike) -> Run:
    """Read a complete run folder; ``ConfigError`` if it is missing, incomplete or malformed."""
    from ..config import read_yaml

    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise ConfigError(run_dir, "run_dir", "does not exist")
    if not run_dir.is_dir() or not is_complete(run_dir):
        raise ConfigError(run_dir, "run_dir", "not a run folder (no COMPLETE marker)")
    config = read_yaml(run_dir / CONFIG_FILE)
    if not isinstance(config, dict) or not {"run", "terrain", "vehicle", "horizon"} <= set(config):
        raise ConfigError(run_dir / CONFIG_FILE, None, "not a resolved run config (needs run, terrain, vehicle, horizon)")
    trajectory = _read_csv(run_dir / TRAJECTORY_FILE)
    try:
        cols = trajectory_columns(config)
    except (KeyError, TypeError, ValueError):
        raise ConfigError(run_dir / CONFIG_FILE, "vehicle.model", "unknown or missing vehicle model") from None
    if tuple(trajectory.columns) != cols:
        raise ConfigError(run_dir / TRAJECTORY_FILE, "columns", f"expected exactly {','.join(cols)}")
    if len(trajectory) == 0:
        raise ConfigError(run_dir / TRAJECTORY_FILE, None, "no rows")
    try:
        trajectory = trajectory.astype(float)
    except (TypeError, ValueError):
        raise ConfigError(run_dir / TRAJECTORY_FILE, None, "non-numeric values") from None
    steps = _read_csv(run_dir / STEPS_FILE)
    if tuple(steps.columns[: len(STEPS_COLUMNS)]) != STEPS_COLUMNS:
        raise ConfigError(run_dir / STEPS_FILE, "columns", f"expected to start with {','.join(STEPS_COLUMNS)}")
    mpath = run_dir / METRICS_FILE
    try:
        metrics = _nan_for_none(json.loads(mpath.read_text(encoding="utf-8")))
    except (OSError, ValueError) as exc:
        raise ConfigError(mpath, None, f"cannot read JSON: {exc}") from None
    npath = run_dir / NEURONS_FILE
    neurons: dict[str, np.ndarray] = {}
    if npath.is_file():
        try:
            with np.load(npath, allow_pickle=False) as z:
                neurons = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ConfigError(npath, None, f"cannot read: {exc}") from None
    return Run(run_dir, config, trajectory, steps, metrics, neurons)


# ============================================================================ experiment table
RUN_KEY_COLUMNS = ("run_id", "experiment", "terrain", "vehicle", "planner", "start", "seed")


def complete_run_dirs(experiment_dir: str | os.PathLike) -> list[Path]:
    """Complete run folders directly inside an experiment folder, sorted by run id."""
    d = Path(experiment_dir)
    if not d.is_dir():
        return []
    return sorted((p for p in d.iterdir() if p.is_dir() and is_complete(p)), key=lambda p: p.name)


def rebuild_metrics_csv(experiment_dir: str | os.PathLike) -> Path:
    """Rewrite ``experiment_dir/metrics.csv`` atomically: one row per complete run folder
    (run keys + metrics.json), sorted by run id; temp and incomplete folders are ignored."""
    from ..config import read_yaml

    experiment_dir = Path(experiment_dir)
    rows = []
    for rd in complete_run_dirs(experiment_dir):
        try:
            metrics = json.loads((rd / METRICS_FILE).read_text(encoding="utf-8"))
            cfg = read_yaml(rd / CONFIG_FILE)
        except (OSError, ValueError, ConfigError):
            continue  # a folder being replaced right now: it will be picked up next time
        run = cfg.get("run", {}) if isinstance(cfg, dict) else {}
        row = {"run_id": rd.name, "experiment": cfg.get("experiment", experiment_dir.name)}
        row.update({k: run.get(k) for k in RUN_KEY_COLUMNS[2:]})
        for k, v in metrics.items():
            if isinstance(v, dict):  # rejections {reason: n} -> one column per reason
                row.update({f"{k}.{sub}": n for sub, n in v.items()})
            elif k not in row:
                row[k] = v
        rows.append(row)
    df = pd.DataFrame(rows, columns=None if rows else list(RUN_KEY_COLUMNS))
    out = experiment_dir / METRICS_CSV
    atomic_write_text(out, df.to_csv(index=False, float_format=format_float))
    return out
