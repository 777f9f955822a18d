"""Vehicle models (SPEC §1) behind one interface, :class:`~neuroplan.vehicles.base.Vehicle`."""

from __future__ import annotations

from ..config import VehicleSpec
from .asv import ASV
from .base import MotionMode, Vehicle, wrap_angle
from .uwv import UWV

MODELS = {"uwv": UWV, "asv": ASV}


def make_vehicle(spec: VehicleSpec) -> Vehicle:
    return MODELS[spec.model](spec)


__all__ = ["Vehicle", "MotionMode", "UWV", "ASV", "make_vehicle", "MODELS", "wrap_angle"]
