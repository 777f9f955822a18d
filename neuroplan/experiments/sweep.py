"""Parameter sweeps: a base experiment times a grid of overrides (SPEC §9, ``neuroplan sweep``).

Sweep YAML::

    base: configs/paper.yaml           # an experiment YAML (path relative to this file)
    grid:                              # every combination of these values
      cno.particles: [5, 10, 20]       # dotted keys: overrides, merged over the base's own
      horizon.T: [1.5, 2.0]
      seeds: [0, 1, 2]                 # top-level experiment keys may be swept too
    experiment: particles-vs-horizon   # optional, default: the file's stem
    description: free text             # optional

Grid values are lists; the combinations are taken in file order, the last key fastest.
A swept top-level key (``seeds``, ``starts``, ``planners``, ``terrains``, ``vehicles``)
replaces the base experiment's list by the one value of the grid point (a value that is
itself a list is used as the list); the modified experiment is validated again through
:func:`~neuroplan.config.experiment_from_dict` with the *base file* as its source, so names
and relative paths still resolve against the base file's folder. Dotted keys are passed to
:func:`~neuroplan.experiments.driver.expand_cases` as extra overrides. Every case of every grid point is
resolved and validated before anything is written; an error found in a grid point names the
sweep file and the grid key (``sweep.yaml: grid.cno.partcles: unknown key at ...``).

Output, in ``<base output>/<sweep experiment>/``:

* one run folder per case (``driver.run_case``: keyed by the hash of its resolved config,
  whose ``experiment`` is the sweep's name; written atomically);
* ``metrics.csv`` (every complete run folder there, as for ``neuroplan run``);
* ``sweep.csv``: one row per case of the sweep in grid order: ``run_id``, one column per grid
  key (named as in the file), the run keys ``terrain, vehicle, planner, start, seed``,
  ``complete``, then the metrics of ``metrics.json`` (empty for a case not complete);
* ``sweep.png``: for each swept key, success rate and median solve time against its values;
  markers are the mean (success) and median (solve time) over seeds, bars the min–max over
  seeds, faint dots the single seeds.

Execution is :func:`neuroplan.experiments.driver.execute_cases`, the loop ``neuroplan run``
uses too (process | serial | dask executors; Ctrl-C once lets running cases finish, twice
abandons them). A case whose run folder is complete is skipped unless ``force``. Hidden temp
entries (``.name.tmp-PID``, ``.name.old-PID``) whose writer process is gone are removed at
start; readers ignore them anyway. Each case's generator is ``config.case_seed`` (from the
seed and the case's config hash), so results do not depend on executor, worker count or
order.

Unreachable worlds as ``neuroplan run`` (SPEC §9, revision 3): when the sweep's cases span
several terrains (the base's list, or ``terrains`` swept), a start with no route to the goal
gives cases of status ``unreachable`` (``driver.write_unreachable``) and the others run;
when they all share one terrain, no route stays bad input.

Exit codes as ``neuroplan run`` (SPEC §9, revision 2): 0 every case ran; 1 a case crashed
or is missing (named), or with ``--strict`` missed its goal or was unreachable; 2 bad input
(:class:`~neuroplan.config.ConfigError`, nothing written); 130 interrupted; 143 terminated.
"""

from __future__ import annotations

import io
import itertools
import json
import math
import os
import re
import reprlib
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import (
    ConfigError,
    Experiment,
    as_mapping,
    check_plain_name,
    experiment_from_dict,
    load_defaults,
    read_yaml,
    resolve_case,
    run_id,
)
from .tempfiles import clean_stale_temp  # noqa: F401  (re-exported: sweep.clean_stale_temp)

