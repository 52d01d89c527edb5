"""The simulated vehicle's global-position messages, as PX4 SITL sends them: SYS_STATUS' sensor
bits (what MAVSDK's health reads: GPS present and healthy -> global position ok; vision ->
local position ok; PREARM_CHECK healthy -> armable), GLOBAL_POSITION_INT, GPS_RAW_INT,
HOME_POSITION and GPS_GLOBAL_ORIGIN.

Two cases, as PX4: the default has a GPS (PX4 SITL's home at boot); the indoor vehicle (external
vision fused, EKF2_EV_CTRL set) has none, a local position once vision is fused, and a global
one only after SET_GPS_GLOBAL_ORIGIN. NED metres <-> WGS-84 through ``offboard.core.geo``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from offboard.core import frames
from offboard.core.geo import to_global
from offboard.core.types import Vec3
from offboard.io import px4

SENSOR_GPS = mavlink2.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_VISION_POSITION = mavlink2.MAV_SYS_STATUS_SENSOR_VISION_POSITION

BASE_SENSORS = (
    px4.SENSOR_3D_GYRO
    | px4.SENSOR_3D_ACCEL
    | px4.SENSOR_3D_MAG
    | px4.SENSOR_ABSOLUTE_PRESSURE
    | px4.SENSOR_ANGULAR_RATE_CONTROL
    | px4.SENSOR_ATTITUDE_STABILIZATION
    | px4.SENSOR_YAW_POSITION
    | px4.SENSOR_Z_ALTITUDE_CONTROL
    | px4.SENSOR_XY_POSITION_CONTROL
    | px4.SENSOR_MOTOR_OUTPUTS
    | px4.SENSOR_AHRS
    | px4.SENSOR_BATTERY
    | px4.SENSOR_PREARM_CHECK
)


def _gps_present(v: Any) -> bool:
    return bool(getattr(v, "gps_present", True))


def sensor_bits(v: Any) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health)."""
    present = BASE_SENSORS
    health = BASE_SENSORS
    h = v.health() if hasattr(v, "health") else None
    if _gps_present(v):
        present |= SENSOR_GPS
        health |= SENSOR_GPS
    else:
        present |= SENSOR_VISION_POSITION
        if h is not None and h.local_position_valid:
            health |= SENSOR_VISION_POSITION
    commander = getattr(v, "commander", None)
    ready = commander is None or h is None or commander.armed
    if not ready and commander is not None and commander.arm_check(v.t, h) is not None:
        health &= ~px4.SENSOR_PREARM_CHECK
    return present, present, health


def _global_valid(v: Any) -> bool:
    h = v.health() if hasattr(v, "health") else None
    origin = v.origin() if hasattr(v, "origin") else None
    return origin is not None and h is not None and h.global_position_valid


def _local_valid(v: Any) -> bool:
    h = v.health() if hasattr(v, "health") else None
    return h is not None and h.local_position_valid


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def _fix(v: Any) -> tuple[Vec3, Vec3, tuple[float, ...]]:
    """(position NED m, velocity NED m/s, (lat deg, lon deg, alt m AMSL)) of the estimate."""
    p_L, v_L = v.position_estimate_L()
    p = frames.lab_to_ned(p_L)
    return p, frames.lab_to_ned(v_L), to_global(v.origin(), p[0], p[1], p[2])


def _global_position_int(tx: Any, v: Any) -> Any:
    if not _global_valid(v):
        return None
    (_n, _e, d), (vn, ve, vd), (lat, lon, alt) = _fix(v)
    home = frames.lab_to_ned(getattr(v, "home_p_L", (0.0, 0.0, 0.0)))
    yaw = frames.yaw_lab_to_ned(v.attitude_estimate()[0][2])
    hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
    return tx.global_position_int_encode(
        int(v.t * 1000) & 0xFFFFFFFF, _e7(lat), _e7(lon), int(round(alt * 1000)),
        int(round((home[2] - d) * 1000)), int(round(vn * 100)), int(round(ve * 100)),
        int(round(vd * 100)), hdg,
    )


def _gps_raw_int(tx: Any, v: Any) -> Any:
    if not _gps_present(v):
        return None
    _p, (vn, ve, _vd), (lat, lon, alt) = _fix(v)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000
    return tx.gps_raw_int_encode(
        int(v.t * 1e6), 3, _e7(lat), _e7(lon), int(round(alt * 1000)),
        80, 120, int(round(math.hypot(vn, ve) * 100)), cog, 10,
    )


def _home_position(tx: Any, v: Any) -> Any:
    if not _local_valid(v):
        return None  # PX4 has no home before it has a position
    h = frames.lab_to_ned(getattr(v, "home_p_L", (0.0, 0.0, 0.0)))
    lat = lon = 0
    alt_mm = 0
    if _global_valid(v):
        la, lo, al = to_global(v.origin(), h[0], h[1], h[2])
        lat, lon, alt_mm = _e7(la), _e7(lo), int(round(al * 1000))
    return tx.home_position_encode(
        lat, lon, alt_mm, h[0], h[1], h[2], [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(v.t * 1e6)
    )


def _gps_global_origin(tx: Any, v: Any) -> Any:
    o = v.origin() if hasattr(v, "origin") else None
    if o is None:
        return None
    return tx.gps_global_origin_encode(
        _e7(o.lat_deg), _e7(o.lon_deg), int(round(o.alt_m * 1000)), int(v.t * 1e6)
    )


# message id -> encoder(tx, vehicle): the message now, or None (not available)
ENCODERS: dict[int, Callable[[Any, Any], Any]] = {
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position_int,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw_int,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: _gps_global_origin,
}
