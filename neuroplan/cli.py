"""The ``neuroplan`` command line (typer). Thin: parse, call one function, report, exit.

Exit codes (SPEC §9, revision 2): 0 every case ran (a missed goal, or DSP breaking a bound,
is a result, shown in the summary); 1 a case crashed or is missing (named on stderr, its
traceback kept in its folder), with ``--strict`` a case missed its goal, ``verify`` found
a failure, or ``plot`` lacks runs for a figure; 2 bad input, reported as one line
``FILE: KEY: problem`` on stderr with nothing written; 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from .config import ConfigError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Receding-horizon trajectory planning by collaborative neurodynamic optimisation.")


def _version(value: bool) -> None:
    if value:
        from . import __version__
        print(f"neuroplan {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="print the version and exit")) -> None:
    """Receding-horizon trajectory planning by collaborative neurodynamic optimisation."""


def _fail(exc: ConfigError) -> None:
    print(f"neuroplan: {exc}", file=sys.stderr)
    raise typer.Exit(2)


def _trusted_cache() -> None:
    """Refuse, before anything runs, a compile cache another user can write (it holds shared
    libraries this process loads: problems.codegen.check_cache); nothing is loaded with
    NEUROPLAN_JIT=0."""
    import os
    if os.environ.get("NEUROPLAN_JIT", "1") != "0":
        from .problems.codegen import check_cache
        check_cache()


@app.command()
def terrain(ref: str = typer.Argument(..., help="terrain name (under terrains/) or YAML path"),
            vehicle: str = typer.Option("uwv", "--vehicle", help="vehicle name or YAML path"),
            out: Optional[Path] = typer.Option(None, "--out", help="PNG file to draw")) -> None:
    """Draw a terrain with inflated obstacles, grid path, waypoints and corridors; print Table I rows."""
    from .plots.terrains import terrain_command
    try:
        code = terrain_command(ref, vehicle, out)
    except ConfigError as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command()
def run(experiment: Path = typer.Argument(..., help="experiment YAML (SPEC §9)"),
        jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="parallel cases (default: all cores)"),
        force: bool = typer.Option(False, "--force", help="rerun cases whose run folder is complete"),
        prune: bool = typer.Option(False, "--prune", help="remove run folders of the output folder that are not "
                                   "cases of this experiment (e.g. from older settings)"),
        strict: bool = typer.Option(False, "--strict", help="exit 1 when a case misses its goal"),
        executor: str = typer.Option("process", "--executor", help="process | serial | dask")) -> None:
    """Run every case of an experiment grid and write its run folders and metrics.csv."""
    from .experiments.driver import run_experiment
    try:
        _trusted_cache()
        code = run_experiment(experiment, jobs=jobs, force=force, prune=prune, strict=strict, executor=executor)
    except ConfigError as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command("compile")
def compile_(experiment: Path = typer.Argument(..., help="experiment or sweep YAML"),
             jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="parallel cases (default: all cores)")) -> None:
    """Compile ahead everything an experiment's (or sweep's) cases need, on all cores, into the cache."""
    from .experiments.compile import compile_experiment
    try:
        _trusted_cache()
        code = compile_experiment(experiment, jobs=jobs)
    except ConfigError as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command()
def sweep(sweep_file: Path = typer.Argument(..., help="sweep YAML: a base experiment and a grid of overrides"),
          executor: str = typer.Option("process", "--executor", help="process | serial | dask"),
          jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="process workers (default: all cores)"),
          scheduler: Optional[str] = typer.Option(None, "--scheduler", help="dask scheduler address tcp://HOST:PORT"),
          dask_local: Optional[int] = typer.Option(None, "--dask-local", help="start a local Dask cluster of N workers"),
          force: bool = typer.Option(False, "--force", help="rerun cases whose run folder is complete"),
          strict: bool = typer.Option(False, "--strict", help="exit 1 when a case misses its goal")) -> None:
    """Run a sweep: every combination of the grid, resumable, on a process pool or a Dask cluster."""
    from .experiments.sweep import run_sweep
    try:
        _trusted_cache()
        code = run_sweep(sweep_file, executor=executor, jobs=jobs, scheduler=scheduler, dask_local=dask_local,
                         force=force, strict=strict)
    except ConfigError as exc:
        _fail(exc)
    except KeyboardInterrupt:  # outside the cases (validation, aggregation)
        raise typer.Exit(130) from None
    raise typer.Exit(code)


@app.command()
def plot(exp_dir: Path = typer.Argument(..., help="experiment folder, e.g. results/paper"),
         allow_missing: bool = typer.Option(False, "--allow-missing", help="exit 0 even when a figure lacks "
                                            "runs it should show (e.g. a reduced grid); they are noted in the figure")) -> None:
    """Redraw Figs. 1-10 and Table I from saved run folders alone (no re-planning).

    Exit 1 when a figure lacks runs it should show (named on stderr), unless --allow-missing.
    """
    from .plots.figures import plot_experiment
    missing: list[str] = []
    try:
        paths = plot_experiment(exp_dir, missing)
    except ConfigError as exc:
        _fail(exc)
    for p in paths:
        print(p)
    for m in missing:
        print(f"neuroplan: {'note' if allow_missing else 'error'}: {m}", file=sys.stderr)
    raise typer.Exit(1 if missing and not allow_missing else 0)


@app.command()
def verify(run_dirs: list[Path] = typer.Argument(..., help="run folders (or experiment folders)"),
           model: str = typer.Option("plant", "--model", help="integrate the run's plant (plant.npz, when the run "
                                     "had one) or the planner's 'nominal' model"),
           strict: bool = typer.Option(False, "--strict", help="a collision or velocity bound broken under a "
                                       "disturbing plant fails (default: reported, a result)")) -> None:
    """Independently re-check finished runs (SPEC §5, §11); exit 1 on any failure."""
    from .verify import verify_command
    if model not in ("plant", "nominal"):
        _fail(ConfigError("--model", "-", f"expected plant or nominal, got {model!r}"))
    try:
        code = verify_command(run_dirs, model=model, strict=strict)
    except ConfigError as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command()
def bench(quick: bool = typer.Option(False, "--quick", help="a few problems and a reduced scaling study (smoke test)"),
          out: Optional[Path] = typer.Option(None, "--out", help="output folder (default ./results/bench; "
                                             "results/bench-quick with --quick, results/bench-custom with "
                                             "--solver or --set)"),
          rebuild_bank: bool = typer.Option(False, "--rebuild-bank", help="re-record the bank of horizon problems"),
          no_scaling: bool = typer.Option(False, "--no-scaling", help="skip the K / M scaling study and end-to-end runs"),
          solver: Optional[list[str]] = typer.Option(None, "--solver", help="run only these solvers (repeatable): "
                                                     "cno, ipopt_warm, ipopt_multi10, slsqp_warm, "
                                                     "fatrop_warm, fatrop_multi10"),
          settings: Optional[list[str]] = typer.Option(None, "--set", help="planner setting for every solver, "
                                                       "KEY=VALUE (repeatable), e.g. --set neuro.max_steps=15"),
          profile: bool = typer.Option(False, "--profile", help="only profile CNO on the bank (cProfile); "
                                       "writes profile.txt")) -> None:
    """Benchmark CNO against IPOPT and FATROP (warm, 10 random starts) and SLSQP on recorded horizon problems."""
    from .bench import bench_command
    if out is None:  # ./results/bench holds the full default run; variants go beside it
        out = Path("results") / ("bench-quick" if quick else "bench-custom" if solver or settings else "bench")
    try:
        _trusted_cache()
        code = bench_command(out, quick=quick, rebuild_bank=rebuild_bank, scaling=not no_scaling,
                             solvers=solver, settings=settings, profile=profile)
    except ConfigError as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command()
def worlds(n: str = typer.Option("100", "--n", help="number of worlds (1-10000)"),
           seed: str = typer.Option("0", "--seed", help="seed: world i of a seed is the same whatever --n"),
           out: Path = typer.Option(..., "--out", help="folder for the terrain YAMLs and worlds.csv"),
           family: Optional[str] = typer.Option(None, "--family", help="clutter | rooms | mixed "
                                                "(default: configs/worldgen.yaml)"),
           width: Optional[str] = typer.Option(None, "--width", help="box width in m, X or LOW:HIGH (drawn per world)"),
           height: Optional[str] = typer.Option(None, "--height", help="box height in m, X or LOW:HIGH"),
           fill: Optional[str] = typer.Option(None, "--fill", help="clutter: initial fill ratio of the automaton; "
                                              "rooms: furniture fraction of the floor; X or LOW:HIGH"),
           force: bool = typer.Option(False, "--force", help="replace the worlds of a folder that is not empty")) -> None:
    """Generate N cluttered terrains (cellular-automaton clutter, rooms and doors) that route for both vehicles."""
    from .world.worlds import worlds_command
    try:
        code = worlds_command(n, seed, out, family=family, width=width, height=height, fill=fill, force=force)
    except ConfigError as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command()
def replay(run_dirs: list[Path] = typer.Argument(..., help="ndp or ipopt run folders (or experiment folders)"),
           solver: Optional[str] = typer.Option(None, "--solver", help="the other solver: ndp or ipopt "
                                                "(default: the one the run did not use)"),
           out: Path = typer.Option(Path("results") / "replay", "--out", help="output folder: <run_id>.csv per "
                                    "run and summary.csv")) -> None:
    """Re-run a run's Procedure 1 and solve each of its horizon problems with the other solver too:
    is a planner's slower run a worse solve, or the same solves parting elsewhere?"""
    from .bench.replay import replay_command
    try:
        _trusted_cache()
        code = replay_command(run_dirs, solver, out)
    except ConfigError as exc:
        _fail(exc)
    raise typer.Exit(code)


