"""Experiment grid -> cases -> executor -> run folders (SPEC §6, §9): the one execution
driver of ``neuroplan run`` and ``neuroplan sweep``.

Every case is validated (terrain placement, reachability, corridors) before anything is
written, so bad input exits with code 2 and leaves nothing behind. Workers receive the
resolved case (plain data) and build their own solver objects. Each case's generator comes
from :func:`~neuroplan.config.case_seed`, so results do not depend on executor, worker count or order.
Run folders are written atomically (results.write_run_folder); a complete folder is skipped
unless ``force``.

Unreachable worlds (SPEC §9, revision 3; issue 38): in an experiment of several terrains, a
start of a terrain from which no path leads to the goal for a vehicle
(:class:`~neuroplan.world.gridpath.NoRouteError`) is not bad input: each of its cases gets a
run folder of status ``unreachable`` (:func:`write_unreachable`), written by the driver
without running a planner, and the other cases run. The folder is an ordinary complete run
folder, so that every reader (metrics.csv, figures, report, verify, summaries) takes it as
it is: ``metrics.json`` has ``"status": "unreachable"``, ``"success": false`` and
``"reason"`` (the one-line error an experiment of one terrain exits 2 with); the vehicle
never moved, so ``trajectory.csv`` is its start state at rest at t = 0 (one row) and
``steps.csv`` has no rows. It counts as a failure (``--strict``: exit 1). In an experiment
of one terrain no path stays bad input (exit 2, nothing written).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import queue
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import (
    ConfigError,
    Experiment,
    case_seed,
    load_defaults,
    load_experiment,
    resolve_case,
    run_id,
)
from ..results import compute_metrics, is_complete, rebuild_metrics_csv, write_run_folder
from .executors import abandon, executor_workers, make_executor

#: exit code of an interrupted run or sweep
EXIT_INTERRUPTED = 130
#: exit code of a run or sweep stopped by SIGTERM (128 + 15, what a shell reports when it kills)
EXIT_TERMINATED = 128 + int(signal.SIGTERM)


#: ``metrics.json`` status of a case whose start has no route to the goal
UNREACHABLE = "unreachable"


def expand_cases(exp: Experiment, extra_overrides: dict | None = None, unreachable: dict | None = None,
                 blocked: dict | None = None) -> list[dict]:
    """Every case of the grid as a resolved run config, validated.

    A start with no path to the goal (:class:`~neuroplan.world.gridpath.NoRouteError`) is
    bad input unless ``unreachable`` (a dict) is given: then its cases stay in the grid and
    ``unreachable`` maps each one's run id to the reason (the error's one line); ``blocked``
    (optional) gets ``(terrain index, vehicle index, start) -> NoRouteError``. A start the
    experiment does not use makes no case, and then its lack of a route is no error either.
    Every other bad input raises :class:`~neuroplan.config.ConfigError`.
    """
    from ..config import vehicle_from_resolved
    from ..vehicles import make_vehicle
    from ..world.gridpath import NoRouteError, try_routes

    defaults = load_defaults()
    cases = []
    for ti, terrain in enumerate(exp.terrains):
        starts = exp.starts if exp.starts is not None else tuple(range(len(terrain.starts)))
        for vi, vspec in enumerate(exp.vehicles):
            probe = resolve_case(exp, terrain, vspec, exp.planners[0], starts[0], exp.seeds[0], extra_overrides, defaults)
            # placement, reachability and corridors of every start (raises ConfigError)
            routes = try_routes(terrain, make_vehicle(vehicle_from_resolved(probe)), probe["geometry"])
            no_route = {i: r for i, r in enumerate(routes) if isinstance(r, NoRouteError) and i in starts}
            if no_route and unreachable is None:
                raise next(iter(no_route.values()))
            if blocked is not None:
                blocked.update({(ti, vi, s): no_route[s] for s in starts if s in no_route})
            for planner in exp.planners:
                for s in starts:
                    for seed in exp.seeds:
                        case = resolve_case(exp, terrain, vspec, planner, s, seed, extra_overrides, defaults)
                        if s in no_route:
                            unreachable[run_id(case)] = str(no_route[s])
                        cases.append(case)
    return cases


#: a test hook: a case whose run id contains this environment variable's value crashes
CRASH_ENV = "NEUROPLAN_CRASH_CASE"
#: the file a crashed case leaves in its (incomplete) run folder
TRACEBACK_FILE = "traceback.txt"


def run_case(resolved: dict, out_dir: str, progress_queue=None) -> dict:
    """Run one case and write its run folder; returns its metrics (worker entry point).

    A case that raises leaves ``<run_id>/traceback.txt`` (and its resolved config.yaml) in an
    incomplete run folder, which every reader ignores and a rerun replaces, then re-raises.
    Without ``progress_queue``, a process-pool worker reports to its pool's queue
    (:func:`~neuroplan.experiments.executors.worker_progress_queue`).
    """
    if progress_queue is None:
        from .executors import worker_progress_queue
        progress_queue = worker_progress_queue()
    try:
        return _run_case(resolved, out_dir, progress_queue)
    except Exception:
        _keep_traceback(Path(out_dir) / run_id(resolved), resolved)
        raise


def _keep_traceback(run_dir: Path, resolved: dict) -> None:
    import traceback

    import yaml
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / TRACEBACK_FILE).write_text(traceback.format_exc())
        if not (run_dir / "config.yaml").exists():
            (run_dir / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    except OSError:
        pass


def _run_case(resolved: dict, out_dir: str, progress_queue=None) -> dict:
    from ..planners import run_planner

    rng = np.random.default_rng(case_seed(resolved))
    rid = run_id(resolved)
    t0 = time.perf_counter()
    crash = os.environ.get(CRASH_ENV)
    if crash and crash in rid:
        raise RuntimeError(f"crash requested by {CRASH_ENV}={crash} (test hook)")

    def progress(t, waypoint, solve_time_s):
        if progress_queue is not None:
            progress_queue.put((rid, t, waypoint, solve_time_s))

    out = run_planner(resolved, rng, progress)
    wall = time.perf_counter() - t0
    metrics = compute_metrics(resolved, out.trajectory, out.steps, wall, plant=out.plant or None)
    metrics["run_id"] = rid
    write_run_folder(Path(out_dir) / rid, resolved, out.trajectory, out.steps, out.neurons, metrics,
                     plans=out.plans or None, plant=out.plant or None)
    return metrics


def write_unreachable(resolved: dict, out_dir: str | os.PathLike, reason: str) -> dict:
    """Write the run folder of a case whose start has no route (status ``unreachable``, see
    the module docstring); returns its metrics. No planner runs and nothing is drawn from
    the case's random stream."""
    import pandas as pd

    from ..config import vehicle_from_resolved
    from ..results import STEPS_COLUMNS, trajectory_columns
    from ..vehicles import make_vehicle

    rid = run_id(resolved)
    vehicle = make_vehicle(vehicle_from_resolved(resolved))
    start = resolved["terrain"]["starts"][int(resolved["run"]["start"])]
    z0 = np.asarray(vehicle.rest_state(*map(float, start[:3])), float)
    cols = trajectory_columns(resolved)
    row = np.zeros(len(cols))
    row[1:1 + len(z0)] = z0  # t = 0, the start at rest, no input (the last row's input is never executed)
    trajectory = pd.DataFrame([row], columns=list(cols))
    steps = pd.DataFrame({c: pd.Series(dtype=float) for c in STEPS_COLUMNS})
    metrics = compute_metrics(resolved, trajectory, steps, 0.0)
    metrics.update(success=False, status=UNREACHABLE, reason=str(reason), run_id=rid)
    write_run_folder(Path(out_dir) / rid, resolved, trajectory, steps, {}, metrics)
    return metrics


