"""The plant: the simulated vehicle, which may differ from the planner's model (SPEC §11).

Without a ``plant:`` section (or with one in which nothing acts) the plant is the planner's
model: it executes the inputs with the model's own RK4 rollout and the planner measures the
exact state, so every run is what it was before the plant existed (results/paper
byte-identical). Otherwise (settings checked by :mod:`neuroplan.config.plant`):

* **mismatch**: the plant's vehicle is built from the vehicle YAML's parameters times the
  factors (a list-valued parameter such as the ASV's d11 = [d0, d1] scales as a whole);
* **current** (ASV): a world-frame water current V_c(t) = speed (cos direction, sin direction)
  + a first-order Gauss-Markov vector b(t), db = -b/tau dt + sigma sqrt(2/tau) dW per world
  axis (stationary standard deviation sigma); it enters the kinematics,
  p' = R(psi) [u, v] + V_c, with u, v the velocities relative to the water (the irrotational
  current model of marine control, Fossen 2011 §10.3), the kinetics unchanged;
* **force**: an additive disturbance, constant plus Gauss-Markov per component: ASV
  body-frame surge force, sway force (N) and yaw moment (N m), m11 u' += F_u, m22 v' += F_v,
  m33 r' += N_r (wind, waves); UWV wheel torques (N m) added to the inputs;
* **slip** (UWV): the effective wheel radius r (1 - s_w) in the kinematics of each wheel w,
  s_w(t) = clip(ratio + Gauss-Markov, 0, 0.95) independently per wheel; the wheels' own
  dynamics are unchanged (a slipping wheel spins as commanded, the ground moves less);
* **noise**: the planner measures y = z + n_j at step j, n_j ~ N(0, diag(sigma^2)) with
  sigma = (position, position, heading, velocity, ...);
* **delay**: the input executed on sub-step k is the one planned for sub-step k - d
  (d = delay / h, zero before the first plan).

The realisation is drawn once per case, before the run, on the fixed grid of the whole run
(sub-steps 0 .. Tp/h + Tc/h, steps 0 .. Tp/Tc + 1), from its own random stream: a seed
sequence of the case's seed and the hash of what decides the world (terrain content,
vehicle, horizon, start, seed, plant settings; not the planner), one child per component.
So every planner of a case meets the same current, force, slip and noise (comparisons are
paired), and the realisation does not depend on what a planner does. Disturbances are held
constant over each sub-step (zero-order hold) and integrated with the model's RK4 at h.

``plant.npz`` (written to the run folder when the plant is not the model), keys:

    settings        JSON text of the checked plant section
    h, Tc           sub-step and step (s)
    mismatch_names, mismatch_factors   the factors (may be empty)
    delay_steps     d (sub-steps)
    current         (n_sub, 2) world-frame current at each sub-step (m/s), ASV only
    force           (n_sub, m or 3) disturbance per sub-step: ASV (F_u N, F_v N, N_r N m),
                    UWV (tau_r, tau_l N m)
    slip            (n_sub, 2) slip ratio of the right and left wheel, UWV only
    noise           (n_steps, nx) measurement noise added at each step (state units)

Only the components the section gives are stored. :func:`plant_rhs` is the plant's
continuous dynamics; the verifier integrates it with the recorded realisation.
"""

from __future__ import annotations

import copy
import hashlib
import json

import numpy as np

from ..config import vehicle_from_resolved
from ..config.plant import delay_steps, is_nominal
from ..vehicles import Vehicle, make_vehicle

#: child-stream index of each component (SeedSequence([seed, world key, index]))
STREAMS = {"current": 1, "force": 2, "slip": 3, "noise": 4}
SLIP_MAX = 0.95


def world_key(resolved: dict) -> int:
    """Hash (int) of what decides the world a case meets: terrain content, vehicle, horizon,
    start, seed and plant settings, not the planner nor its settings."""
    ident = {
        "terrain": {k: v for k, v in resolved["terrain"].items() if k != "name"},
        "vehicle": resolved["vehicle"],
        "horizon": resolved["horizon"],
        "start": int(resolved["run"]["start"]),
        "seed": int(resolved["run"]["seed"]),
        "plant": resolved.get("plant") or {},
    }
    blob = json.dumps(ident, sort_keys=True, separators=(",", ":"), default=float)
    return int(hashlib.sha256(blob.encode()).hexdigest()[:16], 16)


def gauss_markov(rng: np.random.Generator, n: int, dim: int, sigma: float, tau: float, h: float) -> np.ndarray:
    """(n, dim) samples at spacing h of a stationary first-order Gauss-Markov process of
    standard deviation sigma and time constant tau (exact discretisation:
    b_{k+1} = a b_k + sigma sqrt(1 - a^2) w_k, a = exp(-h/tau), b_0 ~ N(0, sigma^2))."""
    out = np.zeros((n, dim))
    if sigma <= 0 or n == 0:
        return out
    a = float(np.exp(-h / tau))
    w = rng.standard_normal((n, dim))
    out[0] = sigma * w[0]
    c = sigma * np.sqrt(1.0 - a * a)
    for k in range(1, n):
        out[k] = a * out[k - 1] + c * w[k]
    return out


