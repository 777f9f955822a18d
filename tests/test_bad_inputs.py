"""The bad-input corpus (tests/data/bad/): every bad input exits 2 with one clean stderr line.

Each experiment file of the corpus is listed in ``tests/data/bad/expected.yaml`` with a
fragment of the line ``neuroplan run FILE`` must print. The corpus is copied to a temporary
folder first and every run starts there, so nothing can be written into the repository, and
the copy's tree is compared before and after: a bad input must leave nothing behind (no
output folder, no run folder, no temporary file), wherever it would have put it.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "tests" / "data" / "bad"
EXPECTED: dict[str, str] = yaml.safe_load((CORPUS / "expected.yaml").read_text())
#: how an error line starts: "neuroplan: FILE: KEY: problem"
LINE = re.compile(r"^neuroplan: (?P<file>[^:]+): (?P<key>.+?): (?P<problem>.+)$")


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


def _tree(root: Path) -> dict[str, tuple]:
    """Every file and folder below root with its size and modification time."""
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(root))] = (p.is_dir(), st.st_size if not p.is_dir() else 0, st.st_mtime_ns)
    return out


@pytest.fixture
def corpus(tmp_path) -> Path:
    """A copy of the corpus two levels below tmp_path (escaping paths still land inside it)."""
    dest = tmp_path / "work" / "bad"
    shutil.copytree(CORPUS, dest)
    return dest


def _assert_one_clean_line(proc, fragment: str) -> re.Match:
    assert proc.returncode == 2, f"exit {proc.returncode}\nstdout: {proc.stdout}\nstderr: {proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert fragment in line, f"{fragment!r} not in {line!r}"
    m = LINE.match(line)
    assert m, f"not 'neuroplan: FILE: KEY: problem': {line!r}"
    return m


def test_corpus_index_is_complete():
    """Every experiment file of the corpus has an expected fragment, and vice versa."""
    experiments = {p.name for p in CORPUS.glob("*.yaml")
                   if p.name != "expected.yaml" and not p.name.startswith(("t_", "v_"))}
    assert experiments == set(EXPECTED)
    assert len(EXPECTED) >= 25


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_input_is_refused(corpus, name):
    before = _tree(corpus.parent.parent)
    proc = _cli("run", name, cwd=corpus)
    m = _assert_one_clean_line(proc, EXPECTED[name])
    # the line names the experiment file, or the terrain/vehicle file it references
    named = Path(m["file"])
    assert not named.is_absolute() and named.parent == Path("."), m["file"]
    assert (corpus / named).exists(), m["file"]
    if named.name != name:
        assert named.name in (corpus / name).read_text(encoding="utf-8", errors="replace"), m["file"]
    assert _tree(corpus.parent.parent) == before, "a bad input left something behind"


def test_missing_experiment_file(tmp_path):
    proc = _cli("run", "nope.yaml", cwd=tmp_path)
    _assert_one_clean_line(proc, "nope.yaml: -: file not found")
    assert not any(tmp_path.iterdir())


def test_experiment_is_a_directory(tmp_path):
    (tmp_path / "exp.yaml").mkdir()
    proc = _cli("run", "exp.yaml", cwd=tmp_path)
    _assert_one_clean_line(proc, "exp.yaml: -: is a directory")


def test_verify_missing_path(tmp_path):
    proc = _cli("verify", tmp_path / "no_such_run", cwd=tmp_path)
    m = _assert_one_clean_line(proc, "run_dir: does not exist")
    assert "no_such_run" in m["file"]
    assert not any(tmp_path.iterdir())


def test_verify_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    before = _tree(tmp_path)
    proc = _cli("verify", tmp_path / "empty", cwd=tmp_path)
    m = _assert_one_clean_line(proc, "run_dir: not a run folder")
    assert m["file"].endswith("empty")
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("terrain,fragment", [
    ("t_start_in_obstacle.yaml", "t_start_in_obstacle.yaml: starts[0]: position (2, 1.75) is inside an inflated obstacle"),
    ("t_walled_off.yaml", "t_walled_off.yaml: goal: no path from start 0"),
    ("t_self_intersecting.yaml", "t_self_intersecting.yaml: obstacles[1].polygon: self-intersecting polygon"),
    ("t_map_yaw.yaml", "t_mapserver_yaw.yaml: origin[2]: origin yaw = 0.5 rad"),
    ("t_map_start_occupied.yaml", "t_map_start_occupied.yaml: starts[0]: position (2, 1.5) is in an occupied map cell"),
    ("t_huge_box.yaml", "t_huge_box.yaml: box: the box needs a grid"),
    ("malformed_yaml.yaml", "malformed_yaml.yaml: -: invalid YAML"),
    ("no_such_terrain", "terrain: unknown terrain name 'no_such_terrain'"),
])
def test_terrain_command_bad_terrain(corpus, terrain, fragment):
    before = _tree(corpus.parent.parent)
    proc = _cli("terrain", terrain, "--vehicle", "uwv", "--out", "fig.png", cwd=corpus)
    _assert_one_clean_line(proc, fragment)
    assert _tree(corpus.parent.parent) == before


def test_terrain_command_bad_vehicle(corpus):
    proc = _cli("terrain", "quick", "--vehicle", "v_nan_bound.yaml", "--out", "fig.png", cwd=corpus)
    _assert_one_clean_line(proc, "v_nan_bound.yaml: bounds.tau_max[0]: must be finite, got nan")
    assert not (corpus / "fig.png").exists()