@app.command("worlds-summary")
def worlds_summary(exp_dir: Path = typer.Argument(..., help="experiment or sweep folder, e.g. results/worlds-sweep")) -> None:
    """Summarise a sweep over many worlds: success against difficulty, arrival ratios, fallbacks,
    solve times, failures and their reasons (EXP_DIR/worlds-summary/)."""
    from .plots.worlds import write_worlds_summary
    try:
        paths = write_worlds_summary(exp_dir)
    except ConfigError as exc:
        _fail(exc)
    for p in paths:
        print(p)
    raise typer.Exit(0)


@app.command()
def animate(run_dir: Path = typer.Argument(..., help="a run folder (with plans.npz)"),
            out: Optional[Path] = typer.Option(None, "--out", help="GIF or MP4 file (default RUN_DIR/animation.gif; "
                                               ".mp4 needs ffmpeg)"),
            fps: Optional[int] = typer.Option(None, "--fps", help="frames (receding-horizon steps) per second "
                                              "(default: configs/plots.yaml)")) -> None:
    """Animate one run step by step: terrain, cells, vehicle, trail, each plan and its backup."""
    from .plots.animate import animate_run
    try:
        res = animate_run(run_dir, out, fps)
    except ConfigError as exc:
        _fail(exc)
    print(f"{res.path} ({res.frames} frames for {res.steps} steps, {res.width}x{res.height} px, "
          f"{res.bytes / 1e6:.2f} MB, {res.seconds:.1f} s)")
    raise typer.Exit(0)