def check_output(exp: Experiment, create: bool = True) -> Path:
    """The experiment's output folder; refuses (ConfigError) an unwritable one before creating
    anything: the write test runs in the nearest existing folder above it."""
    out = Path(exp.output) / exp.name
    anchor = out
    while not anchor.exists() and anchor != anchor.parent:
        anchor = anchor.parent
    if not anchor.is_dir() or not os.access(anchor, os.W_OK | os.X_OK):
        raise ConfigError(exp.source, "output", f"cannot write to {out}: {anchor} is not a writable folder")
    try:
        probe = anchor / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        if create:
            out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(exp.source, "output", f"cannot write to {out}: {exc.strerror or exc}") from None
    return out


def stale_run_dirs(out: Path, cases: list[dict]) -> list[Path]:
    """Complete run folders in ``out`` that are not cases of this grid (other settings or
    code defaults than today's): they would stay in metrics.csv and the figures."""
    from ..results import complete_run_dirs
    ids = {run_id(c) for c in cases}
    return [d for d in complete_run_dirs(out) if d.name not in ids]


class Terminated(KeyboardInterrupt):
    """SIGTERM while cases run (a scheduler's time limit, ``kill``): abandon them now."""


class _Interrupt:
    """SIGINT while cases run: the first press sets ``count`` (running cases finish, nothing
    new starts), the second raises ``KeyboardInterrupt`` (running cases are abandoned).
    SIGTERM raises :class:`Terminated` at once (abandoned as by a second Ctrl-C: a scheduler
    that sends it kills for good soon after)."""

    def __init__(self, say):
        self.count = 0
        self._say = say
        self._old = None
        self._old_term = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
            self._old_term = signal.signal(signal.SIGTERM, self._terminate)
        return self

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        if self._old_term is not None:
            signal.signal(signal.SIGTERM, self._old_term)
        return False

    def _terminate(self, signum, frame):
        raise Terminated

    def _handle(self, signum, frame):
        self.count += 1
        if self.count == 1:
            self._say("interrupted: letting running cases finish, starting no new ones (Ctrl-C again to abandon them)")
        else:
            raise KeyboardInterrupt