def mismatched_resolved(resolved: dict, factors: dict) -> dict:
    """The resolved config with the vehicle's parameters times the mismatch factors."""
    r = copy.deepcopy(resolved)
    params = r["vehicle"]["params"]
    for name, f in factors.items():
        v = params[name]
        params[name] = [float(x) * f for x in v] if isinstance(v, (list, tuple)) else float(v) * f
    return r


def run_substeps(V: Vehicle) -> int:
    """Sub-steps of the realisation's grid: the whole run, a step to spare."""
    return int(round(V.Tp / V.h)) + 2 * V.n_exec


def realise(resolved: dict, V: Vehicle) -> dict:
    """The case's disturbance realisation (plant.npz's arrays; see the module doc)."""
    pl = resolved.get("plant") or {}
    h, Tc = V.h, V.Tc
    n_sub = run_substeps(V)
    n_steps = int(round(V.Tp / Tc)) + 2
    key = world_key(resolved)
    seed = int(resolved["run"]["seed"])

    def stream(name: str) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([seed, key, STREAMS[name]]))

    mm = pl.get("mismatch") or {}
    out = {
        "settings": np.array(json.dumps(pl, sort_keys=True)),
        "h": np.array(h), "Tc": np.array(Tc),
        "mismatch_names": np.array(list(mm), dtype="<U32") if mm else np.zeros(0, "<U32"),
        "mismatch_factors": np.array([mm[k] for k in mm], float),
        "delay_steps": np.array(delay_steps(pl, h), np.int64),
    }
    if "current" in pl:
        c = pl["current"]
        mean = c["speed"] * np.array([np.cos(c["direction"]), np.sin(c["direction"])])
        out["current"] = mean[None, :] + gauss_markov(stream("current"), n_sub, 2, c["sigma"], c["tau"], h)
    if "force" in pl:
        f = pl["force"]
        comps = ("surge", "sway", "yaw") if V.model == "asv" else ("right", "left")
        mean = np.array([f[k] for k in comps], float)
        out["force"] = mean[None, :] + gauss_markov(stream("force"), n_sub, len(comps), f["sigma"], f["tau"], h)
    if "slip" in pl:
        s = pl["slip"]
        out["slip"] = np.clip(s["ratio"] + gauss_markov(stream("slip"), n_sub, 2, s["sigma"], s["tau"], h), 0.0, SLIP_MAX)
    if "noise" in pl:
        nz = pl["noise"]
        sd = np.concatenate([[nz["position"], nz["position"], nz["heading"]], np.full(V.nv, nz["velocity"])])
        out["noise"] = stream("noise").standard_normal((n_steps, V.nx)) * sd[None, :]
    return out


def disturbance_at(real: dict, k) -> dict:
    """The realisation's values on sub-step k, an index or an array of them (what
    :func:`plant_rhs` takes), the last value repeated past the grid's end."""
    out = {}
    for name in ("current", "force", "slip"):
        if name in real:
            a = np.asarray(real[name], float)
            out[name] = a[np.minimum(k, len(a) - 1)]
    return out


def plant_rhs(Vp: Vehicle, z: np.ndarray, tau: np.ndarray, d: dict) -> np.ndarray:
    """The plant's dz/dt at states z (..., nx) under inputs tau (..., m) and disturbance
    values d (``current`` (..., 2), ``force`` (..., 3 or m), ``slip`` (..., 2); any absent):
    see the module doc. Batched over leading axes."""
    z = np.asarray(z, float)
    tau = np.asarray(tau, float)
    force = d.get("force")
    if force is not None:
        force = np.asarray(force, float)
        # UWV: wheel torques on the inputs; ASV: surge force and yaw moment on the inputs,
        # the sway force below
        tau = tau + (force if Vp.model == "uwv" else force[..., [0, 2]])
    f = Vp.f(z, tau)
    slip = d.get("slip")
    if slip is not None:
        zk = z.copy()
        zk[..., 3:] = zk[..., 3:] * (1.0 - np.asarray(slip, float))
        f = np.concatenate([Vp.f(zk, tau)[..., :3], f[..., 3:]], axis=-1)
    if force is not None and Vp.model == "asv":
        f = f.copy()
        f[..., 4] += force[..., 1] / Vp.m22
    cur = d.get("current")
    if cur is not None:
        cur = np.asarray(cur, float)
        f = f.copy()
        f[..., 0] += cur[..., 0]
        f[..., 1] += cur[..., 1]
    return f