#: keys of a sweep YAML
SWEEP_KEYS = ("base", "grid", "experiment", "description")
#: top-level experiment keys that may be swept (each grid value replaces the base's list)
TOP_LEVEL_KEYS = ("seeds", "starts", "planners", "terrains", "vehicles")
#: dotted-key sections whose overrides change the grid path / corridors (validated per value)
_ROUTE_SECTIONS = ("vehicle", "geometry", "horizon")
#: top-level keys the routes depend on (the planner and the seed do not change a route)
_ROUTE_TOP_KEYS = ("terrains", "vehicles", "starts")
#: most grid points a sweep may have
MAX_GRID_POINTS = 10_000
#: metrics that measure time spent, not what was computed (differ from run to run)
TIMING_COLUMNS = ("wall_time_s", "solve_time_median_s", "solve_time_p95_s", "solve_time_max_s")
RUN_COLUMNS = ("terrain", "vehicle", "planner", "start", "seed")
SWEEP_CSV = "sweep.csv"
SWEEP_PNG = "sweep.png"
#: exit code of an interrupted sweep
EXIT_INTERRUPTED = 130

_short = reprlib.Repr()
_short.maxstring = 40
_short.maxother = 40
_short.maxlist = 6


# ----------------------------------------------------------------------------- loading
@dataclass(frozen=True, eq=False)
class Sweep:
    """A parsed sweep file: the base experiment (renamed to the sweep), the grid, its points."""

    path: Path
    name: str
    base_path: Path
    base_raw: dict
    base: Experiment
    grid: dict
    points: tuple[dict, ...]


def read_sweep(path: str | os.PathLike) -> Sweep:
    """Parse and check a sweep YAML and its base experiment (grid points are checked by
    :func:`sweep_cases`)."""
    path = Path(path)
    d = as_mapping(read_yaml(path), path, "(top level)")
    for k in d:
        if k not in SWEEP_KEYS:
            raise ConfigError(path, k, f"unknown key (known: {', '.join(SWEEP_KEYS)})")
    for k in ("base", "grid"):
        if k not in d:
            raise ConfigError(path, k, "missing")
    name = check_plain_name(d.get("experiment", path.stem), path, "experiment", "experiment")
    ref = d["base"]
    if not isinstance(ref, str) or not ref or "\0" in ref:
        raise ConfigError(path, "base", f"expected the path of an experiment YAML, got {_short.repr(ref)}")
    base_path = Path(ref) if Path(ref).is_absolute() else path.parent / ref
    try:
        if not base_path.is_file():
            raise ConfigError(path, "base", f"{'is a directory' if base_path.is_dir() else 'file not found'}: {base_path}")
    except OSError as exc:
        raise ConfigError(path, "base", f"cannot use {base_path}: {exc.strerror or exc}") from None
    raw = read_yaml(base_path)
    if not isinstance(raw, dict):
        experiment_from_dict(raw, base_path)  # raises the base file's own error
    base = experiment_from_dict({**raw, "experiment": name}, base_path)
    grid = as_mapping(d["grid"] if d["grid"] is not None else {}, path, "grid")
    n_points = 1
    for key, values in grid.items():
        if "." not in key and key not in TOP_LEVEL_KEYS:
            raise ConfigError(path, f"grid.{key}", f"unknown key (sweepable experiment keys: {', '.join(TOP_LEVEL_KEYS)}; "
                                                   "or a dotted override such as cno.particles)")
        if not isinstance(values, list) or not values:
            raise ConfigError(path, f"grid.{key}", f"expected a non-empty list of values, got {_short.repr(values)}")
        n_points *= len(values)
        if n_points > MAX_GRID_POINTS:
            raise ConfigError(path, "grid", f"more than {MAX_GRID_POINTS} combinations")
    keys = list(grid)
    points = tuple(dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(grid[k] for k in keys)))
    return Sweep(path, name, base_path, dict(raw), base, dict(grid), points)


def load_sweep(path: str | os.PathLike) -> tuple[Experiment, list[dict], str]:
    """``(base experiment, grid points, sweep name)``. The base experiment is renamed to the
    sweep (its output folder is ``<base output>/<name>``); each grid point is a dict
    ``{grid key: value}``, dotted override keys and top-level experiment keys alike."""
    s = read_sweep(path)
    return s.base, [dict(p) for p in s.points], s.name


def _point_text(point: dict) -> str:
    text = ", ".join(f"{k}={_short.repr(v)}" for k, v in point.items())
    return "grid point " + (text if len(text) <= 160 else text[:157] + "...")