@dataclass
class Execution:
    """What :func:`execute_cases` saw: failed cases (``run_id: error``) and whether it was
    interrupted (Ctrl-C or SIGTERM; ``terminated``: by SIGTERM)."""

    failures: list[str] = field(default_factory=list)
    interrupted: bool = False
    terminated: bool = False


class _ToBar:
    """A progress 'queue' that writes a serial case's progress straight into the bar."""

    def __init__(self, show):
        self._show = show

    def put(self, item) -> None:
        self._show(*item)


def execute_cases(cases: list[dict], out: Path, executor: str = "process", jobs: int | None = None,
                  scheduler: str | None = None, dask_local: int | None = None, force: bool = False,
                  quiet: bool = False, label: str = "", unreachable: dict | None = None) -> Execution:
    """Run every case whose run folder in ``out`` is not complete (all if ``force``).

    The one execution loop of ``neuroplan run`` and ``neuroplan sweep``: cases go to a
    ``concurrent.futures.Executor`` from :func:`~neuroplan.experiments.executors.make_executor`
    (process | serial | dask), at most as many submitted as the executor has workers, so a
    Ctrl-C never has a queue to drain: the first Ctrl-C lets the running cases finish and
    starts nothing new, a second one abandons them (their temp folders are removed on the
    next start). Workers receive the resolved case dict only. A rich progress bar shows the
    experiment and, for process and serial executors, each running case's simulated time,
    waypoint and last solve time. A crashed case is recorded in ``failures`` and costs the
    others nothing. The cases in ``unreachable`` (run id -> reason, from :func:`expand_cases`)
    get their folder from :func:`write_unreachable` here, before any other case runs; a
    complete folder whose status no longer fits (unreachable or not) is written again.
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    unreachable = unreachable or {}
    todo = [c for c in cases if force or not is_complete(out / run_id(c))
            or (run_id(c) in unreachable) != (_status(out / run_id(c)) == UNREACHABLE)]
    skipped = len(cases) - len(todo)
    result = Execution()
    for case in [c for c in todo if run_id(c) in unreachable]:
        rid = run_id(case)
        try:
            write_unreachable(case, out, unreachable[rid])
        except Exception as exc:
            _keep_traceback(out / rid, case)
            result.failures.append(f"{rid}: {type(exc).__name__}: {exc}")
    todo = [c for c in todo if run_id(c) not in unreachable]
    if not todo:
        return result
    if executor == "process":
        jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
        if jobs == 1:
            executor = "serial"
    ex = make_executor(executor, jobs, scheduler, dask_local, progress=executor == "process" and not quiet)
    abandoned = False
    try:
        columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                   TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]
        with Progress(*columns, disable=quiet) as bar:
            def say(msg: str) -> None:
                if quiet:
                    print(f"neuroplan: {msg}", file=sys.stderr)
                else:
                    bar.console.print(f"neuroplan: {msg}")

            task = bar.add_task(label or out.name, total=len(todo), info="")
            state = {"running": 0, "failed": 0}
            case_tasks: dict[str, int] = {}

            def show() -> None:
                info = f"running {state['running']}, failed {state['failed']}"
                bar.update(task, info=info + (f", {skipped} already complete" if skipped else ""))

            def show_case(rid: str, t: float, w: int, st: float) -> None:
                if rid not in case_tasks:
                    case_tasks[rid] = bar.add_task(f"  {rid}", total=None, info="")
                bar.update(case_tasks[rid], info=f"t={t:6.1f}s wp={w} solve={st * 1e3:5.0f}ms")

            # serial: straight into the bar; process pool: the pool's own queue (see
            # executors.ProcessExecutor: a plain multiprocessing queue, no Manager process)
            queue_ = _ToBar(show_case) if executor == "serial" else None
            progress = getattr(ex, "progress_queue", None)

            def drain() -> None:
                if progress is None:
                    return
                while True:
                    try:
                        rid, t, w, st = progress.get_nowait()
                    except (queue.Empty, OSError, ValueError, EOFError):
                        return
                    if rid in pending.values():  # not a case that already finished
                        show_case(rid, t, w, st)

            show()
            waiting = deque(todo)
            pending: dict[cf.Future, str] = {}
            in_submit = False
            with _Interrupt(say) as stop:
                try:
                    t_workers, capacity = 0.0, 1
                    while waiting or pending:
                        if time.monotonic() - t_workers > 2.0:  # a Dask cluster may grow or shrink
                            capacity, t_workers = executor_workers(ex), time.monotonic()
                        while waiting and len(pending) < capacity and not stop.count:
                            case = waiting.popleft()
                            state["running"] = len(pending) + 1
                            show()
                            in_submit = True  # (a serial executor runs the case right here)
                            try:
                                pending[ex.submit(run_case, case, str(out), queue_)] = run_id(case)
                            except cf.BrokenExecutor as exc:  # a worker died (out of memory?)
                                lost = [case, *waiting]
                                waiting.clear()
                                result.failures.extend(f"{run_id(c)}: not run: {type(exc).__name__}: {exc}" for c in lost)
                                state["failed"] += len(lost)
                                bar.advance(task, len(lost))
                            in_submit = False
                        if stop.count:
                            waiting.clear()
                            result.interrupted = True
                        state["running"] = sum(not f.done() for f in pending)
                        show()
                        if not pending:
                            break
                        done, _ = cf.wait(list(pending), timeout=0.5, return_when=cf.FIRST_COMPLETED)
                        drain()
                        for f in done:
                            rid = pending.pop(f)
                            exc = f.exception()
                            # a case that raised but whose folder is complete anyway was
                            # written first by another writer (e.g. a killed sweep's worker)
                            if exc is not None and (force or not is_complete(out / rid)):
                                result.failures.append(f"{rid}: {type(exc).__name__}: {exc}")
                                state["failed"] += 1
                            if rid in case_tasks:
                                bar.remove_task(case_tasks.pop(rid))
                            bar.advance(task)
                        state["running"] = sum(not f.done() for f in pending)
                except KeyboardInterrupt as exc:
                    result.interrupted = abandoned = True
                    result.terminated = isinstance(exc, Terminated)
                    say(f"abandoning {sum(not f.done() for f in pending) + in_submit} running case(s)")
                    abandon(ex)
            show()
    finally:
        if not abandoned:
            ex.shutdown(wait=True)
    return result


def outcome_code(out: Path, cases: list[dict], run: Execution, strict: bool = False) -> int:
    """The exit code of a run or sweep (SPEC §9, revision 2), naming on stderr every case that
    crashed, is missing, or (``strict``) missed its goal: 0 every case ran; 1 a case crashed
    or is missing, or with ``strict`` missed its goal; 130 interrupted; 143 terminated (SIGTERM)."""
    for f in run.failures:
        print(f"neuroplan: case crashed: {f} (traceback in {out / f.split(':', 1)[0] / TRACEBACK_FILE})",
              file=sys.stderr)
    if run.terminated:
        print(f"neuroplan: terminated (SIGTERM); run it again to finish it ({out})", file=sys.stderr)
        return EXIT_TERMINATED
    if run.interrupted:
        print(f"neuroplan: interrupted; run it again to finish it ({out})", file=sys.stderr)
        return EXIT_INTERRUPTED
    crashed = {f.split(":", 1)[0] for f in run.failures}
    missing = [run_id(c) for c in cases if run_id(c) not in crashed and not is_complete(out / run_id(c))]
    for rid in missing:
        print(f"neuroplan: case missing: {rid} (no complete run folder in {out})", file=sys.stderr)
    done = [run_id(c) for c in cases if is_complete(out / run_id(c))]
    blocked = [rid for rid in done if _status(out / rid) == UNREACHABLE]
    missed = [rid for rid in done if rid not in blocked and not _succeeded(out / rid)]
    strict_note = "; --strict: failing" if strict else ""
    if blocked:
        print(f"neuroplan: {len(blocked)} case(s) unreachable: no route from the start to the goal "
              f"(a result, counted as a failure{strict_note}): " + ", ".join(blocked), file=sys.stderr)
    if missed:
        print(f"neuroplan: {len(missed)} case(s) missed the goal (a result{strict_note}): "
              + ", ".join(missed), file=sys.stderr)
    return 1 if (crashed or missing or (strict and (missed or blocked))) else 0


def run_experiment(path, jobs: int | None = None, force: bool = False, quiet: bool = False,
                   prune: bool = False, executor: str = "process", strict: bool = False) -> int:
    from .executors import check_executor

    exp = load_experiment(path)
    check_executor(executor, jobs, None, None)
    # several terrains: a start without a route is a case of status unreachable; one: bad input
    unreachable = {} if len(exp.terrains) > 1 else None
    cases = expand_cases(exp, unreachable=unreachable)
    out = check_output(exp)
    from .tempfiles import clean_stale_temp
    clean_stale_temp(out)  # the temp folders of a killed run's workers
    run = execute_cases(cases, out, executor, jobs, force=force, quiet=quiet, label=exp.name, unreachable=unreachable)
    stale = stale_run_dirs(out, cases)
    if stale and prune:
        import shutil
        for d in stale:
            shutil.rmtree(d, ignore_errors=True)
        print(f"neuroplan: removed {len(stale)} run folder(s) of {out} that are not cases of this experiment")
    elif stale:
        print(f"neuroplan: note: {len(stale)} run folder(s) in {out} are not cases of this experiment "
              "(other settings or older defaults); they stay in metrics.csv and the figures (--prune removes them)",
              file=sys.stderr)
    rebuild_metrics_csv(out)
    print_summary(out, cases)
    return outcome_code(out, cases, run, strict)


def _succeeded(run_dir: Path) -> bool:
    import json
    try:
        return bool(json.loads((run_dir / "metrics.json").read_text())["success"])
    except (OSError, ValueError, KeyError):
        return False


def _status(run_dir: Path) -> str | None:
    """``metrics.json``'s ``status`` of a run folder (None: a run that ran, or no folder)."""
    import json
    try:
        status = json.loads((run_dir / "metrics.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return None
    return status if isinstance(status, str) else None


def print_summary(out: Path, cases: list[dict]) -> None:
    import pandas as pd

    csv = out / "metrics.csv"
    if not csv.exists():
        return
    df = pd.read_csv(csv)
    ids = {run_id(c) for c in cases}
    if "run_id" in df.columns:
        df = df[df["run_id"].isin(ids)]
    if "status" in df.columns:
        df = df.assign(status=df["status"].fillna(""))
    cols = [c for c in ("terrain", "vehicle", "planner", "start", "seed", "status", "success", "arrival_time_s",
                        "max_input_ratio", "max_velocity_ratio", "fallbacks", "fallback_rate", "input_tv_per_s",
                        "solve_time_median_s") if c in df.columns]
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{out}")
    for c in cols:
        table.add_column(c)
    for _, row in df[cols].iterrows():
        table.add_row(*[f"{v:.3g}" if isinstance(v, float) else str(v) for v in row.values])
    import sys
    Console(width=None if sys.stdout.isatty() else 160).print(table)
