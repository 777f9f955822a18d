"""The documentation's commands and names are tested (issue 39 item 4).

* The README's quick start (the shell block after ``<!-- quickstart -->``) runs as written in a
  temporary folder against the installed package (the ``neuroplan`` executable beside
  ``sys.executable``) and writes the page it names.
* Every ``neuroplan/...`` path, ``neuroplan.x.y`` module, ``make`` target and relative link
  that README.md, REPRODUCTION.md or docs/**/*.md name exists (:func:`stale_names`); a test
  shows the check failing on a doc that names a missing module.

The quick start runs through ``bash -e -x``, the block whole, not each line through its own
``bash -c``: the block writes its terrain and experiment YAML with here-documents, whose lines
are not commands on their own. ``-e`` stops at the first command that fails and ``-x`` echoes
every command before it runs, so a failure names the line; this is what a newcomer pasting the
block into a terminal gets, line after line, in one shell.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
QUICKSTART_MARK = "<!-- quickstart -->"


def doc_files(root: Path = ROOT) -> list[Path]:
    """README.md, REPRODUCTION.md and every page under docs/."""
    files = [root / "README.md", root / "REPRODUCTION.md"]
    files += sorted((root / "docs").rglob("*.md"))
    return [f for f in files if f.is_file()]


def make_targets(makefile: Path) -> set[str]:
    """The targets a Makefile defines (rule heads ``name:`` and ``.PHONY`` entries)."""
    text = makefile.read_text()
    targets = set(re.findall(r"^([A-Za-z0-9][\w.-]*)\s*:(?!=)", text, flags=re.M))
    for line in re.findall(r"^\.PHONY\s*:(.*)$", text, flags=re.M):
        targets.update(line.split())
    return targets


def _code_parts(text: str) -> list[str]:
    """The code of a Markdown text: fenced blocks, indented blocks and inline code spans."""
    parts = re.findall(r"^\s*```[^\n]*\n(.*?)^\s*```", text, flags=re.M | re.S)
    rest = re.sub(r"^\s*```[^\n]*\n.*?^\s*```", "", text, flags=re.M | re.S)
    parts += re.findall(r"`([^`\n]+)`", rest)
    prev_blank = True
    block: list[str] = []
    for line in rest.splitlines():
        if line.startswith("    ") and (block or prev_blank) and not line.lstrip().startswith(("-", "*")):
            block.append(line)
        else:
            if block:
                parts.append("\n".join(block))
            block = []
        prev_blank = not line.strip()
    if block:
        parts.append("\n".join(block))
    return parts


_PATH = re.compile(r"(?<![\w./~-])neuroplan/[\w./*-]*")
_MODULE = re.compile(r"(?<![\w./-])neuroplan(?:\.[A-Za-z_]\w*)+")
_LINK = re.compile(r"\]\(([^)\s]+)\)")
_MAKE = re.compile(r"(?:^|[\s;&|(`$])make\s+((?:[A-Z_]+=\S+\s+|-\S+\s+)*)([a-z][\w-]*)", flags=re.M)


def _module_ok(root: Path, dotted: str) -> bool:
    """``neuroplan.a.b.c``: packages down to a module file, then (at most one) attribute that
    the module or package defines or imports."""
    parts = dotted.split(".")
    here = root
    for i, name in enumerate(parts):
        if (here / name / "__init__.py").is_file():
            here = here / name
            continue
        if (here / f"{name}.py").is_file():
            rest = parts[i + 1:]
            return not rest or _defines(here / f"{name}.py", rest[0])
        # not a module: an attribute of the package reached so far
        return i > 0 and _defines(here / "__init__.py", name)
    return True


def _defines(module: Path, name: str) -> bool:
    text = module.read_text()
    return bool(re.search(rf"^\s*(?:def|class|async def)\s+{name}\b|^\s*{name}\s*[:=]|\bimport\b[^\n]*\b{name}\b"
                          rf"|^\s+{name},?\s*$|[(\s,]{name}\s*[,)]", text, flags=re.M))


def stale_names(files: list[Path], root: Path = ROOT) -> list[str]:
    """Every ``neuroplan/...`` path, ``neuroplan.x`` module name (in code), ``make`` target (in
    code) and relative Markdown link that the Markdown ``files`` name and that does not exist
    under ``root``: one line per miss, ``file: kind 'name'``. An empty list means no stale name."""
    targets = make_targets(root / "Makefile")
    misses: list[str] = []
    for f in files:
        text = f.read_text()
        where = f.relative_to(root) if f.is_relative_to(root) else f
        for m in _PATH.finditer(text):
            path = m.group(0).rstrip(".,:;")
            if "*" in path:  # a glob (neuroplan/*/): its folder must exist
                path = path.split("*")[0]
            if not (root / path).exists():
                misses.append(f"{where}: path '{path}'")
        for m in _LINK.finditer(text):
            target = m.group(1).split("#")[0]
            if target and not re.match(r"[a-z]+:", target) and not (f.parent / target).exists():
                misses.append(f"{where}: link '{m.group(1)}'")
        for code in _code_parts(text):
            for m in _MODULE.finditer(code):
                dotted = m.group(0)
                if not _module_ok(root, dotted) and not _is_entry_point_group(dotted):
                    misses.append(f"{where}: module '{dotted}'")
            for m in _MAKE.finditer(code):
                target = m.group(2)
                if target not in targets:
                    misses.append(f"{where}: make target '{target}'")
    return sorted(set(misses))


def _is_entry_point_group(dotted: str) -> bool:
    return dotted in {"neuroplan.planners", "neuroplan.solvers", "neuroplan.vehicles"}


def test_no_stale_paths_modules_or_make_targets():
    misses = stale_names(doc_files())
    assert not misses, "the docs name what does not exist:\n" + "\n".join(misses)


def test_stale_names_fails_on_a_missing_module(tmp_path):
    (tmp_path / "Makefile").write_text(".PHONY: test\ntest:\n\tpytest\n")
    (tmp_path / "neuroplan" / "sim").mkdir(parents=True)
    (tmp_path / "neuroplan" / "__init__.py").write_text("")
    (tmp_path / "neuroplan" / "sim" / "__init__.py").write_text("from .runner import Planner\n")
    (tmp_path / "neuroplan" / "sim" / "runner.py").write_text("class Planner:\n    pass\n")
    good = tmp_path / "good.md"
    good.write_text("The runner (`neuroplan/sim/runner.py`, `neuroplan.sim.runner.Planner`,\n"
                    "`neuroplan.sim.Planner`): `make test`.\n")
    assert stale_names([good], tmp_path) == []
    bad = tmp_path / "bad.md"
    bad.write_text("Procedure 1 (`neuroplan/procedure.py`), `neuroplan.sim.plant`, "
                   "`neuroplan.sim.runner.World`, `make reproduce`; the prose may make sense; [a page](gone.md).\n")
    assert stale_names([bad], tmp_path) == [
        "bad.md: link 'gone.md'",
        "bad.md: make target 'reproduce'",
        "bad.md: module 'neuroplan.sim.plant'",
        "bad.md: module 'neuroplan.sim.runner.World'",
        "bad.md: path 'neuroplan/procedure.py'",
    ]


def quickstart_block(readme: Path = ROOT / "README.md") -> str:
    """The shell block that follows the ``<!-- quickstart -->`` mark in the README."""
    text = readme.read_text()
    assert QUICKSTART_MARK in text, "README.md has no quick start mark"
    after = text.split(QUICKSTART_MARK, 1)[1]
    m = re.search(r"```(?:bash|sh|shell)\n(.*?)```", after, flags=re.S)
    assert m, "no ```bash block after the quick start mark"
    return m.group(1)


def test_quickstart_block_names_its_page():
    block = quickstart_block()
    assert re.search(r"^neuroplan report (\S+)$", block, flags=re.M)
    assert re.search(r"^# open (\S+report\.html)", block, flags=re.M)


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200


@pytest.mark.slow  # two closed-loop runs, compiled (about a minute): make test-slow, which CI runs
def test_quickstart_runs_as_written(tmp_path):
    block = quickstart_block()
    page = re.search(r"^# open (\S+report\.html)", block, flags=re.M).group(1)
    bindir = Path(sys.executable).parent
    assert (bindir / "neuroplan").is_file(), f"no neuroplan executable beside {sys.executable}"
    env = dict(os.environ, PATH=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("NEUROPLAN_JIT", None)  # as a user runs it: compiled (tests/conftest.py sets NEUROPLAN_JIT=0)
    script = tmp_path / "quickstart.sh"
    script.write_text(block)
    work = tmp_path / "work"
    work.mkdir()
    proc = subprocess.run(["bash", "-e", "-x", str(script)], cwd=work, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, f"the quick start failed (exit {proc.returncode}):\n{proc.stderr[-4000:]}"
    html = work / page
    assert html.is_file(), f"the quick start did not write {page}"
    text = html.read_text()
    assert "<html" in text.lower() and "PASS" in text
    assert str(page) in proc.stdout, f"neuroplan report did not print {page}"
    # what the README says of the output: both reach the goal, NDP passes, DSP's bounds are reported
    assert "0 failed; results: 0 missed the goal" in proc.stdout, proc.stdout[-2000:]
    assert re.search(r"-ndp-\S+\s.*\sPASS$", proc.stdout, flags=re.M), proc.stdout[-2000:]
    assert re.search(r"-dsp-\S+\s.*PASS\(bounds reported\)$", proc.stdout, flags=re.M), proc.stdout[-2000:]
    assert (work / "room.png").is_file()
