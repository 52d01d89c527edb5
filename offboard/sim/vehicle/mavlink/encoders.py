"""What the simulated vehicle sends: the stream rates of PX4's "onboard" and "normal" MAVLink
modes, and one encoder per message (``ENCODERS``: message id -> encoder(endpoint, tx), which
returns the message now or None when the vehicle has nothing to say). NED/FRD on the wire; the
vehicle's lab-frame values are converted with ``offboard.core.frames``."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

from offboard.core import frames, model
from offboard.io import px4
from offboard.sim.vehicle.mavlink import global_position

if TYPE_CHECKING:
    from offboard.sim.vehicle.mavlink.endpoint import MavlinkVehicleEndpoint

ID = mavlink2
MSG_PROTOCOL_VERSION = 300  # not in pymavlink's dialects: framed by hand below
PROTOCOL_VERSION_CRC_EXTRA = 217

# Default stream rates (Hz) per link kind (PX4 "onboard" and "normal" mavlink modes).
ONBOARD_STREAMS: dict[int, float] = {
    ID.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    ID.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    ID.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    ID.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    ID.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    ID.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    ID.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    ID.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    ID.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    ID.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    ID.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    ID.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    ID.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    ID.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
# the ground-station link's "normal" mode: the same messages, these at other rates (0: off)
GCS_STREAMS: dict[int, float] = {
    **ONBOARD_STREAMS,
    ID.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    ID.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    ID.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    ID.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
    ID.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
    ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    ID.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    ID.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    ID.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    ID.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
}
STREAMABLE = set(ONBOARD_STREAMS)
ON_REQUEST = {
    ID.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    MSG_PROTOCOL_VERSION,
    ID.MAVLINK_MSG_ID_HOME_POSITION,
    ID.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
}
CAPABILITIES = (
    px4.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | px4.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | px4.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | px4.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | px4.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | px4.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | px4.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | px4.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
SW_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0, FIRMWARE_VERSION_TYPE_OFFICIAL

Encoder = Callable[["MavlinkVehicleEndpoint", Any], Any]


def protocol_version_frame(tx: Any) -> bytes:
    """PROTOCOL_VERSION (MAVLink 2.0, 200-100-200), framed by hand with ``tx``'s sequence."""
    payload = struct.pack("<HHH8B8B", 200, 100, 200, *([0] * 8), *([0] * 8))
    hdr = struct.pack(
        "<BBBBBBBHB", 253, len(payload), 0, 0, tx.seq, tx.srcSystem, tx.srcComponent,
        MSG_PROTOCOL_VERSION & 0xFFFF, MSG_PROTOCOL_VERSION >> 16,
    )
    tx.seq = (tx.seq + 1) % 256
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(struct.pack("B", PROTOCOL_VERSION_CRC_EXTRA))
    return hdr + payload + struct.pack("<H", crc.crc)


def _ms(t: float) -> int:
    return int(t * 1000) & 0xFFFFFFFF


