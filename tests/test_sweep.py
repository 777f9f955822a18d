"""`neuroplan sweep`: grid expansion, executors (serial, process, dask) agree, resume after
SIGKILL, bad input exits 2 with one line.

The cases are DSP runs on terrain `quick` with a short planning time (horizon.Tp), which
take a fraction of a second each; the grid `dsp.n: [5, 7]` x `seeds: [0, 1]` makes 4 cases.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from neuroplan.config import ConfigError
from neuroplan.experiments.sweep import SWEEP_CSV, SWEEP_PNG, TIMING_COLUMNS, load_sweep, run_sweep
from neuroplan.results import is_complete

GRID4 = {"dsp.n": [5, 7], "seeds": [0, 1]}
#: the bound on a wait for an event that a working sweep reaches within seconds (a hang fails)
HANG_S = 300.0


def _write_sweep(folder: Path, grid: dict, name: str = "s4", tp: float = 5.0, **extra) -> Path:
    """A base experiment in folder/base/ (output relative to it) and a sweep file in folder/."""
    (folder / "base").mkdir(parents=True, exist_ok=True)
    base = {"experiment": "basex", "terrains": ["quick"], "vehicles": ["uwv"], "planners": ["dsp"],
            "starts": [0], "seeds": [0], "output": "results", "overrides": {"horizon.Tp": tp}}
    (folder / "base" / "exp.yaml").write_text(yaml.safe_dump(base))
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"base": "base/exp.yaml", "grid": grid, **extra}, sort_keys=False))
    return path


def _out(folder: Path, name: str = "s4") -> Path:
    return folder / "base" / "results" / name


def _runs(out: Path) -> dict[str, int]:
    """Complete run folders -> inode (a rerun replaces the folder, so its inode changes)."""
    return {p.name: p.stat().st_ino for p in out.iterdir() if p.is_dir() and is_complete(p)}


def _numbers(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / SWEEP_CSV).drop(columns=list(TIMING_COLUMNS))


def _expected_rc(out: Path) -> int:
    """0 when every case ran (a missed goal is a result, SPEC §9 rev. 2), else 1."""
    return 0 if pd.read_csv(out / SWEEP_CSV)["complete"].astype(bool).all() else 1


@pytest.fixture(scope="module")
def serial_sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("serial")
    path = _write_sweep(folder, GRID4)
    rc = run_sweep(path, executor="serial", quiet=True)
    return folder, path, rc


@pytest.mark.slow  # sweeps of closed-loop cases: make test-slow (CI runs it after make test)
def test_sweep_layout(serial_sweep):
    folder, path, rc = serial_sweep
    out = _out(folder)
    assert rc == _expected_rc(out)
    base, points, name = load_sweep(path)
    assert name == "s4" and base.name == "s4"
    assert points == [{"dsp.n": 5, "seeds": 0}, {"dsp.n": 5, "seeds": 1}, {"dsp.n": 7, "seeds": 0}, {"dsp.n": 7, "seeds": 1}]
    runs = _runs(out)
    assert len(runs) == 4
    df = pd.read_csv(out / SWEEP_CSV)
    assert list(df.columns[:3]) == ["run_id", "dsp.n", "seeds"]
    assert set(df["run_id"]) == set(runs) and df["complete"].all()
    assert list(df["dsp.n"]) == [5, 5, 7, 7] and list(df["seeds"]) == [0, 1, 0, 1]
    assert (df["seeds"] == df["seed"]).all()
    for _, row in df.iterrows():
        cfg = yaml.safe_load((out / row["run_id"] / "config.yaml").read_text())
        assert cfg["experiment"] == "s4" and cfg["dsp"]["n"] == row["dsp.n"] and cfg["horizon"]["Tp"] == 5.0
    assert (out / SWEEP_PNG).stat().st_size > 1000
    assert len(pd.read_csv(out / "metrics.csv")) == 4
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


@pytest.mark.slow  # sweeps of closed-loop cases: make test-slow (CI runs it after make test)
def test_sweep_resumes_and_force_reruns(serial_sweep):
    folder, path, rc = serial_sweep
    out = _out(folder)
    before = _runs(out)
    assert run_sweep(path, executor="serial", quiet=True) == rc
    assert _runs(out) == before  # complete cases skipped
    numbers = _numbers(out)
    assert run_sweep(path, executor="serial", force=True, quiet=True) == rc
    after = _runs(out)
    assert set(after) == set(before) and all(after[k] != before[k] for k in before)
    pd.testing.assert_frame_equal(_numbers(out), numbers)


@pytest.mark.slow  # sweeps of closed-loop cases: make test-slow (CI runs it after make test)
@pytest.mark.parametrize("executor,options", [("process", {"jobs": 2}), ("dask", {"dask_local": 2})])
def test_executors_agree(serial_sweep, tmp_path, executor, options):
    if executor == "dask":
        pytest.importorskip("distributed")
    folder, _, _ = serial_sweep
    path = _write_sweep(tmp_path, GRID4)
    rc = run_sweep(path, executor=executor, quiet=True, **options)
    out, ref = _out(tmp_path), _out(folder)
    assert rc == _expected_rc(out)
    pd.testing.assert_frame_equal(_numbers(out), _numbers(ref))
    for rid in _runs(ref):
        assert (out / rid / "trajectory.csv").read_bytes() == (ref / rid / "trajectory.csv").read_bytes()


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.mark.slow  # sweeps of closed-loop cases: make test-slow (CI runs it after make test)
def test_sigkill_mid_sweep_then_resume(tmp_path):
    grid = {"dsp.n": [5, 7], "seeds": [0, 1, 2, 3]}
    killed_dir, clean_dir = tmp_path / "killed", tmp_path / "clean"
    path = _write_sweep(killed_dir, grid, name="k8", tp=12.0)
    out = _out(killed_dir, "k8")
    code = f"import sys; from neuroplan.experiments.sweep import run_sweep; sys.exit(run_sweep({str(path)!r}, jobs=2, quiet=True))"
    env = {**os.environ, "NEUROPLAN_JIT": "0"}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # The waits below wait for events (the first case complete; every worker gone) and only bound
    # a hang: no working sweep comes near them, however loaded the machine (the kill lands on the
    # event, not at a time). The kill lands mid-sweep by construction: it follows the first
    # complete case within a poll (20 ms), when 7 of the 8 cases are not complete.
    try:
        deadline = time.monotonic() + HANG_S
        while time.monotonic() < deadline and proc.poll() is None and not (out.is_dir() and _runs(out)):
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)  # the driver only: its workers must notice and stop
        proc.wait()
        deadline = time.monotonic() + HANG_S
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            pytest.fail("workers of the killed sweep are still running")
    finally:
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.stderr.close()
    before = _runs(out)
    assert 1 <= len(before) < 8, "the kill did not land mid-sweep"
    # leftovers of a killed writer: a half-built run folder and a half-written temp file
    dead = _dead_pid()
    (out / f".quick-uwv-dsp-s0-seed3-0123456789.tmp-{dead}").mkdir()
    (out / f".quick-uwv-dsp-s0-seed3-0123456789.tmp-{dead}" / "config.yaml").write_text("half")
    (out / f".sweep.csv.tmp-{dead}-1").write_text("half")

    rc = run_sweep(path, executor="serial", quiet=True)
    after = _runs(out)
    assert len(after) == 8 and all(after[k] == before[k] for k in before)  # finished cases not rerun
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]
    assert len(pd.read_csv(out / "metrics.csv")) == 8

    clean = _write_sweep(clean_dir, grid, name="k8", tp=12.0)
    assert run_sweep(clean, executor="serial", quiet=True) == rc
    pd.testing.assert_frame_equal(_numbers(out), _numbers(_out(clean_dir, "k8")))


def _sweep_cli(*args):
    from neuroplan import cli

    names = {c.name or c.callback.__name__ for c in cli.app.registered_commands}
    assert "sweep" in names
    module = ["neuroplan.cli", "sweep"]
    env = {**os.environ, "NEUROPLAN_JIT": "0"}
    return subprocess.run([sys.executable, "-m", *module, *map(str, args)], capture_output=True, text=True, env=env)


def test_bad_sweep_key_exits_2_with_one_line(tmp_path):
    path = _write_sweep(tmp_path, {"cno.partcles": [5, 10]}, name="bad")
    proc = _sweep_cli(path, "--executor", "serial")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert str(path) in lines[0] and "grid.cno.partcles" in lines[0] and "unknown key" in lines[0]
    assert not (tmp_path / "base" / "results").exists()


@pytest.mark.parametrize("grid,extra,key", [
    ({"speed": [1]}, {}, "grid.speed"),
    ({"cno.particles": ["many"]}, {}, "grid.cno.particles"),
    ({"starts": [0, 3]}, {}, "grid.starts"),
    ({"terrains": ["quick", "nowhere"]}, {}, "grid.terrains"),
    ({"horizon.T": [2.05]}, {}, "grid.horizon.T"),
    ({"dsp.n": 5}, {}, "grid.dsp.n"),
    ({"dsp.n": [5, 5]}, {}, "grid"),
    ({"dsp.n": [5]}, {"output": "x"}, "output"),
])
def test_bad_sweeps_name_the_key(tmp_path, grid, extra, key):
    path = _write_sweep(tmp_path, grid, name="bad", **extra)
    with pytest.raises(ConfigError) as err:
        run_sweep(path, executor="serial", quiet=True)
    assert err.value.key == key and err.value.file == str(path)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "base" / "results").exists()


def test_executor_options_are_checked(tmp_path, monkeypatch):
    from neuroplan.experiments.executors import SerialExecutor, make_executor

    path = _write_sweep(tmp_path, {"dsp.n": [5]}, name="opts")
    for kwargs, key in (({"executor": "threads"}, "--executor"), ({"scheduler": "tcp://localhost:1"}, "--scheduler"),
                        ({"executor": "serial", "dask_local": 2}, "--dask-local"), ({"jobs": 0}, "--jobs")):
        with pytest.raises(ConfigError) as err:
            run_sweep(path, quiet=True, **kwargs)
        assert err.value.key == key
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if dask were not installed
    with pytest.raises(ConfigError, match="dask is not installed") as err:
        run_sweep(path, executor="dask", dask_local=2, quiet=True)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "base" / "results").exists()
    with make_executor("serial") as ex:
        assert isinstance(ex, SerialExecutor)
        assert ex.submit(pow, 2, 10).result() == 1024
        assert isinstance(ex.submit(int, "x").exception(), ValueError)
