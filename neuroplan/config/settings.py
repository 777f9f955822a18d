"""Planner settings: the defaults (``configs/defaults.yaml``), typed, and overrides of them.

Every default lives once, in ``configs/defaults.yaml``; the frozen dataclasses below declare
the sections and keys it must have and their types, and hold no default values of their
own; each field carries its description instead (unit, SPEC section, meaning: :func:`described`),
from which :mod:`neuroplan.config.reference` generates ``docs/reference/configuration.md``
(``python -m neuroplan.config.reference --write``). :func:`load_defaults` refuses a defaults
file with a missing, unknown or mistyped key, and :func:`settings_from_resolved` gives the
typed view of a resolved run config, so code reads ``settings.cno.particles`` rather than a
dictionary lookup with a fallback. Overrides
(dotted keys in an experiment or sweep) are type-checked against the default they replace
(:func:`check_against_default`), with the value rules of _POSITIVE, _CHOICES and _RANGES.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, get_type_hints

from .checks import MAX_COORD, MAX_COUNT, as_float, as_int
from .errors import ConfigError
from .errors import show as _show
from .resources import DEFAULTS_FILE, data_root
from .yamlio import read_yaml

# ----------------------------------------------------------------------------- descriptions
#: the SPEC marker of a key or section that SPEC does not name (the project's own setting)
BEYOND_SPEC = "beyond SPEC"


def described(unit: str, spec: str, doc: str):
    """A settings field with its description and no default (the default is the one in
    ``configs/defaults.yaml``): ``unit`` ("-" for a dimensionless number, a flag or a choice),
    ``spec`` (the SPEC section of what the key sets, e.g. "§2.1" or "§3 rev. 2", also
    where SPEC leaves the choice to the implementer; :data:`BEYOND_SPEC` for what SPEC does not
    describe at all) and ``doc`` (its meaning, one sentence or a few). They live in the
    field's ``metadata``, which neither the checks nor the resolved configs nor the case hashes
    read; :mod:`neuroplan.config.reference` renders them as the configuration reference and
    :func:`neuroplan.config.reference.undocumented` refuses a key without them. A section's
    docstring starts with its SPEC section and meaning the same way (``SPEC §2: ...``)."""
    return field(metadata={"unit": unit, "spec": spec, "doc": doc})


# ----------------------------------------------------------------------------- typed sections
@dataclass(frozen=True)
class GeometrySettings:
    """SPEC §2: grid, smoothing of G, inflation, corridors, waypoint radii."""

    grid_cell: float = described(
        "m", "§2", "Edge of the regular grid over the box on which the 8-connected shortest path to the goal and the "
        "navigation value φ (grid geodesic distance) are computed; a cell is free when its centre is outside every "
        "inflated obstacle and at least e inside the box (SPEC: 0.05 m).")
    beta: float = described(
        "1/m", "§2.1", "Sharpness β of the smooth max/min in the free-space function G of (4d) and (4f); it sets the "
        "smoothing margin m_s = (ln 4 + ln 3)/β used by the inflation and the corridors (SPEC: 50 1/m).")
    inflation_extra: float = described(
        "m", "§2", "Extra clearance of the obstacle inflation e = max(terrain inflation, c + m_s + inflation_extra), "
        "c the vehicle's cell clearance (footprint radius, for the ASV plus its sway drift) (SPEC: 0.05 m).")
    corridor_margin_extra: float = described(
        "m", "§2.1", "Each segment's corridor first grows on all four sides by m_s + this, so that the segment and "
        "both end points lie inside with the smoothing margin, then outward until it comes within c of an obstacle "
        "or the box (SPEC: 0.02 m).")
    waypoint_radius_max: float = described(
        "m", "§2", "Upper limit of the waypoint radii, r_j = min(waypoint_radius_max, waypoint_radius_factor × "
        "distance to the nearest other waypoint) (SPEC: 0.3 m).")
    waypoint_radius_factor: float = described(
        "-", "§2", "Factor of the distance to the nearest other waypoint in r_j (below 0.5 the discs B(p̄_j, r_j) are "
        "disjoint) (SPEC: 0.45).")
    prune_waypoints: bool = described(
        "-", "§2", "Drop a waypoint (never the goal) whose two neighbours see each other with the clearance "
        "their corridor needs (c + m_s + corridor_margin_extra), repeated along the chain: the visibility walk puts "
        "bunched waypoints with tiny discs round inflated corners, where the vehicle stalls. The chain still "
        "satisfies SPEC §2 step 5; false keeps the walk's waypoints.")
    max_grid_cells: int = described(
        "cells", BEYOND_SPEC, "Refuse (bad input, exit 2) a terrain whose box needs a grid of more cells than this at "
        "grid_cell, before anything is allocated.")


@dataclass(frozen=True)
class ProblemSettings:
    """SPEC §3: weights of J, scaling of the constraints, code generation."""

    Q: float = described(
        "-", "§3", "Position weight of J, Q = Q·I₂ on ‖p_k − p̄_i‖² at every node and (times xi) at the end; also in "
        "DSP's cost (SPEC: Q = I₂).")
    R: float = described(
        "-", "§3", "Weight of the normalised velocities ν̃_k (each velocity divided by its bound) in J, R = R·I "
        "(SPEC: 0.1).")
    P: float = described(
        "-", "§3", "Weight of the normalised inputs x_k = τ_k / τ_max in J, P = P·I (SPEC: 0.01).")
    xi: float = described(
        "-", "§3", "Terminal position weight ξ: J gains ξ ‖p_K − p̄_i‖²_Q; in problem (5) it also weighs the final "
        "heading term (SPEC: 10).")
    xi_h: float = described(
        "-", "§3", "Weight ξ_h of the heading part of the navigation function, ξ_h (sqrt(‖d_K‖² + ε²) − d_K·[cos ψ_K, "
        "sin ψ_K]), d_K = p̄_i − p_K: without it a vehicle at rest facing away from its waypoint sits on a stationary "
        "point of J (SPEC: 1).")
    eps_h: float = described(
        "m", "§3", "Smoothing ε of the heading term of J, also of the smooth progress measure V_s of (4g) and of the "
        "acceptance test's progress value (SPEC: 0.01 m).")
    q_psi: float = described(
        "-", "§3", "Heading weight q_ψ of the terminal problem (5): q_ψ·2(1 − cos(ψ_k − ψ_d)) at every node and "
        "(times xi) at the end (SPEC: 1).")
    obstacle_scale: float = described(
        "m", "§4.1", "The constraints measured in metres, G of (4d), (4f) and the progress row (4g), are divided by "
        "this so that every constraint is of unit size (SPEC §4.1 allows the scaling); the feasibility tolerance "
        "in metres is cno.feas_tol × obstacle_scale.")
    jit: bool = described(
        "-", BEYOND_SPEC, "Compile the problem functions to C with gcc, cached in ~/.cache/neuroplan (false, the "
        "environment variable NEUROPLAN_JIT=0 or no gcc on PATH: CasADi's interpreted functions; the same numbers "
        "to rounding).")
    bound_tolerance: float = described(
        "fraction of s_j", "§3 rev. 2", "The velocity bounds (4c) at the nodes are taken this far inside every "
        "non-zero bound, as a fraction of the velocity's scale s_j, so that a point feasible to cno.feas_tol keeps "
        "SPEC's exact bound at the nodes, which the Procedure and the verifier check to 1e-9; zero bounds get none. "
        "An override below cno.feas_tol is bad input.")
    bound_margin: float = described(
        "fraction of s_j", "§3 rev. 2", "Known relaxation of SPEC, unfinished work: the actuated velocities whose "
        "rate depends on the state (the ASV's surge and yaw rate) are held this far inside their non-zero bounds "
        "at the samples between the nodes (not at the nodes, which keep SPEC's exact bounds), so that they hold at "
        "the dense check's samples too (SPEC §3 rev. 2: \"by a margin\"). SPEC's exact bounds between the nodes "
        "are the goal: 0, which needs the dense samples as rows.")
    S: float = described(
        "-", "§3 rev. 2", "Input-rate weight s of problem (4): J gains h Σ_k ‖x_k − x_{k−1}‖²_S, S = s·I, x_{−1} the "
        "normalised input executed last; the default is chosen by measurement (docs/guide/design.md: the trade-off of arrival "
        "time against input total variation). DSP's cost leaves the term out.")
    S_terminal: float = described(
        "-", "§3 rev. 2", "Input-rate weight of the terminal problem (5), the term of S applied to (5) (SPEC names "
        "it for J of (4) only; docs/guide/design.md: the trade-off).")
    between_bounds: str = described(
        "-", "§3 rev. 2", "Which velocities (4c) also bounds between the nodes, among those whose rate depends on the "
        "state (all of the ASV's; the UWV's wheel speeds, with params.d = 0, are affine in time within a sub-step "
        "and need no rows there): none | unactuated (those without an actuator, the ASV's sway) | all, at "
        "between_samples − 1 interior samples of every sub-step.")
    between_samples: int = described(
        "-", "§3 rev. 2", "Sub-divisions of a sub-step for the rows between the nodes: between_samples − 1 interior "
        "samples, RK4 steps of h / between_samples from the node (3: at h/3 and 2h/3; 2: the midpoint; 1: none).")
    between_sharpness: float = described(
        "-", "§3 rev. 2", "The rows at a sub-step's interior samples enter as one smooth max per velocity and bound "
        "side, of this sharpness on the scaled rows (it adds at most ln(samples − 1)/this inside the bound): rows at "
        "samples sharing one input are nearly dependent where a bound is ridden; 0: one row per sample.")
    rest_band: float = described(
        "fraction of s_j", "§3", "(4e) for a velocity at rest on one of its bounds (the ASV's surge, u ≥ 0) is "
        "one-sided, 0 ≤ u_K / s ≤ rest_band, so that a point within the tolerance never crosses the bound; kept above "
        "2 × neuro.margin. The Procedure's rest test allows rest_band + cno.feas_tol.")
    derivatives: str = described(
        "-", "§3", "How the exact derivatives of the single-shooting problem are evaluated: stages (one stage's "
        "functions mapped over the horizon and the rollout's chain rule, generated code independent of K) | single "
        "(the whole rollout differentiated as one expression, C code growing like K²); the same numbers to rounding.")


@dataclass(frozen=True)
class NeuroSettings:
    """SPEC §4.1: the neurodynamic model (3) and its integration."""

    rho: float = described(
        "-", "§4.1", "Initial augmented-Lagrangian penalty ρ of model (3), on the scaled constraints; it adapts per "
        "model (rho_growth, rho_decrease) up to rho_max. ρ does not enter the equilibrium conditions.")
    rho_max: float = described(
        "-", "§4.1 rev. 2", "Upper limit of the adaptive ρ during a run (the final polish has its own, "
        "cno.polish_rho_max).")
    rho_growth: float = described(
        "-", "§4.1 rev. 2", "Factor by which ρ grows after a full Euler step whose violation (above tol) did not fall "
        "below rho_decrease × the previous one.")
    rho_decrease: float = described(
        "-", "§4.1 rev. 2", "Adaptive ρ: the fraction of the previous step's violation that a step's violation must "
        "fall below, else ρ grows by rho_growth.")
    eps: float = described(
        "neuronal s", "§4.1", "Time constant ε of model (3): an Euler step of unit size advances neuronal time by ε "
        "(the time axis of the recorded transients, Figs. 1 and 6) and the velocity is ‖ẋ‖ = ‖s‖/ε.")
    metric: str = described(
        "-", "§4.1", "The metric D of the projection layer: gauss_newton (2 J_rᵀJ_r + ν′I from the residuals of J) | "
        "newton (the exact Hessian of the Lagrangian, eigenvalues mirrored and floored at curvature_floor × the "
        "largest) | identity (D = I/alpha, the plain gradient projection).")
    curvature_floor: float = described(
        "-", "§4.1 rev. 2", "newton metric: the Lagrangian Hessian's eigenvalues are mirrored and floored at this × the "
        "largest (a floor above the smallest curvature slows the rate near a KKT point).")
    alpha: float = described(
        "-", "§4.1", "Gain α of model (3); it enters the identity metric, D = I/α (the other metrics do not use it).")
    regularisation: float = described(
        "-", "§4.1", "Added to the Levenberg-Marquardt weight ν of the metric, relative to its largest diagonal entry: "
        "ν′ = (ν + regularisation) × max diag(D + ρ J_Aᵀ J_A).")
    dual_rate: float = described(
        "-", "§4.1 rev. 2", "Rate of the dual layer (λ, μ) relative to the primal layer; 1: the multipliers jump to "
        "those of the linearised step (the Euler step is a stabilised SQP step).")
    max_steps: int = described(
        "Euler steps", "§4.1", "Budget of one run of a model toward its equilibrium, in Euler steps; a model that has "
        "not settled carries on from its state in CNO's next run (not re-seeded), and the best one is polished.")
    qp_iters: int = described(
        "-", "§4.1 rev. 2", "Semismooth-Newton passes of the metric projection per Euler step at most, until its "
        "active set settles.")
    projection: str = described(
        "-", "§4.1", "Linear algebra of the Gauss-Newton projection: dense (a Cholesky factor per pass, O(K³)) | "
        "stages (a Riccati recursion, O(K); only with metric gauss_newton and problem.derivatives stages, else "
        "dense) | auto (stages from horizon length stages_from_K on).")
    stages_from_K: int = described(
        "sub-steps", "§4.1", "projection auto: the stage-wise projection from this horizon length K on (docs/guide/design.md: "
        "the crossover measured).")
    max_halvings: int = described(
        "-", "§4.1", "Step control: halvings of the Euler step (from 1, Armijo on the merit L_ρ) before a model keeps "
        "its x for the step and grows ν (at most 60).")
    nu_up: float = described(
        "-", "§4.1", "Growth factor of the Levenberg-Marquardt weight ν after a shortened step (it shrinks by 3 after "
        "a full one).")
    lm_initial: float = described(
        "-", "§4.1", "Levenberg-Marquardt weight ν at the start of a run (relative, see regularisation).")
    tol: float = described(
        "-", "§4.1 rev. 2", "Stopping tolerance: a model stops when its KKT residual (natural residual, violation, "
        "complementarity, of the scaled problem) and its velocity ‖ε ẋ‖∞ are below this (SPEC: 1e-6).")
    margin: float = described(
        "-", "§4.1 rev. 2", "The models (and IPOPT and FATROP) aim at g ≤ −margin and stop within it, so returned points "
        "keep g ≤ 0 exactly as the acceptance test and the verifier require, and are KKT points of (2) to tol "
        "(at most tol/2, the default); 0: the equilibria are exactly the KKT points of (2).")


@dataclass(frozen=True)
class CnoSettings:
    """SPEC §4.2: the population, PSO and wavelet mutation."""

    particles: int = described(
        "models", "§4.2", "Population size M: neurodynamic models advanced together (SPEC: 10).")
    max_iterations: int = described(
        "iterations", "§4.2", "k_max: CNO stops after this many iterations (runs of the population) (SPEC: 10).")
    stall_iterations: int = described(
        "iterations", "§4.2", "S: CNO stops after this many iterations without improvement of the global best "
        "(SPEC: 3).")
    improve_tol: float = described(
        "-", "§4.2", "An improvement of the global best smaller than this (relative; of its violation while no "
        "feasible point is known) does not count as one for stall_iterations.")
    w: float = described("-", "§4.2", "PSO inertia weight w in v_i ← w v_i + c1 r1 (p_i − x̄_i) + c2 r2 (p_g − x̄_i) "
                         "(SPEC: 0.7298).")
    c1: float = described("-", "§4.2", "PSO cognitive coefficient c1, toward the personal best p_i (SPEC: 1.496).")
    c2: float = described("-", "§4.2", "PSO social coefficient c2, toward the global best p_g (SPEC: 1.496).")
    feas_tol: float = described(
        "-", "§4.2", "Feasibility tolerance: the largest scaled violation of a feasible point, for CNO's fitness and "
        "for every solver's candidates (IPOPT, FATROP); also the Procedure's bound and rest tolerance (SPEC: 1e-6).")
    polish_steps: int = described(
        "Euler steps", "§4.1 rev. 2", "Final polish: Euler steps at most of the best model alone until its whole state "
        "has settled, KKT residual ≤ neuro.tol (docs/guide/design.md: why 60); 0: no polish.")
    polish_metric: str = described(
        "-", "§4.1 rev. 2", "The polish's metric: newton (the exact Hessian of the Lagrangian) | gauss_newton | "
        "identity, as neuro.metric.")
    polish_rho_max: float = described(
        "-", "§4.1 rev. 2", "The polish settles the whole state (the dual layer too); ρ adapts up to this meanwhile.")
    polish_candidates: int = described(
        "models", "§4.1 rev. 2", "Polish the best model and up to this − 1 models of the last run with a lower objective "
        "whose violation is within polish_viol (docs/guide/design.md: why).")
    polish_viol: float = described(
        "-", "§4.1 rev. 2", "The largest scaled violation of a model of the last run that may join the polish "
        "(polish_candidates).")
    diversity_threshold: float = described(
        "-", "§4.2", "Wavelet mutation when the diversity (1/M) Σ ‖p_i − p_g‖ (in normalised inputs) falls below this.")
    mutation_prob: float = described("-", "§4.2", "p_m: the probability that a component mutates.")
    wavelet_g: float = described("-", "§4.2", "g of the wavelet's dilation a = exp(−ln(g)(1 − k/k_max)^ζ + ln g) "
                                 "(SPEC: 1e4).")
    wavelet_zeta: float = described("-", "§4.2", "ζ of the wavelet's dilation a (SPEC: 2).")
    budget_s: float = described(
        "s", BEYOND_SPEC, "Wall-clock budget per solve of planner ndp (Procedure 1's budget); on expiry CNO returns the best "
        "point found so far, which the acceptance test judges (else the backup runs).")


@dataclass(frozen=True)
class ProcedureSettings:
    """SPEC §4.3: Procedure 1's progress measures, success test and dense check."""

    kappa: float = described(
        "m/rad", "§4.3", "Heading weight κ of the progress measure V_i; its smooth form V_s = D + κ (D − d·[cos ψ, "
        "sin ψ]) enters (4g) (SPEC: 0.1 m/rad).")
    kappa_terminal: float = described(
        "m", "§4.3", "Heading weight of the terminal progress D + 2 kappa_terminal (1 − cos(ψ − ψ_d)) of "
        "problem (5)'s (4g): small, so that reaching the goal position comes first.")
    terminal_reach: float = described(
        "m", "§4.3", "The terminal auxiliary control drives to p_d while the backup's rest point is farther than "
        "this, else only turns to ψ_d.")
    align_within: float = described(
        "m", "§4.3", "(5) in two stages: it faces and reaches p_d while the backup's rest point is beyond "
        "success_pos, then aligns with ψ_d until within this; must lie in (0, success_pos] (bad input otherwise).")
    hold_at_goal: bool = described(
        "-", "§4.3", "Once the backup comes to rest at the goal (its rest state passes the success test), the "
        "terminal phase executes it, held at rest, without solving (5) again (steps.csv phase hold): re-planning "
        "inside the tolerance only puts off the rest.")
    success_pos: float = described("m", "§3", "Success: ‖p − p_d‖ ≤ this (SPEC: 0.05 m).")
    success_psi: float = described("rad", "§3", "Success: |wrap(ψ − ψ_d)| ≤ this (SPEC: 0.1 rad).")
    rest_frac: float = described(
        "-", "§3", "Success needs the vehicle at rest: every velocity within this fraction of its bound (SPEC: 1%).")
    dense_samples: int = described(
        "points per sub-step", "§5", "Points per sub-step of the dense feasibility check of a plan (fine RK4) and of "
        "DSP's rollouts (SPEC: 10).")
    record_solves: int = described(
        "solves", "§4.1", "Record the neuronal states (x, λ, μ against neuronal time) of the first N solves and the "
        "first terminal one into neurons.npz (Figs. 1 and 6).")


