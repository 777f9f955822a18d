"""Plugin registries (SPEC §10): planners, horizon-problem solvers and vehicle models by name.

Every name comes from a Python entry point of the groups :data:`GROUPS`
(``neuroplan.planners``, ``neuroplan.solvers``, ``neuroplan.vehicles``, read with
:mod:`importlib.metadata`); neuroplan's own planners, solvers and vehicles are registered the
same way in its ``pyproject.toml``, so a plugin is in no way second class. The registry sits
in the configuration layer (the case identity, the experiment's planner names and the
figures' planner lists come from it) and imports no planner, solver or vehicle module: an
entry point's object is imported only when it is looked up (:meth:`Plugin.load`).

What an entry point resolves to:

* ``neuroplan.planners``: ``factory(resolved) -> Planner`` (``reset(world)``,
  ``step(obs) -> PlanStep``; neuroplan.sim's runner owns the time loop);
* ``neuroplan.solvers``: ``factory(problem, resolved) -> solver`` whose
  ``solve(pvec, warm, rng, budget_s, record) -> SolveResult`` Procedure 1 calls; a planner
  name that is no registered planner but a registered solver is Procedure 1 with that solver;
* ``neuroplan.vehicles``: a :class:`~neuroplan.vehicles.base.Vehicle` class, built from a
  :class:`~neuroplan.config.VehicleSpec`.

A planner or solver object declares what it reads, as attributes:

* ``reads``: sections of ``configs/defaults.yaml`` (``"geometry"``) or single keys of them
  (``"cno.feas_tol"``);
* ``settings``: sections of its own with their defaults, ``{"mysection": {"key": default}}``
  (bool, int, float, str or a list of them); they are merged into the resolved config of the
  experiments that run it, overrides of them are checked against the defaults like the
  built-ins' (:func:`~neuroplan.config.settings.check_against_default`);
* a planner of Procedure 1 (``ndp``, ``ipopt``) names its solver, ``solver = "cno"``;
* ``bounds_reported = True``: the planner does not keep the bounds (SPEC §4.4, DSP), so the
  verifier reports its bound ratios instead of failing them.

What a planner reads (the runner's :data:`RUNNER_READS`, its own declarations, its solver's,
Procedure 1's :data:`PROCEDURE_READS` for a Procedure planner) is its case identity (:mod:`neuroplan.config.identity`), with the
distribution name and version of every plugin from outside neuroplan.

A name given twice (by two distributions), an entry point that fails to import, or
declarations that do not check are bad input (:class:`ConfigError`, one line, exit 2), found
when the name is looked up (the experiment is loaded) and by ``neuroplan plugins`` for all.
"""

from __future__ import annotations

import copy
import importlib.metadata
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .errors import ConfigError
from .errors import show as _show

#: kind -> entry-point group
GROUPS = {"planners": "neuroplan.planners", "solvers": "neuroplan.solvers", "vehicles": "neuroplan.vehicles"}
#: the distribution whose plugins are the built-ins (their versions stay out of the identity)
BUILTIN_DIST = "neuroplan"
#: what Procedure 1 (planners/procedure.py) reads besides its solver's settings: the
#: geometry of the route, the problems, its own measures, and CNO's feasibility tolerance,
#: the one tolerance every solver and the acceptance test share
PROCEDURE_READS = ("geometry", "problem", "procedure", "cno.feas_tol")
#: what the closed-loop runner (neuroplan/sim/runner.py) reads for every planner: the route
#: (grid, waypoints, corridors; the switching rule's smoothing) and the success test
RUNNER_READS = ("geometry", "procedure")
#: top-level keys of a resolved run config that are not settings sections
RESERVED = ("experiment", "run", "terrain", "vehicle", "horizon", "plant", "versions", "plugins")
_NAME = re.compile(r"[a-z][a-z0-9_]{0,39}\Z")


def entry_points(group: str) -> list[importlib.metadata.EntryPoint]:
    """The entry points of ``group`` of every installed distribution (the registry's one
    source; the tests replace it)."""
    return list(importlib.metadata.entry_points(group=group))


