"""plans.npz (SPEC §6 revision 2), ``neuroplan animate`` and ``neuroplan report``.

One small experiment folder: a short NDP run on the quick terrain (UWV, a reduced CNO) and a
short DSP run on terrain (a) (UWV), both written by the runner (so with plans.npz), then
animated and reported. The report is opened in headless Chromium when it is installed.
"""

from __future__ import annotations

import html.parser
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from neuroplan.config import Experiment, load_terrain, load_vehicle, resolve_case
from neuroplan.experiments.driver import run_case
from neuroplan.plots.animate import animate_run, plots_config
from neuroplan.plots.report import REPORT_FILE
from neuroplan.results import read_run, rebuild_metrics_csv
from neuroplan.results.plans import PLANS_FILE, REQUIRED_KEYS, read_plans

CHROMIUM = next((c for c in ("chromium", "chromium-browser", "google-chrome") if shutil.which(c)), None)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *args], capture_output=True, text=True)


def _resolved(terrain, vehicle, planner, tp, tmp, overrides=None):
    t, v = load_terrain(terrain), load_vehicle(vehicle)
    exp = Experiment("anim", (t,), (terrain,), (v,), (planner,), (0,), (0,), tmp, dict(overrides or {}))
    r = resolve_case(exp, t, v, planner, 0, 0)
    r["horizon"]["Tp"] = tp
    return r


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("anim")
    exp_dir = tmp / "anim"
    exp_dir.mkdir()
    ndp = run_case(_resolved("quick", "uwv", "ndp", 5.0, tmp, {"cno.particles": 4, "cno.max_iterations": 2}),
                   str(exp_dir))
    dsp = run_case(_resolved("a", "uwv", "dsp", 6.0, tmp), str(exp_dir))
    rebuild_metrics_csv(exp_dir)
    return exp_dir, exp_dir / ndp["run_id"], exp_dir / dsp["run_id"]


# ============================================================================ plans.npz
@pytest.mark.parametrize("which", ["ndp", "dsp"])
def test_plans_npz_records_every_step(experiment, which):
    _, ndp_dir, dsp_dir = experiment
    rd = ndp_dir if which == "ndp" else dsp_dir
    run = read_run(rd)
    P = read_plans(rd)
    assert set(REQUIRED_KEYS) <= set(P)
    S = len(run.steps)
    assert S > 0 and len(P["t"]) == S
    np.testing.assert_allclose(P["t"], run.steps["t"].to_numpy(float))
    np.testing.assert_array_equal(P["accepted"], run.steps["accepted"].astype(str).str.lower() == "true")
    np.testing.assert_array_equal(P["waypoint"], run.steps["waypoint"].to_numpy(int))
    assert list(P["phase"]) == list(run.steps["phase"].astype(str))
    K, nx, m = P["plan_tau"].shape[1], len(P["state_names"]), len(P["input_names"])
    assert P["plan_z"].shape == (S, K + 1, nx) and P["backup_z"].shape == (S, K + 1, nx)
    assert P["plan_z"].dtype == np.float32 and P["backup_tau"].shape == (S, K, m)
    assert K == round(float(P["T"]) / float(P["h"]))
    # cells: every step names 1..3 valid cells, every cell is a closed convex polygon
    n_cells = len(P["cell_n_facets"])
    for row in P["step_cells"]:
        idx = row[row >= 0]
        assert 1 <= len(idx) <= 3 and np.all(idx < n_cells)
    # what was executed on [t_s, t_s + Tc] is the start of the plan if accepted, else of the backup
    ne = int(round(float(P["Tc"]) / float(P["h"])))
    xy = run.trajectory[["x", "y"]].to_numpy(float)
    tol = 2e-4 if which == "ndp" else 2e-2  # DSP's plan is its kinematic rollout, executed on the dynamics
    for s in range(S):
        chosen = P["plan_z"][s] if P["accepted"][s] else P["backup_z"][s]
        assert (P["has_plan"][s] if P["accepted"][s] else P["has_backup"][s])
        got = xy[s * ne: s * ne + ne + 1]
        np.testing.assert_allclose(chosen[: len(got), :2], got, atol=tol, err_msg=f"step {s}")
    if which == "ndp":
        assert P["has_backup"].all() and str(P["planner"]) == "ndp"
    else:
        assert str(P["planner"]) == "dsp" and not P["has_backup"][P["accepted"]].any()


def test_read_plans_refuses_a_folder_without_it(experiment, tmp_path):
    _, ndp_dir, _ = experiment
    old = tmp_path / ndp_dir.name
    shutil.copytree(ndp_dir, old)
    (old / PLANS_FILE).unlink()
    proc = _cli("animate", str(old))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and PLANS_FILE in lines[0] and "Traceback" not in proc.stderr
    assert not (old / "animation.gif").exists()


