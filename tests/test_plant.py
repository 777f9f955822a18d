"""The plant (SPEC §11, issue 37): one realisation per case, paired across planners; the
runner executes it; verify checks a disturbed run against the plant and fails it against the
nominal model (the disturbance really acts)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from neuroplan.config import terrain_from_resolved, vehicle_from_resolved
from neuroplan.config.experiment import experiment_from_dict, resolve_case
from neuroplan.results.io import PLANT_FILE, npz_bytes
from neuroplan.sim.plant import Plant, plant_rhs, realise
from neuroplan.vehicles import make_vehicle
from neuroplan.verify import verify_run

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "terrains" / "quick.yaml"
PLANT_UWV = {"mismatch": {"m_c": 1.2}, "force": {"right": 0.005, "left": -0.002, "sigma": 0.002, "tau": 2.0},
             "slip": {"ratio": 0.05, "sigma": 0.02, "tau": 2.0},
             "noise": {"position": 0.005, "heading": 0.005, "velocity": 0.05}, "delay": 0.1}
PLANT_ASV = {"current": {"speed": 0.05, "direction": 1.5708, "sigma": 0.01, "tau": 10.0},
             "force": {"surge": 0.1, "sway": 0.05, "yaw": 0.0, "sigma": 0.02, "tau": 5.0},
             "noise": {"position": 0.01, "heading": 0.005}}


def _experiment(tmp_path: Path, planners: list[str], plant: dict, vehicle: str = "uwv", tp: float = 30.0):
    d = {"experiment": "plant-test", "terrains": [str(QUICK)], "vehicles": [vehicle], "planners": planners,
         "starts": [0], "seeds": [0], "output": str(tmp_path / "out"), "overrides": {"horizon.Tp": tp}, "plant": plant}
    return experiment_from_dict(d, tmp_path / "exp.yaml"), d


def _realisation_bytes(exp, planner: str) -> bytes:
    r = resolve_case(exp, exp.terrains[0], exp.vehicles[0], planner, 0, 0)
    return npz_bytes(realise(r, make_vehicle(vehicle_from_resolved(r))), "plant")


@pytest.mark.parametrize("vehicle,plant", [("uwv", PLANT_UWV), ("asv", PLANT_ASV)])
def test_every_planner_of_a_case_meets_the_same_realisation(tmp_path, vehicle, plant):
    exp, _ = _experiment(tmp_path, ["ndp", "ipopt", "dsp"], plant, vehicle)
    got = {p: _realisation_bytes(exp, p) for p in exp.planners}
    assert got["ndp"] == got["ipopt"] == got["dsp"]
    # adding or removing another planner of the experiment does not change it
    alone, _ = _experiment(tmp_path, ["dsp"], plant, vehicle)
    assert _realisation_bytes(alone, "dsp") == got["dsp"]
    # ... while another seed, or another plant, is another world
    other = dict(plant, noise={"position": 0.02, "heading": 0.0, "velocity": 0.0})
    changed, _ = _experiment(tmp_path, ["dsp"], other, vehicle)
    assert _realisation_bytes(changed, "dsp") != got["dsp"]
    r = resolve_case(exp, exp.terrains[0], exp.vehicles[0], "dsp", 0, 1)
    assert npz_bytes(realise(r, make_vehicle(vehicle_from_resolved(r))), "plant") != got["dsp"]


def test_a_component_realisation_is_its_own_stream(tmp_path):
    """The noise a case meets does not change when its current's strength does (one child
    stream per component, drawn on the fixed grid of the whole run)."""
    a, _ = _experiment(tmp_path, ["dsp"], PLANT_ASV, "asv")
    b, _ = _experiment(tmp_path, ["dsp"], dict(PLANT_ASV, current=dict(PLANT_ASV["current"], sigma=0.05)), "asv")
    ra = resolve_case(a, a.terrains[0], a.vehicles[0], "dsp", 0, 0)
    rb = resolve_case(b, b.terrains[0], b.vehicles[0], "dsp", 0, 0)
    V = make_vehicle(vehicle_from_resolved(ra))
    # the world key differs (the plant settings enter it), so the draws differ; what stays is
    # that each component is drawn alone: zero sigma draws nothing and gives the constant
    ca, cb = realise(ra, V)["current"], realise(rb, V)["current"]
    assert ca.shape == cb.shape == (int(round(V.Tp / V.h)) + 2 * V.n_exec, 2)
    assert not np.allclose(ca, cb)
    zero, _ = _experiment(tmp_path, ["dsp"], {"current": {"speed": 0.1, "direction": 0.0}}, "asv")
    rz = resolve_case(zero, zero.terrains[0], zero.vehicles[0], "dsp", 0, 0)
    assert np.array_equal(realise(rz, V)["current"], np.tile([0.1, 0.0], (ca.shape[0], 1)))


def test_current_enters_the_kinematics_only(tmp_path):
    exp, _ = _experiment(tmp_path, ["dsp"], {"current": {"speed": 0.1, "direction": np.pi / 2}}, "asv")
    r = resolve_case(exp, exp.terrains[0], exp.vehicles[0], "dsp", 0, 0)
    V = make_vehicle(vehicle_from_resolved(r))
    z = np.array([1.0, 1.0, 0.3, 0.2, 0.01, 0.05])
    tau = np.array([1.0, 0.1])
    f0 = V.f(z, tau)
    f1 = plant_rhs(V, z, tau, {"current": np.array([0.0, 0.1])})
    assert np.allclose(f1 - f0, [0.0, 0.1, 0, 0, 0, 0], atol=1e-15)
    # a plant that is the model executes the model's own rollout, bit for bit
    nominal, _ = _experiment(tmp_path, ["dsp"], {"current": {"speed": 0.0}}, "asv")
    rn = resolve_case(nominal, nominal.terrains[0], nominal.vehicles[0], "dsp", 0, 0)
    P = Plant(rn, V)
    taus = np.tile(tau, (5, 1))
    zs, applied = P.execute(z, taus, 0)
    assert np.array_equal(zs, V.rollout(z, taus)) and np.array_equal(applied, taus)
    assert np.array_equal(P.measure(0, z), z)


def test_delay_shifts_the_inputs_by_whole_substeps(tmp_path):
    exp, _ = _experiment(tmp_path, ["dsp"], {"delay": 0.2, "mismatch": {"m_c": 1.0}})
    r = resolve_case(exp, exp.terrains[0], exp.vehicles[0], "dsp", 0, 0)
    V = make_vehicle(vehicle_from_resolved(r))
    P = Plant(r, V)
    assert P.delay == 2
    z = V.rest_state(0.5, 0.5, 0.0)
    taus = np.arange(10, dtype=float).reshape(5, 2) / 100
    _, applied = P.execute(z, taus, 0)
    assert np.array_equal(applied[:2], np.zeros((2, 2))) and np.array_equal(applied[2:], taus[:3])
    _, applied2 = P.execute(z, taus, 5)
    assert np.array_equal(applied2[:2], taus[3:])


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "neuroplan.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def test_a_disturbed_run_verifies_against_its_plant_and_fails_against_the_model(tmp_path):
    _, d = _experiment(tmp_path, ["dsp"], PLANT_UWV)
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(d))
    proc = _cli("run", tmp_path / "exp.yaml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (run_dir,) = [p for p in (tmp_path / "out" / "plant-test").iterdir() if p.is_dir() and p.name.startswith("quick")]
    assert (run_dir / PLANT_FILE).exists()
    with np.load(run_dir / PLANT_FILE) as f:
        assert {"settings", "force", "slip", "noise", "mismatch_names", "delay_steps"} <= set(f.files)
        assert int(f["delay_steps"]) == 1
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert cfg["plant"]["slip"]["ratio"] == 0.05
    good = verify_run(run_dir)
    assert good.against == "plant" and good.dynamics_ok, good.messages
    assert good.ok, good.messages
    assert good.nominal_drift_m > 0.01  # the model alone would have gone elsewhere
    bad = verify_run(run_dir, model="nominal")
    assert not bad.dynamics_ok and not bad.ok
    proc = _cli("verify", "--model", "nominal", run_dir, cwd=tmp_path)
    assert proc.returncode == 1 and "FAIL(dynamics" in proc.stdout
    proc = _cli("verify", run_dir, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout


def test_a_run_without_a_plant_writes_no_realisation(tmp_path):
    d = {"experiment": "nominal", "terrains": [str(QUICK)], "vehicles": ["uwv"], "planners": ["dsp"],
         "output": str(tmp_path / "out"), "overrides": {"horizon.Tp": 3.0}}
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(d))
    assert _cli("run", tmp_path / "exp.yaml", cwd=tmp_path).returncode == 0
    (run_dir,) = [p for p in (tmp_path / "out" / "nominal").iterdir() if p.is_dir() and p.name.startswith("quick")]
    assert not (run_dir / PLANT_FILE).exists()
    assert "plant" not in yaml.safe_load((run_dir / "config.yaml").read_text())
    assert terrain_from_resolved(yaml.safe_load((run_dir / "config.yaml").read_text())).name == "quick"
