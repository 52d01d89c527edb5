"""Offboard set-points as the simulated vehicle takes them: decoded from their MAVLink messages
(type masks, frames, thrust field) by the vehicle's MAVLink server
(``offboard.sim.vehicle.mavlink.setpoints``). NED position, FRD body axes, as sent."""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.core.types import Vec3, Vec4

NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """SET_ATTITUDE_TARGET: a part left out (None) is ignored by the vehicle."""

    q_ned_frd: Vec4 | None  # None: attitude ignored (a rates set-point)
    rates_frd: Vec3 | None  # None: body rates ignored
    thrust: float | None  # normalised [0, 1]; None: keep the thrust of the last set-point


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED: NaN components are ignored by the vehicle."""

    p_ned: Vec3 = NAN3
    v_ned: Vec3 = NAN3
    a_ned: Vec3 = NAN3
    yaw_ned: float = math.nan
    yaw_rate_ned: float = math.nan
    body: bool = False  # MAV_FRAME_BODY_NED: velocity and acceleration in the yaw-rotated frame


@dataclass(frozen=True, slots=True)
class VisionSample:
    """VISION_POSITION_ESTIMATE / ODOMETRY: position NED (m) and its variances (m^2), the
    velocity NED (m/s) when the message has one."""

    t_usec: int | None  # the sender's timestamp (time-synced), or None: now
    p_ned: Vec3
    pos_var: Vec3
    v_ned: Vec3 | None = None
    vel_var: Vec3 = (0.01, 0.01, 0.01)
