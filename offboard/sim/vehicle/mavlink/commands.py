"""COMMAND_LONG / COMMAND_INT on the simulated vehicle: the endpoint's own commands (message
intervals and requests, per link) in ``LINK_COMMANDS``, the rest to the vehicle; every command
is acknowledged, counted when refused and logged in the endpoint's ``requests``."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from offboard.io.px4 import MavCmd, MavResult
from offboard.sim.vehicle.mavlink.encoders import (
    ID,
    MSG_PROTOCOL_VERSION,
    ON_REQUEST,
    STREAMABLE,
    protocol_version_frame,
)
from offboard.sim.vehicle.mavlink.link import UdpLink

if TYPE_CHECKING:
    from offboard.sim.vehicle.mavlink.endpoint import MavlinkVehicleEndpoint

# accepted, these change the vehicle's state: PX4 reports it at once (a HEARTBEAT out of turn)
STATE_CHANGES = {
    MavCmd.DO_SET_MODE,
    MavCmd.COMPONENT_ARM_DISARM,
    MavCmd.NAV_TAKEOFF,
    MavCmd.NAV_LAND,
    MavCmd.NAV_RETURN_TO_LAUNCH,
}

LinkCommand = Callable[["MavlinkVehicleEndpoint", UdpLink, tuple[float, ...]], MavResult]


def set_interval(
    ep: MavlinkVehicleEndpoint, link: UdpLink, msg_id_f: float, interval_us: float
) -> MavResult:
    """MAV_CMD_SET_MESSAGE_INTERVAL on ``link``: < 0 stops, 0 restores the default rate."""
    if not (math.isfinite(msg_id_f) and math.isfinite(interval_us)):
        return MavResult.DENIED
    msg_id = int(msg_id_f)
    if msg_id not in STREAMABLE:
        return MavResult.DENIED
    if interval_us < 0:
        link.intervals[msg_id] = 0.0
    elif interval_us == 0:
        hz = link.spec.streams.get(msg_id, 0.0)
        link.intervals[msg_id] = 1.0 / hz if hz > 0 else 0.0
    else:
        link.intervals[msg_id] = max(interval_us * 1e-6, 1e-4)
    link.next_due[msg_id] = ep.vehicle.t
    return MavResult.ACCEPTED


def request_message(ep: MavlinkVehicleEndpoint, link: UdpLink, msg_id_f: float) -> MavResult:
    """MAV_CMD_REQUEST_MESSAGE: the message once on ``link``, if the vehicle has it now."""
    if not math.isfinite(msg_id_f):
        return MavResult.DENIED
    msg_id = int(msg_id_f)
    if msg_id == MSG_PROTOCOL_VERSION:
        link.send_raw(protocol_version_frame(link.tx))
        return MavResult.ACCEPTED
    if msg_id not in STREAMABLE and msg_id not in ON_REQUEST:
        return MavResult.DENIED
    m = ep.build(link, msg_id)
    if m is None:
        return MavResult.DENIED
    link.send(m)
    return MavResult.ACCEPTED


def _requesting(msg_id: int) -> LinkCommand:
    return lambda ep, link, p: request_message(ep, link, float(msg_id))


LINK_COMMANDS: dict[int, LinkCommand] = {
    MavCmd.SET_MESSAGE_INTERVAL: lambda ep, link, p: set_interval(ep, link, p[0], p[1]),
    MavCmd.REQUEST_MESSAGE: lambda ep, link, p: request_message(ep, link, p[0]),
    MavCmd.REQUEST_AUTOPILOT_CAPABILITIES: _requesting(ID.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    MavCmd.REQUEST_PROTOCOL_VERSION: _requesting(MSG_PROTOCOL_VERSION),
    MavCmd.GET_HOME_POSITION: _requesting(ID.MAVLINK_MSG_ID_HOME_POSITION),
}


def command(
    ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any, cmd: int, p: tuple[float, ...]
) -> None:
    """Run ``cmd`` (params 1-7) and acknowledge it to the sender of ``msg``."""
    v = ep.vehicle
    c = v.counters
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    on_link = LINK_COMMANDS.get(cmd)
    if on_link is not None:
        result = on_link(ep, link, p)
    else:
        result = v.command(cmd, p)
        if result == MavResult.ACCEPTED and cmd in STATE_CHANGES:
            ep.send_now(ID.MAVLINK_MSG_ID_HEARTBEAT)
    if result == MavResult.UNSUPPORTED:
        c.unsupported_commands += 1
    elif result != MavResult.ACCEPTED:
        c.rejected_commands += 1
    ep.requests.append((v.t, "command", int(cmd), src, (p[0], p[1], int(result))))
    link.send(link.tx.command_ack_encode(cmd, int(result), 0, 0, src[0], src[1]))
