"""Vehicle models (SPEC §1) behind one interface, :class:`~neuroplan.vehicles.base.Vehicle`,
looked up by the spec's model name in the plugin registry (:mod:`neuroplan.config.registry`,
entry-point group ``neuroplan.vehicles``; ``uwv`` and ``asv`` are registered in neuroplan's
pyproject.toml like any plugin)."""

from __future__ import annotations

from ..config import VehicleSpec
from ..config.registry import get as registered
from .asv import ASV
from .base import MotionMode, Vehicle, wrap_angle
from .uwv import UWV


def make_vehicle(spec: VehicleSpec) -> Vehicle:
    """The vehicle of ``spec``: the registered class of ``spec.model`` built from the spec."""
    return registered("vehicles", spec.model, spec.source, "model").load()(spec)


__all__ = ["Vehicle", "MotionMode", "UWV", "ASV", "make_vehicle", "wrap_angle"]
