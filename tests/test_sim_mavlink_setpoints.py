"""The simulated vehicle's MAVLink server decodes the set-point messages' type masks and frames
into plain set-points (``offboard.sim.vehicle.targets``) before the vehicle sees them."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from offboard.io import px4
from offboard.sim.vehicle.mavlink.setpoints import attitude_target, position_target
from offboard.sim.vehicle.targets import AttitudeTarget, PositionTarget

Q = [0.9, 0.1, 0.2, 0.3]


def _att(mask: int, thrust: float = 0.6, thrust_body: tuple[float, ...] = (0.0, 0.0, -0.4)) -> (
    AttitudeTarget
):
    msg = mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, mask, Q, 0.1, 0.2, 0.3, thrust)
    msg.thrust_body = list(thrust_body)  # a MAVLink 2 extension this dialect may not declare
    return attitude_target(msg)


def test_attitude_type_mask_bits_leave_out_what_they_name() -> None:
    assert _att(px4.ATT_IGNORE_BODY_RATES) == AttitudeTarget(tuple(Q), None, 0.6)
    assert _att(0) == AttitudeTarget(tuple(Q), (0.1, 0.2, 0.3), 0.6)
    # one rate bit alone does not drop the rates (PX4 ignores them only when all three are set)
    assert _att(px4.ATT_IGNORE_ROLL_RATE).rates_frd == (0.1, 0.2, 0.3)
    assert _att(px4.ATT_IGNORE_ATTITUDE) == AttitudeTarget(None, (0.1, 0.2, 0.3), 0.6)
    assert _att(px4.ATT_IGNORE_THRUST).thrust is None
    thrust = _att(px4.ATT_THRUST_BODY_SET).thrust
    assert thrust is not None and math.isclose(thrust, 0.4, rel_tol=1e-6)  # -thrust_body[2] (FRD)


def _pos(mask: int, frame: int = 1) -> PositionTarget | str:
    msg = mavlink2.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03, 0.5, 0.05
    )
    return position_target(msg)


def test_position_type_mask_bits_become_nan_and_frames_are_checked() -> None:
    full = _pos(0)
    assert isinstance(full, PositionTarget) and not full.body
    assert full.p_ned == (1.0, 2.0, -3.0) and full.v_ned[2] == 0.3
    assert math.isclose(full.yaw_ned, 0.5) and math.isclose(full.yaw_rate_ned, 0.05)
    only_p = _pos(
        px4.POS_IGNORE_VX | px4.POS_IGNORE_VY | px4.POS_IGNORE_VZ | px4.POS_IGNORE_AX
        | px4.POS_IGNORE_AY | px4.POS_IGNORE_AZ | px4.POS_IGNORE_YAW_RATE
    )
    assert isinstance(only_p, PositionTarget)
    assert only_p.p_ned == (1.0, 2.0, -3.0)
    assert all(math.isnan(c) for c in (*only_p.v_ned, *only_p.a_ned, only_p.yaw_rate_ned))
    no_z = _pos(px4.POS_IGNORE_Z | px4.POS_IGNORE_YAW)
    assert isinstance(no_z, PositionTarget)
    assert math.isnan(no_z.p_ned[2]) and no_z.p_ned[:2] == (1.0, 2.0) and math.isnan(no_z.yaw_ned)
    body = _pos(0, frame=8)
    assert isinstance(body, PositionTarget) and body.body
    assert _pos(0, frame=7) == "frame 7 not supported (LOCAL_NED or BODY_NED)"


def test_every_streamed_or_requestable_message_has_an_encoder() -> None:
    from offboard.sim.vehicle.mavlink.encoders import (
        ENCODERS,
        GCS_STREAMS,
        MSG_PROTOCOL_VERSION,
        ON_REQUEST,
        STREAMABLE,
    )

    assert set(GCS_STREAMS) == STREAMABLE
    assert (STREAMABLE | ON_REQUEST) - {MSG_PROTOCOL_VERSION} <= set(ENCODERS)