# ============================================================================ animate
def test_animation_has_a_frame_per_step_and_its_size(experiment, tmp_path):
    _, ndp_dir, _ = experiment
    cfg = plots_config("animate")
    out = tmp_path / "ndp.gif"
    res = animate_run(ndp_dir, out, fps=5, quiet=True)
    S = len(read_plans(ndp_dir)["t"])
    assert res.path == out and res.steps == S and res.frames == S + 1
    im = Image.open(out)
    assert im.format == "GIF" and im.n_frames == S + 1
    w, h = (round(float(v) * float(cfg["dpi"])) for v in cfg["figsize"])
    assert im.size == (w, h) == (res.width, res.height)
    assert 0 < out.stat().st_size <= int(cfg["max_bytes"])
    # frames are not all the same picture (the clock, trail and plan move)
    im.seek(0)
    first = np.asarray(im.convert("RGB")).copy()
    im.seek(S)
    last = np.asarray(im.convert("RGB")).copy()
    assert first.std() > 10 and np.mean(np.any(first != last, axis=-1)) > 1e-3
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_animate_cli_default_output_and_bad_input(experiment, tmp_path):
    _, _, dsp_dir = experiment
    proc = _cli("animate", str(dsp_dir), "--fps", "8")
    assert proc.returncode == 0, proc.stderr
    gif = dsp_dir / "animation.gif"
    assert gif.is_file() and Image.open(gif).n_frames == len(read_run(dsp_dir).steps) + 1
    for args, word in (([str(dsp_dir), "--out", str(tmp_path / "x.png")], "--out"),
                       ([str(dsp_dir), "--fps", "0", "--out", str(tmp_path / "y.gif")], "--fps"),
                       ([str(tmp_path / "missing")], "does not exist"),
                       ([str(dsp_dir), "--out", str(tmp_path / "no" / "z.gif")], "does not exist")):
        p = _cli("animate", *args)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and word in lines[0], (args, p.stderr)
    assert not list(tmp_path.iterdir())


# ============================================================================ report
class _Refs(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.srcs: list[str] = []
        self.links: list[str] = []
        self.metrics_rows = 0
        self._in_metrics = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("img", "video", "source") and a.get("src"):
            self.srcs.append(a["src"])
        if tag == "a" and a.get("href"):
            self.links.append(a["href"])
        if tag == "table" and a.get("id") == "metrics":
            self._in_metrics = True
        if tag == "tr" and self._in_metrics:
            self.metrics_rows += 1

    def handle_endtag(self, tag):
        if tag == "table":
            self._in_metrics = False


@pytest.fixture(scope="module")
def report(experiment):
    exp_dir, ndp_dir, dsp_dir = experiment
    animate_run(ndp_dir, quiet=True)  # ndp_dir/animation.gif
    figs = exp_dir / "figures"
    figs.mkdir(exist_ok=True)
    Image.fromarray(np.full((40, 60, 3), (30, 120, 200), np.uint8)).save(figs / "fig05.png")
    proc = _cli("report", str(exp_dir))
    assert proc.returncode == 0, proc.stderr
    return exp_dir, exp_dir / REPORT_FILE


def test_report_lists_every_run_and_its_images_exist(report, experiment):
    exp_dir, page = report
    text = page.read_text(encoding="utf-8")
    runs = sorted(p.name for p in exp_dir.iterdir() if (p / "COMPLETE").is_file())
    assert len(runs) == 2
    refs = _Refs()
    refs.feed(text)
    assert refs.metrics_rows == 1 + len(runs)  # header + one per run
    for rid in runs:
        assert rid in text
    assert "http://" not in text and "https://" not in text  # no network
    assert "figures/fig05.png" in refs.srcs
    assert any(s.endswith("animation.gif") for s in refs.srcs)
    for src in refs.srcs:
        assert not src.startswith(("/", "data:")) and (exp_dir / src).is_file(), src
    for href in refs.links:
        if href.startswith("#"):
            assert f"id='{href[1:]}'" in text, href
    # the verifier's verdicts are in the page (both runs are short: they do not arrive)
    assert text.count("FAIL(arrival)") + text.count("PASS") >= len(runs)
    assert "Experiment grid" in text and "Verification" in text


def test_report_bad_input_exits_2(tmp_path):
    p = _cli("report", str(tmp_path / "nothing"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    p = _cli("report", str(tmp_path))  # a folder without run folders
    assert p.returncode == 2 and "no complete run folder" in p.stderr
    assert not (tmp_path / REPORT_FILE).exists()


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed (Debian: apt-get install chromium)")
def test_report_renders_in_headless_chromium(report, tmp_path):
    exp_dir, page = report
    base = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
            f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000", "--hide-scrollbars"]
    url = page.resolve().as_uri()
    dom = subprocess.run([*base, "--dump-dom", url], capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", dom.stdout)
    assert body, dom.stdout[:500]
    attrs = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))
    n_img = text_imgs = page.read_text(encoding="utf-8").count("<img ")
    assert text_imgs >= 2
    assert attrs.get("images-loaded") == str(n_img) and attrs.get("images-broken") == "0", attrs
    assert attrs.get("table-rows") == "2", attrs
    shot = tmp_path / "shot.png"
    sc = subprocess.run([*base, f"--screenshot={shot}", "--window-size=1280,900", url], capture_output=True,
                        text=True, timeout=120)
    assert sc.returncode == 0 and shot.is_file(), sc.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (900, 1280) and img.std() > 5  # not a blank page


@pytest.mark.skipif(shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None, reason="ffmpeg not installed")
def test_animation_as_mp4(experiment, tmp_path):
    _, ndp_dir, _ = experiment
    out = tmp_path / "ndp.mp4"
    res = animate_run(ndp_dir, out, fps=4, quiet=True)
    S = len(read_plans(ndp_dir)["t"])
    hold = max(1, round(float(plots_config("animate")["final_hold_s"]) * 4))
    assert res.frames == S + hold and out.stat().st_size > 0
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
                            "stream=nb_read_frames,width,height,codec_name", "-of", "default=noprint_wrappers=1",
                            str(out)], capture_output=True, text=True, check=True)
    info = dict(line.split("=", 1) for line in probe.stdout.split())
    assert info["codec_name"] == "h264" and int(info["nb_read_frames"]) == S + hold
    assert int(info["width"]) == res.width + res.width % 2 and int(info["height"]) == res.height + res.height % 2
