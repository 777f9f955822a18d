"""The configuration reference (docs/reference/configuration.md) and the descriptions it is made of.

* every section and key of configs/defaults.yaml has a description: meaning, unit ("-" where
  dimensionless) and SPEC section (or "beyond SPEC"), and the section's docstring its own;
* the committed page is the generated one (a stale page fails, naming the command that
  regenerates it);
* the checker is a function: on settings with an undocumented field, a half-described one,
  a defaults file with a key the settings do not declare, it reports them, and the generator
  refuses them (one line on stderr, exit 2);
* the descriptions are no defaults: the dataclasses still have none.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from neuroplan.config import ConfigError
from neuroplan.config.reference import (
    PAGE,
    REGENERATE,
    check_documented,
    render,
    section_description,
    stale_diff,
    undocumented,
)
from neuroplan.config.settings import BEYOND_SPEC, SECTIONS, described, load_defaults

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args):
    env = {**os.environ, "NEUROPLAN_JIT": "0"}
    return subprocess.run([sys.executable, "-m", "neuroplan.config.reference", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)


def _with_field(section: str, name: str, t: type, f=None, doc: str | None = None) -> dict[str, type]:
    """SECTIONS with the dataclass of ``section`` extended by a field ``name`` (``f``: its
    dataclasses.field, none = undocumented) and, given ``doc``, another docstring."""
    cls = SECTIONS[section]
    fields = [(x.name, cls.__annotations__[x.name], x) for x in dataclasses.fields(cls)]
    new = dataclasses.make_dataclass(cls.__name__, fields + [(name, t) if f is None else (name, t, f)], frozen=True)
    new.__doc__ = cls.__doc__ if doc is None else doc
    return {**SECTIONS, section: new}


def _defaults_with(section: str, key: str, value) -> dict:
    d = load_defaults()
    d[section] = {**d[section], key: value}
    return d


# ----------------------------------------------------------------------------- main's settings
def test_every_key_and_section_is_documented():
    problems = undocumented(SECTIONS, load_defaults())
    assert problems == [], "undocumented settings:\n" + "\n".join(problems)


def test_every_description_is_explicit():
    """What test_every_key_and_section_is_documented relies on, spelled out key by key."""
    defaults = load_defaults()
    assert set(defaults) == set(SECTIONS)
    n = 0
    for name, cls in SECTIONS.items():
        spec, meaning = section_description(cls)
        assert spec.startswith("§") or spec == BEYOND_SPEC, name
        assert meaning.strip(), name
        assert {f.name for f in dataclasses.fields(cls)} == set(defaults[name]), name
        for f in dataclasses.fields(cls):
            md = f.metadata
            assert md["doc"].strip() and md["unit"].strip(), f"{name}.{f.name}"
            assert md["spec"] == BEYOND_SPEC or md["spec"].startswith("§"), f"{name}.{f.name}"
            n += 1
    assert n == sum(len(v) for v in defaults.values()) > 80


def test_known_descriptions():
    """The keys the issue names: ipopt.form's two forms, bound_margin called a relaxation."""
    fields = {f.name: f.metadata for f in dataclasses.fields(SECTIONS["ipopt"])}
    assert "stagewise" in fields["form"]["doc"] and "single" in fields["form"]["doc"]
    bm = {f.name: f.metadata for f in dataclasses.fields(SECTIONS["problem"])}["bound_margin"]
    assert "relaxation of SPEC" in bm["doc"] and "unfinished" in bm["doc"]


def test_descriptions_are_not_defaults():
    """The dataclasses still hold no default values: configs/defaults.yaml is the only source."""
    for name, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            assert f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING, f"{name}.{f.name}"
        with pytest.raises(TypeError):
            cls()


def test_committed_page_is_current():
    page = ROOT / PAGE
    assert page.exists(), f"{PAGE} is missing: generate it with `{REGENERATE}`"
    committed, generated = page.read_text(encoding="utf-8"), render()
    assert committed == generated, (f"{PAGE} is stale: regenerate it with `{REGENERATE}`\n"
                                    + stale_diff(committed, generated))


def test_page_has_every_key_with_its_default():
    page = (ROOT / PAGE).read_text(encoding="utf-8")
    for name, sec in load_defaults().items():
        assert f"## `{name}`" in page
        for key in sec:
            assert f"| `{name}.{key}` |" in page, f"{name}.{key}"
    assert "| `cno.particles` | int | `10` | ≥ 1 | models |" in page
    assert "| `ipopt.form` | str | `stagewise` | stagewise, single |" in page


def test_page_markdown_is_plain():
    """No relative links (mkdocs --strict resolves them), every table row with its 7 cells."""
    page = (ROOT / PAGE).read_text(encoding="utf-8")
    assert "](" not in page
    for line in page.splitlines():
        if line.startswith("| `"):
            cells = line.replace("\\|", "").split("|")
            assert len(cells) == 9, line


