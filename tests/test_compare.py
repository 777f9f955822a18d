"""neuroplan compare (issue 35, SPEC §12): known answers of every statistic, failures kept,
pairing by content, and the command on the committed paper runs (read-only)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from math import comb
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from neuroplan.cli import app
from neuroplan.plots.compare import (
    TABLE_COLUMNS,
    arm_labels,
    bootstrap_median_ci,
    compare_command,
    compare_frames,
    holm,
    mcnemar_exact,
    report_section,
    wilcoxon_p,
    wilson_interval,
)
from neuroplan.results.store import barn_score

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "results" / "paper"


def _cli(*args):
    """The command in-process (typer's runner: exit code, stdout and stderr apart); one test
    runs it as a process too."""
    res = CliRunner().invoke(app, [str(a) for a in args])
    return SimpleNamespace(returncode=res.exit_code, stdout=res.stdout, stderr=res.stderr, exception=res.exception)


def _process(*args):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


# ----------------------------------------------------------------------------- statistics
def test_wilson_matches_the_formula():
    z = 1.959963984540054
    for k, n in ((7, 10), (0, 5), (5, 5), (13, 40)):
        centre = (k + z * z / 2) / (n + z * z)
        half = z / (n + z * z) * math.sqrt(k * (n - k) / n + z * z / 4)
        lo, hi = wilson_interval(k, n)
        assert lo == pytest.approx(max(0.0, centre - half), abs=1e-12)
        assert hi == pytest.approx(min(1.0, centre + half), abs=1e-12)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_mcnemar_exact_is_the_binomial_tail_of_the_discordant_pairs():
    # b = 1, c = 7: p = 2 * (C(8,0) + C(8,1)) / 2^8
    assert mcnemar_exact(1, 7) == pytest.approx(2 * (comb(8, 0) + comb(8, 1)) / 2**8)
    assert mcnemar_exact(7, 1) == pytest.approx(0.0703125)
    assert mcnemar_exact(0, 6) == pytest.approx(2 / 2**6)
    assert mcnemar_exact(3, 3) == pytest.approx(1.0)
    assert mcnemar_exact(0, 0) == 1.0


def test_wilcoxon_exact_p():
    # all five differences positive: exact two-sided p = 2 / 2^5
    assert wilcoxon_p(np.array([1, 2, 3, 4, 5.5]), np.zeros(5)) == pytest.approx(2 / 32)
    # differences 1, -2, 3, 4, 5: W- = 2; P(W <= 2) = |{}, {1}, {2}| / 32, two-sided x2
    assert wilcoxon_p(np.array([1.0, -2, 3, 4, 5]), np.zeros(5)) == pytest.approx(6 / 32)
    assert wilcoxon_p(np.ones(4), np.ones(4)) == 1.0
    assert math.isnan(wilcoxon_p(np.zeros(0), np.zeros(0)))


def test_holm():
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.2, 0.6]) == pytest.approx([0.4, 0.6])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    out = holm([math.nan, 0.02, 0.5])
    assert math.isnan(out[0]) and list(out[1:]) == pytest.approx([0.04, 0.5])
    assert holm([0.03]) == pytest.approx([0.03])


def test_bootstrap_interval_under_a_fixed_seed():
    v = np.array([0.42, 0.81, 1.13, 0.9, 2.05, 1.31, 0.77, 1.64, 1.02, 0.95, 1.21, 0.66])
    a = bootstrap_median_ci(v, np.random.default_rng(3), 4000)
    assert a == bootstrap_median_ci(v, np.random.default_rng(3), 4000)
    # the percentile bootstrap, computed independently from the same generator's stream
    rng = np.random.default_rng(3)
    meds = np.median(v[rng.integers(0, v.size, (4000, v.size))], axis=1)
    assert a == pytest.approx(tuple(np.percentile(meds, [2.5, 97.5])), abs=1e-12)
    assert a[0] <= np.median(v) <= a[1]
    assert bootstrap_median_ci(np.full(5, 1.5), np.random.default_rng(0)) == (1.5, 1.5)
    assert all(math.isnan(x) for x in bootstrap_median_ci(np.array([1.0]), np.random.default_rng(0)))


def test_barn_score():
    assert barn_score(True, 29.0, 28.0) == pytest.approx(0.25)  # faster than 4 t_opt: clipped
    assert barn_score(True, 150.0, 28.0) == pytest.approx(28 / 150)
    assert barn_score(True, 400.0, 28.0) == pytest.approx(0.125)  # slower than 8 t_opt: clipped
    assert barn_score(False, 30.0, 28.0) == 0.0
    assert math.isnan(barn_score(True, 30.0, math.nan))


# ----------------------------------------------------------------------------- synthetic runs
def _runs(specs, steps=None):
    """runs frame from (planner, world, success, arrival, tp[, experiment]) tuples."""
    rows = []
    for i, s in enumerate(specs):
        planner, world, ok, arr, tp = s[:5]
        exp = s[5] if len(s) > 5 else "x"
        rows.append({"run_uid": f"{exp}/{planner}-{world}-{i}@c", "run_id": f"{planner}-{world}", "experiment": exp,
                     "source_path": f"/r/{exp}/{planner}-{world}", "terrain": f"w{world}", "terrain_hash": f"h{world}",
                     "vehicle": "uwv", "planner": planner, "start": 0, "seed": 0, "plant_key": "nominal",
                     "pair_key": f"h{world}|uwv|0|0|nominal", "code_commit": "c" * 40, "settings_hash": "s" * 64,
                     "success": int(ok), "tc_s": 0.5, "arrival_or_tp_s": arr if ok else tp,
                     "barn_score": 0.25 if ok else 0.0})
    st = steps if steps is not None else pd.DataFrame(columns=["run_uid", "step", "phase", "solve_time_s"])
    return pd.DataFrame(rows), st


def test_dropping_failures_would_flip_the_conclusion_and_compare_does_not():
    # X is fast (20 s vs 40 s) on the three easy worlds and fails (Tp = 120 s) on the nine hard
    # ones where the baseline arrives in 50 s. Among the pairs where both arrive, X looks twice
    # as fast; with failures at Tp it is 2.4 times slower on the median pair.
    specs = []
    for w in range(12):
        easy = w < 3
        specs.append(("ndp", w, easy, 20.0, 120.0))
        specs.append(("ipopt", w, True, 40.0 if easy else 50.0, 120.0))
    runs, steps = _runs(specs)
    t = compare_frames(runs, steps, "ipopt", [], seed=0, n_resamples=2000)
    assert list(t.columns) == list(TABLE_COLUMNS)
    r = t.iloc[0]
    both = np.array([20 / 40] * 3)
    assert np.median(both) < 1  # what dropping the failures would say
    assert r.arrival_ratio_median == pytest.approx(120 / 50)
    assert r.arrival_ratio_lo > 1.0  # the interval says X is slower
    assert (r.pairs, r.mcnemar_b, r.mcnemar_c) == (12, 0, 9)
    assert r.mcnemar_p == pytest.approx(2 / 2**9) and r.mcnemar_p_holm == r.mcnemar_p  # one planner: m = 1
    assert r.success_rate == pytest.approx(0.25) and r.baseline_success_rate == pytest.approx(1.0)
    # Wilcoxon on the arrivals with failures at Tp: 3 differences of -20 s, 9 of +70 s
    assert r.wilcoxon_p < 0.01 and r.wilcoxon_p == pytest.approx(
        wilcoxon_p(np.array([20.0] * 3 + [120.0] * 9), np.array([40.0] * 3 + [50.0] * 9)))


def test_holm_over_the_planners_of_a_group_and_deadline_misses():
    specs, steps = [], []
    for w in range(6):
        specs += [("ipopt", w, True, 40.0, 120.0), ("ndp", w, True, 30.0, 120.0), ("dsp", w, w < 3, 45.0, 120.0)]
    runs, _ = _runs(specs)
    for uid, planner in zip(runs["run_uid"], runs["planner"], strict=True):
        times = {"ipopt": [0.1, 0.6, 0.2], "ndp": [0.1, 0.2, 0.3], "dsp": [0.7, 0.8, 0.1]}[planner]
        for k, s in enumerate(times):
            steps.append({"run_uid": uid, "step": k, "phase": "navigation", "solve_time_s": s})
        steps.append({"run_uid": uid, "step": 3, "phase": "hold", "solve_time_s": math.nan})
    t = compare_frames(runs, pd.DataFrame(steps), "ipopt", [], seed=0, n_resamples=500).set_index("planner")
    assert list(t.index) == ["ndp", "dsp"]
    assert list(t["mcnemar_p_holm"]) == pytest.approx(list(holm(t["mcnemar_p"])))
    assert list(t["wilcoxon_p_holm"]) == pytest.approx(list(holm(t["wilcoxon_p"])))
    assert t.loc["ndp", "planning_steps"] == 18  # hold rows excluded
    assert t.loc["ndp", "deadline_misses"] == 0
    assert t.loc["dsp", "deadline_miss_share"] == pytest.approx(12 / 18)
    assert t.loc["ndp", "baseline_deadline_miss_share"] == pytest.approx(6 / 18)
    assert t.loc["dsp", "solve_time_median_s"] == pytest.approx(0.7)
    assert t.loc["ndp", "solve_time_p95_s"] == pytest.approx(np.percentile([0.1, 0.2, 0.3] * 6, 95))
    assert t.loc["ndp", "arrival_ratio_median"] == pytest.approx(0.75)


def test_pairs_by_content_not_by_name_and_labels_two_experiments():
    runs, steps = _runs([("ndp", 0, True, 30.0, 120.0, "old"), ("ndp", 0, True, 20.0, 120.0, "new"),
                         ("ndp", 1, True, 30.0, 120.0, "old"), ("ndp", 1, False, 0.0, 120.0, "new")])
    labels = arm_labels(runs)
    assert list(labels) == ["ndp@old", "ndp@new", "ndp@old", "ndp@new"]
    t = compare_frames(runs, steps, "ndp@old", [], n_resamples=500)
    assert list(t["planner"]) == ["ndp@new"] and t["pairs"].iloc[0] == 2
    assert t["arrival_ratio_median"].iloc[0] == pytest.approx(np.median([20 / 30, 120 / 30]))
    from neuroplan.config import ConfigError
    with pytest.raises(ConfigError, match="ambiguous"):
        compare_frames(runs, steps, "ndp", [])
    # a run whose world differs only by its name still pairs (the terrain hash is the key)
    runs2, _ = _runs([("ndp", 0, True, 30.0, 120.0), ("dsp", 0, True, 60.0, 120.0)])
    runs2.loc[1, "terrain"] = "renamed"
    t2 = compare_frames(runs2, steps, "dsp", [], n_resamples=500)
    assert t2["pairs"].iloc[0] == 1 and t2["arrival_ratio_median"].iloc[0] == pytest.approx(0.5)


# ----------------------------------------------------------------------------- the paper runs
@pytest.fixture(scope="module")
def paper_copy(tmp_path_factory):
    """A read-only copy of the paper's runs on terrains a and d (the folder itself is never written)."""
    dst = tmp_path_factory.mktemp("paper") / "paper"
    dst.mkdir()
    for rd in sorted(PAPER.iterdir()):
        if rd.is_dir() and rd.name[:1] in "ad" and (rd / "COMPLETE").is_file():
            shutil.copytree(rd, dst / rd.name, ignore=shutil.ignore_patterns("*.gif", "*.mp4", "plans.npz",
                                                                             "neurons.npz"))
    return dst


def test_compare_paper_runs_from_the_folders_alone(paper_copy, tmp_path):
    res = _process("compare", paper_copy, "--baseline", "dsp", "--by", "vehicle", "--out", tmp_path / "out",
               "--resamples", "1000")
    assert res.returncode == 0, res.stderr
    table = pd.read_csv(tmp_path / "out" / "compare.csv")
    assert list(table["group"]) == ["vehicle=asv", "vehicle=uwv"]
    assert set(table["planner"]) == {"ndp"}
    assert (tmp_path / "out" / "compare.md").read_text().count("| vehicle=") == 2
    assert (tmp_path / "out" / "compare.png").stat().st_size > 1000
    # success rates and pairs recounted from metrics.json independently
    for v in ("asv", "uwv"):
        row = table[table["group"] == f"vehicle={v}"].iloc[0]
        per = {}
        for rd in paper_copy.iterdir():
            m = json.loads((rd / "metrics.json").read_text())
            if m["vehicle"] == v:
                per.setdefault(m["planner"], []).append(bool(m["success"]))
        assert row["runs"] == len(per["ndp"]) == row["pairs"] == 4
        assert row["success_rate"] == pytest.approx(np.mean(per["ndp"]))
        assert row["baseline_success_rate"] == pytest.approx(np.mean(per["dsp"]))
        assert row["success_lo"] <= row["success_rate"] <= row["success_hi"]
        assert row["arrival_ratio_lo"] <= row["arrival_ratio_median"] <= row["arrival_ratio_hi"]
    assert "vehicle=asv" in res.stdout
    # the paired arrival ratio recomputed from metrics.json and config.yaml (failure = Tp)
    import yaml
    arrive = {}
    for rd in paper_copy.iterdir():
        m = json.loads((rd / "metrics.json").read_text())
        tp = yaml.safe_load((rd / "config.yaml").read_text())["horizon"]["Tp"]
        arrive[(m["terrain"], m["vehicle"], m["start"], m["planner"])] = m["arrival_time_s"] if m["success"] else tp
    for v in ("asv", "uwv"):
        ratios = [arrive[(t, vv, s, "ndp")] / arrive[(t, vv, s, "dsp")] for (t, vv, s, p) in arrive
                  if vv == v and p == "ndp"]
        row = table[table["group"] == f"vehicle={v}"].iloc[0]
        assert row["arrival_ratio_median"] == pytest.approx(np.median(ratios), rel=1e-12)


def test_compare_bad_input_is_one_line_and_writes_nothing(paper_copy, tmp_path):
    out = tmp_path / "o"
    for args, what in ((["--baseline", "fatrop"], "--baseline"), (["--baseline", "dsp", "--by", "colour"], "--by"),
                       (["--baseline", "dsp", "--resamples", "5"], "--resamples")):
        res = _cli("compare", paper_copy, *args, "--out", out)
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and what in lines[0] and "Traceback" not in res.stderr
        assert not out.exists()
    res = _cli("compare", tmp_path / "nowhere", "--baseline", "dsp")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_report_has_a_compare_section(paper_copy, tmp_path):
    exp = tmp_path / "paper"
    exp.mkdir()
    pair = [rd for rd in sorted(paper_copy.iterdir()) if rd.name.startswith(("a-uwv-ndp-s0", "a-uwv-dsp-s0"))]
    for rd in pair:
        shutil.copytree(rd, exp / rd.name)
    from neuroplan.plots.report import write_report
    from neuroplan.results import rebuild_metrics_csv
    rebuild_metrics_csv(exp)
    assert "id='compare'" not in write_report(exp).read_text()
    compare_command([exp], "dsp", [], None, None, 0, 200, lambda line: None)
    page = write_report(exp).read_text()
    assert "id='compare'" in page and "compare.png" in page and "href='#compare'" in page
    assert report_section(exp).count("<tr>") == 2  # header and the one ndp row