@app.command()
def report(results_dir: Path = typer.Argument(..., help="experiment folder, e.g. results/paper")) -> None:
    """Write RESULTS_DIR/report.html: grid, sortable metrics, verification, figures, animations."""
    from .plots.report import write_report
    try:
        path = write_report(results_dir)
    except ConfigError as exc:
        _fail(exc)
    print(path)
    raise typer.Exit(0)


@app.command()
def plugins() -> None:
    """List every registered planner, solver and vehicle (entry points neuroplan.planners,
    neuroplan.solvers, neuroplan.vehicles): where it comes from and the settings it reads.
    Exit 2 on a name given twice, a plugin that fails to import or settings that do not check."""
    from .config.registry import describe
    try:
        lines = describe()
    except ConfigError as exc:
        _fail(exc)
    print("\n".join(lines))
    raise typer.Exit(0)


def _warn(line: str) -> None:
    print(f"neuroplan: warning: {line}", file=sys.stderr)


@app.command()
def index(results: list[Path] = typer.Argument(..., help="experiment or sweep folders (or run folders)"),
          db: Path = typer.Option(Path("results") / "neuroplan.sqlite", "--db", help="SQLite results store "
                                  "(created if missing; schema in docs/results-store.md)")) -> None:
    """Index finished run folders into the SQLite results store (one row per run, its steps);
    indexing again replaces a run's rows. Unfinished or corrupt folders are named and skipped."""
    from .results.store import index_command
    try:
        n_runs, n_steps, n_skipped = index_command(results, db, _warn)
    except ConfigError as exc:
        _fail(exc)
    print(f"{db}: {n_runs} runs, {n_steps} steps indexed" + (f"; {n_skipped} folders skipped" if n_skipped else ""))
    raise typer.Exit(0)


