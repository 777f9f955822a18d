"""``neuroplan report RESULTS_DIR``: one self-contained HTML page of an experiment.

Writes ``RESULTS_DIR/report.html`` (atomically). The page needs no network: styles and the
table-sorting script are inline, and every image is linked relatively to files inside
``RESULTS_DIR`` (so the folder can be moved or served as it is). Sections:

1. **Experiment grid**: the terrains, vehicles, planners, starts and seeds found in the run
   folders, and a matrix terrain × vehicle against planner × start whose cells say whether
   the run reached the goal (and when), or that it is missing.
2. **Metrics**: every row of ``metrics.csv`` (one per run): success, arrival, fallbacks and
   the fallback rate (``fallback_rate`` of metrics.csv where the runs report it, else
   fallbacks / n_steps, marked so), bound ratios, clearance, solve times, wall time; with
   the verification verdict and a link to the run's animation. Click a header to sort.
3. **Verification**: :func:`neuroplan.verify.verify_run` is run on every run folder (the
   same independent checks as ``neuroplan verify``), with its table and messages.
4. **Figures**: every PNG of ``RESULTS_DIR/figures/`` (``neuroplan plot``) and Table I.
5. **Animations**: for every run folder holding ``animation.gif`` or ``animation.mp4``
   (``neuroplan animate``).

When ``RESULTS_DIR`` holds ``compare.csv`` (``neuroplan compare``), a section **Planners
compared** follows the metrics: its table and the forest plot ``compare.png``.

The ``load`` handler of the page writes ``data-images-loaded`` / ``data-images-broken`` and
``data-table-rows`` on ``<body>``, so a headless browser can check that it rendered.
"""

from __future__ import annotations

import html
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import ConfigError, read_yaml
from ..results import METRICS_CSV, atomic_write_text, complete_run_dirs, read_run
from .animate import plots_config

REPORT_FILE = "report.html"
FIGURES_DIR = "figures"

#: metrics.csv columns shown in the table, in this order (those present), with a header
METRIC_COLUMNS = (
    ("terrain", "terrain"), ("vehicle", "vehicle"), ("planner", "planner"), ("start", "start"), ("seed", "seed"),
    ("status", "status"),  # only an experiment with an unreachable case has it (experiments.driver, issue 38)
    ("success", "success"), ("arrival_time_s", "arrival (s)"), ("fallbacks", "fallbacks"),
    ("n_steps", "steps"), ("fallback_rate", "fallback rate"), ("max_input_ratio", "max |τ|/bound"),
    ("max_velocity_ratio", "max |ν|/bound"), ("min_clearance_m", "min clearance (m)"),
    ("input_tv_per_s", "input TV (1/s)"), ("solve_time_median_s", "solve median (s)"),
    ("solve_time_p95_s", "solve p95 (s)"), ("solve_time_max_s", "solve max (s)"), ("wall_time_s", "wall (s)"),
    ("path_length_m", "path (m)"),
)

STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;margin:1.2em 2em;color:#222}
h1{font-size:1.5em;margin-bottom:.2em} h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
.meta{color:#555;font-size:.9em}
table{border-collapse:collapse;font-size:.82em;margin:.5em 0}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right;white-space:nowrap}
th{background:#f0f0f0;position:sticky;top:0}
table.sortable th{cursor:pointer} table.sortable th:hover{background:#e0e8f0}
th.asc::after{content:" \\25B2"} th.desc::after{content:" \\25BC"}
td.txt,th.txt{text-align:left}
.ok{background:#e3f4e3} .bad{background:#fbe3e3} .warn{background:#fff4d6} .none{color:#999}
figure{margin:1em 0} figcaption{font-size:.85em;color:#444}
img.fig{max-width:100%;border:1px solid #ddd}
.anims{display:flex;flex-wrap:wrap;gap:1.5em}
nav a{margin-right:1em} .scroll{overflow-x:auto;max-width:100%}
pre{font-size:.8em;background:#f7f7f7;padding:.6em;overflow-x:auto}
"""

SCRIPT = """
function sortTable(th){
  const table=th.closest('table'), tbody=table.tBodies[0], idx=[...th.parentNode.children].indexOf(th);
  const asc=!th.classList.contains('asc');
  [...th.parentNode.children].forEach(h=>h.classList.remove('asc','desc'));
  th.classList.add(asc?'asc':'desc');
  const key=r=>{const c=r.children[idx]; const v=c.dataset.v!==undefined?c.dataset.v:c.textContent.trim();
    const n=parseFloat(v); return (v!==''&&!isNaN(n))?[0,n]:[1,v.toLowerCase()];};
  const rows=[...tbody.rows];
  rows.sort((a,b)=>{const x=key(a),y=key(b); if(x[0]!==y[0]) return x[0]-y[0];
    const c=x[1]<y[1]?-1:x[1]>y[1]?1:0; return asc?c:-c;});
  rows.forEach(r=>tbody.appendChild(r));
}
document.querySelectorAll('table.sortable th').forEach(th=>th.addEventListener('click',()=>sortTable(th)));
window.addEventListener('load',()=>{
  const imgs=[...document.images];
  document.body.dataset.imagesLoaded=imgs.filter(i=>i.complete&&i.naturalWidth>0).length;
  document.body.dataset.imagesBroken=imgs.filter(i=>!(i.complete&&i.naturalWidth>0)).length;
  const t=document.getElementById('metrics');
  document.body.dataset.tableRows=t?t.tBodies[0].rows.length:0;
});
"""


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _num(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(f) else f


def _fmt(v, col: str) -> tuple[str, str]:
    """(display text, sort value) of a metrics cell."""
    if isinstance(v, str) and v.lower() in ("true", "false"):
        v = v.lower() == "true"
    if isinstance(v, (bool, np.bool_)):
        return ("yes" if v else "no"), ("1" if v else "0")
    f = _num(v)
    if f is None:
        return ("–" if v is None or (isinstance(v, float) and math.isnan(v)) or v == "" else str(v)), ""
    if col in ("start", "seed", "fallbacks", "n_steps"):
        return f"{int(f)}", repr(f)
    if col == "fallback_rate":
        return f"{100 * f:.1f} %", repr(f)
    if col.endswith("_ratio"):
        return f"{f:.3f}", repr(f)
    if col.startswith("solve_time"):
        return f"{f * 1e3:.0f} ms" if f < 10 else f"{f:.1f} s", repr(f)
    return f"{f:.3g}" if abs(f) < 1e4 else f"{f:.0f}", repr(f)


def _animation_of(run_dir: Path, names: list[str]) -> Path | None:
    for n in names:
        p = run_dir / n
        if p.is_file():
            return p
    return None


def _rel(path: Path, base: Path) -> str:
    return Path(os.path.relpath(path, base)).as_posix()


def _verify_all(run_dirs: list[Path]) -> dict[str, object]:
    from ..verify import verify_run

    out: dict[str, object] = {}
    for rd in run_dirs:
        try:
            out[rd.name] = verify_run(read_run(rd))
        except ConfigError as exc:
            out[rd.name] = exc
    return out


def _grid_section(df: pd.DataFrame) -> str:
    parts = ["<h2 id='grid'>Experiment grid</h2>"]
    axes = []
    for col in ("terrain", "vehicle", "planner", "start", "seed"):
        if col in df.columns:
            vals = sorted({str(v) for v in df[col].dropna()})
            axes.append(f"<li><b>{_e(col)}s</b>: {_e(', '.join(vals))} ({len(vals)})</li>")
    parts.append(f"<ul>{''.join(axes)}</ul>")
    if not {"terrain", "vehicle", "planner", "start"} <= set(df.columns):
        return "".join(parts)
    planners = sorted({str(v) for v in df["planner"]})
    starts = sorted({int(v) for v in df["start"]})
    cols = [(p, s) for p in planners for s in starts]
    head = "".join(f"<th>{_e(p.upper())} s{s}</th>" for p, s in cols)
    rows = []
    for (t, v), g in sorted(df.groupby(["terrain", "vehicle"]), key=lambda kv: (str(kv[0][1]), str(kv[0][0]))):
        cells = []
        for p, s in cols:
            hit = g[(g["planner"].astype(str) == p) & (g["start"].astype(int) == s)]
            if not len(hit):
                cells.append("<td class='none'>no run</td>")
                continue
            r = hit.iloc[0]
            ok = str(r.get("success")).lower() == "true"
            arr = _num(r.get("arrival_time_s"))
            txt = f"✓ {arr:.1f} s" if ok and arr is not None else "✗ missed"
            cells.append(f"<td class='{'ok' if ok else 'bad'}' title='{_e(r['run_id'])}'>{_e(txt)}</td>")
        rows.append(f"<tr><th class='txt'>({_e(t)}) {_e(str(v).upper())}</th>{''.join(cells)}</tr>")
    parts.append("<table><thead><tr><th class='txt'>terrain, vehicle</th>" + head + "</tr></thead><tbody>"
                 + "".join(rows) + "</tbody></table>")
    parts.append("<p class='meta'>✓ reached the goal (arrival time), ✗ missed it.</p>")
    return "".join(parts)


def _metrics_section(df: pd.DataFrame, verdicts: dict, anims: dict[str, str]) -> str:
    cols = [(c, h) for c, h in METRIC_COLUMNS if c in df.columns]
    computed_rate = "fallback_rate" not in df.columns and {"fallbacks", "n_steps"} <= set(df.columns)
    if computed_rate:
        df = df.copy()
        df["fallback_rate"] = pd.to_numeric(df["fallbacks"], errors="coerce") / pd.to_numeric(
            df["n_steps"], errors="coerce").replace(0, float("nan"))
        at = [c for c, _ in cols].index("n_steps") + 1 if "n_steps" in df.columns else len(cols)
        cols.insert(at, ("fallback_rate", "fallback rate*"))
    head = "".join(f"<th class='{'txt' if c in ('terrain', 'vehicle', 'planner') else ''}'>{_e(h)}</th>"
                   for c, h in cols)
    rows = []
    for _, r in df.iterrows():
        rid = str(r.get("run_id", ""))
        tds = [f"<td class='txt'>{_e(rid)}</td>"]
        for c, _h in cols:
            text, key = _fmt(r.get(c), c)
            cls = "txt" if c in ("terrain", "vehicle", "planner", "status") else ""
            if c == "success":
                cls = "ok" if text == "yes" else "bad"
            elif c.endswith("_ratio") and _num(r.get(c)) is not None and _num(r.get(c)) > 1 + 1e-9:
                cls = "warn"
            tds.append(f"<td class='{cls}' data-v='{_e(key)}'>{_e(text)}</td>")
        v = verdicts.get(rid)
        vtxt = v.verdict if hasattr(v, "verdict") else ("unreadable" if v is not None else "–")
        vcls = "ok" if vtxt.startswith("PASS") else ("bad" if vtxt != "–" else "none")
        tds.append(f"<td class='{vcls} txt'>{_e(vtxt)}</td>")
        a = anims.get(rid)
        tds.append(f"<td class='txt'><a href='#anim-{_e(rid)}'>animation</a></td>" if a else "<td class='none'>–</td>")
        rows.append("<tr>" + "".join(tds) + "</tr>")
    note = ("<p class='meta'>* fallback rate computed here as fallbacks / steps (these runs' metrics.csv has no "
            "fallback_rate column). Ratios above 1 (amber) break a bound.</p>" if computed_rate else
            "<p class='meta'>Ratios above 1 (amber) break a bound.</p>")
    return ("<h2 id='metrics-h'>Metrics (metrics.csv; click a header to sort)</h2>"
            f"<div class='scroll'><table id='metrics' class='sortable'><thead><tr><th class='txt'>run</th>{head}"
            "<th class='txt'>verification</th><th class='txt'>animation</th></tr></thead><tbody>"
            + "".join(rows) + "</tbody></table></div>" + note)


def _verify_section(verdicts: dict) -> str:
    from ..verify import format_table

    good = [v for v in verdicts.values() if hasattr(v, "verdict")]
    bad = {k: v for k, v in verdicts.items() if not hasattr(v, "verdict")}
    n_fail = sum(not v.ok for v in good)
    parts = [f"<h2 id='verify'>Verification (neuroplan verify, SPEC §5)</h2><p>{len(good)} run(s) verified, "
             f"{n_fail} failed{f', {len(bad)} unreadable' if bad else ''}.</p>"]
    if good:
        parts.append(f"<pre>{_e(format_table(good))}</pre>")
        msgs = [f"{v.run_id}: {m}" for v in good for m in v.messages]
        if msgs:
            parts.append("<details><summary>messages (" + str(len(msgs)) + ")</summary><pre>" + _e("\n".join(msgs))
                         + "</pre></details>")
    for k, exc in bad.items():
        parts.append(f"<p class='bad'>{_e(k)}: {_e(exc)}</p>")
    return "".join(parts)


def _figures_section(exp_dir: Path, width: int) -> tuple[str, list[str]]:
    fdir = exp_dir / FIGURES_DIR
    pngs = sorted(fdir.glob("*.png")) if fdir.is_dir() else []
    parts = ["<h2 id='figures'>Figures</h2>"]
    if not pngs:
        parts.append(f"<p class='none'>no figures in {_e(FIGURES_DIR)}/ (run <code>neuroplan plot "
                     f"{_e(exp_dir)}</code>)</p>")
    for p in pngs:
        rel = _rel(p, exp_dir)
        parts.append(f"<figure><img class='fig' src='{_e(rel)}' alt='{_e(p.stem)}' style='width:{width}px'>"
                     f"<figcaption>{_e(rel)}</figcaption></figure>")
    t1 = fdir / "table1.csv"
    if t1.is_file():
        try:
            tab = pd.read_csv(t1)
            parts.append(f"<details><summary>Table I (figures/table1.csv, {len(tab)} rows)</summary>"
                         + tab.to_html(index=False, border=0, escape=True) + "</details>")
        except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            parts.append(f"<p class='bad'>figures/table1.csv unreadable: {_e(exc)}</p>")
    return "".join(parts), [_rel(p, exp_dir) for p in pngs]


def _animations_section(exp_dir: Path, anims: dict[str, str]) -> str:
    parts = ["<h2 id='animations'>Animations (neuroplan animate)</h2>"]
    if not anims:
        parts.append("<p class='none'>no run folder holds an animation (run <code>neuroplan animate RUN_DIR</code>)."
                     "</p>")
        return "".join(parts)
    parts.append("<div class='anims'>")
    for rid, rel in anims.items():
        media = (f"<video src='{_e(rel)}' controls loop muted></video>" if rel.endswith(".mp4")
                 else f"<img src='{_e(rel)}' alt='animation of {_e(rid)} (if it does not show: animations are not "
                      f"committed; neuroplan animate RUN_DIR, or make reproduce for the paper, writes it)'>")
        parts.append(f"<figure id='anim-{_e(rid)}'>{media}<figcaption>{_e(rid)}</figcaption></figure>")
    parts.append("</div>")
    return "".join(parts)


def write_report(exp_dir: str | os.PathLike) -> Path:
    """Write ``exp_dir/report.html``; returns its path. ConfigError when ``exp_dir`` is not an
    experiment folder with complete run folders."""
    exp_dir = Path(exp_dir)
    if not exp_dir.is_dir():
        raise ConfigError(exp_dir, "results_dir", "does not exist or is not a folder")
    runs = complete_run_dirs(exp_dir)
    if not runs:
        raise ConfigError(exp_dir, "results_dir", "no complete run folder inside (expected e.g. results/paper)")
    cfg = plots_config("report")
    mcsv = exp_dir / METRICS_CSV
    if not mcsv.is_file():
        raise ConfigError(mcsv, None, "file not found (neuroplan run writes it)")
    try:
        df = pd.read_csv(mcsv)
    except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ConfigError(mcsv, None, f"cannot read CSV: {exc}") from None
    if "run_id" not in df.columns:
        raise ConfigError(mcsv, "run_id", "missing column")
    have = {r.name for r in runs}
    listed = set(df["run_id"].astype(str))
    # run folders without a metrics.csv row (e.g. written after it) still get a row from metrics.json
    extra = []
    for rd in runs:
        if rd.name not in listed:
            try:
                m = json.loads((rd / "metrics.json").read_text(encoding="utf-8"))
                rk = read_yaml(rd / "config.yaml").get("run", {})
            except (OSError, ValueError, ConfigError, AttributeError):
                continue
            extra.append({"run_id": rd.name, **{k: rk.get(k) for k in ("terrain", "vehicle", "planner", "start", "seed")},
                          **{k: v for k, v in m.items() if k not in ("run_id",)}})
    if extra:
        df = pd.concat([df, pd.DataFrame(extra)], ignore_index=True)
    df = df[df["run_id"].astype(str).isin(have)].sort_values("run_id").reset_index(drop=True)
    verdicts = _verify_all(runs)
    names = [str(n) for n in cfg["animation_names"]]
    anims = {}
    for rd in runs:
        a = _animation_of(rd, names)
        if a is not None:
            anims[rd.name] = _rel(a, exp_dir)
    fig_html, _ = _figures_section(exp_dir, int(cfg["image_width_px"]))
    commits = sorted({str(read_yaml(rd / "config.yaml").get("versions", {}).get("git_commit", "unknown"))
                      for rd in runs})
    n_ok = int((df["success"].astype(str).str.lower() == "true").sum()) if "success" in df.columns else 0
    from .compare import report_section  # issue 35: when neuroplan compare wrote compare.csv here
    compare_html = report_section(exp_dir)
    body = [
        f"<h1>neuroplan experiment <code>{_e(exp_dir.name)}</code></h1>",
        f"<p class='meta'>{len(runs)} run folders, {n_ok} reached the goal; code commit(s) "
        f"{_e(', '.join(c[:12] for c in commits))}. Generated by <code>neuroplan report {_e(exp_dir)}</code>.</p>",
        "<nav><a href='#grid'>grid</a><a href='#metrics-h'>metrics</a><a href='#verify'>verification</a>"
        "<a href='#figures'>figures</a><a href='#animations'>animations</a>"
        + ("<a href='#compare'>compare</a>" if compare_html else "") + "</nav>",
        _grid_section(df),
        _metrics_section(df, verdicts, anims),
        *([compare_html] if compare_html else []),
        _verify_section(verdicts),
        fig_html,
        _animations_section(exp_dir, anims),
    ]
    page = ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<title>neuroplan report: {_e(exp_dir.name)}</title><style>{STYLE}</style></head><body>\n"
            + "\n".join(body) + f"\n<script>{SCRIPT}</script>\n</body></html>\n")
    out = exp_dir / REPORT_FILE
    atomic_write_text(out, page)
    return out


__all__ = ["write_report", "REPORT_FILE"]
