"""MAV_CMD_INJECT_FAILURE on the simulated vehicle, as PX4 SITL's failure injection: motors
off or weak, gyro and accelerometer biased, vision off, the MAVLink signal lost, intermittent or
delayed (``Faults``). Needs SYS_FAILURE_EN 1."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

from offboard.io.px4 import (
    FAILURE_TYPE_DELAYED,
    FAILURE_TYPE_INTERMITTENT,
    FAILURE_TYPE_OFF,
    FAILURE_TYPE_OK,
    FAILURE_TYPE_WRONG,
    FAILURE_UNIT_SENSOR_ACCEL,
    FAILURE_UNIT_SENSOR_GYRO,
    FAILURE_UNIT_SENSOR_VIO,
    FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL,
    FAILURE_UNIT_SYSTEM_MOTOR,
    MavResult,
)

if TYPE_CHECKING:
    from offboard.sim.vehicle.vehicle import SimVehicle


def inject_failure(veh: SimVehicle, p: tuple[float, ...]) -> MavResult:
    """MAV_CMD_INJECT_FAILURE as PX4 SITL's failure injection (needs SYS_FAILURE_EN 1)."""
    if veh.params.get_int("SYS_FAILURE_EN") != 1:
        veh.say(4, "Failure injection disabled")
        return MavResult.DENIED
    if not all(math.isfinite(c) for c in p[:3]):
        return MavResult.DENIED
    unit, kind, inst = int(p[0]), int(p[1]), int(p[2])
    f = veh.faults
    if unit == FAILURE_UNIT_SYSTEM_MOTOR and kind in (
        FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_WRONG
    ):
        eff = {FAILURE_TYPE_OK: 1.0, FAILURE_TYPE_OFF: 0.0, FAILURE_TYPE_WRONG: 0.5}[kind]
        if not 0 <= inst <= 4:
            return MavResult.DENIED
        e = list(f.motor_efficiency)
        for i in range(4):
            if inst in (0, i + 1):
                e[i] = eff
        f = replace(f, motor_efficiency=(e[0], e[1], e[2], e[3]))
    elif unit == FAILURE_UNIT_SENSOR_GYRO and kind in (FAILURE_TYPE_OK, FAILURE_TYPE_WRONG):
        b = 0.0 if kind == FAILURE_TYPE_OK else 0.05
        f = replace(f, gyro_bias_rad_s=(b, b, b))
    elif unit == FAILURE_UNIT_SENSOR_ACCEL and kind in (FAILURE_TYPE_OK, FAILURE_TYPE_WRONG):
        b = 0.0 if kind == FAILURE_TYPE_OK else 0.5
        f = replace(f, accel_bias_m_s2=(b, b, b))
    elif unit == FAILURE_UNIT_SENSOR_VIO and kind in (FAILURE_TYPE_OK, FAILURE_TYPE_OFF):
        veh.vision_failed = kind == FAILURE_TYPE_OFF
    elif unit == FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL and kind in (
        FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_INTERMITTENT, FAILURE_TYPE_DELAYED
    ):
        loss = {FAILURE_TYPE_OFF: 1.0, FAILURE_TYPE_INTERMITTENT: 0.5}.get(kind, 0.0)
        delay = 0.2 if kind == FAILURE_TYPE_DELAYED else 0.0
        f = replace(f, link_loss=loss, link_delay_s=delay)
    else:
        return MavResult.UNSUPPORTED
    veh.set_faults(f)
    veh.say(4, f"Failure injected: unit {unit} type {kind} instance {inst}")
    return MavResult.ACCEPTED