@dataclass(frozen=True)
class DspSettings:
    """SPEC §4.4: the sampling baseline."""

    n: int = described("-", "§4.4", "The n × n grid of constant commands sampled every step (SPEC: 9 × 9).")
    accel_factor: float = described(
        "-", "§4.4", "Nominal accelerations of the dynamic window = this × the bound-derived accelerations (UWV: full "
        "torque in pure straight or turning motion; ASV: τ_u,max / m11, τ_r,max / m33).")
    rotate_within: float = described(
        "m", "§4.4", "In the terminal phase, within this of p_d only turns in place are sampled.")
    safe_stop: bool = described(
        "-", "§4.4", "Keep only commands after which braking at the nominal accelerations is collision-free "
        "(DWA's admissible velocities, Fox, Burgard & Thrun 1997); off by default: SPEC's baseline has no such "
        "test (docs/guide/design.md).")


@dataclass(frozen=True)
class IpoptSettings:
    """SPEC §4.5: the IPOPT reference solver."""

    form: str = described(
        "-", "§4.5", "The NLP IPOPT solves: stagewise (the multiple-shooting form FATROP solves, states as "
        "variables, a few MB of generated C) | single (the single-shooting form NDP solves, tens of MB of C per "
        "problem).")
    multistart: int = described(
        "starts", "§4.5", "S: extra random starts uniform in Ω after the warm start (0: warm start only).")
    max_iter: int = described("iterations", "§4.5", "IPOPT's max_iter per NLP solve.")
    tol: float = described("-", "§4.5", "IPOPT's tol, on its scaled KKT error.")
    budget_s: float = described(
        "s", BEYOND_SPEC, "Wall-clock budget per solve (Procedure 1's budget): IPOPT's max_wall_time of each NLP solve, and "
        "the remaining starts of a multistart are skipped once it is spent.")


@dataclass(frozen=True)
class FatropSettings:
    """SPEC §4.5 rev. 3: planner fatrop's solver (CasADi's FATROP on the stage-wise form)."""

    multistart: int = described(
        "starts", "§4.5 rev. 3", "S: extra random starts uniform in Ω after the shifted previous plan, skipped once "
        "the budget is spent (0: warm start only).")
    max_iter: int = described(
        "iterations", "§4.5 rev. 3", "FATROP's max_iter per solve; capped to the largest power of two the budget "
        "pays for when budget_s cannot pay for this many.")
    tol: float = described("-", "§4.5 rev. 3", "FATROP's tol, on its scaled KKT error (as ipopt.tol on IPOPT's).")
    budget_s: float = described(
        "s", BEYOND_SPEC, "Wall-clock budget per solve (Procedure 1's budget); FATROP has no wall-clock limit, so it is "
        "enforced through max_iter (see there).")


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

