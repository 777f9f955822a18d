"""The results store (SPEC §12, issue 35): finished run folders as rows of one SQLite file.

``neuroplan index RESULTS... [--db FILE]`` (default ``results/neuroplan.sqlite``) reads every
finished run folder under RESULTS (an experiment or sweep folder, or a run folder itself) and
writes one row per run into table ``runs``, every metric of metrics.json into ``metrics``
(long form) and the rows of steps.csv into ``steps``; the schema, its columns and units are
in docs/results-store.md. ``neuroplan compare --db FILE`` reads the store back
(:func:`load_store`) and gives the same numbers as reading the folders, because both go
through :func:`read_record`: the folder is read once, into the same row, whatever then
consumes it.

A run is named in the store by ``run_uid = <experiment>/<run_id>@<code commit>``: indexing
the same folder again replaces its rows (idempotent); the same case run by another code
version is another row. A folder that is not a finished run (no ``COMPLETE`` marker, see
:func:`neuroplan.results.io.is_complete`) is skipped with a warning; a finished one whose files
are corrupt (a truncated CSV, a missing or malformed metrics.json or config.yaml) is named and
skipped; neither stops the others.

Pairing (SPEC §12): ``pair_key`` = terrain content hash | vehicle | start | seed | plant key,
where the terrain content hash is the sha256 of the resolved terrain section without its name
(the same world under another name or file pairs) and the plant key is the sha256 of the run
folder's ``plant.npz`` (a disturbed case's realisation, issue 37) or ``nominal``.

BARN score (SPEC §12): ``success * t_opt / clip(t, 4 t_opt, 8 t_opt)`` with ``t_opt`` the grid
shortest path length of SPEC §2 step 3 (:attr:`neuroplan.world.gridpath.Route.path_length`,
rebuilt from the resolved config) over the vehicle's top speed: the speed of straight forward
motion at the velocity bounds, as the auxiliary control models it
(``Vehicle.motion_mode('straight')`` without its margin: ``gain * w_max``), i.e. for the UWV the
wheel radius times the smaller wheel-speed bound (r * min(omega_max) = 0.05 * 10 = 0.5 m/s by
default) and for the ASV the surge bound u_max (0.5 m/s; sway, unactuated, arises only in turns
and is not counted). A failed run scores 0.

A run whose metrics.json says ``status: unreachable`` (SPEC §9 revision 3: its terrain has no
route for the vehicle) is a failure that arrives at Tp; it needs no trajectory or steps.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sqlite3
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..config import ConfigError, read_yaml
from .io import (
    COMPLETE_MARKER,
    CONFIG_FILE,
    METRICS_FILE,
    PHASE_HOLD,
    STEPS_COLUMNS,
    STEPS_FILE,
    TRAJECTORY_FILE,
    _nan_for_none,
    _read_csv,
    is_complete,
    read_run,
)

DEFAULT_DB = Path("results") / "neuroplan.sqlite"
SCHEMA_VERSION = "1"
PLANT_FILE = "plant.npz"  # issue 37: a disturbed case's realisation, saved in its run folder
NOMINAL_PLANT = "nominal"
STATUS_UNREACHABLE = "unreachable"
#: folders inside an experiment folder that are outputs, not runs: skipped without a warning
OUTPUT_FOLDERS = frozenset({"figures", "worlds-summary", "compare"})
TRACEBACK_FILE = "traceback.txt"  # experiments.driver.TRACEBACK_FILE (results may not import experiments)
SQLITE_MAGIC = b"SQLite format 3\x00"

#: metrics.json keys that also get a column of their own in ``runs`` (SPEC §6); every key,
#: these included, is in table ``metrics``
METRIC_COLUMNS: tuple[tuple[str, str], ...] = (
    ("path_length_m", "REAL"), ("min_clearance_m", "REAL"), ("max_input_ratio", "REAL"),
    ("max_velocity_ratio", "REAL"), ("fallbacks", "INTEGER"), ("fallback_rate", "REAL"),
    ("input_tv_per_s", "REAL"), ("n_steps", "INTEGER"), ("solve_time_median_s", "REAL"),
    ("solve_time_p95_s", "REAL"), ("solve_time_max_s", "REAL"), ("wall_time_s", "REAL"),
    ("final_position_error_m", "REAL"), ("final_heading_error_rad", "REAL"), ("t_final_s", "REAL"),
)
#: columns of ``runs`` (name, SQLite type), in order; documented in docs/results-store.md
RUN_COLUMNS: tuple[tuple[str, str], ...] = (
    ("run_uid", "TEXT PRIMARY KEY"), ("run_id", "TEXT NOT NULL"), ("experiment", "TEXT NOT NULL"),
    ("source_path", "TEXT"), ("terrain", "TEXT"), ("terrain_hash", "TEXT"), ("vehicle", "TEXT"),
    ("vehicle_hash", "TEXT"), ("planner", "TEXT"), ("start", "INTEGER"), ("seed", "INTEGER"),
    ("plant_key", "TEXT"), ("pair_key", "TEXT"), ("code_commit", "TEXT"), ("settings_hash", "TEXT"),
    ("status", "TEXT"), ("success", "INTEGER"), ("arrival_time_s", "REAL"), ("tp_s", "REAL"), ("tc_s", "REAL"),
    ("arrival_or_tp_s", "REAL"), ("grid_path_length_m", "REAL"), ("top_speed_m_s", "REAL"), ("t_opt_s", "REAL"),
    ("barn_score", "REAL"), ("planning_steps", "INTEGER"), ("deadline_misses", "INTEGER"),
    *METRIC_COLUMNS, ("metrics_json", "TEXT"), ("indexed_at", "TEXT"),
)
#: steps.csv columns with a column of their own in ``steps``; any other goes to extra_json
STEP_EXTRAS: tuple[tuple[str, str], ...] = (("recovering", "INTEGER"), ("reason", "TEXT"), ("timed_out", "INTEGER"))
STEP_COLUMNS: tuple[tuple[str, str], ...] = (
    ("run_uid", "TEXT NOT NULL"), ("step", "INTEGER NOT NULL"), ("t", "REAL"), ("phase", "TEXT"),
    ("waypoint", "INTEGER"), ("accepted", "INTEGER"), ("objective", "REAL"), ("solve_time_s", "REAL"),
    ("iterations", "INTEGER"), ("evaluations", "INTEGER"), ("max_violation", "REAL"), *STEP_EXTRAS,
    ("extra_json", "TEXT"),
)
_BOOL_STEP = {"accepted", "recovering", "timed_out"}
_INT_STEP = {"waypoint", "iterations", "evaluations"}


class NotFinished(Exception):
    """A folder that is not a finished run folder (skipped with a warning)."""


@dataclass
class Record:
    """One finished run, read once: its ``runs`` row, its metrics and its steps."""

    row: dict
    metrics: dict
    steps: pd.DataFrame


# ============================================================================ hashing
def content_hash(obj: Any) -> str:
    """sha256 of the canonical JSON of ``obj`` (sorted keys, no spaces)."""
    blob = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=float)
    return hashlib.sha256(blob.encode()).hexdigest()


def terrain_hash(config: dict) -> str:
    """The terrain's content hash: its resolved section without its name."""
    return content_hash({k: v for k, v in config["terrain"].items() if k != "name"})


