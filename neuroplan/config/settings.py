"""Planner settings: the defaults (``configs/defaults.yaml``), typed, and overrides of them.

Every default lives once, in ``configs/defaults.yaml``; the frozen dataclasses below declare
the sections and keys it must have and their types, and hold no default values of their
own. :func:`load_defaults` refuses a defaults file with a missing, unknown or mistyped key,
and :func:`settings_from_resolved` gives the typed view of a resolved run config, so code
reads ``settings.cno.particles`` rather than a dictionary lookup with a fallback. Overrides
(dotted keys in an experiment or sweep) are type-checked against the default they replace
(:func:`check_against_default`), with the value rules of _POSITIVE, _CHOICES and _RANGES.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, get_type_hints

from .checks import MAX_COORD, MAX_COUNT, as_float, as_int
from .errors import ConfigError
from .errors import show as _show
from .resources import DEFAULTS_FILE, data_root
from .yamlio import read_yaml


# ----------------------------------------------------------------------------- typed sections
@dataclass(frozen=True)
class GeometrySettings:
    """SPEC §2: grid, smoothing of G, inflation, corridors, waypoint radii."""

    grid_cell: float
    beta: float
    inflation_extra: float
    corridor_margin_extra: float
    waypoint_radius_max: float
    waypoint_radius_factor: float
    prune_waypoints: bool
    max_grid_cells: int


@dataclass(frozen=True)
class ProblemSettings:
    """SPEC §3: weights of J, scaling of the constraints, code generation."""

    Q: float
    R: float
    P: float
    xi: float
    xi_h: float
    eps_h: float
    q_psi: float
    obstacle_scale: float
    jit: bool
    bound_tolerance: float
    bound_margin: float
    S: float
    S_terminal: float
    between_bounds: str
    between_samples: int
    between_sharpness: float
    rest_band: float
    derivatives: str


@dataclass(frozen=True)
class NeuroSettings:
    """SPEC §4.1: the neurodynamic model (3) and its integration."""

    rho: float
    rho_max: float
    rho_growth: float
    rho_decrease: float
    eps: float
    metric: str
    curvature_floor: float
    alpha: float
    regularisation: float
    dual_rate: float
    max_steps: int
    qp_iters: int
    projection: str
    stages_from_K: int
    max_halvings: int
    nu_up: float
    lm_initial: float
    tol: float
    margin: float


@dataclass(frozen=True)
class CnoSettings:
    """SPEC §4.2: the population, PSO and wavelet mutation."""

    particles: int
    max_iterations: int
    stall_iterations: int
    improve_tol: float
    w: float
    c1: float
    c2: float
    feas_tol: float
    polish_steps: int
    polish_metric: str
    polish_rho_max: float
    polish_candidates: int
    polish_viol: float
    diversity_threshold: float
    mutation_prob: float
    wavelet_g: float
    wavelet_zeta: float
    budget_s: float


@dataclass(frozen=True)
class ProcedureSettings:
    """SPEC §4.3: Procedure 1's progress measures, success test and dense check."""

    kappa: float
    kappa_terminal: float
    terminal_reach: float
    align_within: float
    hold_at_goal: bool
    success_pos: float
    success_psi: float
    rest_frac: float
    dense_samples: int
    record_solves: int


@dataclass(frozen=True)
class DspSettings:
    """SPEC §4.4: the sampling baseline."""

    n: int
    accel_factor: float
    rotate_within: float
    safe_stop: bool


@dataclass(frozen=True)
class IpoptSettings:
    """SPEC §4.5: the IPOPT reference solver."""

    form: str
    multistart: int
    max_iter: int
    tol: float
    budget_s: float


@dataclass(frozen=True)
class FatropSettings:
    """SPEC §4.5 revision 3: planner fatrop's solver (CasADi's FATROP on the stage-wise form)."""

    multistart: int
    max_iter: int
    tol: float
    budget_s: float


