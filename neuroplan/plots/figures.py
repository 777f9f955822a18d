"""The paper's Figs. 1–10 and Table I redrawn from saved run folders (SPEC §8).

:func:`plot_experiment` reads every complete run folder of an experiment folder and writes
``figures/fig01.png`` … ``fig10.png`` and ``figures/table1.csv``:

======  =====================================================================  =========
figure  content                                                                 data
======  =====================================================================  =========
1 / 6   transient neuronal states of model (3) in the first recorded solve:     NDP, s0
        normalised inputs x, multipliers λ (inequalities) and μ (equalities),
        and the size of their change per neuronal time step (log scale)
2 / 7   executed inputs against time, one subplot per input × start            NDP, DSP
3 / 8   velocities (UWV ω_R, ω_L; ASV u, v, r)                                 NDP, DSP
4 / 9   positions x, y and heading ψ                                           NDP, DSP
5 / 10  NDP trajectories with heading marks in every terrain, both starts,     NDP
        obstacles, inflated obstacles, waypoints and discs
======  =====================================================================  =========

Figs. 1–5 are the UWV (Figs. 2–4 on terrain (a)), Figs. 6–10 the ASV (Figs. 7–9 on terrain
(d)). Nothing is re-planned: the waypoints, discs and inflated obstacles are recomputed from
each run's resolved config by :func:`neuroplan.gridpath.plan_routes` (deterministic), the
rest is read from the run folders. A missing run (no DSP runs, a terrain not yet run, no
recorded neurons) is said so in the figure's title and the figure shows what exists; no
data are made up. Bounds are dashed lines; NDP is always :data:`PLANNER_COLOR` ``['ndp']``,
DSP ``['dsp']``. PNGs are written atomically (:func:`~neuroplan.plots.terrains.save_figure_atomic`)
from ``matplotlib.figure.Figure`` objects on an Agg canvas (no pyplot state).
"""

from __future__ import annotations

from pathlib import Path

from ..config import ConfigError
from .common import (
    DPI,
    FIGURE_PLAN,
    FIGURES_DIR,
    load_experiment_runs,
)
from .neurons import figure_neurons
from .tables import write_table1
from .terrains import save_figure_atomic
from .timeseries import figure_timeseries
from .trajectories import figure_trajectories


def plot_experiment(exp_dir: Path, missing: list[str] | None = None) -> list[Path]:
    """Redraw Figs. 1–10 and Table I of an experiment from its saved run folders.

    Writes ``exp_dir/figures/fig01.png`` … ``fig10.png`` and ``exp_dir/figures/table1.csv``
    (each atomically) and returns their paths in that order; ``missing`` (a list, if given)
    receives one line per figure that lacks runs it should show (``fig05.png: ...``). Raises
    :class:`~neuroplan.config.ConfigError` when ``exp_dir`` holds no readable complete run folder.
    """
    exp_dir = Path(exp_dir)
    if not exp_dir.is_dir():
        raise ConfigError(exp_dir, None, "experiment folder does not exist")
    data = load_experiment_runs(exp_dir)
    if not data.all_runs:
        raise ConfigError(exp_dir, None, "no complete run folder to plot")
    out_dir = exp_dir / FIGURES_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for model in ("uwv", "asv"):
        first, terrain = FIGURE_PLAN[model]
        figs = [
            figure_neurons(data, model, terrain, first),
            figure_timeseries(data, model, terrain, "inputs", first + 1),
            figure_timeseries(data, model, terrain, "velocities", first + 2),
            figure_timeseries(data, model, terrain, "positions", first + 3),
            figure_trajectories(data, model, first + 4),
        ]
        for k, fig in enumerate(figs):
            out = out_dir / f"fig{first + k:02d}.png"
            save_figure_atomic(fig, out, dpi=DPI)
            written.append(out)
            if missing is not None:
                missing.extend(f"{out.name}: no run for {m}" for m in getattr(fig, "missing", []))
    written.append(write_table1(out_dir, data.all_runs))
    return written
