"""``neuroplan compare RESULTS... --baseline PLANNER [--by ...]``: paired statistics (SPEC §12).

Runs come from run folders (:func:`neuroplan.results.store.collect_records`) or from the
results store (``--db``, :func:`neuroplan.results.store.load_store`); both give the same runs
frame, so the same numbers. Runs are paired by ``pair_key`` (terrain content hash, vehicle,
start, seed, plant realisation; never by folder name). For every group of ``--by`` (terrain,
vehicle, start, seed, plant; default one group of all runs) and every planner other than the
baseline, one row of ``compare.csv`` / ``compare.md`` (in the first RESULTS folder or ``--out``)
and one line of the forest plot ``compare.png``:

* ``runs``, ``baseline_runs``, ``pairs`` (pair keys with a run of both);
* ``success_rate`` with its Wilson 95 % interval over the planner's runs (and the baseline's):
  ``scipy.stats.binomtest(k, n).proportion_ci(method='wilson')``;
* ``mcnemar_p``: McNemar's exact test on the pairs' success, the two-sided binomial test of
  the discordant pairs (b planner-only successes of b + c) at 1/2 (``scipy.stats.binomtest``);
  1 when no pair is discordant;
* ``arrival_ratio_median`` with a seeded bootstrap 95 % interval (percentile method, pairs
  resampled, ``scipy.stats.bootstrap``): the planner's arrival time over the baseline's on the
  same pair, where a run that failed (or whose world is unreachable) counts as arriving at Tp,
  its own run config's ``horizon.Tp``. Failures are never dropped (SPEC §12);
* ``wilcoxon_p``: the Wilcoxon signed-rank test on the paired arrivals (same convention;
  ``scipy.stats.wilcoxon``, zero differences dropped, its default); 1 when every pair ties;
* ``*_holm``: both p-values corrected by Holm's step-down method over the planners compared
  in the group;
* ``barn_mean`` (and the baseline's): the mean BARN score, see :mod:`neuroplan.results.store`;
* ``deadline_miss_share``: of the planner's planning steps (steps.csv rows outside the hold
  phase), the share whose ``solve_time_s`` exceeded Tc; ``solve_time_median_s`` / ``p95`` over
  those steps' solve times (all runs of the group pooled).

The bootstrap's generator is ``numpy.random.default_rng([seed, h])`` with ``h`` from the group
and the planner's label, so a row's interval does not depend on which other rows exist.

A planner label is the planner's name; when one pair key holds more than one run of a planner
(runs of two experiments, or two code versions, of the same case), its runs are labelled
``planner@experiment``, then ``planner@commit`` (12 hex digits), then ``planner@settings hash``,
whichever first tells them apart; ``--baseline`` takes a planner or such a label.
"""

from __future__ import annotations

import hashlib
import html
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from ..config import ConfigError
from ..results import atomic_write_text, format_float
from ..results.store import PHASE_HOLD, collect_records, load_store, records_frames

COMPARE_CSV = "compare.csv"
COMPARE_MD = "compare.md"
COMPARE_PNG = "compare.png"
BY_COLUMNS = {"terrain": "terrain", "vehicle": "vehicle", "start": "start", "seed": "seed", "plant": "plant_key"}
DEFAULT_SEED = 0
DEFAULT_RESAMPLES = 9999
CONFIDENCE = 0.95
TABLE_COLUMNS = (
    "group", "planner", "baseline", "runs", "baseline_runs", "pairs",
    "success_rate", "success_lo", "success_hi", "baseline_success_rate", "baseline_success_lo",
    "baseline_success_hi", "mcnemar_b", "mcnemar_c", "mcnemar_p", "mcnemar_p_holm",
    "arrival_ratio_median", "arrival_ratio_lo", "arrival_ratio_hi", "wilcoxon_p", "wilcoxon_p_holm",
    "barn_mean", "baseline_barn_mean", "planning_steps", "deadline_misses", "deadline_miss_share",
    "baseline_deadline_miss_share", "solve_time_median_s", "solve_time_p95_s", "baseline_solve_time_median_s",
    "baseline_solve_time_p95_s",
)