def plant_key(run_dir: Path) -> str:
    """sha256 of the run folder's plant.npz, or ``nominal`` when it has none."""
    p = run_dir / PLANT_FILE
    if not p.is_file():
        return NOMINAL_PLANT
    try:
        return hashlib.sha256(p.read_bytes()).hexdigest()
    except OSError as exc:
        raise ConfigError(p, None, f"cannot read: {exc}") from None


def settings_hash(config: dict) -> str:
    """Hash of the settings that decide the run besides its world: the case identity
    (:func:`neuroplan.config.identity.case_identity`) without terrain, vehicle, start and seed;
    for a planner the identity does not know, every section but those and the bookkeeping."""
    from ..config.identity import case_identity

    try:
        ident = case_identity(config)
    except (KeyError, TypeError, ValueError):
        ident = {k: v for k, v in config.items() if k not in ("experiment", "run", "versions")}
        ident["planner"] = config.get("run", {}).get("planner")
    return content_hash({k: v for k, v in ident.items() if k not in ("terrain", "vehicle", "start", "seed")})


def pair_key(row: dict) -> str:
    return f"{row['terrain_hash']}|{row['vehicle']}|{row['start']}|{row['seed']}|{row['plant_key']}"


# ============================================================================ t_opt
_TOPT: dict[str, tuple[float, float]] = {}


