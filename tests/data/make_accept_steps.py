"""Record the steps of real runs for tests/test_accept.py (the acceptance rule of SPEC §3).

    .venv/bin/python tests/data/make_accept_steps.py      # writes tests/data/accept_steps.npz

Runs the IPOPT planner (configs/ipopt.yaml, today's defaults) on the cases below and keeps
every ``EVERY``-th step (and every step that fell back, or recovered) as replayable data:
case keys, waypoint index, phase, the present state, the unextended backup and the input
executed last. The test rebuilds the extended backup, the anchor and the problem from them
with the code under test, so the bank stays valid while the code changes as long as the
runs' states are plausible ones.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from neuroplan.config import case_seed, load_experiment  # noqa: E402
from neuroplan.experiments.driver import expand_cases  # noqa: E402
from neuroplan.planners.procedure import run_procedure  # noqa: E402
from neuroplan.solvers import make_solver_factory  # noqa: E402

CASES = [("a", "uwv", 0), ("e", "uwv", 1), ("c", "uwv", 0), ("a", "asv", 0), ("e", "asv", 1), ("d", "asv", 1)]
EVERY = 6


def main() -> None:
    exp = load_experiment(ROOT / "configs" / "ipopt.yaml")
    cases = expand_cases(exp, {"problem.jit": False})
    rec: dict[str, list] = {k: [] for k in ("terrain", "vehicle", "start", "i", "phase", "z", "backup_tau", "backup_z",
                                            "x_last")}
    for terrain, vehicle, start in CASES:
        c = next(c for c in cases if (c["run"]["terrain"], c["run"]["vehicle"], int(c["run"]["start"])) == (terrain, vehicle, start))
        steps: list[dict] = []
        run_procedure(c, make_solver_factory(c), np.random.default_rng(case_seed(c)), step_hook=steps.append)
        for k, s in enumerate(steps):
            if k % EVERY and s["accepted"] and not s["ctx"].recovering:
                continue
            for key, v in (("terrain", terrain), ("vehicle", vehicle), ("start", start), ("i", s["i"]),
                           ("phase", s["phase"]), ("z", s["z"]), ("backup_tau", s["backup_tau"]),
                           ("backup_z", s["backup_z"]), ("x_last", s["x_last"])):
                rec[key].append(v)
        print(f"{terrain}-{vehicle}-s{start}: {len(steps)} steps, kept {sum(1 for t in rec['terrain'])} in all", flush=True)
    out = {}
    for k, v in rec.items():
        if k in ("terrain", "vehicle", "phase", "start", "i"):
            out[k] = np.array(v)
        else:  # arrays of per-vehicle shapes
            out[k] = np.empty(len(v), dtype=object)
            for j, a in enumerate(v):
                out[k][j] = np.asarray(a, float)
    np.savez_compressed(Path(__file__).with_name("accept_steps.npz"), **out)


if __name__ == "__main__":
    main()