# ============================================================================ statistics
def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n (NaN for n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def mcnemar_exact(b: int, c: int) -> float:
    """McNemar's exact test: two-sided binomial test of b discordant pairs of b + c at 1/2."""
    if b + c == 0:
        return 1.0
    return float(stats.binomtest(int(b), int(b + c), 0.5).pvalue)


def wilcoxon_p(x: np.ndarray, y: np.ndarray) -> float:
    """Wilcoxon signed-rank p of paired samples (1 when every pair ties, NaN without pairs)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size == 0:
        return math.nan
    if np.all(x == y):
        return 1.0
    return float(stats.wilcoxon(x, y).pvalue)


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjusted p-values (NaN entries kept NaN and not counted in m)."""
    p = np.asarray(pvalues, float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    adj = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out[order] = adj
    return out


def bootstrap_median_ci(values: np.ndarray, rng: np.random.Generator, n_resamples: int = DEFAULT_RESAMPLES,
                        confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile bootstrap interval of the median of ``values`` (NaN for fewer than 2)."""
    v = np.asarray(values, float)
    if v.size < 2:
        return math.nan, math.nan
    if np.all(v == v[0]):
        return float(v[0]), float(v[0])
    res = stats.bootstrap((v,), lambda a, axis=-1: np.median(a, axis=axis), n_resamples=int(n_resamples),
                          confidence_level=confidence, method="percentile", vectorized=True, rng=rng)
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _rng(seed: int, *labels: str) -> np.random.Generator:
    h = int(hashlib.sha256("|".join(labels).encode()).hexdigest()[:8], 16)
    return np.random.default_rng([int(seed), h])


# ============================================================================ labels
def arm_labels(runs: pd.DataFrame) -> pd.Series:
    """The planner label of each run (module docstring); ConfigError when two runs of one
    planner on one pair key cannot be told apart."""
    labels = runs["planner"].astype(str).to_numpy(dtype=object).copy()
    commit = runs["code_commit"].fillna("unknown").astype(str).str[:12]
    for planner in sorted(set(labels)):
        sel = runs["planner"].astype(str) == planner
        sub = runs[sel]
        if not sub["pair_key"].duplicated().any():
            continue
        for part in (sub["experiment"].astype(str), commit[sel], sub["settings_hash"].astype(str).str[:12]):
            cand = planner + "@" + part
            if not pd.Series(list(zip(sub["pair_key"], cand, strict=True))).duplicated().any():
                labels[sel.to_numpy()] = cand.to_numpy(dtype=object)
                break
        else:
            dup = sub[sub["pair_key"].duplicated(keep=False)]
            a, b = dup["source_path"].iloc[0], dup["source_path"].iloc[1]
            raise ConfigError(b, "pair_key", f"the same case as {a} (same planner, experiment, commit and settings); "
                                             "pass one of them")
    return pd.Series(labels, index=runs.index, dtype=object)


def _resolve_baseline(labels: pd.Series, baseline: str) -> str:
    have = sorted(set(labels))
    if baseline in have:
        return baseline
    matches = [lab for lab in have if lab.split("@", 1)[0] == baseline]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise ConfigError(None, "--baseline", f"{baseline!r} is ambiguous here: {', '.join(matches)}; name one")
    raise ConfigError(None, "--baseline", f"no run of planner {baseline!r} (planners: {', '.join(have)})")


def _order(labels) -> list[str]:
    from .worlds import PLANNER_ORDER

    def key(lab: str):
        p = lab.split("@", 1)[0]
        return (PLANNER_ORDER.index(p) if p in PLANNER_ORDER else 99, lab)

    return sorted(set(labels), key=key)


# ============================================================================ the table
def _step_stats(steps: pd.DataFrame, uids, tc: dict) -> tuple[int, int, float, float]:
    """(planning steps, misses, median, p95 solve time) over the runs ``uids``, hold rows excluded."""
    s = steps[steps["run_uid"].isin(set(uids)) & (steps["phase"].astype(str) != PHASE_HOLD)]
    if not len(s):
        return 0, 0, math.nan, math.nan
    st = pd.to_numeric(s["solve_time_s"], errors="coerce").to_numpy(float)
    lim = s["run_uid"].map(tc).to_numpy(float)
    misses = int(np.sum(np.nan_to_num(st, nan=-np.inf) > lim))
    fin = st[np.isfinite(st)]
    med = float(np.median(fin)) if fin.size else math.nan
    p95 = float(np.percentile(fin, 95)) if fin.size else math.nan
    return int(len(s)), misses, med, p95


def compare_frames(runs: pd.DataFrame, steps: pd.DataFrame, baseline: str, by: list[str],
                   seed: int = DEFAULT_SEED, n_resamples: int = DEFAULT_RESAMPLES) -> pd.DataFrame:
    """The comparison table (TABLE_COLUMNS) of a runs frame against ``baseline``."""
    for b in by:
        if b not in BY_COLUMNS:
            raise ConfigError(None, "--by", f"unknown column {b!r} (one of {', '.join(BY_COLUMNS)})")
    if not len(runs):
        raise ConfigError(None, "RESULTS", "no finished run to compare")
    runs = runs.drop_duplicates("run_uid").reset_index(drop=True)
    runs = runs.assign(label=arm_labels(runs).to_numpy())
    base = _resolve_baseline(runs["label"], baseline)
    if set(runs["label"]) == {base}:
        raise ConfigError(None, "--baseline", f"only runs of {base}: nothing to compare it with")
    tc = dict(zip(runs["run_uid"], runs["tc_s"].astype(float), strict=True))
    cols = [BY_COLUMNS[b] for b in by]
    groups = [("all", runs)] if not cols else [
        (", ".join(f"{b}={v}" for b, v in zip(by, key if isinstance(key, tuple) else (key,), strict=True)), g)
        for key, g in runs.groupby(cols, sort=True)]
    rows = []
    for gname, g in groups:
        b_runs = g[g["label"] == base]
        bmap = b_runs.set_index("pair_key")
        b_ok = b_runs["success"].astype(int).to_numpy()
        bn, bm, bmed, bp95 = _step_stats(steps, b_runs["run_uid"], tc)
        blo, bhi = wilson_interval(int(b_ok.sum()), len(b_ok))
        grows = []
        for lab in _order(g["label"]):
            if lab == base:
                continue
            x = g[g["label"] == lab]
            ok = x["success"].astype(int).to_numpy()
            lo, hi = wilson_interval(int(ok.sum()), len(ok))
            paired = x[x["pair_key"].isin(bmap.index)]
            bp = bmap.loc[paired["pair_key"]]
            xs, bs = paired["success"].astype(int).to_numpy(), bp["success"].astype(int).to_numpy()
            nb, nc = int(np.sum((xs == 1) & (bs == 0))), int(np.sum((xs == 0) & (bs == 1)))
            xa, ba = paired["arrival_or_tp_s"].to_numpy(float), bp["arrival_or_tp_s"].to_numpy(float)
            ratio = xa / ba
            rlo, rhi = bootstrap_median_ci(ratio, _rng(seed, gname, lab, base), n_resamples)
            n_plan, n_miss, med, p95 = _step_stats(steps, x["run_uid"], tc)
            grows.append({
                "group": gname, "planner": lab, "baseline": base, "runs": len(x), "baseline_runs": len(b_runs),
                "pairs": len(paired), "success_rate": float(ok.mean()) if len(ok) else math.nan,
                "success_lo": lo, "success_hi": hi,
                "baseline_success_rate": float(b_ok.mean()) if len(b_ok) else math.nan,
                "baseline_success_lo": blo, "baseline_success_hi": bhi,
                "mcnemar_b": nb, "mcnemar_c": nc, "mcnemar_p": mcnemar_exact(nb, nc) if len(paired) else math.nan,
                "arrival_ratio_median": float(np.median(ratio)) if ratio.size else math.nan,
                "arrival_ratio_lo": rlo, "arrival_ratio_hi": rhi, "wilcoxon_p": wilcoxon_p(xa, ba),
                "barn_mean": float(np.nanmean(x["barn_score"].to_numpy(float))) if len(x) else math.nan,
                "baseline_barn_mean": float(np.nanmean(b_runs["barn_score"].to_numpy(float)))
                if len(b_runs) else math.nan,
                "planning_steps": n_plan, "deadline_misses": n_miss,
                "deadline_miss_share": n_miss / n_plan if n_plan else math.nan,
                "baseline_deadline_miss_share": bm / bn if bn else math.nan,
                "solve_time_median_s": med, "solve_time_p95_s": p95,
                "baseline_solve_time_median_s": bmed, "baseline_solve_time_p95_s": bp95,
            })
        for test in ("mcnemar_p", "wilcoxon_p"):
            adj = holm([r[test] for r in grows])
            for r, a in zip(grows, adj, strict=True):
                r[f"{test}_holm"] = float(a)
        rows.extend(grows)
    return pd.DataFrame(rows, columns=list(TABLE_COLUMNS))


# ============================================================================ outputs
def _f(v, fmt: str = ".3f") -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "–" if not math.isfinite(f) else format(f, fmt)


def _p(v) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "–"
    return f"{f:.2g}" if f < 0.001 else f"{f:.3f}"


def _ms(v) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "–" if not math.isfinite(f) else f"{f * 1e3:.0f}"


def markdown_rows(table: pd.DataFrame) -> list[str]:
    head = ("| group | planner | runs | pairs | success [95% Wilson] | baseline success | McNemar p (Holm) | "
            "arrival ratio median [95% bootstrap] | Wilcoxon p (Holm) | BARN (baseline) | deadline misses "
            "(baseline) | solve median / p95 ms (baseline) |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for r in table.itertuples(index=False):
        lines.append(
            f"| {r.group} | {r.planner} | {r.runs} | {r.pairs} | {_f(r.success_rate, '.2f')} "
            f"[{_f(r.success_lo, '.2f')}, {_f(r.success_hi, '.2f')}] | {_f(r.baseline_success_rate, '.2f')} "
            f"[{_f(r.baseline_success_lo, '.2f')}, {_f(r.baseline_success_hi, '.2f')}] | {_p(r.mcnemar_p)} "
            f"({_p(r.mcnemar_p_holm)}) | {_f(r.arrival_ratio_median)} [{_f(r.arrival_ratio_lo)}, "
            f"{_f(r.arrival_ratio_hi)}] | {_p(r.wilcoxon_p)} ({_p(r.wilcoxon_p_holm)}) | {_f(r.barn_mean)} "
            f"({_f(r.baseline_barn_mean)}) | {_f(100 * r.deadline_miss_share, '.1f')} % "
            f"({_f(100 * r.baseline_deadline_miss_share, '.1f')} %) | {_ms(r.solve_time_median_s)} / "
            f"{_ms(r.solve_time_p95_s)} ({_ms(r.baseline_solve_time_median_s)} / "
            f"{_ms(r.baseline_solve_time_p95_s)}) |")
    return lines


def markdown(table: pd.DataFrame, source: str, seed: int, n_resamples: int) -> str:
    base = table["baseline"].iloc[0] if len(table) else "?"
    lines = [f"# Planners against {base}", "",
             f"Runs: {source}. Paired by terrain content, vehicle, start, seed and plant realisation; a failed "
             "or unreachable run counts as arriving at its Tp (failures are never dropped). Arrival ratio = "
             f"planner / {base} per pair, median and percentile-bootstrap 95 % interval ({n_resamples} resamples, "
             f"seed {seed}). McNemar's exact and Wilcoxon's signed-rank p-values, Holm-corrected over the planners "
             "of a group in parentheses. BARN = success x t_opt / clip(t, 4 t_opt, 8 t_opt). Deadline misses: "
             "share of planning steps (hold rows excluded) whose solve took longer than Tc.", ""]
    lines += markdown_rows(table)
    return "\n".join(lines) + "\n"


def forest_figure(table: pd.DataFrame):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .worlds import PLANNER_COLOR

    n = max(1, len(table))
    fig = Figure(figsize=(8.0, 1.2 + 0.45 * n), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ys = np.arange(n)[::-1]
    labels = []
    for y, r in zip(ys, table.itertuples(index=False), strict=False):
        m, lo, hi = float(r.arrival_ratio_median), float(r.arrival_ratio_lo), float(r.arrival_ratio_hi)
        color = PLANNER_COLOR.get(str(r.planner).split("@", 1)[0], "tab:gray")
        if math.isfinite(m):
            err = [[m - lo], [hi - m]] if math.isfinite(lo) and math.isfinite(hi) else None
            ax.errorbar([m], [y], xerr=err, fmt="o", color=color, capsize=3)
            ax.annotate(f"{m:.2f} [{_f(lo, '.2f')}, {_f(hi, '.2f')}]  Wilcoxon p (Holm) {_p(r.wilcoxon_p_holm)}", (m, y),
                        textcoords="offset points", xytext=(0, 6), ha="center", fontsize=7)
        labels.append(f"{r.group}: {r.planner} ({r.pairs} pairs)")
    ax.axvline(1.0, color="0.3", ls="--", lw=1)
    ax.set_yticks(ys, labels)
    ax.set_xscale("log")
    from matplotlib.ticker import FuncFormatter
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.xaxis.set_minor_formatter(FuncFormatter(
        lambda v, _pos: f"{v:g}" if v > 0 and round(v / 10 ** math.floor(math.log10(v))) in (2, 3, 5) else ""))
    ax.set_xlabel(f"arrival time / {table['baseline'].iloc[0] if len(table) else 'baseline'}'s "
                  "(paired; failure = Tp), median and 95 % bootstrap interval")
    ax.set_ylim(-0.7, n - 0.3)
    ax.grid(alpha=0.3, axis="x")
    return fig


def compare_command(results: list[Path], baseline: str, by: list[str], out: Path | None, db: Path | None,
                    seed: int, n_resamples: int, warn) -> tuple[pd.DataFrame, list[Path]]:
    """``neuroplan compare``: (table, paths written). ConfigError before anything is written."""
    from .terrains import save_figure_atomic

    if n_resamples < 100 or n_resamples > 1_000_000:
        raise ConfigError(None, "--resamples", f"{n_resamples}: expected 100 to 1000000")
    for b in by:
        if b not in BY_COLUMNS:
            raise ConfigError(None, "--by", f"unknown column {b!r} (one of {', '.join(BY_COLUMNS)})")
    if db is not None:
        runs, steps = load_store(Path(db), [Path(r).name for r in results] or None)
        source = f"results store {db}" + (f" (experiments {', '.join(Path(r).name for r in results)})"
                                          if results else "")
        if out is None:
            out = Path(results[0]) if results and Path(results[0]).is_dir() else Path(db).parent
    else:
        if not results:
            raise ConfigError(None, "RESULTS", "give result folders, or --db")
        runs, steps = records_frames(collect_records([Path(r) for r in results], warn))
        source = ", ".join(str(r) for r in results)
        if out is None:
            out = Path(results[0])
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(out, "--out", "exists and is not a folder")
    if not out.parent.is_dir() and not out.is_dir():
        raise ConfigError(out, "--out", f"folder {out.parent} does not exist")
    table = compare_frames(runs, steps, baseline, by, seed, n_resamples)
    out.mkdir(exist_ok=True)
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(out, "--out", "folder is not writable")
    atomic_write_text(out / COMPARE_CSV, table.to_csv(index=False, float_format=format_float))
    atomic_write_text(out / COMPARE_MD, markdown(table, source, seed, n_resamples))
    save_figure_atomic(forest_figure(table), out / COMPARE_PNG, dpi=120)
    return table, [out / COMPARE_CSV, out / COMPARE_MD, out / COMPARE_PNG]


def report_section(exp_dir: Path) -> str | None:
    """The report's section (neuroplan/plots/report.py) when ``exp_dir`` holds compare.csv."""
    path = Path(exp_dir) / COMPARE_CSV
    if not path.is_file():
        return None
    try:
        table = pd.read_csv(path)
        missing = [c for c in TABLE_COLUMNS if c not in table.columns]
    except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        return f"<h2 id='compare'>Planners compared</h2><p class='bad'>{html.escape(str(path))} unreadable: " \
               f"{html.escape(str(exc))}</p>"
    if missing:
        return f"<h2 id='compare'>Planners compared</h2><p class='bad'>{html.escape(str(path))} lacks columns " \
               f"{html.escape(', '.join(missing))}</p>"
    head = ["group", "planner", "runs", "pairs", "success [Wilson 95%]", "baseline success", "McNemar p (Holm)",
            "arrival ratio [bootstrap 95%]", "Wilcoxon p (Holm)", "BARN (baseline)", "deadline misses (baseline)",
            "solve median / p95 ms (baseline)"]
    body = []
    for line in markdown_rows(table)[2:]:
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        body.append("<tr>" + "".join(f"<td class='txt'>{html.escape(c)}</td>" for c in cells) + "</tr>")
    base = html.escape(str(table["baseline"].iloc[0])) if len(table) else "?"
    img = (f"<figure><img class='fig' src='{COMPARE_PNG}' alt='forest plot'><figcaption>{COMPARE_PNG}: paired "
           "arrival ratio per planner and group</figcaption></figure>" if (Path(exp_dir) / COMPARE_PNG).is_file()
           else "")
    return (f"<h2 id='compare'>Planners compared against {base} (neuroplan compare, SPEC §12)</h2>"
            "<p class='meta'>From compare.csv; a failed run counts as arriving at Tp. See compare.md.</p>"
            "<div class='scroll'><table><thead><tr>" + "".join(f"<th class='txt'>{html.escape(h)}</th>" for h in head)
            + "</tr></thead><tbody>" + "".join(body) + "</tbody></table></div>" + img)


__all__ = ["compare_command", "compare_frames", "wilson_interval", "mcnemar_exact", "wilcoxon_p", "holm",
           "bootstrap_median_ci", "report_section"]
