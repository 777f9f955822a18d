"""Fuzzing of the YAML -> configuration layer: anything either loads or raises ConfigError.

Arbitrary YAML-shaped data (nested dicts and lists of strings, integers of any size, floats
including nan and inf, booleans and None) and mutations of valid terrains, vehicles and
experiments (a key dropped, a value replaced by random data, an override added) go through
``terrain_from_dict``, ``vehicle_from_dict``, ``experiment_from_dict`` and
``parse_yaml_text``. Any exception other than :class:`ConfigError` is a bug, and so is an
error message that is not exactly one line. Warnings (numpy overflow and the like) are
errors here too.
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument

from neuroplan.config import (
    ConfigError,
    data_root,
    experiment_from_dict,
    load_defaults,
    parse_yaml_text,
    terrain_from_dict,
    vehicle_from_dict,
)
from neuroplan.vehicles import make_vehicle
from neuroplan.world.gridpath import check_grid_size

pytestmark = pytest.mark.filterwarnings("error")
FUZZ = settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", 200)), deadline=None, suppress_health_check=[HealthCheck.too_slow])

TERRAINS = {n: yaml.safe_load((data_root() / "terrains" / f"{n}.yaml").read_text()) for n in ("quick", "b", "e")}
VEHICLES = {n: yaml.safe_load((data_root() / "configs" / "vehicles" / f"{n}.yaml").read_text()) for n in ("uwv", "asv")}
EXPERIMENT = {"experiment": "fuzz", "terrains": ["quick"], "vehicles": ["uwv"], "planners": ["ndp"],
              "starts": [0], "seeds": [0], "output": "out", "overrides": {"cno.particles": 4}}


def _dotted(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.extend(_dotted(v, key + ".") if isinstance(v, dict) else [key])
    return out


#: every key an override may name (plus a few that it may not)
OVERRIDE_KEYS = sorted(set(_dotted(load_defaults()) + _dotted({"horizon": VEHICLES["uwv"]["horizon"]})
                           + ["vehicle." + k for k in _dotted({k: v for k, v in VEHICLES["uwv"].items() if k != "horizon"})]
                           + ["vehicle." + k for k in _dotted({k: v for k, v in VEHICLES["asv"].items() if k != "horizon"})]
                           + ["terrain.box", "run.seed", "cno", "cno..particles", ".x", "horizon.T.x"]))

# ----------------------------------------------------------------------------- strategies
SPECIAL_FLOATS = st.sampled_from([0.0, -0.0, -1.0, 1e-308, 5e-324, 1e308, -1e308, math.nan, math.inf, -math.inf])
SCALARS = st.one_of(
    st.none(), st.booleans(),
    st.integers(), st.integers(min_value=-3, max_value=3), st.sampled_from([2**63, 2**64]),
    st.sampled_from([10**400, -(10**400)]),  # beyond the float range
    st.floats(allow_nan=True, allow_infinity=True), SPECIAL_FLOATS,
    st.text(max_size=12), st.sampled_from(["", "a", "uwv", "asv", "quick", "ndp", "../x", "/", ".", "..", "a\nb",
                                           "x.yaml", "\x00", "rect", "polygon", "1.5"]),
)
KEYS = st.one_of(st.text(max_size=10), st.integers(), st.none(), st.booleans(),
                 st.sampled_from(["box", "rect", "polygon", "params", "bounds", "horizon", "h", "T", "Tc", "name"]))
DATA = st.recursive(SCALARS, lambda c: st.lists(c, max_size=5) | st.dictionaries(KEYS, c, max_size=5),
                    max_leaves=25)
#: DATA that yaml.safe_dump can write (string keys)
DUMPABLE = st.recursive(SCALARS, lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=10), c, max_size=5),
                        max_leaves=25)


def _paths(node, prefix=()):
    """Every position in a nested structure, as a tuple of keys / indices."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


NEAR = st.one_of(st.floats(-20, 20), st.integers(-3, 30), SPECIAL_FLOATS, st.sampled_from([1e6, 1.1e6, 1e-9]))


@st.composite
def mutated(draw, base: dict, extra_keys=()):
    """``base`` with 1-3 mutations: drop a key or item, replace a value by random data,
    replace a number by another number (near-valid data reaches the deeper checks), add a key."""
    d = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(d) if p]
        op = draw(st.sampled_from(["drop", "replace", "number", "number", "add"])) if paths else "add"
        if op == "number":
            numeric = [p for p in paths if isinstance(_get(d, p), (int, float)) and not isinstance(_get(d, p), bool)]
            if numeric:
                path = draw(st.sampled_from(numeric))
                _get(d, path[:-1])[path[-1]] = draw(NEAR)
                continue
            op = "replace"
        if op == "add":
            parents = [p for p in _paths(d) if isinstance(_get(d, p), dict)]
            parent = _get(d, draw(st.sampled_from(parents)))
            key = draw(st.sampled_from(list(extra_keys)) | KEYS) if extra_keys else draw(KEYS)
            parent[key] = draw(DATA)
            continue
        path = draw(st.sampled_from(paths))
        parent = _get(d, path[:-1])
        if op == "drop":
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(DATA)
    return d


def _get(d, path):
    for k in path:
        d = d[k]
    return d


def _check(fn, *args):
    """fn(*args) loads, or raises ConfigError with a one-line message; anything else fails."""
    try:
        out = fn(*args)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and "\r" not in msg, repr(msg)
        assert msg.count(": ") >= 2, msg
        _event(f"{fn.__name__}: ConfigError")
        return None
    _event(f"{fn.__name__}: loaded")
    return out


