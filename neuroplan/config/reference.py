"""The configuration reference, ``docs/reference/configuration.md``, generated from the code.

Every section and key of ``configs/defaults.yaml`` with its type, default, the values an
override may take, unit, SPEC section and meaning, one table per section. The page is
rendered from the typed settings of :mod:`neuroplan.config.settings` (each field's
description, given with :func:`~neuroplan.config.settings.described`, and each section's
docstring, ``SPEC §2: meaning``), the defaults file's values and the override rules
(``_POSITIVE``, ``_CHOICES``, ``_RANGES``), so it cannot drift from what the code checks.
:func:`undocumented` lists what lacks a description; :func:`render` refuses such settings.
``tests/test_config_reference.py`` fails when a key has no description or the committed page
is not the generated one.

Regenerate the page after changing a key, its description or its default::

    python -m neuroplan.config.reference --write      # writes docs/reference/configuration.md
    python -m neuroplan.config.reference > FILE       # the page on standard output
    python -m neuroplan.config.reference --check      # exit 1 when the committed page is stale

``--defaults FILE`` renders another defaults file (checked like ``configs/defaults.yaml``).
Bad input (a defaults file with a missing, unknown or mistyped key, a key without a
description) is one line on standard error and exit 2, as everywhere in neuroplan.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import re
import sys
from pathlib import Path
from typing import get_type_hints

from . import settings as _settings
from .checks import MAX_COUNT
from .errors import ConfigError
from .resources import DEFAULTS_FILE, source_checkout
from .settings import BEYOND_SPEC, SECTIONS, check_settings, load_defaults
from .yamlio import read_yaml

#: the page, relative to the checkout
PAGE = "docs/reference/configuration.md"
#: the command that regenerates it (named by the stale-page messages)
REGENERATE = "python -m neuroplan.config.reference --write"

#: a SPEC marker: a section (§2, §2.1, §4.5 rev. 3, ...) or BEYOND_SPEC
_SPEC_RE = re.compile(r"§\d+(\.\d+)*( rev\. \d+)?")
#: a section docstring's first line: "SPEC §2: meaning" or "Beyond SPEC: meaning"
_SECTION_RE = re.compile(r"(?:SPEC (?P<spec>§\d+(?:\.\d+)*(?: rev(?:ision|\.) \d+)?)|(?P<beyond>Beyond SPEC)):\s*(?P<doc>\S.*)")
_TYPE_NAMES = {bool: "bool", int: "int", float: "float", str: "str"}
_SETTINGS_FILE = "neuroplan/config/settings.py"


def _is_spec(s: object) -> bool:
    return isinstance(s, str) and (s == BEYOND_SPEC or _SPEC_RE.fullmatch(s) is not None)


def section_description(cls: type) -> tuple[str, str] | None:
    """(SPEC section or BEYOND_SPEC, meaning) of a section's dataclass, from its docstring's
    first paragraph (``SPEC §2: grid, ...``); None when the docstring has no such form."""
    doc = " ".join((cls.__doc__ or "").split("\n\n")[0].split())
    m = _SECTION_RE.fullmatch(doc)
    if m is None:
        return None
    return (BEYOND_SPEC if m["beyond"] else m["spec"]), m["doc"]


def undocumented(sections: dict[str, type] | None = None, defaults: dict | None = None) -> list[str]:
    """What the configuration reference lacks, one ``section.key: problem`` line each: a
    section whose docstring does not start with its SPEC section and meaning, a key whose
    field has no description (``doc``), no unit (``-`` for dimensionless numbers, flags and
    choices) or no SPEC section (or :data:`~neuroplan.config.settings.BEYOND_SPEC`), and with
    ``defaults`` (plain data of a defaults file) a section or key of the file that the
    settings do not declare, or one they declare that the file lacks. Empty: all documented.
    """
    sections = SECTIONS if sections is None else sections
    out = []
    for name, cls in sections.items():
        if section_description(cls) is None:
            out.append(f"{name}: the section's docstring does not start with 'SPEC §N: meaning' "
                       f"(or 'Beyond SPEC: meaning')")
        declared = {f.name: f for f in dataclasses.fields(cls)}
        for key, f in declared.items():
            md = f.metadata
            missing = [part for part in ("doc", "unit") if not (isinstance(md.get(part), str) and md[part].strip())]
            if not _is_spec(md.get("spec")):
                missing.append("spec")
            if missing:
                out.append(f"{name}.{key}: no description ({', '.join(missing)}): give the field "
                           f"described(unit, spec, doc)")
        if defaults is not None:
            sec = defaults.get(name)
            if not isinstance(sec, dict):
                out.append(f"{name}: declared in {_SETTINGS_FILE} but not a section of the defaults")
                continue
            out += [f"{name}.{k}: in the defaults but not declared in {_SETTINGS_FILE}" for k in sec if k not in declared]
            out += [f"{name}.{k}: declared in {_SETTINGS_FILE} but not in the defaults" for k in declared if k not in sec]
    if defaults is not None:
        out += [f"{name}: a section of the defaults that {_SETTINGS_FILE} does not declare"
                for name in defaults if name not in sections]
    return out


def check_documented(sections: dict[str, type] | None = None, defaults: dict | None = None) -> None:
    """Raise :class:`ConfigError` (``settings.py: section.key: problem``) on the first of
    :func:`undocumented`'s findings (the count of the others in the message)."""
    problems = undocumented(sections, defaults)
    if problems:
        key, _, what = problems[0].partition(": ")
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ConfigError(_SETTINGS_FILE, key, what + more)


