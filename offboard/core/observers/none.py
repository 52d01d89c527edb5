"""The ``none`` observer: always zero (the standard backstepping baseline)."""

from __future__ import annotations

from offboard.core.gains import ObserverGains
from offboard.core.observers.base import Subsystem
from offboard.core.types import ZERO3, AppliedInput, Measurement, Vec3, VehicleParams


class NoObserver:
    name = "none"

    def __init__(self, params: VehicleParams, gains: ObserverGains, subsystem: Subsystem) -> None:
        self.subsystem: Subsystem = subsystem

    def reset(self, d0: float = 0.0) -> None:
        return None

    def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
        return ZERO3
