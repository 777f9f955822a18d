"""Issue 38 item 1: a killed ``neuroplan sweep`` or ``neuroplan run`` leaves no process behind.

Each test starts the real command line in a session of its own, records by pid every
process of its tree while the cases run (``/proc/<pid>/task/*/children``; a pid is matched
with its start time, so a reused pid is not mistaken for a survivor), kills the driver
alone, and checks that none of them is alive 5 s later. The resumed sweep (or run) then
completes every case once: the cases finished before the kill are not rerun, the others
are written once. A failing test still kills whatever survived (``finally``).

The cases are DSP runs on terrain ``quick`` (no compile), as in tests/test_sweep.py.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from neuroplan.experiments.sweep import SWEEP_CSV
from neuroplan.results import is_complete

#: heavy (minutes on 2 cores): run by `make test-all`, left out of `make test`, which stays under 10 min
pytestmark = pytest.mark.slow

GRID6 = {"dsp.n": [5, 7], "seeds": [0, 1, 2]}
#: seconds after the kill by which every process of the tree must be gone
GRACE_S = 5.0


def _base(folder: Path, seeds: list[int]) -> Path:
    (folder / "base").mkdir(parents=True, exist_ok=True)
    base = {"experiment": "basex", "terrains": ["quick"], "vehicles": ["uwv"], "planners": ["dsp"],
            "starts": [0], "seeds": seeds, "output": "results", "overrides": {"horizon.Tp": 12.0}}
    path = folder / "base" / "exp.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


def _sweep(folder: Path) -> tuple[Path, Path]:
    _base(folder, [0])
    path = folder / "k6.yaml"
    path.write_text(yaml.safe_dump({"base": "base/exp.yaml", "grid": GRID6}, sort_keys=False))
    return path, folder / "base" / "results" / "k6"


def _runs(out: Path) -> dict[str, int]:
    """Complete run folders -> inode (a rerun replaces the folder, so its inode changes)."""
    if not out.is_dir():
        return {}
    return {p.name: p.stat().st_ino for p in out.iterdir() if p.is_dir() and is_complete(p)}


# ----------------------------------------------------------------------------- /proc
def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, start time in clock ticks) of a process, None when it does not exist."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return fields[0], int(fields[1]), int(fields[19])


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError, ValueError):
            kids += [int(c) for c in (task / "children").read_text().split()]
    return kids


def _tree(root: int) -> dict[int, int]:
    """Every live process of the tree under ``root`` (itself included): pid -> start time."""
    found: dict[int, int] = {}
    todo = [root]
    while todo:
        pid = todo.pop()
        st = _stat(pid)
        if pid in found or st is None or st[0] == "Z":
            continue
        found[pid] = st[2]
        todo += _children(pid)
    return found


def _alive(procs: dict[int, int]) -> dict[int, str]:
    """The processes of ``procs`` still alive (same pid, same start time, not a zombie) -> cmdline."""
    out = {}
    for pid, start in procs.items():
        st = _stat(pid)
        if st is not None and st[2] == start and st[0] != "Z":
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                cmd = "?"
            out[pid] = f"ppid {st[1]}: {cmd[:160]}"
    return out


def _kill_all(procs: dict[int, int]) -> None:
    for pid in _alive(procs):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


@pytest.fixture
def no_proc():
    if not Path("/proc/self/task").is_dir() or not list(Path("/proc/self/task").glob("*/children")):
        pytest.skip("needs Linux /proc/<pid>/task/<tid>/children")


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "neuroplan.cli", *map(str, args)]


def _start_and_kill(cmd: list[str], out: Path, sig: int = signal.SIGKILL, timeout_s: float = 120.0):
    """Start ``cmd`` in a session of its own, wait until a case is complete in ``out``, send
    ``sig`` to the driver only; returns (the tree's processes seen, the driver's exit status,
    survivors GRACE_S after the driver ended, stderr). Kills every survivor before it returns.
    (stderr goes to a file: a survivor would hold a pipe open for good.)"""
    env = {**os.environ, "NEUROPLAN_JIT": "0", "COLUMNS": "120"}
    err_path = out.parent / f".stderr-{os.getpid()}.txt"
    err_path.parent.mkdir(parents=True, exist_ok=True)
    err_file = err_path.open("wb")
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=err_file)
    seen: dict[int, int] = {}
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None and not _runs(out):
            seen.update(_tree(proc.pid))
            time.sleep(0.05)
        seen.update(_tree(proc.pid))
        assert proc.poll() is None, f"the command ended before the kill: {err_path.read_text(errors='replace')}"
        os.kill(proc.pid, sig)
        status = proc.wait(timeout=120)  # at once for SIGKILL; SIGTERM first writes the books
        t_end = time.monotonic()
        while time.monotonic() < t_end + GRACE_S and _alive(seen):
            time.sleep(0.1)
        time.sleep(max(0.0, t_end + GRACE_S - time.monotonic()))  # and still none at GRACE_S
        survivors = _alive(seen)
        return seen, status, survivors, err_path.read_text(errors="replace")
    finally:
        _kill_all(seen)
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        err_file.close()


def _check_resume(out: Path, before: dict[str, int], n_cases: int, resume) -> None:
    assert 1 <= len(before) < n_cases, f"the kill did not land mid-sweep ({len(before)} of {n_cases} complete)"
    assert resume() in (0, 1)
    after = _runs(out)
    assert len(after) == n_cases
    assert all(after[k] == before[k] for k in before), "a case finished before the kill was run again"
    df = pd.read_csv(out / "metrics.csv")
    assert len(df) == n_cases and df["run_id"].is_unique and set(df["run_id"]) == set(after)
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "temp entries left behind"


# ----------------------------------------------------------------------------- tests
@pytest.mark.parametrize("executor", [["--executor", "process", "-j", "2"], ["--executor", "dask", "--dask-local", "2"]],
                         ids=["process", "dask"])
def test_sigkill_sweep_leaves_no_process(tmp_path, no_proc, executor):
    """SIGKILL of ``neuroplan sweep`` (its progress bar on, as a user runs it): no process of
    the tree is alive 5 s later; the resumed sweep completes every case once."""
    if executor[1] == "dask":
        pytest.importorskip("distributed")
    from neuroplan.experiments.sweep import run_sweep

    path, out = _sweep(tmp_path)
    seen, status, survivors, err = _start_and_kill(_cli("sweep", path, *executor), out)
    assert status == -signal.SIGKILL
    helpers = len(seen) - 1
    assert helpers >= 2, f"expected the driver's worker processes in its tree, saw {seen}"
    assert not survivors, f"{len(survivors)} of {helpers} helper processes outlived the killed sweep: {survivors}"
    before = _runs(out)
    _check_resume(out, before, 6, lambda: run_sweep(path, executor="serial", quiet=True))
    df = pd.read_csv(out / SWEEP_CSV)
    assert len(df) == 6 and df["complete"].astype(bool).all()


def test_sigkill_run_leaves_no_process(tmp_path, no_proc):
    """The same for ``neuroplan run`` on a process pool."""
    from neuroplan.experiments.driver import run_experiment

    exp = _base(tmp_path, [0, 1, 2, 3])
    out = tmp_path / "base" / "results" / "basex"
    seen, status, survivors, _ = _start_and_kill(_cli("run", exp, "-j", "2"), out)
    assert status == -signal.SIGKILL
    assert len(seen) - 1 >= 2
    assert not survivors, f"helper processes outlived the killed run: {survivors}"
    _check_resume(out, _runs(out), 4, lambda: run_experiment(exp, executor="serial", quiet=True))


def test_sigterm_sweep_abandons_cases_and_keeps_its_books(tmp_path, no_proc):
    """SIGTERM: the running cases are abandoned, the bookkeeping (metrics.csv, sweep.csv) is
    written for what is complete, the exit status is 143 with a line saying so, no process
    remains; the rerun finishes the rest."""
    from neuroplan.experiments.sweep import run_sweep

    path, out = _sweep(tmp_path)
    seen, status, survivors, err = _start_and_kill(_cli("sweep", path, "--executor", "process", "-j", "2"), out,
                                                   sig=signal.SIGTERM)
    assert status == 143, err
    assert "terminated (SIGTERM)" in err
    assert not survivors, f"helper processes outlived the terminated sweep: {survivors}"
    before = _runs(out)
    df = pd.read_csv(out / SWEEP_CSV)
    assert len(df) == 6 and df["complete"].astype(bool).sum() == len(before)
    assert len(pd.read_csv(out / "metrics.csv")) == len(before)
    _check_resume(out, before, 6, lambda: run_sweep(path, executor="serial", quiet=True))


def test_worker_dies_with_its_parent(tmp_path, no_proc):
    """executors.die_with_parent: a process that armed it is killed by the kernel the moment
    its parent dies (here a parent blocked for good, killed by SIGKILL)."""
    child_code = ("import os, sys, time; from neuroplan.experiments.executors import die_with_parent; "
                  "assert die_with_parent(os.getppid()); print(os.getpid(), flush=True); time.sleep(120)")
    parent_code = (f"import subprocess, sys, time; p = subprocess.Popen([sys.executable, '-c', {child_code!r}]); "
                   "time.sleep(120)")
    parent = subprocess.Popen([sys.executable, "-c", parent_code], start_new_session=True, stdout=subprocess.PIPE)
    seen: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 60
        child = None
        while child is None and time.monotonic() < deadline:
            seen.update(_tree(parent.pid))
            ready, _, _ = select.select([parent.stdout], [], [], 0.1)
            if ready:
                child = int(parent.stdout.readline() or -1)
        assert child is not None and child > 0, "the child did not arm die_with_parent"
        seen.update(_tree(parent.pid))
        assert child in seen
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=30)
        deadline = time.monotonic() + GRACE_S
        while time.monotonic() < deadline and _alive(seen):
            time.sleep(0.05)
        assert not _alive(seen)
    finally:
        _kill_all(seen)
        with contextlib.suppress(OSError):
            os.killpg(parent.pid, signal.SIGKILL)
        parent.stdout.close()
