"""The simulated vehicle's MAVLink 2 endpoint over UDP, laid out as PX4 SITL does it.

Two links (PX4 ``mavlink start`` lines of ``px4-rc.mavlink``):

- offboard API link: bound to 127.0.0.1:(14580 + instance), sending to 14540 + instance
  ("onboard" stream set: ATTITUDE 100 Hz, ATTITUDE_QUATERNION and HIGHRES_IMU 50 Hz,
  LOCAL_POSITION_NED and ODOMETRY 30 Hz, EXTENDED_SYS_STATE 5 Hz, ...);
- ground-station link: bound to 127.0.0.1:(18570 + instance), sending to 14550 ("normal" set).

Each link sends to its configured port until a client talks to it, then to that first partner,
and keeps its own stream rates (SET_MESSAGE_INTERVAL applies to the link it came in on), its
own sequence numbers and its own parser. Every datagram is parsed on its own: a corrupt or
truncated frame costs that frame only. Bad input is counted in the vehicle's ``counters`` and
never raises.

The vehicle behind it is any object with the ``VehicleModel`` interface (the simulated vehicle of
``offboard.sim.vehicle``); NED/FRD <-> lab conversions go through ``offboard.core.frames``.
"""

from __future__ import annotations

import math
import random
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from offboard.core import frames, model
from offboard.core.geo import GeoOrigin
from offboard.core.types import Vec3, Vec4
from offboard.io import px4, vehicle_global
from offboard.io.px4 import MavCmd, MavResult
from offboard.io.vehicle_mission import MissionServer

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
GCS_STREAMS: dict[int, float] = {
    ID.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    ID.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    ID.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    ID.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    ID.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    ID.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    ID.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
    ID.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
    ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    ID.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    ID.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    ID.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    ID.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    ID.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    ID.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
STREAMABLE = set(ONBOARD_STREAMS)
ON_REQUEST = {
    ID.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    MSG_PROTOCOL_VERSION,
    ID.MAVLINK_MSG_ID_HOME_POSITION,
    ID.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
}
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

SENSORS = vehicle_global.BASE_SENSORS


# Datagrams read per link and call: a flood (or a backlog after a stall) is read in slices
# between physics ticks, so the vehicle's clock and streams never wait for the input to end.
RECEIVE_BATCH = 64


class VehicleModel(Protocol):
    """What the endpoint needs of a vehicle (``offboard.sim.vehicle.SimVehicle`` provides it)."""

    t: float
    counters: Any
    params: Any
    faults: Any

    @property
    def mode(self) -> px4.Px4Mode: ...
    @property
    def armed(self) -> bool: ...
    @property
    def landed_state(self) -> px4.LandedState: ...

    def command(self, cmd: int, p: tuple[float, ...]) -> MavResult: ...
    def set_attitude_target(
        self, q_ned_frd: Vec4, rates_frd: Vec3, thrust: float, type_mask: int, thrust_body: Vec3
    ) -> str | None: ...
    def set_position_target_ned(
        self,
        frame: int,
        type_mask: int,
        p_ned: Vec3,
        v_ned: Vec3,
        a_ned: Vec3,
        yaw_ned: float,
        yaw_rate_ned: float,
    ) -> str | None: ...
    def vision(
        self,
        t_usec: int | None,
        p_ned: Vec3,
        pos_var: Vec3,
        v_ned: Vec3 | None = None,
        vel_var: Vec3 = (0.01, 0.01, 0.01),
    ) -> str | None: ...
    def set_gps_origin(self, origin: GeoOrigin | None = None) -> None: ...
    def drain_messages(self) -> list[tuple[int, str]]: ...
    def say(self, severity: int, text: str) -> None: ...
    def position_estimate_L(self) -> tuple[Vec3, Vec3]: ...
    def attitude_estimate(self) -> tuple[Vec3, Vec3]: ...
    def battery(self) -> tuple[float, float, int]: ...


@dataclass
class LinkSpec:
    name: str
    bind_port: int
    remote_port: int
    streams: dict[int, float]
    host: str = "127.0.0.1"


@dataclass
class _Pending:
    due: float
    data: bytes
    addr: tuple[str, int] = ("", 0)


def _reset_parser(mav: mavlink2.MAVLink) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


class UdpLink:
    """One UDP MAVLink link: socket, sender state, parser, stream schedule, faults."""

    def __init__(
        self,
        spec: LinkSpec,
        system_id: int,
        clock: Callable[[], float],
        rng: random.Random,
    ) -> None:
        self.spec = spec
        self.clock = clock
        self.rng = rng
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((spec.host, spec.bind_port))
        self.sock.setblocking(False)
        self.remote: tuple[str, int] = (spec.host, spec.remote_port)
        self._partner_locked = False
        comp = px4.AUTOPILOT_COMPONENT_ID
        self.tx = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=comp)
        self.rx = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=comp)
        self.rx.robust_parsing = True
        self.intervals: dict[int, float] = {
            m: (1.0 / hz if hz > 0.0 else 0.0) for m, hz in spec.streams.items()
        }
        self.next_due: dict[int, float] = {m: 0.0 for m in self.intervals}
        self.delay_s = 0.0
        self.loss = 0.0
        self._out: deque[_Pending] = deque()
        self._in: deque[_Pending] = deque()
        self.sent = 0
        self.received = 0
        self.dropped = 0
        self.send_errors = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    # --- out ------------------------------------------------------------------------------------

    def send(self, msg: Any) -> None:
        try:
            data = bytes(msg.pack(self.tx))
        except Exception:  # a value out of range for its field: never kill the loop
            self.send_errors += 1
            return
        self.send_raw(data)

    def send_raw(self, data: bytes) -> None:
        if self.loss > 0.0 and self.rng.random() < self.loss:
            self.dropped += 1
            return
        if self.delay_s > 0.0:
            self._out.append(_Pending(self.clock() + self.delay_s, data))
            return
        self._sendto(data)

    def _sendto(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.remote)
            self.sent += 1
        except OSError:  # nobody listening (ECONNREFUSED), buffer full: a radio drops too
            self.send_errors += 1

    def flush(self) -> None:
        now = self.clock()
        while self._out and self._out[0].due <= now:
            self._sendto(self._out.popleft().data)

    # --- in -------------------------------------------------------------------------------------

    def receive(self, limit: int = RECEIVE_BATCH) -> list[bytes]:
        """Datagrams that are due (after the injected delay and loss), at most ``limit`` read
        from the socket: under a flood the rest waits (or the kernel drops it), the physics
        does not."""
        out: list[bytes] = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP errors surface here on Linux: ignore them
                continue
            self.received += 1
            # Partner: the configured port, or the first other sender (then locked, as PX4's UDP
            # link keeps its first partner): a stray sender does not steal the streams.
            if not self._partner_locked or addr[1] == self.spec.remote_port:
                self.remote = (addr[0], addr[1])
                self._partner_locked = True
            if self.loss > 0.0 and self.rng.random() < self.loss:
                self.dropped += 1
                continue
            if self.delay_s > 0.0:
                self._in.append(_Pending(self.clock() + self.delay_s, data, addr))
            else:
                out.append(data)
        now = self.clock()
        while self._in and self._in[0].due <= now:
            out.append(self._in.popleft().data)
        return out

    def parse(self, data: bytes) -> list[Any]:
        _reset_parser(self.rx)
        try:
            msgs = self.rx.parse_buffer(data)
        except Exception:
            msgs = None
            return [mavlink2.MAVLink_bad_data(bytearray(data[:16]), "parser error")]
        leftover = self.rx.buf_len() > 0
        _reset_parser(self.rx)
        res = list(msgs or [])
        if leftover:
            res.append(mavlink2.MAVLink_bad_data(bytearray(data[-16:]), "truncated frame"))
        return res