def grid_length_and_top_speed(config: dict) -> tuple[float, float]:
    """(grid shortest path length of the run's start in m, vehicle top speed in m/s); NaN for
    what cannot be computed (no route: an unreachable world; a vehicle model without a
    straight motion). Cached per terrain, vehicle, geometry and start."""
    key = content_hash({k: config.get(k) for k in ("terrain", "vehicle", "geometry")}) + f"|{config['run']['start']}"
    if key in _TOPT:
        return _TOPT[key]
    from ..config import terrain_from_resolved, vehicle_from_resolved
    from ..vehicles import make_vehicle
    from ..world.gridpath import plan_route

    length = speed = math.nan
    try:
        vehicle = make_vehicle(vehicle_from_resolved(config))
        mode = vehicle.motion_mode("straight", nu_margin=1.0)
        speed = float(mode.gain) * float(mode.w_max)
    except (ConfigError, KeyError, TypeError, ValueError, AttributeError):
        vehicle = None
    if vehicle is not None:
        try:
            route = plan_route(terrain_from_resolved(config), vehicle, config["geometry"], int(config["run"]["start"]))
            length = float(route.path_length)
        except (ConfigError, KeyError, TypeError, ValueError):
            pass
    if len(_TOPT) > 4096:
        _TOPT.clear()
    _TOPT[key] = (length, speed)
    return length, speed


def barn_score(success: bool, t: float, t_opt: float) -> float:
    """BARN's score (SPEC §12): success * t_opt / clip(t, 4 t_opt, 8 t_opt); 0 for a failure."""
    if not success:
        return 0.0
    if not (math.isfinite(t) and math.isfinite(t_opt) and t_opt > 0):
        return math.nan
    return float(t_opt / min(max(t, 4.0 * t_opt), 8.0 * t_opt))