@app.command()
def compare(results: Optional[list[Path]] = typer.Argument(None, help="experiment folders (with --db: experiment "
                                                           "names to select, default all)"),
            baseline: str = typer.Option(..., "--baseline", help="planner (or planner@label) to compare against"),
            by: str = typer.Option("", "--by", help="group by these, comma-separated: terrain,vehicle,start,seed,plant"),
            out: Optional[Path] = typer.Option(None, "--out", help="folder for compare.csv/.md/.png "
                                               "(default: the first RESULTS folder)"),
            db: Optional[Path] = typer.Option(None, "--db", help="read the runs from this results store"),
            seed: int = typer.Option(0, "--seed", help="seed of the bootstrap's generator"),
            resamples: int = typer.Option(9999, "--resamples", help="bootstrap resamples")) -> None:
    """Paired comparison of planners against a baseline (SPEC §12): success with Wilson intervals,
    McNemar, arrival ratio with bootstrap interval (failure = Tp), Wilcoxon, Holm, BARN, deadline misses."""
    from .plots.compare import compare_command, markdown_rows
    groups = [b.strip() for b in by.split(",") if b.strip()]
    try:
        table, paths = compare_command(list(results or []), baseline, groups, out, db, seed, resamples, _warn)
    except ConfigError as exc:
        _fail(exc)
    print("\n".join(markdown_rows(table)))
    for p in paths:
        print(p)
    raise typer.Exit(0)


@app.command()
def robustness(results: list[Path] = typer.Argument(..., help="experiment or sweep folders, each varying one "
                                                     "disturbance of the plant (current, mismatch, noise, slip)"),
               seed: int = typer.Option(0, "--seed", help="seed of the bootstrap intervals")) -> None:
    """Success, collisions, clearance (mean, CVaR 10 %) and arrival against a disturbance's
    magnitude, per planner, with intervals: RESULTS/robustness.csv and figures/robustness.png."""
    from .plots.robustness import robustness_command
    try:
        tables = robustness_command(results, seed=seed)
    except ConfigError as exc:
        _fail(exc)
    for d, t in zip(results, tables, strict=True):
        print(f"{d}:")
        print(t[["disturbance", "magnitude", "vehicle", "planner", "runs", "success_rate", "collisions",
                 "clearance_mean_m", "clearance_cvar10_m", "arrival_median_s"]].to_string(index=False))


def main() -> None:
    try:
        app()
    except ConfigError as exc:  # pragma: no cover - commands catch their own
        print(f"neuroplan: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