@dataclass
class EndpointConfig:
    instance: int = 0
    mavlink_port: int = px4.OFFBOARD_PORT_BASE  # remote offboard port = this + instance
    gcs_port: int = px4.GCS_PORT  # 0: no ground-station link
    local_port: int | None = None  # default 14580 + instance
    gcs_local_port: int | None = None  # default 18570 + instance
    host: str = "127.0.0.1"
    system_id: int | None = None  # default 1 + instance (PX4 SITL's MAV_SYS_ID)
    onboard_streams: dict[int, float] = field(default_factory=lambda: dict(ONBOARD_STREAMS))
    gcs_streams: dict[int, float] = field(default_factory=lambda: dict(GCS_STREAMS))


class MavlinkVehicleEndpoint:
    """PX4's MAVLink module for one simulated vehicle."""

    def __init__(self, vehicle: VehicleModel, cfg: EndpointConfig, seed: int = 0) -> None:
        self.vehicle = vehicle
        self.cfg = cfg
        n = cfg.instance
        self.system_id = cfg.system_id if cfg.system_id is not None else px4.SYSTEM_ID_BASE + n
        self.rng = random.Random(seed + 7919)
        specs = [
            LinkSpec(
                "offboard",
                cfg.local_port if cfg.local_port is not None else 14580 + n,
                cfg.mavlink_port + n,
                cfg.onboard_streams,
                cfg.host,
            )
        ]
        if cfg.gcs_port:
            specs.append(
                LinkSpec(
                    "gcs",
                    cfg.gcs_local_port if cfg.gcs_local_port is not None else 18570 + n,
                    cfg.gcs_port,
                    cfg.gcs_streams,
                    cfg.host,
                )
            )
        self.links: list[UdpLink] = []
        try:
            for s in specs:
                self.links.append(UdpLink(s, self.system_id, self._now, self.rng))
        except OSError:
            self.close()
            raise
        self._last_reject_text = -math.inf
        self._wall0 = time.time()
        self._faults_seen: Any = None
        # who asked for what: (t, kind, what, (src system, src component), detail), kind
        # "command" (what = MAV_CMD, detail = (param1, param2, result)) or "param-read" /
        # "param-set" (what = name); drained by the truth trace of the SITL tests
        self.requests: deque[tuple[float, str, Any, tuple[int, int], Any]] = deque(maxlen=4096)
        self.missions = MissionServer(vehicle) if hasattr(vehicle, "mission") else None
        self.apply_faults()

    def _now(self) -> float:
        return self.vehicle.t

    def apply_faults(self) -> None:
        """Take the vehicle's link faults (delay, loss) into the links."""
        f = self.vehicle.faults
        self._faults_seen = f
        for link in self.links:
            link.delay_s = float(getattr(f, "link_delay_s", 0.0))
            link.loss = float(getattr(f, "link_loss", 0.0))

    def filenos(self) -> list[int]:
        return [link.fileno() for link in self.links]

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links = []

    @property
    def ports(self) -> dict[str, int]:
        return {link.spec.name: link.sock.getsockname()[1] for link in self.links}

    # --- receive --------------------------------------------------------------------------------

    def poll(self, limit: int = RECEIVE_BATCH) -> int:
        """Read and handle up to ``limit`` pending datagrams per link; returns the number of
        messages handled."""
        n = 0
        for link in self.links:
            for data in link.receive(limit):
                for msg in link.parse(data):
                    n += 1
                    try:
                        self._handle(link, msg)
                    except Exception as exc:  # a handler bug must not kill the vehicle
                        self.vehicle.counters.bad_frames += 1
                        self._reject_text(f"input error: {type(exc).__name__}")
        return n

    def _reject_text(self, text: str) -> None:
        t = self.vehicle.t
        if t - self._last_reject_text >= 1.0:  # at most one STATUSTEXT a second for bad input
            self._last_reject_text = t
            self.vehicle.say(px4.MAV_SEVERITY_WARNING, text)

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.system_id):
            return False
        return target_component is None or target_component in (0, px4.AUTOPILOT_COMPONENT_ID)

    def _handle(self, link: UdpLink, msg: Any) -> None:
        v = self.vehicle
        c = v.counters
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            c.bad_frames += 1
            return
        if mtype.startswith("UNKNOWN"):
            c.unknown_messages += 1
            return
        if mtype == "COMMAND_LONG":
            if not self._for_us(msg.target_system, msg.target_component):
                return
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self._command(link, msg, msg.command, p)
        elif mtype == "COMMAND_INT":
            if not self._for_us(msg.target_system, msg.target_component):
                return
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            self._command(link, msg, msg.command, p)
        elif mtype == "SET_ATTITUDE_TARGET":
            if not self._for_us(msg.target_system):
                return
            why = v.set_attitude_target(
                (msg.q[0], msg.q[1], msg.q[2], msg.q[3]),
                (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
                msg.thrust,
                msg.type_mask,
                tuple(getattr(msg, "thrust_body", (0.0, 0.0, 0.0)))[:3],
            )
            if why is not None:
                c.rejected_setpoints += 1
                self._reject_text(f"Offboard setpoint rejected: {why}")
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if not self._for_us(msg.target_system):
                return
            why = v.set_position_target_ned(
                msg.coordinate_frame,
                msg.type_mask,
                (msg.x, msg.y, msg.z),
                (msg.vx, msg.vy, msg.vz),
                (msg.afx, msg.afy, msg.afz),
                msg.yaw,
                msg.yaw_rate,
            )
            if why is not None:
                c.rejected_setpoints += 1
                self._reject_text(f"Offboard setpoint rejected: {why}")
        elif mtype == "VISION_POSITION_ESTIMATE":
            cov = list(msg.covariance)
            why = v.vision(int(msg.usec), (msg.x, msg.y, msg.z), (cov[0], cov[6], cov[11]))
            if why is not None:
                c.rejected_vision += 1
                self._reject_text(f"Vision rejected: {why}")
        elif mtype == "ODOMETRY":
            self._odometry(msg)
        elif mtype == "PARAM_REQUEST_LIST":
            if self._for_us(msg.target_system):
                for i in range(len(v.params)):
                    link.send(self._param_value(v.params.name_at(i)))
        elif mtype == "PARAM_REQUEST_READ":
            if self._for_us(msg.target_system):
                self._param_read(link, msg)
        elif mtype == "PARAM_SET":
            if self._for_us(msg.target_system):
                self._param_set(link, msg)
        elif mtype == "TIMESYNC":
            if msg.tc1 == 0:
                link.send(link.tx.timesync_encode(int(v.t * 1e9), msg.ts1))
        elif mtype == "SET_GPS_GLOBAL_ORIGIN":
            if self._for_us(msg.target_system):
                v.set_gps_origin(GeoOrigin(msg.latitude * 1e-7, msg.longitude * 1e-7,
                                           msg.altitude * 1e-3))
                self._send_now(ID.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        elif mtype in BENIGN or (self.missions is not None and self.missions.handle(link, msg)):
            return
        else:
            c.unknown_messages += 1

    # --- commands -------------------------------------------------------------------------------

    def _ack(self, link: UdpLink, msg: Any, command: int, result: int) -> None:
        link.send(
            link.tx.command_ack_encode(
                command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _command(self, link: UdpLink, msg: Any, command: int, p: tuple[float, ...]) -> None:
        v = self.vehicle
        c = v.counters
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if command == MavCmd.SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, p[0], p[1])
        elif command == MavCmd.REQUEST_MESSAGE:
            result = self._request_message(link, p[0])
        elif command == MavCmd.REQUEST_AUTOPILOT_CAPABILITIES:
            result = self._request_message(link, float(ID.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        elif command == MavCmd.REQUEST_PROTOCOL_VERSION:
            result = self._request_message(link, float(MSG_PROTOCOL_VERSION))
        elif command == MavCmd.GET_HOME_POSITION:
            result = self._request_message(link, float(ID.MAVLINK_MSG_ID_HOME_POSITION))
        else:
            result = v.command(command, p)
            if result == MavResult.ACCEPTED and command in (
                MavCmd.DO_SET_MODE,
                MavCmd.COMPONENT_ARM_DISARM,
                MavCmd.NAV_TAKEOFF,
                MavCmd.NAV_LAND,
                MavCmd.NAV_RETURN_TO_LAUNCH,
            ):
                self._send_now(ID.MAVLINK_MSG_ID_HEARTBEAT)  # PX4 reports state changes at once
        if result == MavResult.UNSUPPORTED:
            c.unsupported_commands += 1
        elif result != MavResult.ACCEPTED:
            c.rejected_commands += 1
        self.requests.append((v.t, "command", int(command), src, (p[0], p[1], int(result))))
        self._ack(link, msg, command, int(result))

    def _set_interval(self, link: UdpLink, msg_id_f: float, interval_us: float) -> MavResult:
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
        link.next_due[msg_id] = self.vehicle.t
        return MavResult.ACCEPTED

    def _request_message(self, link: UdpLink, msg_id_f: float) -> MavResult:
        if not math.isfinite(msg_id_f):
            return MavResult.DENIED
        msg_id = int(msg_id_f)
        if msg_id == MSG_PROTOCOL_VERSION:
            link.send_raw(self._protocol_version_frame(link))
            return MavResult.ACCEPTED
        if msg_id not in STREAMABLE and msg_id not in ON_REQUEST:
            return MavResult.DENIED
        m = self._build(link, msg_id)
        if m is None:
            return MavResult.DENIED
        link.send(m)
        return MavResult.ACCEPTED

    # --- parameters -----------------------------------------------------------------------------

    def _param_value(self, name: str | None) -> Any:
        ps = self.vehicle.params
        assert name is not None
        val = ps.get(name)
        if ps.is_int(name):
            # PX4 encodes INT32 parameters bytewise in the float field
            f = struct.unpack("<f", struct.pack("<i", int(val)))[0]
            ptype = px4.MAV_PARAM_TYPE_INT32
        else:
            f = float(val)
            ptype = px4.MAV_PARAM_TYPE_REAL32
        return self.links[0].tx.param_value_encode(
            name.encode(), f, ptype, len(ps), ps.index(name)
        )

    def _send_param(self, link: UdpLink, name: str) -> None:
        m = self._param_value(name)
        link.send(m)

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes | bytearray):
            raw = raw.decode("ascii", errors="replace")
        return str(raw).split("\x00", 1)[0].strip()

    def _param_read(self, link: UdpLink, msg: Any) -> None:
        ps = self.vehicle.params
        name: str | None
        if msg.param_index >= 0:
            name = ps.name_at(msg.param_index)
        else:
            name = self._param_name(msg.param_id)
            if name not in ps:
                name = None
        if name is None:
            self.vehicle.counters.rejected_params += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self.requests.append((self.vehicle.t, "param-read", name, src, None))
        self._send_param(link, name)

    def _param_set(self, link: UdpLink, msg: Any) -> None:
        ps = self.vehicle.params
        name = self._param_name(msg.param_id)
        if name not in ps:
            self.vehicle.counters.rejected_params += 1
            self._reject_text(f"Parameter {name[:16]} unknown")
            return
        if ps.is_int(name):
            if msg.param_type != px4.MAV_PARAM_TYPE_INT32:
                self.vehicle.counters.rejected_params += 1
                self._reject_text(f"Parameter {name} type mismatch")
                self._send_param(link, name)
                return
            value = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
        else:
            if msg.param_type != px4.MAV_PARAM_TYPE_REAL32:
                self.vehicle.counters.rejected_params += 1
                self._reject_text(f"Parameter {name} type mismatch")
                self._send_param(link, name)
                return
            value = float(msg.param_value)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self.requests.append((self.vehicle.t, "param-set", name, src, value))
        try:
            ps.set(name, value)
        except ValueError:  # out of PX4's range (or not finite): kept, and the kept value echoed
            self.vehicle.counters.rejected_params += 1
            self.vehicle.say(px4.MAV_SEVERITY_WARNING, f"[pm] {name}: {value:g} out of range")
        for each in self.links:  # PX4 broadcasts the new value
            self._send_param(each, name)

    # --- vision ---------------------------------------------------------------------------------

    def _odometry(self, msg: Any) -> None:
        v = self.vehicle
        if msg.frame_id not in (1, 20):  # MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD
            v.counters.rejected_vision += 1
            self._reject_text("ODOMETRY frame not supported")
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
        why = v.vision(int(msg.time_usec), (msg.x, msg.y, msg.z), (pc[0], pc[6], pc[11]), vel,
                       (vc[0] if math.isfinite(vc[0]) and vc[0] > 0 else 0.01,) * 3)
        if why is not None:
            v.counters.rejected_vision += 1
            self._reject_text(f"Vision rejected: {why}")

    # --- streams --------------------------------------------------------------------------------

    def after_step(self) -> None:
        """Status texts, due streams, delayed datagrams: call once per simulation tick."""
        v = self.vehicle
        if v.faults is not self._faults_seen:  # injected at run time (API or INJECT_FAILURE)
            self.apply_faults()
        for sev, text in v.drain_messages():
            for link in self.links:
                link.send(link.tx.statustext_encode(sev, text.encode()[:50]))
        if self.missions is not None:
            self.missions.after_step(self.links)
        t = v.t
        for link in self.links:
            for msg_id, interval in link.intervals.items():
                if interval <= 0.0:
                    continue
                due = link.next_due[msg_id]
                if t + 1e-9 >= due:
                    m = self._build(link, msg_id)
                    if m is not None:
                        link.send(m)
                    due += interval
                    if due <= t:  # fell behind (or faster than the tick): no bursts
                        due = t + interval
                    link.next_due[msg_id] = due
            link.flush()

    def _send_now(self, msg_id: int) -> None:
        for link in self.links:
            m = self._build(link, msg_id)
            if m is not None:
                link.send(m)

    def _protocol_version_frame(self, link: UdpLink) -> bytes:
        payload = struct.pack("<HHH8B8B", 200, 100, 200, *([0] * 8), *([0] * 8))
        mav = link.tx
        hdr = struct.pack(
            "<BBBBBBBHB",
            253,
            len(payload),
            0,
            0,
            mav.seq,
            mav.srcSystem,
            mav.srcComponent,
            MSG_PROTOCOL_VERSION & 0xFFFF,
            MSG_PROTOCOL_VERSION >> 16,
        )
        mav.seq = (mav.seq + 1) % 256
        from pymavlink.generator.mavcrc import x25crc

        crc = x25crc(hdr[1:] + payload)
        crc.accumulate(struct.pack("B", PROTOCOL_VERSION_CRC_EXTRA))
        return hdr + payload + struct.pack("<H", crc.crc)

    def _build(self, link: UdpLink, msg_id: int) -> Any:
        v = self.vehicle
        tx = link.tx
        t = v.t
        t_ms = int(t * 1000) & 0xFFFFFFFF
        t_us = int(t * 1e6)
        if msg_id == ID.MAVLINK_MSG_ID_HEARTBEAT:
            mode = v.mode
            status = px4.MAV_STATE_ACTIVE if v.armed else px4.MAV_STATE_STANDBY
            if getattr(getattr(v, "commander", None), "failsafe", False) and v.armed:
                status = px4.MAV_STATE_CRITICAL
            return tx.heartbeat_encode(
                px4.MAV_TYPE_QUADROTOR,
                px4.MAV_AUTOPILOT_PX4,
                px4.base_mode(mode, v.armed),
                px4.encode_custom_mode(mode),
                status,
                3,
            )
        if msg_id == ID.MAVLINK_MSG_ID_ATTITUDE or msg_id == ID.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            euler_L, omega_flu = v.attitude_estimate()
            rates = frames.flu_to_frd(omega_flu)
            if msg_id == ID.MAVLINK_MSG_ID_ATTITUDE:
                e = frames.euler_lab_to_ned(euler_L)
                return tx.attitude_encode(t_ms, e[0], e[1], e[2], rates[0], rates[1], rates[2])
            q = frames.quat_lab_to_ned(frames.quat_from_euler(euler_L))
            return tx.attitude_quaternion_encode(
                t_ms, q[0], q[1], q[2], q[3], rates[0], rates[1], rates[2]
            )
        if msg_id == ID.MAVLINK_MSG_ID_HIGHRES_IMU:
            imu = getattr(v, "imu", None)
            if imu is None:
                return None
            a, g = imu.accel_frd, imu.gyro_frd
            return tx.highres_imu_encode(
                t_us, a[0], a[1], a[2], g[0], g[1], g[2], 0.21, 0.0, 0.42, 1013.25, 0.0, 0.0,
                25.0, 0x1FFF, 0,
            )
        if msg_id == ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p_L, v_L = v.position_estimate_L()
            p, vel = frames.lab_to_ned(p_L), frames.lab_to_ned(v_L)
            return tx.local_position_ned_encode(t_ms, p[0], p[1], p[2], vel[0], vel[1], vel[2])
        if msg_id == ID.MAVLINK_MSG_ID_ODOMETRY:
            p_L, v_L = v.position_estimate_L()
            euler_L, omega_flu = v.attitude_estimate()
            p = frames.lab_to_ned(p_L)
            q = frames.quat_lab_to_ned(frames.quat_from_euler(euler_L))
            R = frames.rotation_from_quat(q)
            vb = frames.apply(frames.transpose(R), frames.lab_to_ned(v_L))
            rates = frames.flu_to_frd(omega_flu)
            nan21 = [math.nan] * 21
            return tx.odometry_encode(
                t_us, 1, 12, p[0], p[1], p[2], list(q), vb[0], vb[1], vb[2],
                rates[0], rates[1], rates[2], nan21, nan21, 0, 0, 100,
            )
        if msg_id == ID.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return tx.extended_sys_state_encode(0, int(v.landed_state))
        if msg_id == ID.MAVLINK_MSG_ID_SYS_STATUS:
            volt, amps, rem = v.battery()
            cn = v.counters
            errors = min(65535, cn.bad_frames + cn.unknown_messages)
            present, enabled, health = vehicle_global.sensor_bits(v)
            return tx.sys_status_encode(
                present, enabled, health, 250, int(volt * 1000), int(amps * 100), rem,
                0, errors, 0, 0, 0, 0,
            )
        if msg_id == ID.MAVLINK_MSG_ID_BATTERY_STATUS:
            volt, amps, rem = v.battery()
            cells = 4
            cell_mv = int(volt * 1000 / cells)
            voltages = [cell_mv] * cells + [65535] * (10 - cells)
            used = int(getattr(v, "battery_used_mah", 0.0))
            return tx.battery_status_encode(
                0, 1, 3, 2500, voltages, int(amps * 100), used, -1, rem
            )
        if msg_id == ID.MAVLINK_MSG_ID_SYSTEM_TIME:
            return tx.system_time_encode(int((self._wall0 + t) * 1e6), t_ms)
        if msg_id == ID.MAVLINK_MSG_ID_ATTITUDE_TARGET:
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
            return tx.attitude_target_encode(t_ms, mask, list(q), r[0], r[1], r[2], thrust)
        if msg_id == ID.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                px4.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | px4.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | px4.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | px4.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | px4.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | px4.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | px4.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | px4.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            )
            sw = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0, FIRMWARE_VERSION_TYPE_OFFICIAL
            return tx.autopilot_version_encode(
                caps, sw, sw, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011,
                0x5349_4D00 + self.cfg.instance,
            )
        if msg_id in vehicle_global.MESSAGES:
            return vehicle_global.build(tx, v, msg_id)
        if msg_id == ID.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.missions.current_message(tx) if self.missions is not None else None
        return None
