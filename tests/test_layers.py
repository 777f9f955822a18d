"""The house's layers (pyproject.toml [tool.importlinter]): imports point down the data flow.

The contracts are checked by import-linter, which reads the imports statically (grimp), and
a second test proves they can fail: a copy of the package with one upward import added (a
solver importing a planner, the verifier importing a solver, a figure importing a planner)
must break them.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter not installed (pip install -e '.[dev]')")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(cwd), "PATH": "/usr/bin:/bin"}
    return subprocess.run([str(LINT), "pyproject.toml", "--no-logo", "--no-cache"], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_contracts_are_kept():
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "3 kept, 0 broken" in out.stdout


@pytest.mark.parametrize("module, line, contract", [
    ("solvers/base.py", "from ..planners import procedure", "data flow"),
    ("verify.py", "from .solvers import cno", "verifier is independent"),
    ("plots/neurons.py", "from ..planners import common", "plots import no solver"),
    ("config/settings.py", "from ..world import geometry", "data flow"),
])
def test_an_upward_import_breaks_them(tmp_path, module, line, contract):
    shutil.copytree(ROOT / "neuroplan", tmp_path / "neuroplan", ignore=shutil.ignore_patterns("__pycache__", "_data"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "neuroplan" / module
    target.write_text(target.read_text() + f"\n{line}  # an upward import\n")
    out = _lint(tmp_path)
    assert out.returncode == 1, out.stdout
    assert "BROKEN" in out.stdout and contract in " ".join(out.stdout.split())
