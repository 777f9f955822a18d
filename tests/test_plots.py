"""Figures 1–10 and Table I (SPEC §8) redrawn from saved run folders: neuroplan.plots.figures/tables.

A small experiment folder is built from short DSP runs (terrain a UWV, terrain d ASV, starts 0
and 1; DSP needs no solver) plus, for the NDP slots, copies of two of them relabelled as NDP
with a synthetic, converging neurons.npz (only the plotting is under test here)."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
import yaml

from neuroplan.config import (
    ConfigError,
    Experiment,
    load_terrain,
    load_vehicle,
    resolve_case,
)
from neuroplan.experiments.driver import run_case
from neuroplan.plots.figures import (
    figure_neurons,
    figure_timeseries,
    figure_trajectories,
    load_experiment_runs,
    plot_experiment,
)
from neuroplan.plots.tables import TABLE1_COLUMNS, table1_frame
from neuroplan.results import read_run
from neuroplan.results.plans import read_plans

CASES = [("a", "uwv", 10.0), ("d", "asv", 24.0)]


def _resolved(terrain, vehicle, start, tp, tmp):
    t, v = load_terrain(terrain), load_vehicle(vehicle)
    exp = Experiment("plots", (t,), (terrain,), (v,), ("dsp",), (start,), (0,), tmp, {})
    resolved = resolve_case(exp, t, v, "dsp", start, 0)
    resolved["horizon"]["Tp"] = tp
    return resolved


def _fake_ndp(dsp_dir: Path, exp_dir: Path, n_x: int) -> Path:
    """Copy a DSP run folder as an 'NDP' run with synthetic neurons converging in neuronal time."""
    dst = exp_dir / dsp_dir.name.replace("-dsp-", "-ndp-")
    shutil.copytree(dsp_dir, dst)
    cfg = yaml.safe_load((dst / "config.yaml").read_text())
    cfg["run"]["planner"] = "ndp"
    (dst / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    rng = np.random.default_rng(0)
    t = np.arange(40.0)
    decay = np.exp(-t / 6.0)[:, None]
    x_end = rng.uniform(-1, 1, n_x)
    x = x_end + (rng.uniform(-1, 1, n_x) - x_end) * decay
    lam = np.maximum(0.0, rng.normal(0.02, 0.02, 30)) * (1 - decay)
    mu = rng.normal(0, 0.05, 2) * (1 - decay)
    np.savez_compressed(dst / "neurons.npz", solve0_t=t, solve0_x=x, solve0_lam=lam, solve0_mu=mu)
    return dst


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    exp_dir = tmp_path_factory.mktemp("plots") / "exp"
    dsp_only = exp_dir.parent / "dsp_only"
    exp_dir.mkdir()
    first = {}
    for terrain, vehicle, tp in CASES:
        for start in (0, 1):
            m = run_case(_resolved(terrain, vehicle, start, tp, exp_dir.parent), str(exp_dir))
            if start == 0:
                first[vehicle] = exp_dir / m["run_id"]
    shutil.copytree(exp_dir, dsp_only)
    for d in first.values():
        _fake_ndp(d, exp_dir, 40)
    return exp_dir, dsp_only


def _check_png(p: Path):
    assert p.is_file() and p.suffix == ".png"
    assert p.stat().st_size > 20_000, (p, p.stat().st_size)
    img = mpimg.imread(p)
    assert img.ndim == 3 and img.shape[0] > 500 and img.shape[1] > 900, img.shape
    rgb = img[..., :3]
    assert float(rgb.var()) > 1e-3, p  # not a single colour
    # more than a couple of colours: lines, fills and text
    q = (rgb[::3, ::3] * 255).astype(np.int64)
    assert np.unique(q[..., 0] * 65536 + q[..., 1] * 256 + q[..., 2]).size > 20


@pytest.fixture(scope="module")
def plotted(experiment):
    exp_dir, _ = experiment
    return exp_dir, plot_experiment(exp_dir)


@pytest.mark.slow  # figures of 4 closed-loop DSP runs: make test-slow (CI runs it after make test)
def test_plot_experiment_writes_ten_figures_and_table(plotted):
    exp_dir, written = plotted
    fig_dir = exp_dir / "figures"
    assert written == [fig_dir / f"fig{k:02d}.png" for k in range(1, 11)] + [fig_dir / "table1.csv"]
    for p in written[:10]:
        _check_png(p)
    # atomic writes leave no temporary files behind
    assert sorted(p.name for p in fig_dir.iterdir()) == sorted(p.name for p in written)
    # table I: every terrain, vehicle and start present, the route's waypoints
    df = pd.read_csv(written[-1])
    assert tuple(df.columns) == TABLE1_COLUMNS
    for terrain, vehicle, _ in CASES:
        for start in (0, 1):
            rows = df[(df.terrain == terrain) & (df.vehicle == vehicle) & (df.start == start)]
            run_dir = next(p for p in exp_dir.iterdir() if p.name.startswith(f"{terrain}-{vehicle}-dsp-s{start}-"))
            run = read_run(run_dir)
            cfg = run.config
            # against what the run itself recorded while it ran (plans.npz: the route the planner
            # was given; steps.csv: the waypoints it went through), not against the route planned
            # again as the table plans it
            used = read_plans(run_dir)
            n = len(used["waypoints"])
            assert list(rows.waypoint) == list(range(1, n + 1))
            np.testing.assert_allclose(rows[["x_m", "y_m"]].to_numpy(), used["waypoints"], rtol=0, atol=1e-6)
            np.testing.assert_allclose(rows.radius_m.to_numpy(), used["radii"], rtol=0, atol=1e-6)
            np.testing.assert_allclose(rows[["x_m", "y_m"]].to_numpy()[-1], cfg["terrain"]["goal"][:2], atol=1e-6)
            assert run.steps["waypoint"].max() <= n and (not run.metrics["success"] or run.steps["waypoint"].max() == n)
            assert set(rows.h_s) == {cfg["horizon"]["h"]} and set(rows.T_s) == {cfg["horizon"]["T"]}
            assert set(rows.Tc_s) == {cfg["horizon"]["Tc"]}


@pytest.mark.slow  # figures of 4 closed-loop DSP runs: make test-slow (CI runs it after make test)
def test_missing_runs_are_said_in_titles(experiment):
    _, dsp_only = experiment
    data = load_experiment_runs(dsp_only)
    fig = figure_timeseries(data, "uwv", "a", "velocities", 3)
    title = fig.get_suptitle()
    assert title.startswith("Fig. 3 — UWV planned velocities, terrain (a)") and "NDP (any start)" in title
    assert "DSP" not in title.split("\n", 1)[1]  # DSP runs exist for both starts
    fig1 = figure_neurons(data, "uwv", "a", 1)
    assert "no NDP run" in fig1.get_suptitle()
    fig5 = figure_trajectories(data, "asv", 10)
    assert "(b)" in fig5.get_suptitle() and "(d) start 0" in fig5.get_suptitle()
    # they render (mathtext and layout errors only show when drawing)
    for k, f in ((1, fig1), (3, fig), (10, fig5)):
        out = dsp_only / f"fig{k:02d}.png"
        f.savefig(out, dpi=100)
        assert out.stat().st_size > 20_000


@pytest.mark.slow  # figures of 4 closed-loop DSP runs: make test-slow (CI runs it after make test)
def test_inputs_figure_draws_bounds_and_both_planners(experiment):
    exp_dir, _ = experiment
    data = load_experiment_runs(exp_dir)
    fig = figure_timeseries(data, "asv", "d", "inputs", 7)
    axes = fig.axes
    assert len(axes) == 4  # tau_u, tau_r x starts 0, 1
    tau_max = data.get("asv", "d", "dsp", 0).config["vehicle"]["bounds"]["tau_max"]
    ax = axes[0]  # tau_u, start 0
    dashed = sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--")
    assert dashed == pytest.approx([-tau_max[0], tau_max[0]])
    colors = {line.get_color() for line in ax.get_lines() if line.get_linestyle() == "-"}
    assert {"tab:blue", "tab:orange"} <= colors
    assert ax.get_ylabel() == r"$\tau_u$ (N)"
    assert axes[-1].get_xlabel() == "time t (s)"


def test_no_runs_is_an_error(tmp_path):
    with pytest.raises(ConfigError):
        plot_experiment(tmp_path)
    with pytest.raises(ConfigError):
        plot_experiment(tmp_path / "missing")


@pytest.mark.slow  # figures of 4 closed-loop DSP runs: make test-slow (CI runs it after make test)
def test_table1_prefers_one_run_per_start(experiment):
    exp_dir, _ = experiment
    runs = load_experiment_runs(exp_dir).all_runs
    df = table1_frame(runs)
    # an NDP and a DSP run of the same terrain/vehicle/start give one block of rows
    assert not df.duplicated(["terrain", "vehicle", "start", "waypoint"]).any()
