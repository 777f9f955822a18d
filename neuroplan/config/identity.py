"""Case identity (SPEC §9, revision 2): what names a run folder and seeds its random stream.

A case's identity is what decides its result, and nothing else: the terrain's content
(its geometry, starts and goal, not its name or file), the vehicle's parameters and
horizon, the planner, the start, the seed, and the settings sections that planner reads
(:data:`PLANNER_SECTIONS`). The experiment's name, its output folder, the settings of its
other planners and the executor do not enter, so the same case run inside any experiment
or sweep, serially, in a process pool or on Dask, lands in a folder of the same name and
draws the same random numbers: its trajectory.csv is the same bytes.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

#: settings each planner reads (besides terrain, vehicle, horizon, start, seed): whole
#: sections, or single ``section.key`` entries (the IPOPT planner and Procedure 1 judge
#: feasibility by CNO's tolerance, ``cno.feas_tol``, the one tolerance every solver shares)
PLANNER_SECTIONS: dict[str, tuple[str, ...]] = {
    "ndp": ("geometry", "problem", "procedure", "neuro", "cno"),
    "ipopt": ("geometry", "problem", "procedure", "ipopt", "cno.feas_tol"),
    "dsp": ("geometry", "problem", "procedure", "dsp"),
}


def case_identity(resolved: dict) -> dict:
    """The part of a resolved run config that decides the case's result (see module doc)."""
    run = resolved["run"]
    planner = run["planner"]
    ident = {
        "terrain": {k: v for k, v in resolved["terrain"].items() if k != "name"},
        "vehicle": resolved["vehicle"],
        "horizon": resolved["horizon"],
        "planner": planner,
        "start": int(run["start"]),
        "seed": int(run["seed"]),
    }
    for entry in PLANNER_SECTIONS[planner]:
        section, _, key = entry.partition(".")
        if key:
            ident[entry] = resolved[section][key]
        else:
            ident[section] = resolved[section]
    return ident


def config_hash(resolved: dict) -> str:
    """Stable hash of a case's identity (what names its run folder)."""
    blob = json.dumps(case_identity(resolved), sort_keys=True, separators=(",", ":"), default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


def run_id(resolved: dict) -> str:
    r = resolved["run"]
    return f"{r['terrain']}-{r['vehicle']}-{r['planner']}-s{r['start']}-seed{r['seed']}-{config_hash(resolved)}"


def case_seed(resolved: dict) -> np.random.SeedSequence:
    """The seed sequence of a case's random stream: its seed and the hash of its identity."""
    key = int(config_hash(resolved), 16)
    return np.random.SeedSequence([int(resolved["run"]["seed"]), key])