def _blame(exc: ConfigError, s: Sweep, point: dict) -> ConfigError:
    """An error found while expanding a grid point, reworded to name the sweep's grid key."""
    key = exc.key[len("overrides."):] if exc.key.startswith("overrides.") else exc.key
    root = re.split(r"[.\[]", key, maxsplit=1)[0]
    hit = None
    if exc.file == ConfigError(s.base_path, None, "").file:
        for k in point:
            if ("." in k and (key == k or key.startswith((k + "[", k + ".")))) or ("." not in k and root == k):
                hit = k
                break
        if hit is None and exc.key.startswith("overrides.vehicle."):
            hit = next((k for k in point if k.startswith("vehicle.")), None)
    if hit is not None:
        return ConfigError(s.path, f"grid.{hit}", f"{exc.problem} at {_point_text(point)}")
    return ConfigError(s.path, "grid", f"{exc} at {_point_text(point)}")


def _frozen(v: Any) -> str:
    return json.dumps(v, sort_keys=True, default=str)


def _resolve_all(exp: Experiment, overrides: dict, defaults: dict, blocked: dict | None = None,
                 unreachable: dict | None = None) -> list[dict]:
    """The cases of ``exp`` in ``driver.expand_cases`` order, without re-planning routes; the
    cases of the starts in ``blocked`` (from ``expand_cases`` of the same routes) go into
    ``unreachable`` (run id -> reason)."""
    cases = []
    for ti, terrain in enumerate(exp.terrains):
        starts = exp.starts if exp.starts is not None else tuple(range(len(terrain.starts)))
        for vi, vspec in enumerate(exp.vehicles):
            for planner in exp.planners:
                for st in starts:
                    for seed in exp.seeds:
                        case = resolve_case(exp, terrain, vspec, planner, st, seed, overrides, defaults)
                        if blocked and (ti, vi, st) in blocked:
                            unreachable[run_id(case)] = str(blocked[(ti, vi, st)])
                        cases.append(case)
    return cases


def sweep_cases(s: Sweep, unreachable: dict | None = None) -> list[tuple[dict, dict]]:
    """``(grid point, resolved case)`` for every case of the sweep, in grid order, all
    validated (ConfigError otherwise); two grid points giving the same case are refused.

    ``unreachable`` (a dict): when the cases span several terrains, the cases of a start with
    no route to the goal are kept and their run ids mapped to the reason here; without it,
    or when every case has the same terrain, no route is bad input (the first one raised).
    """
    from .driver import expand_cases

    defaults = load_defaults()
    experiments: dict[str, Experiment] = {}
    routed: dict[str, dict] = {}  # route key -> its blocked starts
    pairs: list[tuple[dict, dict]] = []
    seen: dict[str, dict] = {}
    found: dict[str, str] = {}  # run id -> reason, for the cases of a start without a route
    first_blocked: ConfigError | None = None
    terrains: set[str] = set()
    for point in s.points:
        top = {k: v for k, v in point.items() if k in TOP_LEVEL_KEYS}
        dotted = {k: v for k, v in point.items() if "." in k}
        top_key = _frozen(top)
        try:
            exp = experiments.get(top_key)
            if exp is None:
                exp = experiment_from_dict({**s.base_raw, **top, "experiment": s.name}, s.base_path) if top else s.base
                experiments[top_key] = exp
            # routes (placement, reachability, corridors) depend on terrain, vehicle, start and
            # geometry only, not on the planner or the seed: plan them once per distinct
            # combination, resolve the other points directly
            route_key = _frozen([{k: v for k, v in top.items() if k in _ROUTE_TOP_KEYS},
                                 {k: v for k, v in dotted.items() if k.split(".")[0] in _ROUTE_SECTIONS}])
            if route_key in routed:
                cases = _resolve_all(exp, dotted, defaults, routed[route_key], found)
            else:
                blocked: dict = {}
                cases = expand_cases(exp, dotted, unreachable=found, blocked=blocked)
                routed[route_key] = blocked
                if blocked and first_blocked is None:
                    first_blocked = _blame(next(iter(blocked.values())), s, point)
        except ConfigError as exc:
            raise _blame(exc, s, point) from None
        terrains.update(_frozen(t.to_dict()) for t in exp.terrains)
        for case in cases:
            rid = run_id(case)
            if rid in seen:
                raise ConfigError(s.path, "grid", f"{_point_text(seen[rid])} and {_point_text(point)[11:]} "
                                                  f"give the same case {rid} (duplicate values?)")
            seen[rid] = point
            pairs.append((point, case))
    if found and (unreachable is None or len(terrains) < 2):
        raise first_blocked
    if unreachable is not None:
        unreachable.update(found)
    return pairs