def _event(text: str) -> None:
    """hypothesis.event (statistics: how much loads), also usable from plain tests."""
    try:
        event(text)
    except InvalidArgument:  # not inside a hypothesis test
        pass


# ----------------------------------------------------------------------------- terrain
@FUZZ
@given(st.one_of(DATA, st.sampled_from(list(TERRAINS.values())).flatmap(mutated)))
def test_terrain_from_dict(d):
    t = _check(terrain_from_dict, d, "fuzz.yaml")
    if t is not None:  # a loaded terrain survives its own round trip and sizes its grid
        assert _check(terrain_from_dict, t.to_dict(), "again.yaml") is not None
        _check(check_grid_size, t, 0.05, 4_000_000)


@FUZZ
@given(st.sampled_from(list(TERRAINS.values())).flatmap(
    lambda t: mutated({"obstacles": t["obstacles"], "starts": t["starts"]}, ())))
def test_terrain_geometry_values(part):
    """Mutations of the obstacle and start lists of a terrain that is otherwise valid."""
    d = {**TERRAINS["quick"], **part}
    t = _check(terrain_from_dict, d, "fuzz.yaml")
    if t is not None:
        _check(check_grid_size, t, 0.05, 4_000_000)


# ----------------------------------------------------------------------------- vehicle
@FUZZ
@given(st.one_of(DATA, st.sampled_from(list(VEHICLES.values())).flatmap(mutated)))
def test_vehicle_from_dict(d):
    v = _check(vehicle_from_dict, d, "fuzz.yaml")
    if v is not None:  # a loaded vehicle survives its own round trip and builds its model
        assert _check(vehicle_from_dict, v.to_dict(), "again.yaml") is not None
        make_vehicle(v)


# ----------------------------------------------------------------------------- experiment
@pytest.fixture(scope="module")
def exp_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz_experiment")


@st.composite
def overrides(draw):
    keys = st.sampled_from(OVERRIDE_KEYS) | st.text(max_size=12)
    return draw(st.dictionaries(keys, DATA | SPECIAL_FLOATS | st.lists(SPECIAL_FLOATS, max_size=3), max_size=3))


@FUZZ
@given(st.one_of(
    DATA,
    mutated(EXPERIMENT, extra_keys=("overrides", "starts", "seeds", "output", "experiment")),
    overrides().map(lambda ov: {**EXPERIMENT, "overrides": ov}),
    overrides().map(lambda ov: {**EXPERIMENT, "vehicles": ["asv"], "overrides": ov}),
))
def test_experiment_from_dict(exp_dir, d):
    before = sorted(exp_dir.rglob("*"))
    _check(experiment_from_dict, d, exp_dir / "fuzz.yaml")
    assert sorted(exp_dir.rglob("*")) == before, "loading an experiment wrote something"


# ----------------------------------------------------------------------------- YAML text
TOKENS = st.sampled_from(["&a ", "*a", "&b ", "*b", "[", "]", "{", "}", ",", ": ", ":", "- ", "? ", "!!str ",
                          "!!python/object:os.system ", "!!binary ", "!!set ", "<<: ", "|", ">", "'", '"', "#",
                          "\n", "\n  ", "  ", "\t", "---\n", "...\n", "%YAML 1.1\n", "%TAG ! x\n", ".nan", ".inf",
                          "1e400", "0x1F", "0o17", "2001-12-14", "~", "null", "yes", "\\", "\x00", "\ufeff",
                          "\ud800", "key", "terrains", "quick"])


@FUZZ
@given(st.one_of(
    st.text(max_size=200),
    st.lists(TOKENS, max_size=40).map("".join),
    st.tuples(DUMPABLE, st.integers(0, 200), st.text(max_size=5)).map(
        lambda t: (lambda s: s[:t[1]] + t[2] + s[t[1]:])(yaml.safe_dump(t[0], default_flow_style=None))),
))
def test_parse_yaml_text(text):
    _check(parse_yaml_text, text, "fuzz.yaml")


# An int beyond sys.get_int_max_str_digits() digits: str() and repr() of it raise ValueError
# (hypothesis cannot show it either, hence plain tests).
GIANT = 10**5000


@pytest.mark.parametrize("path", [("box", 1), ("inflation",), ("starts", 0, 0), ("obstacles", 0, "rect", 2), ("name",)])
def test_terrain_giant_int(path):
    d = copy.deepcopy(TERRAINS["quick"])
    _get(d, path[:-1])[path[-1]] = GIANT
    assert _check(terrain_from_dict, d, "fuzz.yaml") is None


@pytest.mark.parametrize("path", [("params", "r"), ("bounds", "tau_max", 0), ("horizon", "T"), ("footprint",),
                                  ("terminal_tol",), ("model",)])
def test_vehicle_giant_int(path):
    d = copy.deepcopy(VEHICLES["uwv"])
    _get(d, path[:-1])[path[-1]] = GIANT
    assert _check(vehicle_from_dict, d, "fuzz.yaml") is None


@pytest.mark.parametrize("change", [{"terrains": [GIANT]}, {"vehicles": [GIANT]}, {"seeds": [GIANT]},
                                    {"starts": [GIANT]}, {"experiment": GIANT}, {"output": GIANT},
                                    {"overrides": {"cno.particles": GIANT}}, {"overrides": {"cno.budget_s": GIANT}},
                                    {"overrides": {GIANT: 1}}, {"planners": [GIANT]}])
def test_experiment_giant_int(exp_dir, change):
    assert _check(experiment_from_dict, {**EXPERIMENT, **change}, exp_dir / "fuzz.yaml") is None


def test_alias_bomb_is_refused_quickly():
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 12)]
    with pytest.raises(ConfigError, match="alias bomb"):
        parse_yaml_text("\n".join(lines), "bomb.yaml")