def allowed(dotted: str, t: type) -> str:
    """The values an override of ``dotted`` may take (the rules of
    :func:`~neuroplan.config.settings.check_against_default`), as the page shows them."""
    if t is bool:
        return "true, false"
    if t is str:
        choices = _settings._CHOICES.get(dotted)
        return ", ".join(choices) if choices else "any string"
    if t is int:
        return "≥ 1" if dotted in _settings._POSITIVE else "≥ 0"
    if dotted in _settings._RANGES:
        lo, hi = _settings._RANGES[dotted]
        return f"[{lo:g}, {hi:g}]"
    if dotted in _settings._POSITIVE:
        return "> 0"
    return "finite" if dotted.startswith("problem.") else "≥ 0"


def show_value(v: object) -> str:
    """A default as YAML spells it (true, 0.05, 1e-06, stagewise)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.1f}" if v.is_integer() and abs(v) < 1e6 else f"{v:g}"
    return str(v)


def _cell(s: str) -> str:
    """Text safe inside a Markdown table cell (no pipe, no HTML, one line)."""
    return " ".join(s.split()).replace("\\", "\\\\").replace("|", "\\|").replace("<", "&lt;").replace("*", "\\*")


def render(sections: dict[str, type] | None = None, defaults: dict | None = None,
           defaults_name: str = DEFAULTS_FILE) -> str:
    """The Markdown page of the settings ``sections`` (default: neuroplan's) with the values of
    ``defaults`` (plain data; default: ``configs/defaults.yaml``, loaded and checked). Raises
    :class:`ConfigError` when a section or key is undocumented (:func:`check_documented`)."""
    sections = SECTIONS if sections is None else sections
    defaults = load_defaults() if defaults is None else defaults
    check_documented(sections, defaults)
    lines = [
        "# Configuration reference",
        "",
        f"<!-- Generated by `{REGENERATE}` from {_SETTINGS_FILE} (the descriptions) and "
        f"{defaults_name} (the defaults). Do not edit by hand: tests/test_config_reference.py "
        "fails when this page is stale. -->",
        "",
        f"Every planner default lives once, in `{defaults_name}`; the same defaults serve every terrain "
        "of a vehicle. An experiment overrides them with dotted keys, "
        "`overrides: {cno.particles: 20, neuro.max_steps: 15}`, a sweep grids over them "
        "(`grid: {cno.particles: [5, 10, 20]}`), and `neuroplan bench --set neuro.max_steps=15` sets one "
        "for a bench. An override must have the default's type and satisfy the rule in the column "
        f"*Allowed* (integers at most {MAX_COUNT}); an unknown key or a bad value is bad input "
        "(one line on standard error, exit 2, nothing written). The horizon (h, T, Tc, Tp) and the "
        "vehicle's parameters and bounds belong to the vehicle files (`configs/vehicles/*.yaml`), "
        "overridden as `horizon.Tc`, `vehicle.…`.",
        "",
        "Units: `-` is a dimensionless number, a flag or a choice; *fraction of s_j* is relative to a "
        "velocity's scale s_j = max(\\|ν_min\\|, \\|ν_max\\|); scaled violations and tolerances are of the "
        "constraints scaled to unit size (SPEC §4.1). The column *SPEC* names the section of the "
        "specification (SPEC.md) "
        f"that describes what the key sets (also where SPEC leaves the choice to the implementer); "
        f"*{BEYOND_SPEC}* marks a setting SPEC does not describe. A planner's case identity includes "
        "the sections it reads, so changing a default changes the run ids of the cases that read it.",
        "",
    ]
    for name, cls in sections.items():
        spec, meaning = section_description(cls)
        types = get_type_hints(cls)
        heading = f"`{name}`" + (f" — SPEC {spec}" if spec != BEYOND_SPEC else f" — {BEYOND_SPEC}")
        lines += [f"## {heading}", "", meaning[0].upper() + meaning[1:].rstrip(".") + ".", "",
                  "| Key | Type | Default | Allowed | Unit | SPEC | Meaning |",
                  "|---|---|---|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            dotted, t, md = f"{name}.{f.name}", types[f.name], f.metadata
            lines.append("| " + " | ".join([
                f"`{dotted}`", _TYPE_NAMES.get(t, t.__name__), f"`{show_value(defaults[name][f.name])}`",
                _cell(allowed(dotted, t)), _cell(md["unit"]), _cell(md["spec"]), _cell(md["doc"])]) + " |")
        lines.append("")
    return "\n".join(lines)


def stale_diff(committed: str, generated: str, name: str = PAGE, limit: int = 40) -> str:
    """The first ``limit`` lines of the unified diff from the committed page to the generated one."""
    diff = list(difflib.unified_diff(committed.splitlines(), generated.splitlines(), f"{name} (committed)",
                                     f"{name} (generated)", lineterm="", n=1))
    return "\n".join(diff[:limit] + ([f"... ({len(diff) - limit} more diff lines)"] if len(diff) > limit else []))


def _page_path() -> Path:
    root = source_checkout()
    if root is None:
        raise ConfigError(PAGE, "-", "not in a source checkout: give --output")
    return root / PAGE


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m neuroplan.config.reference",
                                 description="Render the configuration reference (docs/reference/configuration.md).")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help=f"write the page ({PAGE} of the checkout, or --output)")
    mode.add_argument("--check", action="store_true", help="exit 1 when the page differs from the generated one")
    ap.add_argument("--output", type=Path, help=f"the page's path for --write and --check (default: {PAGE})")
    ap.add_argument("--defaults", type=Path, help="render this defaults file (default: configs/defaults.yaml)")
    args = ap.parse_args(argv)
    try:
        if args.defaults is not None:
            d = read_yaml(args.defaults)
            check_settings(d, args.defaults)
            page = render(defaults=d, defaults_name=str(args.defaults))
        else:
            page = render()
        if not (args.write or args.check):
            sys.stdout.write(page)
            return 0
        path = args.output if args.output is not None else _page_path()
        if args.write:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(page, encoding="utf-8")
            return 0
        committed = path.read_text(encoding="utf-8") if path.exists() else ""
        if committed != page:
            print(f"{path}: stale configuration reference: regenerate it with `{REGENERATE}`", file=sys.stderr)
            print(stale_diff(committed, page, str(path)), file=sys.stderr)
            return 1
        return 0
    except ConfigError as exc:
        print(f"neuroplan: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
