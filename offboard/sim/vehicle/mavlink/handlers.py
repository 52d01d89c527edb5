"""What the simulated vehicle does with each message it receives (``HANDLERS``: message type ->
(handler(endpoint, link, msg), addressing)). Set-points are decoded here
(``offboard.sim.vehicle.mavlink.setpoints``) and handed to the vehicle; a refused one is counted
and answered with a rate-limited STATUSTEXT."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from offboard.core import frames
from offboard.core.geo import GeoOrigin
from offboard.core.types import Vec3
from offboard.sim.vehicle.mavlink import commands, parameters, setpoints
from offboard.sim.vehicle.mavlink.encoders import ID
from offboard.sim.vehicle.mavlink.link import UdpLink
from offboard.sim.vehicle.targets import VisionSample

if TYPE_CHECKING:
    from offboard.sim.vehicle.mavlink.endpoint import MavlinkVehicleEndpoint

Handler = Callable[["MavlinkVehicleEndpoint", UdpLink, Any], None]

# addressing a message must match to be handled (others are ignored, not counted)
ANY = 0  # no target fields, or they do not matter
SYSTEM = 1  # target_system 0 or ours
COMPONENT = 2  # and target_component 0 or the autopilot's

# Messages a vehicle receives in normal operation and may ignore without counting them.
BENIGN = {
    "HEARTBEAT",
    "SYSTEM_TIME",
    "MANUAL_CONTROL",
    "PING",
    "REQUEST_DATA_STREAM",
    "COMMAND_ACK",
    "PARAM_VALUE",
    "STATUSTEXT",
    "MISSION_ACK",
    "RC_CHANNELS_OVERRIDE",
}


def _command_long(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    commands.command(ep, link, msg, msg.command, p)


def _command_int(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    commands.command(ep, link, msg, msg.command, p)


def _setpoint_refused(ep: MavlinkVehicleEndpoint, why: str | None) -> None:
    if why is not None:
        ep.vehicle.counters.rejected_setpoints += 1
        ep.reject_text(f"Offboard setpoint rejected: {why}")


def _set_attitude_target(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    _setpoint_refused(ep, ep.vehicle.set_attitude_target(setpoints.attitude_target(msg)))


def _set_position_target(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    sp = setpoints.position_target(msg)
    _setpoint_refused(ep, sp if isinstance(sp, str) else ep.vehicle.set_position_target(sp))


def _vision_refused(ep: MavlinkVehicleEndpoint, why: str | None) -> None:
    if why is not None:
        ep.vehicle.counters.rejected_vision += 1
        ep.reject_text(f"Vision rejected: {why}")


def _vision_position(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    cov = list(msg.covariance)
    sample = VisionSample(int(msg.usec), (msg.x, msg.y, msg.z), (cov[0], cov[6], cov[11]))
    _vision_refused(ep, ep.vehicle.vision(sample))


def _odometry(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    v = ep.vehicle
    if msg.frame_id not in (1, 20):  # MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD
        v.counters.rejected_vision += 1
        ep.reject_text("ODOMETRY frame not supported")
        return
    pc = list(msg.pose_covariance)
    vc = list(msg.velocity_covariance)
    vel: Vec3 | None = (msg.vx, msg.vy, msg.vz)
    if vel is not None and not all(math.isfinite(x) for x in vel):
        vel = None
    if vel is not None and msg.child_frame_id == 12:  # MAV_FRAME_BODY_FRD: rotate to NED
        q = tuple(msg.q)
        try:
            R = frames.rotation_from_quat((q[0], q[1], q[2], q[3]))
            vel = frames.apply(R, vel)
        except ValueError:
            vel = None
    vel_var = vc[0] if math.isfinite(vc[0]) and vc[0] > 0 else 0.01
    sample = VisionSample(int(msg.time_usec), (msg.x, msg.y, msg.z), (pc[0], pc[6], pc[11]), vel,
                          (vel_var, vel_var, vel_var))
    _vision_refused(ep, v.vision(sample))


def _timesync(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    if msg.tc1 == 0:
        link.send(link.tx.timesync_encode(int(ep.vehicle.t * 1e9), msg.ts1))


def _set_gps_origin(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    ep.vehicle.set_gps_origin(
        GeoOrigin(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
    )
    ep.send_now(ID.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)


HANDLERS: dict[str, tuple[Handler, int]] = {
    "COMMAND_LONG": (_command_long, COMPONENT),
    "COMMAND_INT": (_command_int, COMPONENT),
    "SET_ATTITUDE_TARGET": (_set_attitude_target, SYSTEM),
    "SET_POSITION_TARGET_LOCAL_NED": (_set_position_target, SYSTEM),
    "VISION_POSITION_ESTIMATE": (_vision_position, ANY),
    "ODOMETRY": (_odometry, ANY),
    "PARAM_REQUEST_LIST": (parameters.request_list, SYSTEM),
    "PARAM_REQUEST_READ": (parameters.request_read, SYSTEM),
    "PARAM_SET": (parameters.set_param, SYSTEM),
    "TIMESYNC": (_timesync, ANY),
    "SET_GPS_GLOBAL_ORIGIN": (_set_gps_origin, SYSTEM),
}