@dataclass(frozen=True)
class Plugin:
    """One registered name: where it comes from, and (once loaded) what it declares."""

    kind: str  #: planners | solvers | vehicles
    name: str
    value: str  #: module:attribute
    dist: str  #: distribution name
    version: str
    entry: Any = field(repr=False, compare=False, default=None)

    @property
    def group(self) -> str:
        return GROUPS[self.kind]

    @property
    def builtin(self) -> bool:
        return self.dist == BUILTIN_DIST

    @property
    def where(self) -> str:
        """What error messages name: the entry point and its distribution."""
        return f"entry point {self.group}:{self.name} ({self.dist} {self.version})"

    def load(self) -> Any:
        """The entry point's object (imported once per process); an import that fails is bad input."""
        key = (self.group, self.name, self.value, self.dist, self.version)
        if key not in _LOADED:
            try:
                obj = self.entry.load()
            except Exception as exc:  # any error of a plugin's import is its fault, not ours
                raise ConfigError(self.where, self.value, f"cannot import: {type(exc).__name__}: {exc}") from None
            _LOADED[key] = obj
        return _LOADED[key]

    # ------------------------------------------------------------------ declarations
    def settings(self) -> dict[str, dict]:
        """Its own settings sections with their defaults (checked)."""
        if self.kind == "vehicles":
            return {}
        return copy.deepcopy(_declarations(self)[0])

    def reads(self) -> tuple[str, ...]:
        """The sections and keys of ``configs/defaults.yaml`` it reads (checked)."""
        if self.kind == "vehicles":
            return ()
        return _declarations(self)[1]

    def solver(self) -> str | None:
        """The solver of a Procedure 1 planner (None: the planner runs its own loop)."""
        return _declarations(self)[2] if self.kind == "planners" else None

    def bounds_reported(self) -> bool:
        return bool(getattr(self.load(), "bounds_reported", False)) if self.kind == "planners" else False


_LOADED: dict[tuple, Any] = {}
_DECLARED: dict[tuple, tuple] = {}
#: (source function, kind) -> {name: [Plugin, ...]} (rescanned when the source is replaced)
_SCANNED: dict[tuple, dict[str, list[Plugin]]] = {}


def reset() -> None:
    """Forget what was scanned and loaded (a distribution installed or removed in this process)."""
    _SCANNED.clear()
    _LOADED.clear()
    _DECLARED.clear()


def _dist_of(ep) -> tuple[str, str]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "<unknown distribution>", "?"
    name = (dist.metadata["Name"] if dist.metadata is not None else None) or getattr(dist, "name", None)
    return str(name or "<unknown distribution>"), str(dist.version or "?")


def _scan(kind: str) -> dict[str, list[Plugin]]:
    if any(src is not entry_points for src, _ in _SCANNED):  # the source was replaced (tests)
        reset()
    key = (entry_points, kind)
    if key not in _SCANNED:
        found: dict[str, list[Plugin]] = {}
        for ep in entry_points(GROUPS[kind]):
            dist, version = _dist_of(ep)
            p = Plugin(kind, ep.name, ep.value, dist, version, ep)
            same = found.setdefault(ep.name, [])
            if all(q.dist != p.dist for q in same):  # one distribution seen on two sys.path entries
                same.append(p)
        _SCANNED[key] = found
    return _SCANNED[key]


def _unique(kind: str, name: str, found: list[Plugin]) -> Plugin:
    if len(found) > 1:
        by = ", ".join(f"{p.dist} {p.version} ({p.value})" for p in found)
        raise ConfigError(f"entry points {GROUPS[kind]}", name, f"the name is given twice, by {by}: uninstall one")
    return found[0]


def names(kind: str) -> tuple[str, ...]:
    """The registered names of ``kind``, sorted (metadata only: nothing is imported)."""
    return tuple(sorted(_scan(kind)))


def planner_names() -> tuple[str, ...]:
    """Every name an experiment may list under ``planners``: the planners, then the solvers
    that are no planner's name (Procedure 1 with that solver)."""
    planners = names("planners")
    return planners + tuple(n for n in names("solvers") if n not in planners)


def get(kind: str, name: str, file=None, key: str | None = None, load: bool = True) -> Plugin:
    """The plugin registered as ``name`` (loaded and its declarations checked, unless
    ``load`` is False); an unknown or doubly given name is bad input naming ``file``/``key``."""
    found = _scan(kind).get(name) if isinstance(name, str) else None
    if not found:
        what = {"planners": "planner", "solvers": "solver", "vehicles": "vehicle model"}[kind]
        known = planner_names() if kind == "planners" else names(kind)
        raise ConfigError(file, key or kind, f"unknown {what} {_show(name)} (known: {', '.join(known) or 'none'})")
    p = _unique(kind, name, found)
    if load:
        obj = p.load()
        if kind != "vehicles":
            _declarations(p)
        elif not isinstance(obj, type):
            raise ConfigError(p.where, p.value, f"expected a Vehicle class, got {type(obj).__name__}")
    return p


