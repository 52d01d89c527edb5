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
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from offboard.core import frames
from offboard.core.geo import to_global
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


def build(tx: Any, v: Any, msg_id: int) -> Any:
    """The message ``msg_id`` of this module for vehicle ``v`` now, or None (not available)."""
    t = v.t
    t_ms = int(t * 1000) & 0xFFFFFFFF
    t_us = int(t * 1e6)
    if msg_id == mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        if not _global_valid(v):
            return None
        p_L, v_L = v.position_estimate_L()
        n, e, d = frames.lab_to_ned(p_L)
        vn, ve, vd = frames.lab_to_ned(v_L)
        lat, lon, alt = to_global(v.origin(), n, e, d)
        home = frames.lab_to_ned(getattr(v, "home_p_L", (0.0, 0.0, 0.0)))
        yaw = frames.yaw_lab_to_ned(v.attitude_estimate()[0][2])
        hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
        return tx.global_position_int_encode(
            t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round((home[2] - d) * 1000)), int(round(vn * 100)), int(round(ve * 100)),
            int(round(vd * 100)), hdg,
        )
    if msg_id == mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT:
        if not _gps_present(v):
            return None
        p_L, v_L = v.position_estimate_L()
        n, e, d = frames.lab_to_ned(p_L)
        vn, ve, _vd = frames.lab_to_ned(v_L)
        lat, lon, alt = to_global(v.origin(), n, e, d)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000
        return tx.gps_raw_int_encode(
            t_us, 3, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            80, 120, int(round(math.hypot(vn, ve) * 100)), cog, 10,
        )
    if msg_id == mavlink2.MAVLINK_MSG_ID_HOME_POSITION:
        if not _local_valid(v):
            return None  # PX4 has no home before it has a position
        h = frames.lab_to_ned(getattr(v, "home_p_L", (0.0, 0.0, 0.0)))
        lat = lon = 0
        alt_mm = 0
        if _global_valid(v):
            la, lo, al = to_global(v.origin(), h[0], h[1], h[2])
            lat, lon, alt_mm = int(round(la * 1e7)), int(round(lo * 1e7)), int(round(al * 1000))
        return tx.home_position_encode(
            lat, lon, alt_mm, h[0], h[1], h[2], [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us
        )
    if msg_id == mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
        o = v.origin() if hasattr(v, "origin") else None
        if o is None:
            return None
        return tx.gps_global_origin_encode(
            int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)), int(round(o.alt_m * 1000)),
            t_us,
        )
    return None


MESSAGES = {
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
    mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
}