@dataclass(frozen=True)
class Settings:
    """All planner settings of one run, typed (sections of ``configs/defaults.yaml``)."""

    geometry: GeometrySettings
    problem: ProblemSettings
    neuro: NeuroSettings
    cno: CnoSettings
    procedure: ProcedureSettings
    dsp: DspSettings
    ipopt: IpoptSettings
    fatrop: FatropSettings


#: section name -> its dataclass
SECTIONS: dict[str, type] = get_type_hints(Settings)

_KINDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _section_types(cls: type) -> dict[str, type]:
    return get_type_hints(cls)


def check_settings(d: Any, file) -> None:
    """Refuse settings data with a missing, unknown or mistyped section or key."""
    if not isinstance(d, dict):
        raise ConfigError(file, "(top level)", f"expected a mapping of sections, got {_show(d)}")
    for name in d:
        if name not in SECTIONS:
            raise ConfigError(file, str(name), f"unknown section (allowed: {', '.join(SECTIONS)})")
    for name, cls in SECTIONS.items():
        sec = d.get(name)
        if not isinstance(sec, dict):
            raise ConfigError(file, name, "missing section" if sec is None else f"expected a mapping, got {_show(sec)}")
        types = _section_types(cls)
        for k in sec:
            if k not in types:
                raise ConfigError(file, f"{name}.{k}", f"unknown key (allowed: {', '.join(types)})")
        for k, t in types.items():
            if k not in sec:
                raise ConfigError(file, f"{name}.{k}", "missing required key")
            v = sec[k]
            ok = (isinstance(v, bool) if t is bool else
                  isinstance(v, int) and not isinstance(v, bool) if t is int else
                  isinstance(v, (int, float)) and not isinstance(v, bool) if t is float else isinstance(v, t))
            if not ok:
                raise ConfigError(file, f"{name}.{k}", f"expected {_KINDS.get(t, t.__name__)}, got {_show(v)}")


def settings_from_resolved(resolved: dict) -> Settings:
    """The typed settings of a resolved run config (checked: see :func:`check_settings`)."""
    d = {name: resolved[name] for name in SECTIONS if name in resolved}
    check_settings(d, "<resolved>")
    kw = {}
    for name, cls in SECTIONS.items():
        types = _section_types(cls)
        kw[name] = cls(**{k: (float(v) if types[k] is float else v) for k, v in d[name].items()})
    return Settings(**kw)


# ----------------------------------------------------------------------------- defaults
# ----------------------------------------------------------------------------- defaults
def load_defaults() -> dict:
    """``configs/defaults.yaml`` as plain data, checked against :class:`Settings` (every
    section and key present, none unknown, each of its declared type)."""
    path = data_root() / DEFAULTS_FILE
    d = read_yaml(path)
    check_settings(d, path)
    return d


#: keys whose values must be strictly positive numbers
_POSITIVE = {
    "geometry.grid_cell", "geometry.beta", "geometry.waypoint_radius_max", "geometry.waypoint_radius_factor",
    "geometry.max_grid_cells", "problem.obstacle_scale", "problem.eps_h", "neuro.rho", "neuro.eps", "neuro.alpha",
    "neuro.max_steps", "neuro.tol", "neuro.dual_rate", "neuro.qp_iters", "neuro.stages_from_K", "cno.particles", "cno.max_iterations", "cno.stall_iterations",
    "cno.feas_tol", "cno.polish_rho_max", "cno.polish_candidates", "cno.wavelet_g", "cno.wavelet_zeta", "cno.budget_s", "procedure.success_pos",
    "procedure.success_psi", "procedure.rest_frac", "procedure.dense_samples", "problem.between_samples", "dsp.n", "dsp.accel_factor",
    "ipopt.max_iter", "ipopt.tol", "ipopt.budget_s", "fatrop.max_iter", "fatrop.tol", "fatrop.budget_s",
}
_CHOICES = {"neuro.metric": ("newton", "gauss_newton", "identity"),
            "neuro.projection": ("auto", "dense", "stages"),
            "cno.polish_metric": ("newton", "gauss_newton", "identity"),
            "problem.between_bounds": ("none", "unactuated", "all"),
            "problem.derivatives": ("stages", "single"),
            "ipopt.form": ("stagewise", "single")}
