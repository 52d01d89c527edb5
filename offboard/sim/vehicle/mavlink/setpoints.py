"""The offboard set-point messages' type masks and frames, decoded into the vehicle's plain
set-points (``offboard.sim.vehicle.targets``): what each bit means, as PX4's mavlink_receiver
reads it."""

from __future__ import annotations

import math
from typing import Any

from offboard.core.types import Vec3
from offboard.io import px4
from offboard.sim.vehicle.targets import AttitudeTarget, PositionTarget

FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8


def attitude_target(msg: Any) -> AttitudeTarget:
    """SET_ATTITUDE_TARGET -> AttitudeTarget. Rates count unless all three ignore bits are set;
    THRUST_BODY_SET takes the thrust from -thrust_body[2] (FRD)."""
    mask = int(msg.type_mask)
    q = None if mask & px4.ATT_IGNORE_ATTITUDE else (msg.q[0], msg.q[1], msg.q[2], msg.q[3])
    rates: Vec3 | None = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
    if mask & px4.ATT_IGNORE_BODY_RATES == px4.ATT_IGNORE_BODY_RATES:
        rates = None
    thrust = float(msg.thrust)
    if mask & px4.ATT_THRUST_BODY_SET:
        thrust_body = tuple(getattr(msg, "thrust_body", (0.0, 0.0, 0.0)))
        thrust = -float(thrust_body[2])
    return AttitudeTarget(q, rates, None if mask & px4.ATT_IGNORE_THRUST else thrust)


def _pick(mask: int, v: Vec3, bits: tuple[int, int, int]) -> Vec3:
    return (
        math.nan if mask & bits[0] else v[0],
        math.nan if mask & bits[1] else v[1],
        math.nan if mask & bits[2] else v[2],
    )


def position_target(msg: Any) -> PositionTarget | str:
    """SET_POSITION_TARGET_LOCAL_NED -> PositionTarget (ignored parts NaN), or why not."""
    frame = int(msg.coordinate_frame)
    if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
        return f"frame {frame} not supported (LOCAL_NED or BODY_NED)"
    mask = int(msg.type_mask)
    return PositionTarget(
        _pick(mask, (msg.x, msg.y, msg.z), (px4.POS_IGNORE_X, px4.POS_IGNORE_Y, px4.POS_IGNORE_Z)),
        _pick(mask, (msg.vx, msg.vy, msg.vz),
              (px4.POS_IGNORE_VX, px4.POS_IGNORE_VY, px4.POS_IGNORE_VZ)),
        _pick(mask, (msg.afx, msg.afy, msg.afz),
              (px4.POS_IGNORE_AX, px4.POS_IGNORE_AY, px4.POS_IGNORE_AZ)),
        math.nan if mask & px4.POS_IGNORE_YAW else float(msg.yaw),
        math.nan if mask & px4.POS_IGNORE_YAW_RATE else float(msg.yaw_rate),
        body=frame == FRAME_BODY_NED,
    )
