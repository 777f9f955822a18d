"""One source of truth for what a planner reads (issue 36 item 6): the access test.

Every built-in planner runs on a tiny case with a resolved config that records every
``section.key`` it reads (:class:`Recording`, a dict whose sections log their reads, also
through ``get``, ``items``, ``values``, iteration, ``dict()``, ``{**...}``, ``json.dumps`` and
``deepcopy``). A read outside the case's identity (:func:`neuroplan.config.identity.case_identity`)
is a setting that changes the planner's results but not its run id, so that a rerun would skip
the changed case as complete: the test fails on it. DSP runs to its end; NDP, IPOPT and FATROP for two
receding-horizon steps (Tp = 2 Tc), on the UWV and the ASV.

The test asks the identity itself (``case_identity``'s keys), not the registry's declarations,
so it judges any code that computes the identity: on the commit before the registry it fails,
the IPOPT planner reading ``neuro.margin`` (solvers/ipopt.py) which its identity omitted.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from neuroplan.config import Experiment, case_seed, load_terrain, load_vehicle, resolve_case
from neuroplan.config.identity import case_identity
from neuroplan.planners import run_planner

#: heavy (minutes on 2 cores): run by `make test-all`, left out of `make test`, which stays under 10 min
pytestmark = pytest.mark.slow

#: keys of ``run`` that are in the identity under another name
RUN_KEYS = {"run.planner": "planner", "run.start": "start", "run.seed": "seed"}
#: names, which label outputs and decide nothing (the identity leaves them out on purpose: the
#: same case inside any experiment, of a terrain under any file name, is the same case)
LABELS = {"experiment", "run.terrain", "run.vehicle", "terrain.name"}


class Recording(dict):
    """A section of a resolved config that logs ``<section>.<key>`` of every read value."""

    def __init__(self, data: dict, log: set, section: str):
        super().__init__(data)
        self._log, self._section = log, section

    def _read(self, key):
        self._log.add(f"{self._section}.{key}")

    def __getitem__(self, key):
        self._read(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        if key in self:
            self._read(key)
        return super().get(key, default)

    def items(self):
        for k in self.keys():
            self._read(k)
        return super().items()

    def values(self):
        for k in self.keys():
            self._read(k)
        return super().values()

    def __iter__(self):  # dict(x), {**x} then read through __getitem__
        return iter(list(self.keys()))

    def copy(self):
        return {k: self[k] for k in self.keys()}

    def __deepcopy__(self, memo):
        return copy.deepcopy(self.copy(), memo)

    def __reduce_ex__(self, protocol):  # pickling (a process pool) reads everything
        return (dict, (self.copy(),))


class RecordingConfig(Recording):
    """A resolved config whose sections are :class:`Recording`; a top-level value that is
    not a section is logged under its own name."""

    def __init__(self, resolved: dict, log: set):
        super().__init__({k: Recording(v, log, k) if isinstance(v, dict) else v for k, v in resolved.items()}, log, "")

    def _read(self, key):
        if not isinstance(dict.__getitem__(self, key), Recording):
            self._log.add(str(key))


def _resolved(planner: str, vehicle: str) -> dict:
    t, v = load_terrain("quick"), load_vehicle(vehicle)
    exp = Experiment("access", (t,), ("quick",), (v,), (planner,), None, (0,), Path("/tmp"),
                     {"cno.particles": 3, "cno.max_iterations": 2})
    resolved = resolve_case(exp, t, v, planner, 0, 0)
    if planner != "dsp":  # two receding-horizon steps
        resolved["horizon"]["Tp"] = 2 * resolved["horizon"]["Tc"]
    return resolved


def outside_identity(reads: set, resolved: dict) -> list[str]:
    """The reads that are neither in the case's identity nor names."""
    ident = case_identity(resolved)
    out = []
    for r in sorted(reads):
        section = r.partition(".")[0]
        if r in LABELS or RUN_KEYS.get(r) in ident or r in ident:
            continue
        if section != "run" and section in ident:  # a whole section of the identity
            continue
        out.append(r)
    return out


def _run_recorded(planner: str, vehicle: str) -> tuple[set, dict]:
    resolved = _resolved(planner, vehicle)
    log: set = set()
    out = run_planner(RecordingConfig(resolved, log), np.random.default_rng(case_seed(resolved)))
    assert len(out.steps) >= 2
    return log, resolved


@pytest.mark.parametrize("vehicle", ["uwv", "asv"])
@pytest.mark.parametrize("planner", ["dsp", "ndp", "ipopt", "fatrop"])
def test_a_planner_reads_nothing_outside_its_identity(planner, vehicle):
    log, resolved = _run_recorded(planner, vehicle)
    assert any(r.startswith("problem.") for r in log)  # the recording sees the planner's reads
    bad = outside_identity(log, resolved)
    assert not bad, (f"{planner} reads {', '.join(bad)}, outside its case identity: an override of it would "
                     f"change the run's result but not its run id")


def test_the_recording_sees_reads_through_every_door():
    log: set = set()
    cfg = RecordingConfig({"a": {"x": 1, "y": 2}, "b": {"z": 3}, "c": {"w": 4}, "d": {"v": 5}, "top": 7}, log)
    cfg["a"]["x"]
    cfg["a"].get("nope")
    dict(cfg["b"])
    copy.deepcopy(cfg["c"])
    import json
    json.dumps(cfg["d"])
    cfg["top"]
    assert log == {"a.x", "b.z", "c.w", "d.v", "top"}


def test_a_read_outside_the_identity_is_found():
    resolved = _resolved("dsp", "uwv")
    assert outside_identity({"dsp.n", "geometry.beta", "run.seed", "terrain.name"}, resolved) == []
    assert outside_identity({"cno.particles", "neuro.margin", "run.start"}, resolved) == ["cno.particles", "neuro.margin"]
