"""neuroplan index: the SQLite results store (issue 35, SPEC §12). Run folders are copies of
committed paper runs in tmp_path (results/paper itself is only read)."""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from neuroplan.cli import app
from neuroplan.results.store import RUN_COLUMNS, read_record

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "results" / "paper"
PREFIXES = ("a-uwv-ndp-s0", "a-uwv-dsp-s0", "a-asv-ndp-s1", "a-asv-dsp-s1", "d-asv-ndp-s0", "d-asv-dsp-s0")


def _cli(*args):
    """The command in-process (typer's runner: exit code, stdout and stderr apart); one test
    runs it as a process too."""
    res = CliRunner().invoke(app, [str(a) for a in args])
    return SimpleNamespace(returncode=res.exit_code, stdout=res.stdout, stderr=res.stderr, exception=res.exception)


def _process(*args):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def _copy_runs(dst: Path, prefixes=PREFIXES) -> list[Path]:
    dst.mkdir(parents=True, exist_ok=True)
    out = []
    for rd in sorted(PAPER.iterdir()):
        if rd.is_dir() and rd.name.startswith(prefixes) and (rd / "COMPLETE").is_file():
            shutil.copytree(rd, dst / rd.name, ignore=shutil.ignore_patterns("*.gif", "*.mp4", "plans.npz",
                                                                             "neurons.npz"))
            out.append(dst / rd.name)
    assert len(out) == len(prefixes)
    return out


