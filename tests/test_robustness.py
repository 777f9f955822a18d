"""neuroplan robustness (issue 37 item 5): the per-magnitude table and figure of a sweep over
one disturbance, from run folders (synthetic ones here: config.yaml, metrics.json, COMPLETE)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from neuroplan.config import ConfigError
from neuroplan.plots.robustness import ROBUSTNESS_CSV, cvar_low, robustness_command, run_kinds


def _run(folder: Path, name: str, planner: str, plant: dict | None, success: bool, clearance: float,
         arrival: float | None, tp: float = 120.0, status: str | None = None) -> None:
    d = folder / name
    d.mkdir(parents=True)
    cfg = {"run": {"terrain": "a", "vehicle": "asv", "planner": planner, "start": 0, "seed": 0},
           "horizon": {"h": 0.3, "T": 6.0, "Tc": 1.5, "Tp": tp}}
    if plant is not None:
        cfg["plant"] = plant
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    met = {"success": success, "arrival_time_s": arrival, "min_clearance_m": clearance, "collided": clearance < 0}
    if status:
        met["status"] = status
    (d / "metrics.json").write_text(json.dumps(met))
    (d / "COMPLETE").write_text("complete\n")


def test_cvar_is_the_mean_of_the_worst_tenth():
    v = np.arange(1.0, 21.0)  # 20 values: the worst 10 % are the two smallest
    assert cvar_low(v) == 1.5
    assert cvar_low(np.array([3.0, np.nan, 1.0])) == 1.0
    assert math.isnan(cvar_low(np.array([np.nan])))


def test_kinds_and_magnitudes():
    assert run_kinds(None) == {}
    assert run_kinds({"current": {"speed": 0.1, "direction": 0.0, "sigma": 0.0, "tau": 10.0}}) == {"current": 0.1}
    assert run_kinds({"mismatch": {"m11": 1.2, "m22": 1.2}}) == {"mismatch": pytest.approx(1.2)}


def test_table_keeps_failures_and_counts_collisions(tmp_path):
    exp = tmp_path / "current"
    cur = {"speed": 0.1, "direction": 1.57, "sigma": 0.0, "tau": 10.0}
    # magnitude 0 (no plant section: the model): both arrive
    _run(exp, "r0-ndp", "ndp", None, True, 0.05, 40.0)
    _run(exp, "r0-dsp", "dsp", None, True, 0.02, 60.0)
    # magnitude 0.1: NDP fails without colliding (arrival counts as Tp), DSP collides
    _run(exp, "r1-ndp", "ndp", {"current": cur}, False, 0.01, None)
    _run(exp, "r1-dsp", "dsp", {"current": cur}, False, -0.03, None)
    # an unreachable case is a failure too
    _run(exp, "r2-ndp", "ndp", {"current": cur}, False, float("nan"), None, status="unreachable")
    (table,) = robustness_command([exp])
    assert (exp / ROBUSTNESS_CSV).exists() and (exp / "figures" / "robustness.png").stat().st_size > 1000
    t = pd.read_csv(exp / ROBUSTNESS_CSV)
    assert set(t["magnitude"]) == {0.0, 0.1}
    ndp1 = t[(t.planner == "ndp") & (t.magnitude == 0.1)].iloc[0]
    assert ndp1["runs"] == 2 and ndp1["successes"] == 0 and ndp1["arrival_median_s"] == 120.0
    assert 0.0 <= ndp1["success_lo"] <= ndp1["success_rate"] <= ndp1["success_hi"] <= 1.0
    dsp1 = t[(t.planner == "dsp") & (t.magnitude == 0.1)].iloc[0]
    assert dsp1["collisions"] == 1 and dsp1["clearance_cvar10_m"] == pytest.approx(-0.03)
    ndp0 = t[(t.planner == "ndp") & (t.magnitude == 0.0)].iloc[0]
    assert ndp0["success_rate"] == 1.0 and ndp0["arrival_median_s"] == 40.0
    assert len(table) == 4


def test_a_folder_of_two_disturbances_is_refused(tmp_path):
    exp = tmp_path / "mixed"
    _run(exp, "a", "ndp", {"current": {"speed": 0.1, "direction": 0.0, "sigma": 0.0, "tau": 10.0}}, True, 0.1, 30.0)
    _run(exp, "b", "ndp", {"noise": {"position": 0.01, "heading": 0.0, "velocity": 0.0}}, True, 0.1, 30.0)
    with pytest.raises(ConfigError, match="exactly one disturbance"):
        robustness_command([exp])
    assert not (exp / ROBUSTNESS_CSV).exists()
    with pytest.raises(ConfigError, match="complete runs"):
        robustness_command([tmp_path / "missing"])
