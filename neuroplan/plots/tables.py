"""Table I of the paper (waypoints and parameters per terrain) redrawn from saved run folders.

:func:`table1_frame` builds the table from the configs of run folders: one row per terrain,
vehicle, start and waypoint, with the waypoint's position and disc radius (recomputed by
:func:`neuroplan.gridpath.plan_routes` from the run's resolved config, which is deterministic
and cheap; nothing is re-planned) and the vehicle's horizon parameters h, T, Tc (and Tp) and
the obstacle inflation e used by the grid path. :func:`write_table1` writes it atomically as
``table1.csv``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path

import pandas as pd

from ..results import Run, atomic_write_text, format_float

TABLE1_FILE = "table1.csv"
TABLE1_COLUMNS = ("terrain", "vehicle", "start", "waypoint", "x_m", "y_m", "radius_m",
                  "h_s", "T_s", "Tc_s", "Tp_s", "inflation_m")
#: which planner's config describes a (terrain, vehicle, start) when several ran it
PLANNER_PREFERENCE = ("ndp", "dsp", "ipopt")


@lru_cache(maxsize=64)
def _routes_cached(key: str):
    from ..config import terrain_from_resolved, vehicle_from_resolved
    from ..vehicles import make_vehicle
    from ..world.gridpath import try_routes

    cfg = json.loads(key)
    terrain = terrain_from_resolved(cfg)
    vehicle = make_vehicle(vehicle_from_resolved(cfg))
    # a start without a route (its cases unreachable, experiments.driver) keeps its NoRouteError
    return tuple(try_routes(terrain, vehicle, cfg["geometry"]))


def routes_for_config(config: dict) -> tuple:
    """The routes (:class:`~neuroplan.gridpath.Route`, one per start of the terrain) that the
    run with resolved config ``config`` followed; cached on the parts of the config they
    depend on (terrain, vehicle, horizon, geometry)."""
    key = json.dumps({k: config[k] for k in ("terrain", "vehicle", "horizon", "geometry")}, sort_keys=True,
                     default=float)
    return _routes_cached(key)


def _planner_rank(run: Run) -> int:
    p = run.config["run"]["planner"]
    return PLANNER_PREFERENCE.index(p) if p in PLANNER_PREFERENCE else len(PLANNER_PREFERENCE)


def table1_frame(runs: Iterable[Run]) -> pd.DataFrame:
    """Table I: per terrain, vehicle and start of the given runs, every waypoint j = 1..N
    (N is the goal) with x, y (m) and radius r_j (m), rounded to 1 µm, plus h, T, Tc, Tp (s) of the vehicle
    and the obstacle inflation e (m). Sorted by terrain, vehicle, start, waypoint."""
    chosen: dict[tuple[str, str, int], Run] = {}
    for run in sorted(runs, key=lambda r: (_planner_rank(r), int(r.config["run"]["seed"]), r.path.name)):
        rk = run.config["run"]
        key = (str(rk["terrain"]), str(rk["vehicle"]), int(rk["start"]))
        chosen.setdefault(key, run)
    rows = []
    for (terrain, vehicle, start), run in sorted(chosen.items()):
        cfg = run.config
        hz = cfg["horizon"]
        route = routes_for_config(cfg)[start]
        for j, (w, r) in enumerate(zip(route.waypoints, route.radii, strict=True)):
            rows.append({
                "terrain": terrain, "vehicle": vehicle, "start": start, "waypoint": j + 1,
                "x_m": round(float(w[0]), 6), "y_m": round(float(w[1]), 6), "radius_m": round(float(r), 6),
                "h_s": float(hz["h"]), "T_s": float(hz["T"]), "Tc_s": float(hz["Tc"]), "Tp_s": float(hz["Tp"]),
                "inflation_m": round(float(route.e), 6),
            })
    return pd.DataFrame(rows, columns=list(TABLE1_COLUMNS))


def write_table1(out_dir: str | Path, runs: Iterable[Run]) -> Path:
    """Write :func:`table1_frame` of ``runs`` to ``out_dir/table1.csv`` atomically; returns the path."""
    out = Path(out_dir) / TABLE1_FILE
    df = table1_frame(runs)
    atomic_write_text(out, df.to_csv(index=False, float_format=format_float))
    return out