# ----------------------------------------------------------------------------- aggregation
def _cell(v: Any) -> Any:
    """A grid value as a CSV cell (lists and mappings as JSON)."""
    return v if isinstance(v, (str, int, float, bool)) or v is None else json.dumps(v)


def _read_metrics(run_dir: Path) -> dict | None:
    from ..results import METRICS_FILE, is_complete

    if not is_complete(run_dir):
        return None
    try:
        m = json.loads((run_dir / METRICS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return {k: (math.nan if v is None else v) for k, v in m.items()} if isinstance(m, dict) else None


def aggregate(out: str | os.PathLike, keys: list[str], pairs: list[tuple[dict, dict]]):
    """Write ``out/sweep.csv`` (one row per case, grid order) atomically; returns the frame."""
    import pandas as pd

    from ..results import atomic_write_text, format_float

    out = Path(out)
    rows = []
    for point, case in pairs:
        rid = run_id(case)
        row: dict[str, Any] = {"run_id": rid}
        row.update({k: _cell(point[k]) for k in keys})
        row.update({k: case["run"][k] for k in RUN_COLUMNS})
        metrics = _read_metrics(out / rid)
        row["complete"] = metrics is not None
        row.update({k: v for k, v in (metrics or {}).items() if k not in row})
        rows.append(row)
    df = pd.DataFrame(rows, columns=None if rows else ["run_id", *keys, *RUN_COLUMNS, "complete"])
    atomic_write_text(out / SWEEP_CSV, df.to_csv(index=False, float_format=format_float))
    return df


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _by_seed(df, key: str, value: Any):
    """Per-seed success rate and median solve time of the complete cases with ``key == value``."""
    import pandas as pd

    sub = df[(df[key] == _cell(value)) & df["complete"].astype(bool)]
    if sub.empty:
        return pd.Series(dtype=float), pd.Series(dtype=float)
    success = pd.to_numeric(sub["success"].astype(float), errors="coerce")
    solve = pd.to_numeric(sub.get("solve_time_median_s", pd.Series(math.nan, index=sub.index)), errors="coerce")
    return success.groupby(sub["seed"]).mean(), solve.groupby(sub["seed"]).median().dropna()


def plot_sweep(df, grid: dict, path: str | os.PathLike, title: str = "") -> Path:
    """``sweep.png``: per swept key, success rate (top) and median solve time (bottom)
    against its values; mean / median over seeds with min–max bars, single seeds faint."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..results import atomic_write_bytes

    keys = list(grid) or ["(base)"]
    fig = Figure(figsize=(max(4.0, 3.4 * len(keys)), 5.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(keys), squeeze=False, sharex="col")
    for j, key in enumerate(keys):
        values = grid.get(key, [None])
        numeric = all(_is_number(v) for v in values)
        xs = [float(v) for v in values] if numeric else list(range(len(values)))
        ax_s, ax_t = axes[0, j], axes[1, j]
        centres: dict[int, list] = {0: [], 1: []}
        for x, v in zip(xs, values, strict=True):
            if key not in df.columns:
                break
            sr, st = _by_seed(df, key, v)
            for i, (ax, per_seed, centre) in enumerate(((ax_s, sr, sr.mean() if len(sr) else math.nan),
                                                        (ax_t, st, st.median() if len(st) else math.nan))):
                if not len(per_seed) or not math.isfinite(centre):
                    continue
                ax.errorbar([x], [centre], yerr=[[centre - per_seed.min()], [per_seed.max() - centre]],
                            fmt="o", color="C0", capsize=4, ms=6, zorder=3)
                if len(per_seed) > 1:
                    ax.plot(np.full(len(per_seed), x), per_seed.to_numpy(float), ".", color="C0", alpha=0.3, zorder=2)
                centres[i].append((x, float(centre)))
        for i, ax in enumerate((ax_s, ax_t)):
            if len(centres[i]) > 1:
                ax.plot(*zip(*centres[i], strict=True), "-", color="C0", alpha=0.5, zorder=1)
        times = centres[1]
        ax_s.set_ylim(-0.05, 1.05)
        ax_s.set_title(key)
        ax_s.set_ylabel("success rate" if j == 0 else "")
        ax_t.set_ylabel("median solve time (s)" if j == 0 else "")
        positive = [t for _, t in times if t > 0]
        if positive and max(positive) / min(positive) > 30:
            ax_t.set_yscale("log")
        ax_t.set_xlabel(key)
        if not numeric or len(values) <= 12:
            ax_t.set_xticks(xs, [str(v) for v in values], rotation=30 if len(values) > 4 else 0)
        if not numeric:
            for ax in (ax_s, ax_t):
                ax.set_xlim(-0.5, len(values) - 0.5)
        for ax in (ax_s, ax_t):
            ax.grid(alpha=0.3)
    n_done = int(df["complete"].astype(bool).sum()) if "complete" in df.columns else 0
    fig.suptitle(f"{title}: {n_done} of {len(df)} cases complete (bars: min-max over seeds)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def print_sweep_summary(df, grid: dict, title: str) -> None:
    """Per swept key and value: cases, complete, success rate, median solve time."""
    import pandas as pd
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for c in ("key", "value", "cases", "complete", "success rate", "median solve time (s)"):
        table.add_column(c)
    for key, values in grid.items():
        for v in values:
            sub = df[df[key] == _cell(v)]
            done = sub[sub["complete"].astype(bool)]
            rate = pd.to_numeric(done["success"].astype(float)).mean() if len(done) and "success" in done else math.nan
            med = pd.to_numeric(done["solve_time_median_s"]).median() if len(done) and "solve_time_median_s" in done else math.nan
            table.add_row(key, str(_cell(v)), str(len(sub)), str(len(done)), f"{rate:.2f}", f"{med:.3g}")
    Console().print(table)


# ----------------------------------------------------------------------------- running
def run_sweep(path: str | os.PathLike, executor: str = "process", jobs: int | None = None,
              scheduler: str | None = None, dask_local: int | None = None, force: bool = False,
              quiet: bool = False, strict: bool = False) -> int:
    """Run every case of a sweep not yet complete (all if ``force``); write the run folders,
    ``metrics.csv``, ``sweep.csv`` and ``sweep.png``; return the exit code (see module doc).

    Bad input (sweep, base experiment, grid values, executor options) raises ConfigError
    before anything is written.
    """
    from ..results import rebuild_metrics_csv
    from .driver import check_output, execute_cases, outcome_code
    from .executors import check_executor

    s = read_sweep(path)
    unreachable: dict[str, str] = {}
    pairs = sweep_cases(s, unreachable)
    check_executor(executor, jobs, scheduler, dask_local)
    out = check_output(s.base)
    clean_stale_temp(out)
    run = execute_cases([c for _, c in pairs], out, executor, jobs, scheduler, dask_local, force=force,
                        quiet=quiet, label=s.name, unreachable=unreachable)
    if out.is_dir():
        rebuild_metrics_csv(out)
        df = aggregate(out, list(s.grid), pairs)
        try:
            plot_sweep(df, s.grid, out / SWEEP_PNG, s.name)
        except Exception as exc:  # the data are safe in sweep.csv; say so, do not fail the sweep
            print(f"neuroplan: warning: {out / SWEEP_PNG} not drawn: {type(exc).__name__}: {exc}", file=sys.stderr)
        if not quiet:
            print_sweep_summary(df, s.grid, f"{out} ({len(pairs)} cases)")
    return outcome_code(out, [c for _, c in pairs], run, strict)