#: (min, max) of geometry overrides: beyond these the grid size or the smoothing margin
#: ln(12)/beta overflows (the box is at most 2 MAX_COORD wide)
_RANGES = {
    "geometry.grid_cell": (1e-6, MAX_COORD), "geometry.beta": (1e-6, 1e12),
    "geometry.inflation_extra": (0.0, MAX_COORD), "geometry.corridor_margin_extra": (0.0, MAX_COORD),
    "geometry.waypoint_radius_max": (0.0, MAX_COORD), "geometry.waypoint_radius_factor": (0.0, MAX_COORD),
    "neuro.nu_up": (1.0, 1e6), "problem.S": (0.0, 1e6), "problem.S_terminal": (0.0, 1e6),
    "problem.bound_tolerance": (0.0, 0.1), "cno.polish_viol": (0.0, 1e6), "problem.bound_margin": (0.0, 0.1),
    "problem.between_sharpness": (0.0, 1e8),
}


def check_against_default(value: Any, default: Any, file, key: str) -> Any:
    """Type-check an override against the default it replaces.

    ``key`` is what errors name (``overrides.cno.particles``); the rules (_POSITIVE, _CHOICES,
    _RANGES) are looked up without the ``overrides.`` prefix and without list indices.
    """
    rule = key.removeprefix("overrides.").split("[", 1)[0]
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(file, key, f"expected true or false, got {_show(value)}")
        return value
    if isinstance(default, int):
        return as_int(value, file, key, minimum=1 if rule in _POSITIVE else 0, maximum=MAX_COUNT)
    if isinstance(default, float):
        f = as_float(value, file, key, positive=rule in _POSITIVE,
                     nonneg=rule not in _POSITIVE and not rule.startswith("problem."))
        if rule in _RANGES and not _RANGES[rule][0] <= f <= _RANGES[rule][1]:
            lo, hi = _RANGES[rule]
            raise ConfigError(file, key, f"must be between {lo:g} and {hi:g}, got {f:g}")
        return f
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(file, key, f"expected a string, got {_show(value)}")
        if rule in _CHOICES and value not in _CHOICES[rule]:
            raise ConfigError(file, key, f"must be one of {', '.join(_CHOICES[rule])}, got {_show(value)}")
        return value
    if isinstance(default, list):
        if not isinstance(value, list) or len(value) != len(default):
            raise ConfigError(file, key, f"expected a list of {len(default)} values, got {_show(value)}")
        return [check_against_default(v, d0, file, f"{key}[{i}]") for i, (v, d0) in enumerate(zip(value, default, strict=True))]
    if default is None:
        return value
    raise ConfigError(file, key, "cannot be overridden")


def apply_overrides(resolved: dict, overrides: dict, file) -> dict:
    """Apply dotted-key overrides to a resolved config, refusing unknown keys and bad types."""
    out = copy.deepcopy(resolved)
    for dotted, value in overrides.items():
        if not isinstance(dotted, str) or "." not in dotted:
            raise ConfigError(file, f"overrides.{dotted}", "expected a dotted key such as cno.particles")
        parts = dotted.split(".")
        node = out
        for p in parts[:-1]:
            if not isinstance(node, dict) or p not in node or not isinstance(node[p], dict):
                raise ConfigError(file, f"overrides.{dotted}", "unknown key")
            node = node[p]
        leaf = parts[-1]
        if leaf not in node or parts[0] in ("run", "terrain", "versions"):
            raise ConfigError(file, f"overrides.{dotted}", "unknown key")
        node[leaf] = check_against_default(value, node[leaf], file, f"overrides.{dotted}")
    return out

