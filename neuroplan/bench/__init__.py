"""``neuroplan bench``: the horizon-problem bank, solvers side by side, and how cost grows.

Bank. Horizon problems (4) and (5) recorded from real closed-loop runs of Procedure 1 with
the IPOPT reference planner (deterministic, and independent of the solver under test, so
the bank does not move when NDP changes). The main set: UWV on terrains (a) and (b), ASV on
terrain (d), both starts. From each run the bank keeps the first step, every step right
after a waypoint switch, the first terminal step, and evenly spaced steps to fill its quota
(10 per UWV run, 20 per ASV run: 40 problems per vehicle). The hard set (where local
minima matter; reported apart, in bench_hard.csv): runs that start inside the U-trap of
terrain (b) or facing away from the path, their first steps and the steps right after
waypoint switches (see :mod:`neuroplan.bench.bank`). Each problem keeps its parameter
vector, the warm starts the Procedure gave the solver (extended backup, shifted previous
solution) and the multipliers of the previous step's IPOPT solve, shifted like the inputs,
where there is one, so every solver sees the same problem and the same warm start. The
bank is written to ``results/bench/bank.npz`` and reused until ``--rebuild-bank``, a
change of :data:`~neuroplan.bench.bank.BANK_LAYOUT`, or a change of the problems' rows or
parameters that the recorded problems no longer fit (``harness.bank_misfit``).

Solvers, in one process, one after another, on every problem:

* ``cno``: NDP's collaborative neurodynamic optimisation with the default settings;
* ``ipopt_warm``: IPOPT from the Procedure's primary warm start (as the IPOPT planner) and,
  where the bank has them, the previous step's multipliers (``harness.IPOPT_WARM_START``);
* ``ipopt_multi10``: IPOPT from 10 random starts uniform in Omega, the best feasible kept;
* ``slsqp_warm``: scipy's SLSQP from the same warm start, exact CasADi derivatives.

Every result is judged by the same test: feasible when the max scaled violation of the
returned point on the problem's own constraints is <= ``cno.feas_tol`` (1e-6) for every
solver, on SPEC's exact bounds at the nodes (today's vehicle YAML; ``problem.bound_margin`` between them, see
``harness.apply_settings``). It is scored by the unscaled objective J; the gap is
(J - J_best) / max(|J_best|, 1), J_best the best feasible J any solver that ran found on
that problem. bench.csv also has the point's ``violation`` and ``kkt``, its KKT residual with
the solver's own multipliers (NaN for SLSQP, which returns none; see ``harness``). Solve
times are wall-clock times of the solve call, after one discarded warm-up solve per problem
type (the compiled functions and CasADi maps exist before the clock starts).

Scaling: CNO's solve time and gap against the horizon length K (M = 10) and the population
M (K = 20) on a subset of the bank's navigation problems, K changed by rebuilding the problem
with T = K h (warm starts cut or padded with zero input); gaps there are relative to the best
of CNO, warm-started IPOPT and 10-start IPOPT on the same problem. And the end-to-end wall
time of one full NDP run per vehicle. Both measure CNO, so they run only when ``cno`` is
among the solvers.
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
    HARD_RUNS,
    QUICK_RUNS,
    Bank,
    _quick_subset,
    build_bank,
    load_bank,
    save_bank,
)
from .harness import (
    SOLVERS,
    _Problems,
    apply_settings,
    bank_duals,
    bank_misfit,
    parse_settings,
    profile_cno,
    run_bank,
)
from .report import _fmt_table, beats_warm_ipopt, goals, plot_bench, summarise
from .scaling import (
    codegen_table,
    end_to_end,
    growth_exponent,
    plot_scaling,
    run_scaling,
    scaling_table,
)


def _huge_mb() -> float:
    """The size above which generated C stays interpreted (problems.codegen.HUGE_SOURCE_BYTES), MB."""
    from ..problems import codegen
    return codegen.HUGE_SOURCE_BYTES / 1e6


def _record(quick: bool, log) -> Bank:
    return build_bank(QUICK_RUNS, log) if quick else build_bank(BANK_RUNS, log, hard_runs=HARD_RUNS)


def fairness_note(df: pd.DataFrame, bank_problems: list) -> str:
    """What summary.md says of the bench's judging: one tolerance, the gap, the columns, the
    warm starts."""
    from ..config import load_defaults
    from ..problems.horizon import ZERO_BOUND_TOL
    d = load_defaults()
    tol = float(d["cno"]["feas_tol"])
    bm = float(d["problem"]["bound_margin"])
    bt = float(d["problem"]["bound_tolerance"])
    sb = int(d["problem"]["between_samples"])
    n_d = sum(1 for p in bank_problems if bank_duals(p) is not None)
    text = (f"Every solver is judged by one feasibility tolerance: a returned point is feasible when its max "
            f"scaled violation (g^+ and |h| of the problem's own constraints) is <= {tol:g} (`cno.feas_tol`), on "
            f"today's bounds (the velocity bounds of configs/vehicles, SPEC's, with the feasibility tolerance taken "
            f"inside the non-zero ones at the nodes, `problem.bound_tolerance` = {bt:g}, and the ASV's surge and yaw "
            f"rate held `problem.bound_margin` = {bm:g} inside their bounds at the {sb - 1} samples inside every "
            f"sub-step, `problem.between_samples` = {sb}; the rows of a zero bound, the ASV's u >= 0 at the nodes, "
            f"weigh {bt:g} / {ZERO_BOUND_TOL:g} in the violation, so a feasible point crosses it by at most "
            f"{ZERO_BOUND_TOL:g} of its scale), whatever the bank was recorded with. "
            "gap = (J - J_best) / max(|J_best|, 1), J the unscaled objective and J_best the best feasible J of "
            "the solvers that ran on that problem. `violation` is the returned point's max scaled violation; "
            "`kkt` its KKT residual (max of the natural residual of the Lagrangian over the box, the violation "
            "and the complementarity) with the solver's own multipliers, NaN for slsqp_warm, which returns none.")
    from ..problems.codegen import jit_enabled
    jit = jit_enabled(d["problem"]["jit"])
    text += (" Every solver evaluates the same CasADi functions of the problem (exact derivatives) as compiled C "
             "(`problem.jit`: CasADi's code generator and gcc, cached on disk; CNO's derivatives and the polish's "
             "Hessian, SLSQP's derivatives, IPOPT's and FATROP's f, g, gradient, Jacobian and Hessian of the "
             "Lagrangian), so no solver is timed on CasADi's interpreter against another's C." if jit else
             " Every solver evaluates the problem's functions in CasADi's interpreter (`problem.jit` off or no gcc).")
    if "ipopt_warm" in set(df["solver"]):
        text += (f" Warm IPOPT starts from the Procedure's primary warm start and, on {n_d} of {len(bank_problems)} "
                 "problems, from the multipliers of the previous step's IPOPT solve too (shifted like the inputs; "
                 "IPOPT's warm_start_init_point); on the others (a run's first step, a step after a fallback) "
                 "there is no previous solve to take them from and it starts primal-only.")
    if {"fatrop_warm", "fatrop_multi10"} & set(df["solver"]):
        text += (" FATROP solves the stage-wise (multiple-shooting) form of the same problem "
                 "(neuroplan/problems/multiple_shooting.py: the same rows and residuals, the states as variables, the RK4 "
                 "steps as equalities; its stage structure detected by CasADi), with IPOPT's tolerance and iteration "
                 "limit; it starts from the states the warm start's inputs roll out (primal only: CasADi's FATROP "
                 "interface takes no multipliers), fatrop_multi10 from 10 random inputs like ipopt_multi10, and its "
                 "inputs and multipliers are judged on the single-shooting problem like every other solver's.")
    return text


def _section(df: pd.DataFrame, which: str = "") -> list[str]:
    """Summary table, goals and the closing note of one set of problems (``which``: '' for
    the main bank, or e.g. 'hard set')."""
    suffix = f" ({which})" if which else ""
    text = [_fmt_table(summarise(df)), "", f"## Goals{suffix}", ""]
    text += [f"- [{'x' if ok else ' '}] {name}: {meas}" for name, ok, meas in goals(df)]
    missing = [s for s in SOLVERS if s not in set(df["solver"])]
    if missing:
        text.append(f"- not run (the goals that need them are not evaluated): {', '.join(missing)}")
    ran = set(df["solver"])
    if "ipopt_warm" in ran and len(ran) > 1:
        beat = beats_warm_ipopt(df)
        where = f" of the {which}" if which else ""
        others = ", ".join(s for s in SOLVERS if s in ran and s != "ipopt_warm")
        text += ["", f"In short: a solver ({others}) beats warm IPOPT by more than 1e-3 (fair gap) on "
                     f"{len(beat)} of the {df['problem'].nunique()} problems{where}"
                     + (f" ({', '.join(beat)})." if beat else ".")]
    return text


def bench_command(out: Path, quick: bool = False, rebuild_bank: bool = False, scaling: bool = True,
                  solvers: list[str] | None = None, settings: list[str] | None = None,
                  profile: bool = False) -> int:
    out = Path(out)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    solvers = tuple(dict.fromkeys(solvers)) if solvers else SOLVERS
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
    store = None
    if rebuild_bank or src is None:
        bank = _record(quick, log)
    else:
        bank = load_bank(src)
        if bank.layout != BANK_LAYOUT:
            log(f"bench: {src} was recorded for another problem layout ({bank.layout}, now {BANK_LAYOUT}); "
                "recording the bank again")
            bank = _record(quick, log)
        else:
            store = _Problems()
            why = bank_misfit(bank, settings_d, store)
            if why:
                log(f"bench: {src} does not fit today's problems ({why}); recording the bank again")
                bank = _record(quick, log)
            elif quick:
                bank = _quick_subset(bank)
    out.mkdir(parents=True, exist_ok=True)
    save_bank(bank, bank_path)
    pd.DataFrame([{**{k: getattr(p, k) for k in ("problem", "vehicle", "terrain", "start", "step", "kind", "tag", "set")},
                   "multipliers": bank_duals(p) is not None}
                  for p in bank.problems]).to_csv(out / "bank.csv", index=False)
    if profile:
        text = profile_cno(bank, settings_d)
        (out / "profile.txt").write_text(text)
        print(text)
        return 0
    t0 = time.perf_counter()
    df_all = run_bank(bank, solvers=solvers, log=log, settings=settings_d, store=store)
    log(f"bench: {len(bank.problems)} problems x {len(solvers)} solvers in {time.perf_counter() - t0:.0f} s")
    set_of = {p.problem: p.set for p in bank.problems}
    in_main = df_all["problem"].map(set_of).fillna("main") == "main"
    df, df_hard = df_all[in_main].reset_index(drop=True), df_all[~in_main].reset_index(drop=True)
    df.to_csv(out / "bench.csv", index=False)
    summarise(df).to_csv(out / "summary.csv", index=False)
    plot_bench(df, out / "bench.png")
    main_probs = [p for p in bank.problems if p.set == "main"]
    text = ["# neuroplan bench", "", f"{len(main_probs)} horizon problems "
            f"({', '.join(f'{v}: {n}' for v, n in df.drop_duplicates('problem')['vehicle'].value_counts().items())}); "
            "times are wall-clock seconds on this machine.", "", fairness_note(df, main_probs), ""]
    text += _section(df, "")
    for stale in ("bench_hard.csv", "summary_hard.csv", "bench_hard.png"):
        (out / stale).unlink(missing_ok=True)
    if len(df_hard):
        df_hard = df_hard.copy()
        df_hard.to_csv(out / "bench_hard.csv", index=False)
        summarise(df_hard).to_csv(out / "summary_hard.csv", index=False)
        plot_bench(df_hard, out / "bench_hard.png", "hard set, ")
        hard_probs = [p for p in bank.problems if p.set == "hard"]
        text += ["", "## Hard set", "",
                 f"{len(hard_probs)} harder horizon problem{'s' if len(hard_probs) != 1 else ''} "
                 f"({', '.join(f'{v}: {n}' for v, n in df_hard.drop_duplicates('problem')['vehicle'].value_counts().items())}), "
                 "where local minima matter: runs that start inside the U-trap of terrain (b) facing its closed end, "
                 "or at the paper's starts turned by pi (facing away from the path); their first steps (the turn "
                 "about), the steps right after waypoint switches, the first terminal step (bench_hard.csv, same "
                 "columns and judging; gaps relative to the best on each problem). Warm IPOPT has the previous "
                 f"step's multipliers on {sum(1 for p in hard_probs if bank_duals(p) is not None)} of them.", ""]
        text += _section(df_hard, "hard set")
    else:
        text += ["", "(no hard set in this bank: it is recorded with the full bank, not with --quick)"]
    print("\n".join(text[2:]))
    if scaling and "cno" not in solvers:  # the scaling study and the end-to-end runs measure CNO
        text += ["", "(scaling study and end-to-end NDP runs skipped: they measure CNO, which did not run)"]
        scaling = False
    if scaling:
        per = 3 if quick else 8
        sources: list = []
        raw = run_scaling(bank, per, Ks=(10, 20) if quick else (10, 20, 40, 80), Ms=(5, 10) if quick else (5, 10, 20, 40),
                          log=log, settings=settings_d, sources=sources)
        cg = codegen_table(sources)
        cg.to_csv(out / "codegen.csv", index=False)
        raw.to_csv(out / "scaling_raw.csv", index=False)
        tab = scaling_table(raw)
        e2e = end_to_end(log=log, settings=settings_d) if not quick else pd.DataFrame()
        tab.to_csv(out / "scaling.csv", index=False)
        if len(e2e):
            e2e.to_csv(out / "end_to_end.csv", index=False)
        plot_scaling(tab, out / "scaling.png")
        text += ["", "## Scaling (CNO)", "", "CNO at M = 10 against K, at K = 20 against M; fatrop_warm (one "
                 "local solve, M = 1) against K beside it; the gap against the best of CNO, ipopt_warm, fatrop_warm "
                 "and fatrop_multi10 on each problem.", "", _fmt_table(tab), ""]
        for veh in dict.fromkeys(tab["vehicle"]):
            text.append(f"- {veh}: CNO time ~ K^{growth_exponent(tab, veh, 'K'):.2f} (M = 10), "
                        f"~ M^{growth_exponent(tab, veh, 'M'):.2f} (K = 20); fatrop_warm ~ "
                        f"K^{growth_exponent(tab, veh, 'K', 'fatrop_warm'):.2f}")
        if len(cg):
            text += ["", "Generated C (`codegen.csv`): per vehicle, horizon and solver family, the largest source "
                     "generated for the scaling study's problems (cno: the problem's functions, f/g/h, the rollout, CNO's "
                     "derivatives and its polish's Hessian, stage by stage under `problem.derivatives: stages`; ipopt: "
                     "IPOPT's on the single-shooting form; fatrop: FATROP's on the stage-wise form). Sources above "
                     f"{_huge_mb():g} MB are not compiled (they run interpreted).", "",
                     _fmt_table(cg)]
        if len(e2e):
            text += ["", "## End-to-end NDP runs", "", _fmt_table(e2e)]
        print("\n".join(text[text.index("## Scaling (CNO)"):]))
    (out / "summary.md").write_text("\n".join(text) + "\n")
    return 0
