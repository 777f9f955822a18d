"""Experiment YAML (SPEC §9) -> :class:`Experiment`, and the resolved run config of a case.

:func:`resolve_case` merges the defaults (``configs/defaults.yaml``), the vehicle, the
terrain and the overrides into one plain nested dict, the *resolved run config*, which is
all a worker needs (plain data, never solver objects) and whose hash names the run folder
(:mod:`neuroplan.config.identity`).
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .checks import (
    MAX_COUNT,
    MAX_SEED,
    _is_number,
    as_int,
    as_mapping,
    check_keys,
    check_plain_name,
)
from .errors import ConfigError
from .errors import show as _show
from .plant import check_plant, is_nominal, set_dotted
from .registry import planner as registered_planner
from .registry import plugin_settings
from .settings import apply_overrides, load_defaults, settings_from_resolved
from .terrain import Terrain, load_terrain
from .vehicle import VehicleSpec, check_horizon, load_vehicle, vehicle_from_resolved
from .yamlio import read_yaml

EXPERIMENT_KEYS = {"experiment", "terrains", "vehicles", "planners", "starts", "seeds", "output", "overrides", "description", "plant"}


@dataclass(frozen=True, eq=False)
class Experiment:
    """An experiment grid (SPEC §9): terrains x vehicles x planners x starts x seeds."""

    name: str
    terrains: tuple[Terrain, ...]
    terrain_refs: tuple[str, ...]
    vehicles: tuple[VehicleSpec, ...]
    planners: tuple[str, ...]
    starts: tuple[int, ...] | None
    seeds: tuple[int, ...]
    output: Path
    overrides: dict = field(default_factory=dict)
    source: str = "<experiment>"
    plant: dict = field(default_factory=dict)  # the raw plant: section (SPEC §11), checked per case


def _as_list(v: Any, file, key: str) -> list:
    if isinstance(v, (str, int)) and not isinstance(v, bool):
        return [v]
    if not isinstance(v, list) or not v:
        raise ConfigError(file, key, f"expected a non-empty list, got {_show(v)}")
    return v


def _number_ref(t: Any) -> Any:
    """A number may name a terrain (terrains/1.yaml); anything else that is not a string is
    left for resolve_ref to refuse (never str() it: aliased YAML data can expand to gigabytes)."""
    if _is_number(t):
        try:
            return str(t)
        except ValueError:  # an int of more than sys.get_int_max_str_digits() digits
            return t
    return t


def experiment_from_dict(d: Any, file) -> Experiment:
    d = as_mapping(d, file, "(top level)")
    check_keys(d, EXPERIMENT_KEYS, file, required=("terrains", "vehicles"))
    base = Path(str(file)).parent
    name = check_plain_name(d.get("experiment", Path(str(file)).stem), file, "experiment", "experiment")
    trefs = [_number_ref(t) for t in _as_list(d["terrains"], file, "terrains")]
    terrains = tuple(load_terrain(t, base, file, f"terrains[{i}]") for i, t in enumerate(trefs))
    vehicles = tuple(load_vehicle(v, base, file, f"vehicles[{i}]") for i, v in enumerate(_as_list(d["vehicles"], file, "vehicles")))
    planners = _as_list(d.get("planners", ["ndp"]), file, "planners")
    for i, p in enumerate(planners):
        registered_planner(p, file, f"planners[{i}]")  # a registered planner or solver (SPEC §10), loaded and checked
    starts = d.get("starts")
    if starts is not None:
        starts = tuple(as_int(s, file, f"starts[{i}]", minimum=0, maximum=MAX_COUNT)
                       for i, s in enumerate(_as_list(starts, file, "starts")))
        for t in terrains:
            for s in starts:
                if s >= len(t.starts):
                    raise ConfigError(file, "starts", f"start index {s} out of range for terrain {t.name} ({len(t.starts)} starts)")
    seeds = tuple(as_int(s, file, f"seeds[{i}]", minimum=0, maximum=MAX_SEED)
                  for i, s in enumerate(_as_list(d.get("seeds", [0]), file, "seeds")))
    out = d.get("output", "results")
    if not isinstance(out, str) or not out:
        raise ConfigError(file, "output", f"expected a folder path, got {_show(out)}")
    if "\0" in out:
        raise ConfigError(file, "output", "a folder path may not contain a NUL character")
    output = Path(out) if Path(out).is_absolute() else base / out
    check_output_path(output, file)
    overrides = as_mapping(d.get("overrides") or {}, file, "overrides")
    plant = as_mapping(d.get("plant") or {}, file, "plant")
    exp = Experiment(name, terrains, tuple(trefs), vehicles, tuple(planners), starts, seeds, output, dict(overrides), str(file),
                     plant=dict(plant))
    # validate overrides once against a resolved case
    for v in vehicles:
        resolve_case(exp, terrains[0], v, planners[0], 0, seeds[0])
    return exp


def check_output_path(output: Path, file) -> None:
    """Refuse an output root that is, or lies below, something other than a folder.

    Only looks; creating the folders (and the write test) is the runner's job.
    """
    try:
        if output.exists() and not output.is_dir():
            raise ConfigError(file, "output", f"{output} exists and is not a folder")
        for parent in output.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise ConfigError(file, "output", f"cannot create {output}: {parent} is not a folder")
                break
    except OSError as exc:  # e.g. a name too long for the file system
        raise ConfigError(file, "output", f"cannot use {_show(str(output))}: {exc.strerror or exc}") from None


def load_experiment(path: str | os.PathLike) -> Experiment:
    return experiment_from_dict(read_yaml(path), Path(path))


def resolve_case(exp: Experiment, terrain: Terrain, vehicle: VehicleSpec, planner: str, start: int, seed: int,
                 extra_overrides: dict | None = None, defaults: dict | None = None) -> dict:
    """The resolved run config: plain nested data, everything a run needs."""
    defaults = copy.deepcopy(defaults if defaults is not None else load_defaults())
    vd = vehicle.to_dict()
    resolved = {
        "experiment": exp.name,
        "run": {"terrain": terrain.name, "vehicle": vehicle.name, "planner": planner, "start": int(start), "seed": int(seed)},
        "terrain": terrain.to_dict(),
        "vehicle": {k: v for k, v in vd.items() if k != "horizon"},
        "horizon": vd["horizon"],
        **defaults,
        **plugin_settings(exp.planners, exp.source),  # the own settings sections of the experiment's plugins
    }
    ov = dict(exp.overrides)
    ov.update(extra_overrides or {})
    # the plant (SPEC §11): the experiment's section, then its dotted keys among the overrides
    # and grid points (plant.current.speed: 0.1), checked for this vehicle; absent = the model
    plant = copy.deepcopy(exp.plant)
    for k in [k for k in ov if isinstance(k, str) and (k == "plant" or k.startswith("plant."))]:
        set_dotted(plant, k, ov.pop(k), exp.source)
    resolved = apply_overrides(resolved, ov, exp.source)
    checked_plant = check_plant(plant, resolved["vehicle"], resolved["horizon"], exp.source)
    if not is_nominal(checked_plant):  # a plant in which nothing acts is the model: the same case
        resolved["plant"] = checked_plant
    check_horizon(resolved["horizon"], exp.source, "horizon", complete=True)
    settings_from_resolved(resolved)  # every section and key of the settings, typed
    prc = resolved["procedure"]
    if not 0.0 < float(prc["align_within"]) <= float(prc["success_pos"]):
        # the terminal phase's two stages need 0 < align_within <= success_pos: above it the
        # stages would alternate every step, at 0 the reach stage would never end
        raise ConfigError(exp.source, "overrides.procedure.align_within",
                          f"must lie in (0, procedure.success_pos = {float(prc['success_pos']):g}], "
                          f"got {float(prc['align_within']):g}")
    pb, ft = float(resolved["problem"]["bound_tolerance"]), float(resolved["cno"]["feas_tol"])
    if pb < ft:
        # the node rows keep SPEC's exact bounds only for points feasible to cno.feas_tol if the
        # tolerance is taken inside them (problems/horizon.py); less and a feasible plan can be rejected
        raise ConfigError(exp.source, "overrides.problem.bound_tolerance",
                          f"must be at least cno.feas_tol = {ft:g}, got {pb:g}")
    if any(k.startswith("vehicle.") for k in ov if isinstance(k, str)):
        try:  # overrides of vehicle.* must leave a valid vehicle
            vehicle_from_resolved(resolved)
        except ConfigError as exc:
            raise ConfigError(exp.source, f"overrides.vehicle.{exc.key}", exc.problem) from None
    from .limits import check_resources

    check_resources(resolved, exp.source)  # issue 15 item 4: absurd counts are bad input
    return resolved

