"""``neuroplan bench``: the horizon-problem bank, solvers side by side, and how cost grows.

Bank. Horizon problems (4) and (5) recorded from real closed-loop runs of Procedure 1 with
the IPOPT reference planner (deterministic, and independent of the solver under test, so
the bank does not move when NDP changes): UWV on terrains (a) and (b), ASV on terrain (d),
both starts. From each run the bank keeps the first step, every step right after a
waypoint switch, the first terminal step, and evenly spaced steps to fill its quota (10 per
UWV run, 20 per ASV run: 40 problems per vehicle). Each problem keeps its parameter vector
and the warm starts the Procedure gave the solver (extended backup, shifted previous
solution), so every solver sees the same problem and the same warm start. The bank is
written to ``results/bench/bank.npz`` and reused until ``--rebuild-bank``.

Solvers, in one process, one after another, on every problem:

* ``cno``: NDP's collaborative neurodynamic optimisation with the default settings;
* ``ipopt_warm``: IPOPT from the Procedure's primary warm start (as the IPOPT planner);
* ``ipopt_multi10``: IPOPT from 10 random starts uniform in Omega, the best feasible kept;
* ``slsqp_warm``: scipy's SLSQP from the same warm start, exact CasADi derivatives.

Every result is judged by the same test (max scaled violation <= ``cno.feas_tol`` on the
problem's own constraints) and scored by the unscaled objective J; the gap is relative to
the best feasible J any solver found on that problem. Solve times are wall-clock times of
the solve call, after one discarded warm-up solve per problem type (the compiled functions
and CasADi maps exist before the clock starts).

Scaling: CNO's solve time and gap against the horizon length K (M = 10) and the population
M (K = 20) on a subset of the bank's navigation problems, K changed by rebuilding the problem
with T = K h (warm starts cut or padded with zero input); gaps there are relative to the best
of CNO, warm-started IPOPT and 10-start IPOPT on the same problem. And the end-to-end wall
time of one full NDP run per vehicle.
"""

from __future__ import annotations

import copy
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConfigError, vehicle_from_resolved
from .bank import (
    BANK_LAYOUT,
    BANK_RUNS,
    QUICK_RUNS,
    Bank,
    _quick_subset,
    build_bank,
    load_bank,
    save_bank,
)
from .harness import SOLVERS, apply_settings, parse_settings, profile_cno, run_bank
from .report import _fmt_table, goals, plot_bench, summarise
from .scaling import end_to_end, growth_exponent, plot_scaling, run_scaling, scaling_table


def bench_command(out: Path, quick: bool = False, rebuild_bank: bool = False, scaling: bool = True,
                  solvers: list[str] | None = None, settings: list[str] | None = None,
                  profile: bool = False) -> int:
    out = Path(out)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    solvers = tuple(solvers) if solvers else SOLVERS
    for sname in solvers:
        if sname not in SOLVERS:
            raise ConfigError("--solver", sname, f"unknown solver (one of {', '.join(SOLVERS)})")
    settings_d = parse_settings(settings or [])
    from ..config import load_defaults
    probe = {k: v for k, v in load_defaults().items() if isinstance(v, dict)}
    probe.update({"vehicle": {}, "horizon": {}})
    apply_settings(probe, settings_d)  # bad keys or values: exit 2 before anything runs
    bank_path = out / "bank.npz"
    full_bank = out.parent / "bench" / "bank.npz"  # the full bench beside a variant
    src = bank_path if bank_path.exists() else full_bank if full_bank.exists() else None
    if rebuild_bank or src is None:
        bank = build_bank(QUICK_RUNS if quick else BANK_RUNS, log)
    else:
        bank = load_bank(src)
        if bank.layout != BANK_LAYOUT:
            log(f"bench: {src} was recorded for another problem layout ({bank.layout}, now {BANK_LAYOUT}); "
                "recording the bank again")
            bank = build_bank(QUICK_RUNS if quick else BANK_RUNS, log)
        elif quick:
            bank = _quick_subset(bank)
    out.mkdir(parents=True, exist_ok=True)
    save_bank(bank, bank_path)
    pd.DataFrame([{k: getattr(p, k) for k in ("problem", "vehicle", "terrain", "start", "step", "kind", "tag")}
                  for p in bank.problems]).to_csv(out / "bank.csv", index=False)
    if profile:
        text = profile_cno(bank, settings_d)
        (out / "profile.txt").write_text(text)
        print(text)
        return 0
    t0 = time.perf_counter()
    df = run_bank(bank, solvers=solvers, log=log, settings=settings_d)
    log(f"bench: {len(bank.problems)} problems x {len(SOLVERS)} solvers in {time.perf_counter() - t0:.0f} s")
    df.to_csv(out / "bench.csv", index=False)
    summ = summarise(df)
    summ.to_csv(out / "summary.csv", index=False)
    plot_bench(df, out / "bench.png")
    tc = {}
    for p in bank.problems:
        tc.setdefault(p.vehicle, float(bank.runs[p.run]["horizon"]["Tc"]))
    gl = goals(df, tc)
    text = ["# neuroplan bench", "", f"{len(bank.problems)} horizon problems "
            f"({', '.join(f'{v}: {n}' for v, n in df.drop_duplicates('problem')['vehicle'].value_counts().items())}); "
            "times are wall-clock seconds on this machine.", "", _fmt_table(summ), "", "## Goals", ""]
    text += [f"- [{'x' if ok else ' '}] {name}: {meas}" for name, ok, meas in gl]
    print("\n".join(text[2:]))
    if scaling:
        per = 3 if quick else 8
        raw = run_scaling(bank, per, Ks=(10, 20) if quick else (10, 20, 40), Ms=(5, 10) if quick else (5, 10, 20), log=log,
                          settings=settings_d)
        raw.to_csv(out / "scaling_raw.csv", index=False)
        tab = scaling_table(raw)
        e2e = end_to_end(log=log, settings=settings_d) if not quick else pd.DataFrame()
        tab.to_csv(out / "scaling.csv", index=False)
        if len(e2e):
            e2e.to_csv(out / "end_to_end.csv", index=False)
        plot_scaling(tab, out / "scaling.png")
        text += ["", "## Scaling (CNO)", "", _fmt_table(tab), ""]
        for veh in dict.fromkeys(tab["vehicle"]):
            text.append(f"- {veh}: time ~ K^{growth_exponent(tab, veh, 'K'):.2f} (M = 10), "
                        f"~ M^{growth_exponent(tab, veh, 'M'):.2f} (K = 20)")
        if len(e2e):
            text += ["", "## End-to-end NDP runs", "", _fmt_table(e2e)]
        print("\n".join(text[text.index("## Scaling (CNO)"):]))
    (out / "summary.md").write_text("\n".join(text) + "\n")
    return 0
