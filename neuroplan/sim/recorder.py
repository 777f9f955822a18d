"""Recording ``plans.npz`` while the closed-loop runner runs a planner: per receding-horizon step the plan, the
extended backup, acceptance and the cells used. The keys are documented in
:mod:`neuroplan.results.plans`, which writes and reads the file."""

from __future__ import annotations

import numpy as np


class PlanRecorder:
    """Collects one record per receding-horizon step; :meth:`arrays` gives plans.npz's content."""

    def __init__(self, vehicle, route, planner: str):
        self.V = vehicle
        self.cells = list(route.cells)
        self.planner = str(planner)
        self.waypoints = np.asarray(route.waypoints, float)
        self.radii = np.asarray(route.radii, float)
        self.rows: list[tuple] = []

    def _cell_index(self, cell) -> int:
        for k, c in enumerate(self.cells):
            if c is cell:
                return k
        self.cells.append(cell)  # a cell not of the route (kept, so that nothing is lost)
        return len(self.cells) - 1

    def add(self, t: float, phase: str, waypoint: int, accepted: bool, recovering: bool, plan_z, plan_tau,
            backup_z, backup_tau, cells, solve_time_s: float) -> None:
        """One step: plan and backup as (K+1, nx) states and (K, m) inputs, or None."""
        idx = tuple(self._cell_index(c) for c in cells)
        self.rows.append((float(t), str(phase), int(waypoint), bool(accepted), bool(recovering),
                          self._copy(plan_z), self._copy(plan_tau), self._copy(backup_z), self._copy(backup_tau),
                          idx, float(solve_time_s)))

    @staticmethod
    def _copy(a):
        return None if a is None else np.array(a, dtype=np.float32)

    def arrays(self) -> dict[str, np.ndarray]:
        V = self.V
        K, nx, m = V.K, V.nx, V.m
        S = len(self.rows)

        def stack(col: int, shape: tuple) -> tuple[np.ndarray, np.ndarray]:
            out = np.full((S, *shape), np.nan, np.float32)
            have = np.zeros(S, bool)
            for s, row in enumerate(self.rows):
                a = row[col]
                if a is not None:
                    n = min(len(a), shape[0])  # a horizon is never longer than K; never pad silently past it
                    out[s, :n] = a[:n]
                    have[s] = True
            return out, have

        plan_z, has_plan = stack(5, (K + 1, nx))
        plan_tau, _ = stack(6, (K, m))
        backup_z, has_backup = stack(7, (K + 1, nx))
        backup_tau, _ = stack(8, (K, m))
        C = max([len(r[9]) for r in self.rows], default=0)
        step_cells = np.full((S, max(C, 1)), -1, np.int16)
        for s, r in enumerate(self.rows):
            step_cells[s, :len(r[9])] = r[9]
        F = max([c.n_facets for c in self.cells], default=1)
        n_cells = len(self.cells)
        verts = np.full((n_cells, F, 2), np.nan, np.float32)
        A = np.full((n_cells, F, 2), np.nan, np.float32)
        b = np.full((n_cells, F), np.nan, np.float32)
        nf = np.zeros(n_cells, np.int16)
        for k, c in enumerate(self.cells):
            f = c.n_facets
            verts[k, :f], A[k, :f], b[k, :f], nf[k] = c.vertices, c.A, c.b, f
        phases = [r[1] for r in self.rows]
        return {
            "planner": np.array(self.planner),
            "state_names": np.array(list(V.state_names)),
            "input_names": np.array(list(V.input_names)),
            "h": np.array(V.h), "Tc": np.array(V.Tc), "T": np.array(V.T),
            "waypoints": self.waypoints, "radii": self.radii,
            "t": np.array([r[0] for r in self.rows], float),
            "phase": np.array(phases, dtype="<U10") if phases else np.zeros(0, "<U10"),
            "waypoint": np.array([r[2] for r in self.rows], np.int32),
            "accepted": np.array([r[3] for r in self.rows], bool),
            "recovering": np.array([r[4] for r in self.rows], bool),
            "has_plan": has_plan, "plan_z": plan_z, "plan_tau": plan_tau,
            "has_backup": has_backup, "backup_z": backup_z, "backup_tau": backup_tau,
            "solve_time_s": np.array([r[10] for r in self.rows], np.float32),
            "step_cells": step_cells,
            "cell_vertices": verts, "cell_A": A, "cell_b": b, "cell_n_facets": nf,
        }