# ----------------------------------------------------------------------------- the checker on other inputs
def test_undocumented_field_fails():
    sections = _with_field("problem", "new_key", float)
    defaults = _defaults_with("problem", "new_key", 1.0)
    assert "problem.new_key: no description (doc, unit, spec): give the field described(unit, spec, doc)" \
        in undocumented(sections, defaults)
    assert not any(p.startswith("problem.new_key") for p in undocumented(SECTIONS, load_defaults()))
    with pytest.raises(ConfigError, match=r"^neuroplan/config/settings\.py: problem\.new_key: no description"):
        render(sections, defaults)
    with pytest.raises(ConfigError, match=r"problem\.new_key: no description"):
        check_documented(sections, defaults)


def test_half_described_field_fails():
    sections = _with_field("cno", "new_key", int, dataclasses.field(metadata={"doc": "a count", "unit": " "}))
    assert "cno.new_key: no description (unit, spec): give the field described(unit, spec, doc)" \
        in undocumented(sections)
    bad_spec = _with_field("cno", "new_key", int, described("-", "see SPEC", "a count"))
    assert "cno.new_key: no description (spec): give the field described(unit, spec, doc)" in undocumented(bad_spec)
    ok = _with_field("cno", "new_key", int, described("-", BEYOND_SPEC, "a count"))
    assert undocumented(ok) == undocumented(SECTIONS)
    assert "| `cno.new_key` | int | `7` | ≥ 0 | - | beyond SPEC | a count |" in render(ok, _defaults_with("cno", "new_key", 7))


def test_undocumented_section_fails():
    sections = _with_field("dsp", "new_key", bool, described("-", "§4.4", "a flag"), doc="The sampling baseline.")
    assert "dsp: the section's docstring does not start with 'SPEC §N: meaning' (or 'Beyond SPEC: meaning')" \
        in undocumented(sections)
    assert not any(p.startswith("dsp:") for p in undocumented(SECTIONS))


def test_defaults_key_not_declared_fails():
    defaults = _defaults_with("geometry", "new_key", 0.5)
    assert "geometry.new_key: in the defaults but not declared in neuroplan/config/settings.py" \
        in undocumented(SECTIONS, defaults)
    with pytest.raises(ConfigError, match=r"geometry\.new_key: in the defaults but not declared"):
        render(SECTIONS, defaults)
    missing = load_defaults()
    del missing["fatrop"]["tol"]
    assert "fatrop.tol: declared in neuroplan/config/settings.py but not in the defaults" \
        in undocumented(SECTIONS, missing)
    extra_section = {**load_defaults(), "newsection": {"a": 1}}
    assert "newsection: a section of the defaults that neuroplan/config/settings.py does not declare" \
        in undocumented(SECTIONS, extra_section)


def test_stale_page_is_reported():
    page = render()
    stale = page.replace("| `cno.particles` | int | `10` |", "| `cno.particles` | int | `12` |")
    diff = stale_diff(stale, page)
    assert "-| `cno.particles` | int | `12` |" in diff and "+| `cno.particles` | int | `10` |" in diff


# ----------------------------------------------------------------------------- the command
def test_cli_check_and_write(tmp_path):
    out = tmp_path / "configuration.md"
    r = _cli("--check", "--output", out)
    assert r.returncode == 1 and REGENERATE in r.stderr
    r = _cli("--write", "--output", out)
    assert r.returncode == 0, r.stderr
    assert out.read_text(encoding="utf-8") == (ROOT / PAGE).read_text(encoding="utf-8")
    assert _cli("--check", "--output", out).returncode == 0
    out.write_text(out.read_text(encoding="utf-8").replace("`stagewise`", "`single`"), encoding="utf-8")
    r = _cli("--check", "--output", out)
    assert r.returncode == 1
    assert r.stderr.splitlines()[0] == f"{out}: stale configuration reference: regenerate it with `{REGENERATE}`"


def test_cli_refuses_a_defaults_file_with_an_extra_key(tmp_path):
    d = load_defaults()
    d["problem"]["new_key"] = 1.0
    bad = tmp_path / "defaults.yaml"
    bad.write_text(yaml.safe_dump(d), encoding="utf-8")
    r = _cli("--defaults", bad)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == [f"neuroplan: {bad}: problem.new_key: unknown key (allowed: "
                                     + ", ".join(f.name for f in dataclasses.fields(SECTIONS["problem"])) + ")"]
    good = tmp_path / "good.yaml"
    d["problem"].pop("new_key")
    d["cno"]["particles"] = 12
    good.write_text(yaml.safe_dump(d), encoding="utf-8")
    r = _cli("--defaults", good)
    assert r.returncode == 0, r.stderr
    assert "| `cno.particles` | int | `12` |" in r.stdout