@dataclass(frozen=True)
class PlannerEntry:
    """A planner name of an experiment resolved: the planner plugin, or Procedure 1 with a
    solver plugin (``planner`` None), and the solver of a Procedure planner."""

    name: str
    planner: Plugin | None
    solver: Plugin | None

    @property
    def plugins(self) -> tuple[Plugin, ...]:
        return tuple(p for p in (self.planner, self.solver) if p is not None)

    def reads(self) -> tuple[str, ...]:
        """Every section and key the planner reads: the runner's, its own, its solver's,
        Procedure 1's, and its plugins' own settings sections (what its case identity holds)."""
        out: list[str] = list(RUNNER_READS) + (list(PROCEDURE_READS) if self.solver is not None else [])
        for p in self.plugins:
            out += p.reads()
            out += list(p.settings())
        return normalise_reads(out)

    def settings(self) -> dict[str, dict]:
        """The plugins' own settings sections with their defaults."""
        out: dict[str, dict] = {}
        for p in self.plugins:
            out.update(p.settings())
        return out

    def origins(self) -> dict[str, list[str]]:
        """``{kind: [distribution, version]}`` of its plugins from outside neuroplan."""
        return {p.kind: [p.dist, p.version] for p in self.plugins if not p.builtin}

    def bounds_reported(self) -> bool:
        return self.planner is not None and self.planner.bounds_reported()


def planner(name: str, file=None, key: str | None = None) -> PlannerEntry:
    """Resolve an experiment's planner name (loaded and checked): a registered planner, else
    Procedure 1 with the registered solver of that name."""
    if isinstance(name, str) and name in _scan("planners"):
        p = get("planners", name, file, key)
        sname = p.solver()
        solver = get("solvers", sname, p.where, "solver") if sname is not None else None
        return PlannerEntry(name, p, solver)
    if isinstance(name, str) and name in _scan("solvers"):
        return PlannerEntry(name, None, get("solvers", name, file, key))
    get("planners", name, file, key)  # raises: unknown planner
    raise AssertionError("unreachable")


def bounds_reported(name: str) -> bool:
    """Whether the planner of that name declares that it does not keep the bounds (DSP), so
    that the verifier reports its bound ratios instead of failing them; False for a name no
    installed distribution registers (the run of an uninstalled plugin is held to the bounds)."""
    if not isinstance(name, str) or (name not in _scan("planners") and name not in _scan("solvers")):
        return False
    return planner(name).bounds_reported()


class _Labels(Mapping):
    """Planner name -> what figures and tables call it: a registered planner's (or solver's)
    declared ``label``, else its name in capitals (NDP, IPOPT, DSP). A name no installed
    distribution registers, or whose plugin is broken, is no key (``.get(p, p)`` keeps it)."""

    def __getitem__(self, name: str) -> str:
        try:
            if not isinstance(name, str) or name not in planner_names():
                raise KeyError(name)
            entry = planner(name)
        except ConfigError:
            raise KeyError(name) from None
        label = getattr((entry.planner or entry.solver).load(), "label", None)
        return label if isinstance(label, str) and label else name.upper()

    def __iter__(self):
        return iter(planner_names())

    def __len__(self) -> int:
        return len(planner_names())


#: planner name -> label (see :class:`_Labels`)
PLANNER_LABELS: Mapping[str, str] = _Labels()


def normalise_reads(entries) -> tuple[str, ...]:
    """Sorted, without duplicates, and without a ``section.key`` whose whole section is read."""
    entries = set(entries)
    whole = {e for e in entries if "." not in e}
    return tuple(sorted(e for e in entries if "." not in e or e.partition(".")[0] not in whole))


def plugin_settings(planners, file=None) -> dict[str, dict]:
    """The own settings sections (defaults) of the given experiment planner names; a section
    two of them declare differently is bad input."""
    out: dict[str, dict] = {}
    owner: dict[str, str] = {}
    for i, name in enumerate(planners):
        for section, values in planner(name, file, f"planners[{i}]").settings().items():
            if section in out and out[section] != values:
                raise ConfigError(file, f"planners[{i}]", f"planner {name!r} declares settings section {section!r} "
                                  f"that planner {owner[section]!r} declares with other keys or defaults")
            out[section], owner[section] = values, name
    return out


# ---------------------------------------------------------------------------- checks
def _declarations(p: Plugin) -> tuple[dict, tuple[str, ...], str | None]:
    key = (p.group, p.name, p.value, p.dist, p.version)
    if key not in _DECLARED:
        _DECLARED[key] = _check_declarations(p, p.load())
    return _DECLARED[key]