# ============================================================================ reading a folder
def _check_csv_intact(path: Path, expect_rows: int | None) -> None:
    """A CSV written by pandas ends with a newline and every line has the header's field count;
    a truncated file breaks one of these (or has fewer rows than metrics.json counts)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(path, None, f"cannot read: {exc}") from None
    if not data.endswith(b"\n"):
        raise ConfigError(path, None, "truncated (does not end with a newline)")
    try:
        rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(path, None, f"cannot read CSV: {exc}") from None
    if not rows:
        raise ConfigError(path, None, "empty")
    width = len(rows[0])
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != width:
            raise ConfigError(path, f"line {i}", f"{len(r)} fields, the header has {width} (truncated or corrupt)")
    if expect_rows is not None and len(rows) - 1 != expect_rows:
        raise ConfigError(path, None, f"{len(rows) - 1} rows, metrics.json n_steps says {expect_rows} (truncated?)")


def _read_metrics(run_dir: Path) -> dict:
    mpath = run_dir / METRICS_FILE
    if not mpath.is_file():
        raise ConfigError(mpath, None, "file not found")
    try:
        metrics = json.loads(mpath.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(mpath, None, f"cannot read JSON: {exc}") from None
    if not isinstance(metrics, dict):
        raise ConfigError(mpath, None, "not a JSON object")
    return _nan_for_none(metrics)


def _flat_metrics(metrics: dict) -> dict:
    """metrics.json flattened: ``{reason: n}`` dicts become ``key.reason``."""
    out = {}
    for k, v in metrics.items():
        if isinstance(v, dict):
            for sub, n in v.items():
                out[f"{k}.{sub}"] = n
        else:
            out[k] = v
    return out


def _float(v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f


def _int_or_none(v):
    f = _float(v)
    return int(f) if math.isfinite(f) else None


def step_counts(steps: pd.DataFrame, tc: float) -> tuple[int, int]:
    """(planning steps, deadline misses): rows of steps.csv outside the hold phase, and those
    whose solve_time_s exceeds Tc."""
    if not len(steps) or "solve_time_s" not in steps.columns:
        return 0, 0
    plan = steps["phase"].astype(str) != PHASE_HOLD
    st = pd.to_numeric(steps["solve_time_s"], errors="coerce").to_numpy(float)[plan.to_numpy()]
    return int(plan.sum()), int(np.sum(np.nan_to_num(st, nan=-np.inf) > tc))


def read_record(run_dir: str | os.PathLike) -> Record:
    """Read one finished run folder into its store row. ``NotFinished`` when it is not a
    finished run (no COMPLETE marker), ``ConfigError`` naming the file when it is corrupt."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir() or not is_complete(run_dir):
        why = ("crashed: traceback.txt, no COMPLETE marker" if (run_dir / TRACEBACK_FILE).is_file()
               else f"not a finished run (no {COMPLETE_MARKER} marker)")
        raise NotFinished(why)
    metrics = _read_metrics(run_dir)
    status = str(metrics.get("status") or "")
    if status == STATUS_UNREACHABLE:
        config = read_yaml(run_dir / CONFIG_FILE)
        if not isinstance(config, dict) or not {"run", "terrain", "vehicle", "horizon"} <= set(config):
            raise ConfigError(run_dir / CONFIG_FILE, None, "not a resolved run config (needs run, terrain, vehicle, "
                                                           "horizon)")
        steps = pd.DataFrame(columns=list(STEPS_COLUMNS))
        if (run_dir / STEPS_FILE).is_file():
            _check_csv_intact(run_dir / STEPS_FILE, None)
            steps = _read_csv(run_dir / STEPS_FILE)
    else:
        run = read_run(run_dir)  # config, trajectory, steps, metrics checked as every reader does
        config, steps = run.config, run.steps
        n = metrics.get("n_steps")
        _check_csv_intact(run_dir / STEPS_FILE, int(n) if isinstance(n, (int, float)) and math.isfinite(n) else None)
        _check_csv_intact(run_dir / TRAJECTORY_FILE, None)
    try:
        r = config["run"]
        hz = config["horizon"]
        tp, tc = float(hz["Tp"]), float(hz["Tc"])
        start, seed = int(r["start"]), int(r["seed"])
        planner, vehicle, terrain = str(r["planner"]), str(r["vehicle"]), str(r["terrain"])
    except (KeyError, TypeError, ValueError):
        raise ConfigError(run_dir / CONFIG_FILE, "run/horizon", "missing or malformed run keys or horizon Tp, Tc") \
            from None
    commit = str((config.get("versions") or {}).get("git_commit") or "")
    commit = None if commit in ("", "unknown") else commit
    experiment = str(config.get("experiment") or run_dir.parent.name)
    success = bool(metrics.get("success")) and status != STATUS_UNREACHABLE
    arrival = _float(metrics.get("arrival_time_s"))
    length, speed = grid_length_and_top_speed(config)
    t_opt = length / speed if math.isfinite(length) and math.isfinite(speed) and speed > 0 else math.nan
    n_plan, n_miss = step_counts(steps, tc)
    flat = _flat_metrics(metrics)
    row = {
        "run_uid": f"{experiment}/{run_dir.name}@{commit or 'unknown'}",
        "run_id": run_dir.name, "experiment": experiment, "source_path": str(run_dir.resolve()),
        "terrain": terrain, "terrain_hash": terrain_hash(config), "vehicle": vehicle,
        "vehicle_hash": content_hash(config["vehicle"]), "planner": planner, "start": start, "seed": seed,
        "plant_key": plant_key(run_dir), "code_commit": commit, "settings_hash": settings_hash(config),
        "status": status or ("reached" if success else "failed"), "success": int(success),
        "arrival_time_s": arrival if success else math.nan, "tp_s": tp, "tc_s": tc,
        "arrival_or_tp_s": arrival if success and math.isfinite(arrival) else tp,
        "grid_path_length_m": length, "top_speed_m_s": speed, "t_opt_s": t_opt,
        "barn_score": barn_score(success, arrival, t_opt), "planning_steps": n_plan, "deadline_misses": n_miss,
    }
    row["pair_key"] = pair_key(row)
    for k, typ in METRIC_COLUMNS:
        v = flat.get(k)
        row[k] = _int_or_none(v) if typ == "INTEGER" else _float(v)
    row["metrics_json"] = json.dumps({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                      for k, v in metrics.items()}, sort_keys=True)
    return Record(row, flat, steps)


# ============================================================================ finding folders
def _looks_like_run(path: Path) -> bool:
    return any((path / f).exists() for f in (COMPLETE_MARKER, METRICS_FILE, TRACEBACK_FILE, CONFIG_FILE))


def _subfolders(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith(".")
                  and p.name not in OUTPUT_FOLDERS)


def _candidates(path: Path) -> list[Path]:
    """The folders to read under ``path``: itself when it looks like a run folder, else its
    sub-folders (hidden temp folders and known output folders left out); a sub-folder that is
    itself a folder of run folders (``results/`` given for ``results/paper``) is opened too."""
    if _looks_like_run(path):
        return [path]
    out = []
    for p in _subfolders(path):
        inner = [] if _looks_like_run(p) else [q for q in _subfolders(p) if is_complete(q)]
        out.extend(_subfolders(p) if inner else [p])
    return out