@pytest.fixture(scope="module")
def exp(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("store") / "paper"
    _copy_runs(d)
    return d


def _dump(db: Path) -> dict:
    con = sqlite3.connect(db)
    try:
        cols = [n for n, _ in RUN_COLUMNS if n != "indexed_at"]
        return {"runs": con.execute(f"SELECT {', '.join(cols)} FROM runs ORDER BY run_uid").fetchall(),
                "metrics": con.execute("SELECT * FROM metrics ORDER BY run_uid, name").fetchall(),
                "steps": con.execute("SELECT * FROM steps ORDER BY run_uid, step").fetchall()}
    finally:
        con.close()


def test_index_then_compare_db_gives_the_folders_numbers_and_is_idempotent(exp, tmp_path):
    db = tmp_path / "store.sqlite"
    res = _cli("index", exp, "--db", db)
    assert res.returncode == 0, res.stderr
    assert "6 runs" in res.stdout and res.stderr == ""
    first = _dump(db)
    assert len(first["runs"]) == 6
    n_rows = sum(len(pd.read_csv(rd / "steps.csv")) for rd in exp.iterdir())
    assert len(first["steps"]) == n_rows
    assert _cli("index", exp, "--db", db).returncode == 0
    assert _dump(db) == first  # indexing again changes nothing
    a, b = tmp_path / "folders", tmp_path / "store"
    r1 = _cli("compare", exp, "--baseline", "dsp", "--by", "vehicle", "--out", a, "--resamples", "2000")
    r2 = _cli("compare", "--db", db, "--baseline", "dsp", "--by", "vehicle", "--out", b, "--resamples", "2000")
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    assert (a / "compare.csv").read_bytes() == (b / "compare.csv").read_bytes()
    assert r1.stdout.splitlines()[:4] == r2.stdout.splitlines()[:4]
    t = pd.read_csv(a / "compare.csv")
    assert list(t["group"]) == ["vehicle=asv", "vehicle=uwv"] and list(t["pairs"]) == [2, 1]


def test_store_rows_hold_identity_metrics_and_steps(exp, tmp_path):
    db = tmp_path / "s.sqlite"
    assert _cli("index", exp, "--db", db).returncode == 0
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    rd = sorted(exp.glob("a-uwv-ndp-s0-*"))[0]
    row = con.execute("SELECT * FROM runs WHERE run_id = ?", (rd.name,)).fetchone()
    m = json.loads((rd / "metrics.json").read_text())
    assert (row["experiment"], row["terrain"], row["vehicle"], row["planner"], row["start"], row["seed"]) == \
        ("paper", "a", "uwv", "ndp", 0, 0)
    assert row["arrival_time_s"] == m["arrival_time_s"] and row["solve_time_p95_s"] == m["solve_time_p95_s"]
    assert row["plant_key"] == "nominal" and len(row["terrain_hash"]) == 64 and len(row["settings_hash"]) == 64
    assert row["code_commit"] is None or len(row["code_commit"]) == 40
    assert row["top_speed_m_s"] == pytest.approx(0.5)  # r * omega_max = 0.05 * 10
    assert row["t_opt_s"] == pytest.approx(row["grid_path_length_m"] / 0.5)
    assert row["barn_score"] == pytest.approx(row["t_opt_s"] / min(max(m["arrival_time_s"], 4 * row["t_opt_s"]),
                                                                    8 * row["t_opt_s"]))
    metrics = dict(con.execute("SELECT name, value FROM metrics WHERE run_uid = ?", (row["run_uid"],)).fetchall())
    assert metrics["n_steps"] == m["n_steps"] and metrics["min_clearance_m"] == m["min_clearance_m"]
    steps = pd.read_csv(rd / "steps.csv")
    got = con.execute("SELECT t, phase, solve_time_s FROM steps WHERE run_uid = ? ORDER BY step",
                      (row["run_uid"],)).fetchall()
    assert [g[0] for g in got] == list(steps["t"]) and [g[1] for g in got] == list(steps["phase"])
    tc = row["tc_s"]
    plan = steps[steps["phase"] != "hold"]
    assert row["planning_steps"] == len(plan) and row["deadline_misses"] == int((plan["solve_time_s"] > tc).sum())
    # the world's name does not enter the pairing: the same terrain renamed hashes the same
    asv = con.execute("SELECT terrain_hash FROM runs WHERE terrain = 'a' AND vehicle = 'asv'").fetchall()
    assert {h[0] for h in asv} == {row["terrain_hash"]}
    con.close()


def test_bad_folders_are_named_and_skipped_the_good_ones_written(tmp_path):
    exp = tmp_path / "mixed"
    runs = _copy_runs(exp, PREFIXES[:4])
    trunc, nometrics = runs[1], runs[2]
    data = (trunc / "steps.csv").read_bytes()
    (trunc / "steps.csv").write_bytes(data[: len(data) // 2 - 7])  # cut mid-line
    (nometrics / "metrics.json").unlink()
    (exp / "foreign").mkdir()
    (exp / "foreign" / "notes.txt").write_text("not a run\n")
    unfinished = exp / "a-uwv-ndp-s9-seed0-0000000000"
    unfinished.mkdir()
    (unfinished / "config.yaml").write_text("experiment: x\n")
    db = tmp_path / "s.sqlite"
    res = _process("index", exp, "--db", db)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 4
    assert any(trunc.name in e and "steps.csv" in e and "corrupt" in e for e in err)
    assert any(nometrics.name in e and "metrics.json" in e and "corrupt" in e for e in err)
    assert any("foreign" in e and "COMPLETE" in e for e in err)
    assert any(unfinished.name in e for e in err)
    con = sqlite3.connect(db)
    ids = {r[0] for r in con.execute("SELECT run_id FROM runs")}
    con.close()
    assert ids == {runs[0].name, runs[3].name}
    # a corrupt metrics.json (bad JSON) is named too
    (runs[3] / "metrics.json").write_text('{"success": tru')
    res = _cli("index", exp, "--db", tmp_path / "t.sqlite")
    assert res.returncode == 0 and runs[3].name in res.stderr and "cannot read JSON" in res.stderr


def test_db_that_is_a_folder_or_not_sqlite_is_one_line_exit_2(exp, tmp_path):
    folder = tmp_path / "dbdir"
    folder.mkdir()
    res = _cli("index", exp, "--db", folder)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "directory" in res.stderr
    assert list(folder.iterdir()) == []
    text = tmp_path / "notes.sqlite"
    text.write_text("this is not a database\n" * 10)
    before = text.read_bytes()
    for cmd in (["index", exp, "--db", text], ["compare", "--db", text, "--baseline", "dsp", "--out", tmp_path / "o"]):
        res = _process(*cmd)
        assert res.returncode == 2, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1 and "not a SQLite" in res.stderr
        assert "Traceback" not in res.stderr
    assert text.read_bytes() == before and not (tmp_path / "o").exists()
    other = tmp_path / "other.sqlite"  # a SQLite file of someone else's: left alone
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    before = other.read_bytes()
    res = _cli("index", exp, "--db", other)
    assert res.returncode == 2 and "not a neuroplan results store" in res.stderr and other.read_bytes() == before
    res = _cli("compare", "--db", tmp_path / "missing.sqlite", "--baseline", "dsp")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    res = _cli("index", tmp_path / "no-such-folder", "--db", tmp_path / "new.sqlite")
    assert res.returncode == 2 and not (tmp_path / "new.sqlite").exists()


def test_unreachable_run_is_a_failure_at_tp_and_plant_npz_keys_the_pair(tmp_path):
    exp = tmp_path / "e"
    dsp, ndp = _copy_runs(exp, ("a-uwv-ndp-s0", "a-uwv-dsp-s0"))  # sorted by name
    assert "-dsp-" in dsp.name and "-ndp-" in ndp.name
    # an unreachable case of issue 38: config, metrics.json with its status, no trajectory or steps
    unr = exp / "u-uwv-ndp-s0-seed0-1111111111"
    unr.mkdir()
    cfg = (ndp / "config.yaml").read_text().replace("name: a\n", "name: u\n").replace("terrain: a,", "terrain: u,")
    cfg = cfg.replace("goal: [9.0, 1.5, 0.0]", "goal: [9.0, 1.6, 0.0]")
    (unr / "config.yaml").write_text(cfg)
    (unr / "metrics.json").write_text(json.dumps({"status": "unreachable", "success": False, "arrival_time_s": None,
                                                  "planner": "ndp", "terrain": "u"}))
    (unr / "COMPLETE").write_text("complete\n")
    # as issue 38's driver writes it: steps.csv with no rows (trajectory.csv, its one row, is not read)
    (unr / "steps.csv").write_text((ndp / "steps.csv").read_text().splitlines()[0] + "\n")
    rec = read_record(unr)
    assert len(rec.steps) == 0 and rec.row["planning_steps"] == 0
    assert rec.row["status"] == "unreachable" and rec.row["success"] == 0
    assert rec.row["arrival_or_tp_s"] == 120.0 and rec.row["barn_score"] == 0.0
    # the DSP run of the same unreachable world pairs with it
    unr_d = exp / "u-uwv-dsp-s0-seed0-2222222222"
    shutil.copytree(unr, unr_d)
    (unr_d / "config.yaml").write_text(cfg.replace("planner: ndp", "planner: dsp"))
    (unr_d / "metrics.json").write_text(json.dumps({"status": "unreachable", "success": False}))
    # a disturbed copy of the DSP run: its plant.npz makes it another pair
    dist = exp / (dsp.name[:-1] + "x")
    shutil.copytree(dsp, dist)
    np.savez(dist / "plant.npz", w=np.arange(3.0))
    assert read_record(dist).row["plant_key"] == hashlib.sha256((dist / "plant.npz").read_bytes()).hexdigest()
    db = tmp_path / "s.sqlite"
    assert _cli("index", exp, "--db", db).returncode == 0
    res = _cli("compare", "--db", db, "--baseline", "dsp", "--out", tmp_path / "o", "--resamples", "500")
    assert res.returncode == 0, res.stderr
    t = pd.read_csv(tmp_path / "o" / "compare.csv").iloc[0]
    assert (t["runs"], t["baseline_runs"], t["pairs"]) == (2, 3, 2)
    assert t["success_rate"] == pytest.approx(0.5)  # the unreachable world counts as a failure
    m_ndp = json.loads((ndp / "metrics.json").read_text())
    m_dsp = json.loads((dsp / "metrics.json").read_text())
    assert t["arrival_ratio_median"] == pytest.approx(np.median([m_ndp["arrival_time_s"] / m_dsp["arrival_time_s"],
                                                                 1.0]))
