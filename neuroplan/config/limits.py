"""Resource sanity (issue 15 item 4): refuse a case that cannot fit in the machine's memory.

Counts that are valid but absurd (``cno.particles: 100000000``, a grid of 10⁹ cells) used
to exhaust a worker's memory mid-run. :func:`check_resources` estimates the peak memory of
one case from its resolved config before anything runs and raises
:class:`~neuroplan.config.ConfigError` (exit 2, nothing written) naming the estimate when it
exceeds ``memory_fraction`` of the physical memory. The constants live in
``configs/resources.yaml``; the estimate, in bytes, is

    overhead_bytes
    + bytes_per_grid_cell · (grid cells of the box at geometry.grid_cell, at most
                             geometry.max_grid_cells: larger grids are refused anyway)
    + bytes_per_map_cell · (cells of the terrain's occupancy map, if any)
    + 8 · population · (n_r + n_g + n_h + n + 2) · n · TEMPORARIES

with n = m·K decision variables (K = T / h sub-steps, m inputs), n_r ≈ (2 + n_v + m)·K
residuals, n_g ≈ (2 n_v (1 + S_b) + 1)·K + 2 inequality (velocity bounds at the nodes and
at S_b = problem.between_samples - 1 samples between them, problem.between_bounds) and n_h ≤ n_v equality constraints (SPEC §3):
every candidate of a batched solve holds its dense Jacobians (n × (n_r + n_g + n_h)), its
metric (n × n) and a few temporaries of the same size (TEMPORARIES = 6 copies). The
population is cno.particles for NDP, dsp.n² command candidates for DSP and one point for
IPOPT (its multi-starts run one after another). It is an order-of-magnitude estimate meant
to catch absurd settings, not to tune the defaults: the paper's settings need < 1 GB.
"""

from __future__ import annotations

import os

from .errors import ConfigError
from .resources import data_root
from .yamlio import read_yaml

#: dense per-candidate arrays of a batched solve held at once (Jacobians, metric, temporaries)
TEMPORARIES = 6


def resource_settings() -> dict:
    return read_yaml(data_root() / "configs" / "resources.yaml")


def physical_memory_bytes() -> int:
    """Installed physical memory (bytes); 0 where the platform does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 0


def estimate_bytes(resolved: dict, settings: dict | None = None) -> tuple[float, dict]:
    """(estimated peak bytes of the case, its parts) from a resolved run config."""
    s = settings if settings is not None else resource_settings()
    hz, geom, veh = resolved["horizon"], resolved["geometry"], resolved["vehicle"]
    K = max(1, round(float(hz["T"]) / float(hz["h"])))
    m = len(veh["bounds"]["tau_max"])
    nv = len(veh["bounds"]["nu_max"])
    n = m * K
    pr = resolved.get("problem", {})
    mid = int(pr.get("between_samples", 1)) if pr.get("between_bounds", "none") != "none" else 1
    n_r, n_g, n_h = (2 + nv + m) * K, (2 * nv * mid + 1) * K + 2 * nv + 2, nv
    planner = resolved["run"]["planner"]
    population = {"ndp": int(resolved["cno"]["particles"]), "dsp": int(resolved["dsp"]["n"]) ** 2}.get(planner, 1)
    t = resolved["terrain"]
    box = t["box"]
    cell = float(geom["grid_cell"])
    grid_cells = ((float(box[1]) - float(box[0])) / cell + 1) * ((float(box[3]) - float(box[2])) / cell + 1)
    # a grid above geometry.max_grid_cells is refused by the grid code with its own message
    grid_cells = min(grid_cells, float(geom["max_grid_cells"]))
    map_cells = 0
    if isinstance(t.get("map"), dict):
        ny, nx = t["map"]["shape"]
        map_cells = int(ny) * int(nx)
    parts = {
        "overhead": float(s["overhead_bytes"]),
        "grid": float(s["bytes_per_grid_cell"]) * grid_cells,
        "map": float(s["bytes_per_map_cell"]) * map_cells,
        "solver": 8.0 * population * (n_r + n_g + n_h + n + 2) * n * TEMPORARIES,
    }
    return sum(parts.values()), {**parts, "population": population, "n": n, "grid_cells": grid_cells}


def _gb(b: float) -> str:
    return f"{b / 1e9:.3g} GB"


def check_resources(resolved: dict, source, settings: dict | None = None, total_bytes: int | None = None) -> float:
    """ConfigError(source, key) when the case's estimate exceeds memory_fraction x physical memory.

    ``key`` names the largest contributor (``overrides.cno.particles``, ``geometry.grid_cell``,
    ``terrain.map``); returns the estimate (bytes).
    """
    s = settings if settings is not None else resource_settings()
    total = physical_memory_bytes() if total_bytes is None else int(total_bytes)
    est, parts = estimate_bytes(resolved, s)
    if total <= 0:
        return est
    limit = float(s["memory_fraction"]) * total
    if est > limit:
        planner = resolved["run"]["planner"]
        worst = max(("solver", "grid", "map"), key=lambda k: parts[k])
        if worst == "solver":
            key = {"ndp": "cno.particles", "dsp": "dsp.n"}.get(planner, "horizon.T")
            what = (f"population {parts['population']} x {parts['n']} decision variables "
                    f"({_gb(parts['solver'])})")
        elif worst == "grid":
            key = "geometry.grid_cell"
            what = f"a grid of {parts['grid_cells']:.3g} cells ({_gb(parts['grid'])})"
        else:
            key = "terrain.map"
            what = f"the occupancy map ({_gb(parts['map'])})"
        raise ConfigError(source, key, f"the {planner} case {resolved['run']['terrain']}/{resolved['run']['vehicle']} "
                                       f"needs an estimated {_gb(est)} of memory, mostly {what}; "
                                       f"more than {float(s['memory_fraction']):g} x the {_gb(total)} this machine has "
                                       "(configs/resources.yaml)")
    return est
