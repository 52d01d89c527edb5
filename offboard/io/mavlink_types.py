"""What :class:`offboard.io.mavlink_link.MavlinkLink` hands out: the newest value of each stream
PX4 sends (NED/FRD, as on the wire) with its receive time, and the errors of its commands."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from pymavlink.dialects.v20 import common as mav

from offboard.core.types import Vec3, Vec4

T = TypeVar("T")

MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}


class CommandError(RuntimeError):
    """A COMMAND_LONG that was refused or never acknowledged."""

    def __init__(self, command: int, result: int | None, detail: str) -> None:
        super().__init__(detail)
        self.command = command
        self.result = result


class Latest(Generic[T]):
    """The newest value of a stream and its receive time (STYLE 7: no queue for state)."""

    __slots__ = ("count", "t", "value")

    def __init__(self) -> None:
        self.value: T | None = None
        self.t: float = -math.inf
        self.count = 0

    def set(self, value: T, t: float) -> None:
        self.value, self.t = value, t
        self.count += 1

    def age(self, now: float) -> float:
        return now - self.t


@dataclass(frozen=True, slots=True)
class Attitude:
    q_ned_frd: Vec4
    rates_frd: Vec3  # rad/s
    t_boot_ms: int


@dataclass(frozen=True, slots=True)
class Imu:
    accel_frd: Vec3  # specific force, m/s^2
    gyro_frd: Vec3  # rad/s
    t_usec: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True, slots=True)
class Battery:
    """SYS_STATUS's battery: voltage (NaN when unknown) and remaining % (NaN when unknown)."""

    voltage_v: float
    remaining_pct: float


@dataclass(frozen=True, slots=True)
class LocalPosition:
    p_ned: Vec3
    v_ned: Vec3
    t_boot_ms: int


def upper_triangle_cov(diag: Sequence[float]) -> list[float]:
    """The 21-element upper triangle (row-major) of a diagonal 6x6 covariance."""
    out: list[float] = []
    for i in range(6):
        for j in range(i, 6):
            out.append(float(diag[i]) if i == j else 0.0)
    return out


def command_name(command: int) -> str:
    enum = mav.enums.get("MAV_CMD", {})
    entry = enum.get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"