def check_result_paths(paths: list[Path]) -> None:
    for p in paths:
        if not Path(p).is_dir():
            raise ConfigError(p, "RESULTS", "does not exist or is not a folder")


def collect_records(paths: list[Path], warn) -> list[Record]:
    """Every finished, readable run under ``paths``; ``warn(line)`` for each folder skipped."""
    check_result_paths(paths)
    out: list[Record] = []
    seen: set[Path] = set()
    for base in paths:
        for rd in _candidates(Path(base)):
            key = rd.resolve()
            if key in seen:
                continue
            seen.add(key)
            try:
                out.append(read_record(rd))
            except NotFinished as exc:
                warn(f"{rd}: skipped: {exc}")
            except ConfigError as exc:
                warn(f"{rd}: skipped, corrupt: {exc}")
    return out


# ============================================================================ the SQLite file
def check_db_path(db: Path, must_exist: bool) -> None:
    """Refuse a --db that is a folder, not a SQLite file, or (``must_exist``) missing."""
    db = Path(db)
    if db.is_dir():
        raise ConfigError(db, "--db", "is a directory, expected a SQLite file")
    if db.exists():
        try:
            with db.open("rb") as f:
                head = f.read(len(SQLITE_MAGIC))
        except OSError as exc:
            raise ConfigError(db, "--db", f"cannot read: {exc}") from None
        if head and head != SQLITE_MAGIC:
            raise ConfigError(db, "--db", "not a SQLite database file")
        if head:
            try:
                con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
                try:
                    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                    ver = (con.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
                           if "meta" in tables else None)
                finally:
                    con.close()
            except sqlite3.Error as exc:
                raise ConfigError(db, "--db", f"not a readable SQLite database: {exc}") from None
            if tables and not {"meta", "runs", "metrics", "steps"} <= tables:
                raise ConfigError(db, "--db", "a SQLite file that is not a neuroplan results store")
            if tables and (ver is None or ver[0] != SCHEMA_VERSION):
                raise ConfigError(db, "--db", f"results store of another schema version ({ver[0] if ver else 'none'}; "
                                              f"this neuroplan writes {SCHEMA_VERSION})")
            if must_exist and not tables:
                raise ConfigError(db, "--db", "holds no results store (run neuroplan index first)")
        elif must_exist:
            raise ConfigError(db, "--db", "is empty (run neuroplan index first)")
    elif must_exist:
        raise ConfigError(db, "--db", "file not found (run neuroplan index first)")
    elif not db.parent.is_dir():
        raise ConfigError(db, "--db", f"folder {db.parent} does not exist")


def _schema(con: sqlite3.Connection) -> None:
    cols = ", ".join(f"{n} {t}" for n, t in RUN_COLUMNS)
    scols = ", ".join(f"{n} {t}" for n, t in STEP_COLUMNS)
    con.executescript(f"""
        CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
        CREATE TABLE IF NOT EXISTS runs ({cols});
        CREATE TABLE IF NOT EXISTS metrics (run_uid TEXT NOT NULL, name TEXT NOT NULL, value REAL, text TEXT,
                                            PRIMARY KEY (run_uid, name));
        CREATE TABLE IF NOT EXISTS steps ({scols}, PRIMARY KEY (run_uid, step));
        CREATE INDEX IF NOT EXISTS runs_pair ON runs (pair_key, planner);
        CREATE INDEX IF NOT EXISTS runs_experiment ON runs (experiment);
    """)
    con.execute("INSERT OR REPLACE INTO meta (key, value) VALUES ('schema_version', ?)", (SCHEMA_VERSION,))


def _sql_value(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return None if not math.isfinite(float(v)) else float(v)
    return v


def _bool_cell(v):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    s = str(v).strip().lower()
    if s in ("true", "1", "1.0", "yes"):
        return 1
    if s in ("false", "0", "0.0", "no"):
        return 0
    return None


def _step_rows(uid: str, steps: pd.DataFrame) -> list[tuple]:
    known = {n for n, _ in STEP_COLUMNS}
    extra_cols = [c for c in steps.columns if c not in known]
    out = []
    for i, rec in enumerate(steps.to_dict("records")):
        vals = [uid, i]
        for name, _typ in STEP_COLUMNS[2:-1]:
            v = rec.get(name)
            if name in _BOOL_STEP:
                vals.append(_bool_cell(v))
            elif name in _INT_STEP:
                vals.append(_int_or_none(v))
            elif name in ("phase", "reason"):
                vals.append(None if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))
            else:
                vals.append(_sql_value(_float(v)))
        extra = {c: _sql_value(rec[c]) for c in extra_cols}
        vals.append(json.dumps(extra, default=str) if extra else None)
        out.append(tuple(vals))
    return out


