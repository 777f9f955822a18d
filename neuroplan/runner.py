"""Experiment grid -> cases -> executor -> run folders (SPEC §6, §9).

Every case is validated (terrain placement, reachability, corridors) before anything is
written, so bad input exits with code 2 and leaves nothing behind. Workers receive the
resolved case (plain data) and build their own solver objects. Each case's generator comes
from ``SeedSequence([seed, case key])``, so results do not depend on worker count or order.
Run folders are written atomically (results.write_run_folder); a complete folder is skipped
unless ``force``.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

from .config import ConfigError, Experiment, load_defaults, load_experiment, resolve_case, run_id
from .executors import abandon, make_executor
from .results import compute_metrics, is_complete, rebuild_metrics_csv, write_run_folder


def expand_cases(exp: Experiment, extra_overrides: dict | None = None) -> list[dict]:
    """Every case of the grid as a resolved run config, validated."""
    from .config import vehicle_from_resolved
    from .gridpath import plan_routes
    from .vehicles import make_vehicle

    defaults = load_defaults()
    cases = []
    for terrain in exp.terrains:
        starts = exp.starts if exp.starts is not None else tuple(range(len(terrain.starts)))
        for vspec in exp.vehicles:
            probe = resolve_case(exp, terrain, vspec, exp.planners[0], starts[0], exp.seeds[0], extra_overrides, defaults)
            # placement, reachability and corridors of every start (raises ConfigError)
            plan_routes(terrain, make_vehicle(vehicle_from_resolved(probe)), probe["geometry"])
            for planner in exp.planners:
                for s in starts:
                    for seed in exp.seeds:
                        cases.append(resolve_case(exp, terrain, vspec, planner, s, seed, extra_overrides, defaults))
    return cases


def case_seed(resolved: dict) -> np.random.SeedSequence:
    key = int(run_id(resolved).rsplit("-", 1)[1], 16)
    return np.random.SeedSequence([int(resolved["run"]["seed"]), key])


def run_case(resolved: dict, out_dir: str, progress_queue=None) -> dict:
    """Run one case and write its run folder; returns its metrics (worker entry point)."""
    from .procedure import run_procedure
    from .solvers import make_solver_factory

    rng = np.random.default_rng(case_seed(resolved))
    rid = run_id(resolved)
    t0 = time.perf_counter()

    def progress(t, waypoint, solve_time_s):
        if progress_queue is not None:
            progress_queue.put((rid, t, waypoint, solve_time_s))

    planner = resolved["run"]["planner"]
    if planner == "dsp":
        from .solvers.sampling import run_dsp
        out = run_dsp(resolved, rng, progress)
    else:
        out = run_procedure(resolved, make_solver_factory(resolved), rng, progress)
    wall = time.perf_counter() - t0
    metrics = compute_metrics(resolved, out.trajectory, out.steps, wall)
    metrics["run_id"] = rid
    write_run_folder(Path(out_dir) / rid, resolved, out.trajectory, out.steps, out.neurons, metrics)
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
    from .results import complete_run_dirs
    ids = {run_id(c) for c in cases}
    return [d for d in complete_run_dirs(out) if d.name not in ids]


def run_experiment(path, jobs: int | None = None, force: bool = False, quiet: bool = False,
                   prune: bool = False) -> int:
    exp = load_experiment(path)
    cases = expand_cases(exp)
    out = check_output(exp)
    todo = [c for c in cases if force or not is_complete(out / run_id(c))]
    skipped = len(cases) - len(todo)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo) or 1))
    results: dict[str, dict] = {}
    failures: list[str] = []
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.fields[info]}"), disable=quiet, transient=False) as bar:
        overall = bar.add_task(f"{exp.name}", total=len(todo), info=f"{skipped} complete, skipped" if skipped else "")
        if jobs == 1:
            for c in todo:
                rid = run_id(c)
                task = bar.add_task(f"  {rid}", total=None, info="")

                class _Q:  # progress straight into the bar
                    def put(self, item, _task=task):
                        _, t, w, st = item
                        bar.update(_task, info=f"t={t:6.1f}s wp={w} solve={st * 1e3:5.0f}ms")

                try:
                    results[rid] = run_case(c, str(out), _Q())
                except Exception as exc:  # a crashed case must not cost the others
                    failures.append(f"{rid}: {type(exc).__name__}: {exc}")
                bar.remove_task(task)
                bar.advance(overall)
        else:
            ctx = mp.get_context("spawn")
            manager = ctx.Manager()
            q = manager.Queue()
            tasks = {}
            with make_executor("process", jobs) as ex:
                futs = {ex.submit(run_case, c, str(out), q): run_id(c) for c in todo}
                pending = set(futs)
                try:
                    _drain(bar, overall, tasks, futs, pending, q, results, failures)
                except KeyboardInterrupt:
                    abandon(ex)  # workers ignore SIGINT; run folders are atomic, nothing half-written
                    raise
            manager.shutdown()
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
    for f in failures:
        print(f"neuroplan: case failed: {f}")
    missed = [run_id(c) for c in cases if not _succeeded(out / run_id(c))]
    return 1 if (missed or failures) else 0


def _drain(bar, overall, tasks, futs, pending, q, results, failures) -> None:
    """Collect finished cases and progress messages until every case is done."""
    while pending:
        done, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
        while not q.empty():
            rid, t, w, st = q.get()
            if rid not in tasks:
                tasks[rid] = bar.add_task(f"  {rid}", total=None, info="")
            bar.update(tasks[rid], info=f"t={t:6.1f}s wp={w} solve={st * 1e3:5.0f}ms")
        for f in done:
            rid = futs[f]
            try:
                results[rid] = f.result()
            except Exception as exc:
                failures.append(f"{rid}: {type(exc).__name__}: {exc}")
            if rid in tasks:
                bar.remove_task(tasks.pop(rid))
            bar.advance(overall)


def _succeeded(run_dir: Path) -> bool:
    import json
    try:
        return bool(json.loads((run_dir / "metrics.json").read_text())["success"])
    except (OSError, ValueError, KeyError):
        return False


def print_summary(out: Path, cases: list[dict]) -> None:
    import pandas as pd

    csv = out / "metrics.csv"
    if not csv.exists():
        return
    df = pd.read_csv(csv)
    ids = {run_id(c) for c in cases}
    if "run_id" in df.columns:
        df = df[df["run_id"].isin(ids)]
    cols = [c for c in ("terrain", "vehicle", "planner", "start", "seed", "success", "arrival_time_s",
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
