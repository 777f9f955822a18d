"""Configuration: YAML files -> validated, frozen objects and resolved run configs.

Every bad input raises :class:`ConfigError`, whose text is one line ``FILE: KEY: problem``;
the CLI prints it on stderr and exits with code 2 before anything is written.

Modules, in the order they build on each other: ``errors`` (ConfigError), ``yamlio``
(hardened YAML), ``checks`` (value validators), ``resources`` (name lookup, shipped data),
``terrain``, ``vehicle``, ``settings`` (typed defaults, overrides), ``experiment`` (grids,
resolved run configs), ``identity`` (run ids, random streams).
"""

from .checks import (
    MAX_COORD,
    MAX_COUNT,
    MAX_NAME_BYTES,
    MAX_SEED,
    PHYS_MAX,
    PHYS_MIN,
    as_float,
    as_int,
    as_mapping,
    as_vector,
    check_keys,
    check_plain_name,
)
from .errors import ConfigError, show
from .experiment import (
    EXPERIMENT_KEYS,
    Experiment,
    check_output_path,
    experiment_from_dict,
    load_experiment,
    resolve_case,
)
from .identity import case_seed, config_hash, run_id
from .resources import data_root, resolve_ref, source_checkout
from .settings import (
    Settings,
    apply_overrides,
    check_against_default,
    load_defaults,
    settings_from_resolved,
)
from .terrain import (
    TERRAIN_KEYS,
    Terrain,
    load_terrain,
    polygon_from_entry,
    terrain_from_dict,
    terrain_from_resolved,
)
from .vehicle import (
    N_INPUT,
    N_VEL,
    VEHICLE_KEYS,
    VehicleSpec,
    check_horizon,
    load_vehicle,
    vehicle_from_dict,
    vehicle_from_resolved,
)
from .yamlio import MAX_YAML_ALIASES, MAX_YAML_BYTES, parse_yaml_text, read_yaml

__all__ = [name for name in dir() if not name.startswith("_")]