def _heartbeat(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    mode = v.mode
    status = px4.MAV_STATE_ACTIVE if v.armed else px4.MAV_STATE_STANDBY
    if getattr(getattr(v, "commander", None), "failsafe", False) and v.armed:
        status = px4.MAV_STATE_CRITICAL
    return tx.heartbeat_encode(
        px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, px4.base_mode(mode, v.armed),
        px4.encode_custom_mode(mode), status, 3,
    )


def _attitude(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    euler_L, omega_flu = v.attitude_estimate()
    r = frames.flu_to_frd(omega_flu)
    e = frames.euler_lab_to_ned(euler_L)
    return tx.attitude_encode(_ms(v.t), e[0], e[1], e[2], r[0], r[1], r[2])


def _attitude_quaternion(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    euler_L, omega_flu = v.attitude_estimate()
    r = frames.flu_to_frd(omega_flu)
    q = frames.quat_lab_to_ned(frames.quat_from_euler(euler_L))
    return tx.attitude_quaternion_encode(_ms(v.t), q[0], q[1], q[2], q[3], r[0], r[1], r[2])


def _highres_imu(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    imu = getattr(v, "imu", None)
    if imu is None:
        return None
    a, g = imu.accel_frd, imu.gyro_frd
    return tx.highres_imu_encode(
        int(v.t * 1e6), a[0], a[1], a[2], g[0], g[1], g[2], 0.21, 0.0, 0.42, 1013.25, 0.0, 0.0,
        25.0, 0x1FFF, 0,
    )


def _local_position_ned(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    p_L, v_L = v.position_estimate_L()
    p, vel = frames.lab_to_ned(p_L), frames.lab_to_ned(v_L)
    return tx.local_position_ned_encode(_ms(v.t), p[0], p[1], p[2], vel[0], vel[1], vel[2])


def _odometry(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    p_L, v_L = v.position_estimate_L()
    euler_L, omega_flu = v.attitude_estimate()
    p = frames.lab_to_ned(p_L)
    q = frames.quat_lab_to_ned(frames.quat_from_euler(euler_L))
    R = frames.rotation_from_quat(q)
    vb = frames.apply(frames.transpose(R), frames.lab_to_ned(v_L))
    r = frames.flu_to_frd(omega_flu)
    nan21 = [math.nan] * 21
    return tx.odometry_encode(
        int(v.t * 1e6), 1, 12, p[0], p[1], p[2], list(q), vb[0], vb[1], vb[2],
        r[0], r[1], r[2], nan21, nan21, 0, 0, 100,
    )


def _extended_sys_state(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    return tx.extended_sys_state_encode(0, int(ep.vehicle.landed_state))


def _sys_status(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    volt, amps, rem = v.battery()
    cn = v.counters
    errors = min(65535, cn.bad_frames + cn.unknown_messages)
    present, enabled, health = global_position.sensor_bits(v)
    return tx.sys_status_encode(
        present, enabled, health, 250, int(volt * 1000), int(amps * 100), rem,
        0, errors, 0, 0, 0, 0,
    )


def _battery_status(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    volt, amps, rem = v.battery()
    cells = 4
    cell_mv = int(volt * 1000 / cells)
    voltages = [cell_mv] * cells + [65535] * (10 - cells)
    used = int(getattr(v, "battery_used_mah", 0.0))
    return tx.battery_status_encode(0, 1, 3, 2500, voltages, int(amps * 100), used, -1, rem)


def _system_time(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    t = ep.vehicle.t
    return tx.system_time_encode(int((ep.wall0 + t) * 1e6), _ms(t))


def _attitude_target(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    v = ep.vehicle
    sp = getattr(v, "applied_sp", None)
    vp = getattr(v, "thrust_params", None)
    if sp is None or vp is None:
        return None
    if sp.q_sp is not None:
        q = frames.quat_lab_to_ned(sp.q_sp)
        mask = px4.ATT_IGNORE_BODY_RATES
    else:
        q = (1.0, 0.0, 0.0, 0.0)
        mask = px4.ATT_IGNORE_ATTITUDE
    r = frames.flu_to_frd(sp.rates_sp)
    thrust = model.thrust_norm_from_force(vp, sp.thrust_n) if sp.thrust_n > 0 else 0.0
    return tx.attitude_target_encode(_ms(v.t), mask, list(q), r[0], r[1], r[2], thrust)


def _autopilot_version(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    return tx.autopilot_version_encode(
        CAPABILITIES, SW_VERSION, SW_VERSION, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011,
        0x5349_4D00 + ep.cfg.instance,
    )


def _mission_current(ep: MavlinkVehicleEndpoint, tx: Any) -> Any:
    return ep.missions.current_message(tx) if ep.missions is not None else None


def _global(encode: Callable[[Any, Any], Any]) -> Encoder:
    return lambda ep, tx: encode(tx, ep.vehicle)


ENCODERS: dict[int, Encoder] = {
    ID.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
    ID.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    ID.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    ID.MAVLINK_MSG_ID_HIGHRES_IMU: _highres_imu,
    ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position_ned,
    ID.MAVLINK_MSG_ID_ODOMETRY: _odometry,
    ID.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
    ID.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    ID.MAVLINK_MSG_ID_BATTERY_STATUS: _battery_status,
    ID.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time,
    ID.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
    ID.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _autopilot_version,
    ID.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
    **{msg_id: _global(enc) for msg_id, enc in global_position.ENCODERS.items()},
}
