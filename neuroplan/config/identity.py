"""Case identity (SPEC §9, revision 2): what names a run folder and seeds its random stream.

A case's identity is what decides its result, and nothing else: the terrain's content
(its geometry, starts and goal, not its name or file), the vehicle's parameters and
horizon, the planner, the start, the seed, the settings sections that planner reads
(:func:`planner_reads`, declared in the plugin registry), the distribution name and version
of a plugin from outside neuroplan, and the ``plant`` section when it is given (SPEC §11).
The experiment's name, its output folder, the settings of its other planners and the
executor do not enter, so the same case run inside any experiment
or sweep, serially, in a process pool or on Dask, lands in a folder of the same name and
draws the same random numbers: its trajectory.csv is the same bytes.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from .registry import get, names
from .registry import planner as planner_entry


def planner_reads(planner: str) -> tuple[str, ...]:
    """The settings a planner reads (besides terrain, vehicle, horizon, start, seed): whole
    sections, or single ``section.key`` entries, as the plugin registry declares them
    (:meth:`neuroplan.config.registry.PlannerEntry.reads`: its own, its solver's and
    Procedure 1's; ndp: geometry, problem, procedure, neuro, cno; dsp: geometry, problem,
    procedure, dsp)."""
    return planner_entry(planner).reads()


def case_identity(resolved: dict) -> dict:
    """The part of a resolved run config that decides the case's result (see module doc)."""
    run = resolved["run"]
    planner = run["planner"]
    entry = planner_entry(planner)
    ident = {
        "terrain": {k: v for k, v in resolved["terrain"].items() if k != "name"},
        "vehicle": resolved["vehicle"],
        "horizon": resolved["horizon"],
        "planner": planner,
        "start": int(run["start"]),
        "seed": int(run["seed"]),
    }
    for entry_key in entry.reads():
        section, _, key = entry_key.partition(".")
        if key:
            ident[entry_key] = resolved[section][key]
        else:
            ident[section] = resolved[section]
    plugins = entry.origins()
    model = resolved["vehicle"].get("model")
    vehicle = _vehicle_plugin(model)
    if vehicle is not None and not vehicle.builtin:
        plugins["vehicles"] = [vehicle.dist, vehicle.version]
    if plugins:  # a plugin from outside neuroplan: its distribution and version (SPEC §10)
        ident["plugins"] = plugins
    if resolved.get("plant"):  # the plant section (SPEC §11), absent or empty by default
        ident["plant"] = resolved["plant"]
    return ident


def _vehicle_plugin(model):
    if not isinstance(model, str) or model not in names("vehicles"):
        return None
    return get("vehicles", model, load=False)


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