def plant_step(Vp: Vehicle, z: np.ndarray, tau: np.ndarray, d: dict, h) -> np.ndarray:
    """One classical RK4 step of :func:`plant_rhs` with tau and d held constant (h a number,
    or (..., 1) per batch row)."""
    k1 = plant_rhs(Vp, z, tau, d)
    k2 = plant_rhs(Vp, z + 0.5 * h * k1, tau, d)
    k3 = plant_rhs(Vp, z + 0.5 * h * k2, tau, d)
    k4 = plant_rhs(Vp, z + h * k3, tau, d)
    return z + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def plant_vehicle(resolved: dict, real: dict) -> Vehicle:
    """The plant's vehicle of a run: the model's parameters times the recorded mismatch factors."""
    names = [str(n) for n in np.asarray(real.get("mismatch_names", []))]
    factors = [float(f) for f in np.asarray(real.get("mismatch_factors", []))]
    return make_vehicle(vehicle_from_resolved(mismatched_resolved(resolved, dict(zip(names, factors, strict=True)))))


def row_disturbances(real: dict, n_rows: int) -> dict:
    """The realisation's values on sub-steps 0 .. n_rows-1 (rows of a trajectory at spacing h),
    the last value repeated past the grid's end."""
    return disturbance_at(real, np.arange(n_rows))


def plant_dense_states(Vp: Vehicle, real: dict, t: np.ndarray, z: np.ndarray, tau: np.ndarray,
                       per_row: int) -> np.ndarray:
    """The plant's states at ``per_row`` points of every row interval of a trajectory (fine RK4
    of :func:`plant_rhs` from each row's state with its input and the row's disturbance),
    plus the final row: ((n - 1) per_row + 1, nx), as ``results.metrics.dense_states``."""
    n = len(t)
    if n < 2:
        return np.asarray(z, float).copy()
    h = (np.diff(t) / per_row)[:, None]
    zk = np.asarray(z[:-1], float).copy()
    tk = np.asarray(tau[:-1], float)
    d = row_disturbances(real, n - 1)
    out = np.empty((n - 1, per_row, z.shape[1]))
    for j in range(per_row):
        out[:, j] = zk
        zk = plant_step(Vp, zk, tk, d, h)
    return np.vstack([out.reshape(-1, z.shape[1]), z[-1:]])


class Plant:
    """The simulated vehicle of one run (see the module doc)."""

    def __init__(self, resolved: dict, model: Vehicle):
        self.model = model
        self.settings = dict(resolved.get("plant") or {})
        self.nominal = is_nominal(self.settings)
        self.real = realise(resolved, model) if self.settings else {}
        if self.nominal:
            self.vehicle = model
            self.delay = 0
        else:
            mm = self.settings.get("mismatch") or {}
            self.vehicle = make_vehicle(vehicle_from_resolved(mismatched_resolved(resolved, mm))) if mm else model
            self.delay = delay_steps(self.settings, model.h)
        self._queue = np.zeros((self.delay, model.m))

    def measure(self, j: int, z: np.ndarray) -> np.ndarray:
        """The state the planner measures at step j."""
        noise = self.real.get("noise")
        if self.nominal or noise is None:
            return np.array(z, float, copy=True)
        return np.asarray(z, float) + noise[min(j, len(noise) - 1)]

    def execute(self, z: np.ndarray, taus: np.ndarray, k0: int) -> tuple[np.ndarray, np.ndarray]:
        """Execute the planned inputs ``taus`` (n, m) from state z on sub-steps k0 .. k0+n-1;
        returns the states (n+1, nx) and the inputs that acted (n, m)."""
        taus = np.asarray(taus, float)
        if self.nominal:
            return self.model.rollout(z, taus), taus.copy()
        n = taus.shape[0]
        if self.delay:
            q = np.vstack([self._queue, taus])
            applied, self._queue = q[:n].copy(), q[n:].copy()
        else:
            applied = taus.copy()
        out = np.empty((n + 1, self.model.nx))
        out[0] = z
        zk = np.asarray(z, float)
        for k in range(n):
            d = disturbance_at(self.real, k0 + k)
            zk = plant_step(self.vehicle, zk, applied[k], d, self.model.h)
            out[k + 1] = zk
        return out, applied

    def arrays(self) -> dict:
        """plant.npz's content; {} when the plant is the model (nothing is written)."""
        return dict(self.real) if self.settings else {}


def make_plant(resolved: dict, model: Vehicle) -> Plant:
    return Plant(resolved, model)


__all__ = ["Plant", "make_plant", "plant_rhs", "plant_step", "plant_vehicle", "plant_dense_states", "row_disturbances", "realise", "world_key", "gauss_markov",
           "mismatched_resolved", "disturbance_at", "STREAMS"]
