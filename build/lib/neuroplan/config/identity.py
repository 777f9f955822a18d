"""Case identity: the hash of a resolved run config names its run folder and seeds its
random stream."""

from __future__ import annotations

import hashlib
import json

import numpy as np


def config_hash(resolved: dict) -> str:
    """Stable hash of a resolved config (what names its run folder)."""
    blob = json.dumps(resolved, sort_keys=True, separators=(",", ":"), default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


def run_id(resolved: dict) -> str:
    r = resolved["run"]
    return f"{r['terrain']}-{r['vehicle']}-{r['planner']}-s{r['start']}-seed{r['seed']}-{config_hash(resolved)}"



def case_seed(resolved: dict) -> np.random.SeedSequence:
    """The seed sequence of a case's random stream: its seed and its config hash."""
    key = int(run_id(resolved).rsplit("-", 1)[1], 16)
    return np.random.SeedSequence([int(resolved["run"]["seed"]), key])
