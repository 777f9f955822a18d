"""``neuroplan compile``: compile ahead everything an experiment's cases need, on all cores.

A case's planner compiles its problem functions and solvers the first time they are needed on a
machine (``problem.jit``; the libraries are cached in ``NEUROPLAN_CACHE``, keyed by their C
source). :func:`compile_experiment` builds, for every distinct case of an experiment or sweep,
what a run builds before its first step (the terrain, the vehicle, the route and
``planner.reset``), in a process pool, so that the libraries are in the cache before a sweep
starts and no case's first step waits for gcc. Nothing is solved and nothing is written but the
cache. Two cases that differ only in their seed or plant build the same functions, so one of
them is built; the rest differ in what the functions are generated from (vehicle, horizon,
problem settings, the route's largest cell) or are cheap to look up in the cache.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from ..config import ConfigError


def _compile_key(resolved: dict) -> str:
    """What a case's compiled functions can depend on: everything but its seed and its plant."""
    keep = {k: v for k, v in resolved.items() if k not in ("plant", "experiment")}
    run = {k: v for k, v in resolved.get("run", {}).items() if k != "seed"}
    return json.dumps({**keep, "run": run}, sort_keys=True, default=str)


def compile_case(resolved: dict) -> float:
    """Build what the case's planner builds before its first step (its problems and solvers,
    compiled into the cache when missing); returns the wall time it took."""
    import numpy as np

    from ..config import terrain_from_resolved, vehicle_from_resolved
    from ..planners import make_planner
    from ..sim.runner import World
    from ..vehicles import make_vehicle
    from ..world.gridpath import plan_route

    t0 = time.perf_counter()
    terrain = terrain_from_resolved(resolved)
    V = make_vehicle(vehicle_from_resolved(resolved))
    route = plan_route(terrain, V, resolved["geometry"], int(resolved["run"]["start"]))
    planner = make_planner(resolved)
    planner.reset(World(resolved, terrain, V, route, np.random.default_rng(0)))
    return time.perf_counter() - t0


def _cases(path: Path) -> tuple[str, list[dict]]:
    """(name, resolved cases) of an experiment or a sweep file (a sweep has ``base`` and ``grid``)."""
    from ..config import load_experiment
    from ..config.identity import run_id
    from ..config.yamlio import read_yaml
    from .driver import expand_cases
    from .sweep import read_sweep, sweep_cases

    doc = read_yaml(path)
    unreachable: dict = {}  # run id -> reason: cases without a route compile nothing
    if isinstance(doc, dict) and "grid" in doc and "base" in doc:
        s = read_sweep(path)
        name, cases = s.name, [case for _, case in sweep_cases(s, unreachable=unreachable)]
    else:
        exp = load_experiment(path)
        name, cases = exp.name, expand_cases(exp, unreachable=unreachable if len(exp.terrains) > 1 else None)
    return name, [c for c in cases if run_id(c) not in unreachable]


def _libraries() -> set[str]:
    from ..problems.codegen import cache_dir
    folder = cache_dir()
    return {p.name for p in folder.glob("*.so")} if folder.is_dir() else set()


def compile_experiment(path: str | os.PathLike, jobs: int | None = None) -> int:
    """Compile ahead what every case of the experiment or sweep at ``path`` needs (see the
    module docstring); one line per distinct case and a summary on stdout. Exit code 0, or 1
    when a case's set-up failed (its error on stderr); bad input raises ConfigError."""
    import concurrent.futures as cf

    from .executors import ProcessExecutor

    name, cases = _cases(Path(path))
    distinct: dict[str, dict] = {}
    for c in cases:
        distinct.setdefault(_compile_key(c), c)
    todo = list(distinct.values())
    before = _libraries()
    t0 = time.perf_counter()
    print(f"neuroplan: compiling ahead for {name}: {len(todo)} distinct case(s) of {len(cases)}", flush=True)
    failed = 0
    workers = max(1, min(int(jobs or os.cpu_count() or 1), len(todo) or 1))
    with ProcessExecutor(workers) as pool:
        futures = {pool.submit(compile_case, c): c for c in todo}
        for fut in cf.as_completed(futures):
            c = futures[fut]
            r = c["run"]
            label = f"{r['terrain']}-{r['vehicle']}-{r['planner']}-s{r['start']}"
            try:
                dt = fut.result()
            except ConfigError:  # bad input: one line, exit 2 (the CLI's)
                raise
            except Exception as exc:  # a planner plugin's set-up failing is reported, the rest go on
                failed += 1
                print(f"neuroplan: compile: {label}: {type(exc).__name__}: {exc}", file=sys.stderr)
                continue
            print(f"  {label}: ready ({dt:.1f} s)", flush=True)
    new = sorted(_libraries() - before)
    from ..problems.codegen import cache_dir
    print(f"neuroplan: {len(new)} new librar{'y' if len(new) == 1 else 'ies'} in {cache_dir()} "
          f"({time.perf_counter() - t0:.0f} s); the cases of {name} start without compiling")
    return 1 if failed else 0


__all__ = ["compile_case", "compile_experiment"]