def write_records(db: Path, records: list[Record]) -> None:
    """Insert or replace the records' rows in one transaction (idempotent per run_uid)."""
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    try:
        _write(db, records, stamp)
    except sqlite3.Error as exc:  # read-only file or folder, disk full, locked: nothing committed
        raise ConfigError(db, "--db", f"cannot write the results store: {exc}") from None


def _write(db: Path, records: list[Record], stamp: str) -> None:
    con = sqlite3.connect(db)
    try:
        with con:
            _schema(con)
            names = [n for n, _ in RUN_COLUMNS]
            q_run = f"INSERT OR REPLACE INTO runs ({', '.join(names)}) VALUES ({', '.join('?' * len(names))})"
            q_step = f"INSERT INTO steps VALUES ({', '.join('?' * len(STEP_COLUMNS))})"
            for rec in records:
                uid = rec.row["run_uid"]
                con.execute("DELETE FROM steps WHERE run_uid = ?", (uid,))
                con.execute("DELETE FROM metrics WHERE run_uid = ?", (uid,))
                row = dict(rec.row, indexed_at=stamp)
                con.execute(q_run, [_sql_value(row.get(n)) for n in names])
                mrows = []
                for k, v in rec.metrics.items():
                    if isinstance(v, (bool, np.bool_, int, float, np.integer, np.floating)) and v is not None:
                        mrows.append((uid, k, _sql_value(float(v)), None))
                    else:
                        mrows.append((uid, k, None, None if v is None else str(v)))
                con.executemany("INSERT INTO metrics VALUES (?, ?, ?, ?)", mrows)
                con.executemany(q_step, _step_rows(uid, rec.steps))
    finally:
        con.close()


def load_store(db: Path, experiments: list[str] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(runs frame, steps frame with run_uid, phase, solve_time_s) read from the store."""
    check_db_path(db, must_exist=True)
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        where, args = "", []
        if experiments:
            where = f" WHERE experiment IN ({', '.join('?' * len(experiments))})"
            args = list(experiments)
        runs = pd.read_sql_query(f"SELECT * FROM runs{where} ORDER BY run_uid", con, params=args)
        steps = pd.read_sql_query(
            f"SELECT s.run_uid, s.step, s.phase, s.solve_time_s FROM steps s JOIN runs r ON r.run_uid = s.run_uid"
            f"{where.replace('experiment', 'r.experiment')} ORDER BY s.run_uid, s.step", con, params=args)
    except (sqlite3.Error, pd.errors.DatabaseError) as exc:
        raise ConfigError(db, "--db", f"cannot read the results store: {exc}") from None
    finally:
        con.close()
    for c in ("success", "start", "seed", "planning_steps", "deadline_misses"):
        runs[c] = runs[c].astype(int)
    return runs, steps


def records_frames(records: list[Record]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(runs frame, steps frame) of records read from folders, as :func:`load_store` returns them."""
    names = [n for n, _ in RUN_COLUMNS if n != "indexed_at"]
    runs = pd.DataFrame([{n: r.row.get(n) for n in names} for r in records], columns=names)
    parts = []
    for r in records:
        if len(r.steps):
            parts.append(pd.DataFrame({"run_uid": r.row["run_uid"], "step": np.arange(len(r.steps)),
                                       "phase": r.steps["phase"].astype(str).to_numpy(),
                                       "solve_time_s": pd.to_numeric(r.steps["solve_time_s"], errors="coerce")
                                       .to_numpy(float)}))
    steps = (pd.concat(parts, ignore_index=True) if parts
             else pd.DataFrame(columns=["run_uid", "step", "phase", "solve_time_s"]))
    if len(runs):
        runs = runs.sort_values("run_uid", kind="stable").reset_index(drop=True)
    return runs, steps


def index_command(paths: list[Path], db: Path, warn) -> tuple[int, int, int]:
    """``neuroplan index``: (runs written, steps written, folders skipped). Bad input
    (ConfigError) before anything is written."""
    check_db_path(db, must_exist=False)
    check_result_paths(paths)
    skipped: list[str] = []

    def _warn(line: str) -> None:
        skipped.append(line)
        warn(line)

    records = collect_records(paths, _warn)
    write_records(db, records)
    return len(records), sum(len(r.steps) for r in records), len(skipped)