def _check_declarations(p: Plugin, obj: Any) -> tuple[dict, tuple[str, ...], str | None]:
    from .settings import SECTIONS, check_against_default, load_defaults

    where = p.where
    if not _NAME.match(p.name):  # it names run folders: <terrain>-<vehicle>-<planner>-s<start>-...
        raise ConfigError(where, p.name, "a planner or solver name is lower-case letters, digits and _ "
                          "(at most 40, starting with a letter)")
    if not callable(obj):  # a planner or solver factory (a class or a function)
        raise ConfigError(where, p.value, f"expected a callable factory, got {type(obj).__name__}")
    settings = getattr(obj, "settings", None)
    settings = {} if settings is None else settings
    if not isinstance(settings, dict):
        raise ConfigError(where, "settings", f"expected a mapping of sections, got {_show(settings)}")
    checked: dict[str, dict] = {}
    for section, values in settings.items():
        if not isinstance(section, str) or not _NAME.match(section):
            raise ConfigError(where, f"settings.{_show(section)}", "a section name is lower-case letters, digits and _")
        if section in SECTIONS or section in RESERVED:
            raise ConfigError(where, f"settings.{section}", "a plugin's own section may not take the name of "
                              "neuroplan's (declare it under reads to read it)")
        if not isinstance(values, dict) or not values:
            raise ConfigError(where, f"settings.{section}", f"expected a non-empty mapping of keys to defaults, got {_show(values)}")
        sec = {}
        for k, v in values.items():
            if not isinstance(k, str) or not _NAME.match(k):
                raise ConfigError(where, f"settings.{section}.{_show(k)}", "a key is lower-case letters, digits and _")
            scalar = (bool, int, float, str)
            if not (isinstance(v, scalar) or isinstance(v, list) and all(isinstance(x, scalar) for x in v)):
                raise ConfigError(where, f"settings.{section}.{k}", f"a default is a bool, int, float, string or a list "
                                  f"of them, got {_show(v)}")
            sec[k] = check_against_default(copy.deepcopy(v), v, where, f"settings.{section}.{k}")
        checked[section] = sec
    reads = getattr(obj, "reads", ())
    reads = () if reads is None else reads
    if isinstance(reads, str) or not isinstance(reads, (tuple, list)):
        raise ConfigError(where, "reads", f"expected a list of sections or section.key entries, got {_show(reads)}")
    defaults = load_defaults()
    for e in reads:
        if not isinstance(e, str):
            raise ConfigError(where, "reads", f"expected a section or section.key, got {_show(e)}")
        section, _, k = e.partition(".")
        if section not in defaults:
            raise ConfigError(where, f"reads: {e}", f"no such section (known: {', '.join(defaults)})")
        if k and k not in defaults[section]:
            raise ConfigError(where, f"reads: {e}", f"no such key in section {section}")
    solver = getattr(obj, "solver", None) if p.kind == "planners" else None
    if solver is not None and not isinstance(solver, str):
        raise ConfigError(where, "solver", f"expected the name of a registered solver, got {_show(solver)}")
    return checked, tuple(reads), solver


def check_all() -> list[Plugin]:
    """Every registered plugin, loaded and its declarations checked (``neuroplan plugins``);
    the first problem is bad input."""
    out = []
    for kind in GROUPS:
        for name, found in sorted(_scan(kind).items()):
            p = _unique(kind, name, found)
            out.append(get(kind, name))
            if kind == "planners" and p.solver() is not None:
                get("solvers", p.solver(), p.where, "solver")
    for name in planner_names():
        plugin_settings([name])  # a planner's and its solver's sections agree
    return out


def _kind_of(v: Any) -> str:
    return {bool: "bool", int: "int", float: "float", str: "str", list: "list"}.get(type(v), type(v).__name__)


def describe() -> list[str]:
    """What ``neuroplan plugins`` prints: every registered name of every group, where it comes
    from (distribution, version, entry point) and what it reads (a planner: everything its case
    identity holds; a solver: its own reads, and as a planner name Procedure 1 with it).
    Loads and checks every plugin first (:func:`check_all`)."""
    check_all()
    lines = []
    for kind in GROUPS:
        lines.append(f"{kind} ({GROUPS[kind]}):")
        for name in names(kind):
            p = get(kind, name)
            head = f"  {name:<10} {p.dist} {p.version:<8} {p.value}"
            if kind == "vehicles":
                lines.append(head)
                continue
            if kind == "planners":
                entry = planner(name)
                how = (f"Procedure 1 with solver {p.solver()}" if p.solver() else "its own loop") + (
                    "; bounds reported, not failed" if p.bounds_reported() else "")
                reads = entry.reads()
            else:
                users = [n for n in names("planners") if get("planners", n).solver() == name]
                how = "; ".join(([f"the solver of {', '.join(users)}"] if users else []) +
                                ([] if name in names("planners") else ["as a planner name: Procedure 1 with it"]))
                reads = normalise_reads(list(p.reads()) + list(p.settings()))
            lines.append(f"{head}  ({how})")
            lines.append(f"  {'':<10} reads: {', '.join(reads) or '-'}")
            for section, values in p.settings().items():
                keys = ", ".join(f"{k} = {v!r} ({_kind_of(v)})" for k, v in values.items())
                lines.append(f"  {'':<10} settings {section}: {keys}")
    return lines
