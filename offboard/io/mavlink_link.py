"""The companion-side MAVLink link to PX4, on pymavlink alone (DESIGN 5).

The flight-critical path (setpoint stream, vision forwarding, telemetry in) must run on every
target board, including 32-bit ARM where mavsdk 4.x does not exist, and the setpoint stream must
stop the instant the control loop stops (MAVSDK re-sends the last setpoint on its own). So this
link sends a setpoint only when :meth:`MavlinkLink.send_attitude_target` is called: there is no
background re-sender, and a dead control task means silence on the wire, which PX4 turns into
its offboard-loss failsafe after COM_OF_LOSS_T.

Link URLs are written as MAVSDK writes them:

- ``udpin://0.0.0.0:14540``: listen; reply to whoever spoke last (PX4 SITL's offboard port);
- ``udpout://127.0.0.1:14580``: send to a fixed address, receive the replies;
- ``serial:///dev/ttyACM0:921600``: a serial port (USB or UART) at the given baud rate.

Everything here is asyncio on the event loop thread: UDP through a datagram endpoint, serial
through ``loop.add_reader`` on a raw tty file descriptor. pymavlink is used only as the codec.
Frames: the caller passes NED/FRD values (convert in ``offboard.core.frames``); telemetry comes
back in NED/FRD too, with the monotonic receive time ``t`` of this process.

Other MAVLink clients of the same vehicle (MAVSDK, ``offboard.io.mavsdk_client``) share this
link the way mavlink-router shares a serial port: :meth:`MavlinkLink.add_frame_tap` hands them
the frames received from PX4, :meth:`MavlinkLink.send_raw` sends their frames to PX4, and a
COMMAND_ACK addressed to another component never completes one of this link's commands.
"""

from __future__ import annotations

import asyncio
import math
import os
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from pymavlink.dialects.v20 import common as mav

from offboard.config.links import BAUDS, LinkError, LinkUrl, parse_url
from offboard.core.types import Vec3, Vec4

__all__ = ["LinkError", "LinkUrl", "MavlinkLink", "parse_url"]

T = TypeVar("T")

MAV_COMP_ID_ONBOARD_COMPUTER = 191
# SET_ATTITUDE_TARGET type_mask: ignore the three body rates, use attitude + thrust.
ATT_IGNORE_BODY_RATES = 0b0000_0111
MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}


class CommandError(RuntimeError):
    """A COMMAND_LONG that was refused or never acknowledged."""

    def __init__(self, command: int, result: int | None, detail: str) -> None:
        super().__init__(detail)
        self.command = command
        self.result = result


class Latest(Generic[T]):
    """The newest value of a stream and its receive time (STYLE 7: no queue for state)."""

    __slots__ = ("count", "t", "value")

    def __init__(self) -> None:
        self.value: T | None = None
        self.t: float = -math.inf
        self.count = 0

    def set(self, value: T, t: float) -> None:
        self.value, self.t = value, t
        self.count += 1

    def age(self, now: float) -> float:
        return now - self.t


@dataclass(frozen=True, slots=True)
class Attitude:
    q_ned_frd: Vec4
    rates_frd: Vec3  # rad/s
    t_boot_ms: int


@dataclass(frozen=True, slots=True)
class Imu:
    accel_frd: Vec3  # specific force, m/s^2
    gyro_frd: Vec3  # rad/s
    t_usec: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True, slots=True)
class Battery:
    """SYS_STATUS's battery: voltage (NaN when unknown) and remaining % (NaN when unknown)."""

    voltage_v: float
    remaining_pct: float


@dataclass(frozen=True, slots=True)
class LocalPosition:
    p_ned: Vec3
    v_ned: Vec3
    t_boot_ms: int


# --- transports ----------------------------------------------------------------------------------


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(
        self, on_data: Callable[[bytes], None], fixed_peer: tuple[str, int] | None
    ) -> None:
        self.on_data = on_data
        self.peer = fixed_peer
        self.fixed = fixed_peer is not None
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.fixed:
            self.peer = addr
        self.on_data(data)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable etc.: keep going
        pass

    def send(self, data: bytes) -> bool:
        if self.transport is None or self.peer is None:
            return False
        self.transport.sendto(data, self.peer)
        return True


class _Serial:
    """A raw tty on the event loop: reads through ``add_reader``; writes never block and never
    cut a frame. What the UART cannot take now waits in a bounded buffer, written out by an
    ``add_writer`` callback; a frame that does not fit in it is dropped whole (the stream is
    setpoints: a newer one follows). A read or write error, or end of file, is a lost device
    (USB unplugged): reported once through ``on_lost`` and the port closed."""

    MAX_PENDING = 16 * 1024  # bytes: ~0.18 s of line time at 921600 baud

    def __init__(
        self,
        device: str,
        baud: int,
        on_data: Callable[[bytes], None],
        on_lost: Callable[[str], None] = lambda _why: None,
        max_pending: int = MAX_PENDING,
    ) -> None:
        import termios
        import tty

        self.name = f"serial://{device}:{baud}"
        try:
            self.fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise LinkError(f"{self.name}: cannot open: {exc.strerror}") from exc
        try:
            tty.setraw(self.fd)
            attrs = termios.tcgetattr(self.fd)
            attrs[4] = attrs[5] = BAUDS[baud]
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except (OSError, termios.error) as exc:
            os.close(self.fd)
            raise LinkError(f"{self.name}: not a serial port: {exc}") from exc
        self.on_data = on_data
        self.on_lost = on_lost
        self.max_pending = max_pending
        self.pending = bytearray()  # the tail of a frame being written, then whole frames
        self.frames_dropped = 0
        self.partial_writes = 0
        self.lost: str | None = None
        self._writing = False
        self.loop = asyncio.get_running_loop()
        self.loop.add_reader(self.fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lose(f"read failed: {exc.strerror or exc}")
            return
        if not data:
            self._lose("end of file")
            return
        self.on_data(data)

    def send(self, data: bytes) -> bool:
        """Queue one or more whole frames; False when they were dropped (buffer full, lost)."""
        if self.lost is not None:
            return False
        if self.pending:
            if len(self.pending) + len(data) > self.max_pending:
                self.frames_dropped += 1
                return False
            self.pending += data
            return True
        try:
            n = os.write(self.fd, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError as exc:
            self._lose(f"write failed: {exc.strerror or exc}")
            return False
        if n < len(data):
            self.partial_writes += 1
            self.pending += data[n:]
            self._want_writes(True)
        return True

    def _writable(self) -> None:
        try:
            n = os.write(self.fd, self.pending)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lose(f"write failed: {exc.strerror or exc}")
            return
        del self.pending[:n]
        if not self.pending:
            self._want_writes(False)

    def _want_writes(self, on: bool) -> None:
        if on and not self._writing:
            self.loop.add_writer(self.fd, self._writable)
        elif not on and self._writing:
            self.loop.remove_writer(self.fd)
        self._writing = on

    def _lose(self, why: str) -> None:
        if self.lost is not None:
            return
        self.lost = f"{self.name}: {why}"
        self._release()
        self.on_lost(self.lost)

    def _release(self) -> None:
        if self.fd < 0:
            return
        self.loop.remove_reader(self.fd)
        self._want_writes(False)
        self.pending.clear()
        os.close(self.fd)
        self.fd = -1

    def close(self) -> None:
        self._release()


# --- the link ------------------------------------------------------------------------------------


class MavlinkLink:
    """MAVLink 2 to one PX4 over one URL. Open with ``await link.open()``; close with
    ``link.close()``. ``clock`` is the service's monotonic clock (s)."""

    def __init__(
        self,
        url: str,
        *,
        system_id: int = 1,
        component_id: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        target_system: int = 1,
        target_component: int = 1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.url = parse_url(url)
        self.url_text = url
        self.clock = clock
        self.t0 = clock()
        self.target_system = target_system
        self.target_component = target_component
        self.mav = mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self._udp: _UdpProtocol | None = None
        self._serial: _Serial | None = None
        self.attitude: Latest[Attitude] = Latest()
        self.imu: Latest[Imu] = Latest()
        self.heartbeat: Latest[Heartbeat] = Latest()
        self.landed_state: Latest[int] = Latest()
        self.local_position: Latest[LocalPosition] = Latest()
        self.attitude_target: Latest[Any] = Latest()
        self.battery: Latest[Battery] = Latest()
        self.statustext: asyncio.Queue[str] = asyncio.Queue(maxsize=100)
        self.setpoints_sent = 0
        self.last_setpoint_t = -math.inf
        self.vision_sent = 0
        self.rx_count = 0
        self.rx_errors = 0
        self._acks: dict[int, asyncio.Future[tuple[int, int]]] = {}
        self._listeners: list[Callable[[Any, float], None]] = []
        self._taps: list[tuple[Callable[[bytes], None], frozenset[int]]] = []
        self.params: dict[str, float] = {}  # every PARAM_VALUE seen (PX4 broadcasts changes)
        self._param_waits: dict[str, asyncio.Future[float]] = {}
        self.lost: str | None = None  # why the device went away (serial: unplugged), or None
        self._lost_listeners: list[Callable[[str], None]] = []

    # --- open / close ---------------------------------------------------------------------------

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        u = self.url
        try:
            if u.kind == "udpin":
                _, proto = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self._on_data, None), local_addr=(u.host, u.port)
                )
            elif u.kind == "udpout":
                _, proto = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self._on_data, (u.host, u.port)),
                    local_addr=("0.0.0.0", 0),
                )
            else:
                self._serial = _Serial(u.device, u.baud, self._on_data, self._on_lost)
                return
        except OSError as exc:
            raise LinkError(f"link url {self.url_text!r}: cannot open: {exc.strerror}") from exc
        self._udp = proto

    def close(self) -> None:
        if self._udp is not None and self._udp.transport is not None:
            self._udp.transport.close()
        self._udp = None
        if self._serial is not None:
            self._serial.close()
            self._serial = None
        for fut in self._acks.values():
            if not fut.done():
                fut.cancel()

    @property
    def connected(self) -> bool:
        """A peer is known (UDP in: PX4 has spoken), a heartbeat arrived, the device is there."""
        return self.heartbeat.count > 0 and self.lost is None

    def add_lost_listener(self, fn: Callable[[str], None]) -> None:
        """Call ``fn(reason)`` once when the device goes away (a serial port unplugged: read or
        write error, end of file), on the event loop thread. UDP has no such event: a silent
        PX4 shows as the age of its last heartbeat."""
        self._lost_listeners.append(fn)

    def _on_lost(self, why: str) -> None:
        self.lost = why
        for fn in list(self._lost_listeners):
            try:
                fn(why)
            except Exception:  # a listener's trouble never hides the loss from the others
                self.rx_errors += 1

    def add_listener(self, fn: Callable[[Any, float], None]) -> None:
        """Call ``fn(msg, t)`` for every message received (on the event loop thread)."""
        self._listeners.append(fn)

    def add_frame_tap(self, fn: Callable[[bytes], None], skip_ids: frozenset[int]) -> None:
        """Call ``fn(frames)`` with the raw bytes of every batch of frames received from PX4,
        less the message ids in ``skip_ids`` (on the event loop thread: ``fn`` must not block).
        This is how a second MAVLink client (MAVSDK) shares the link."""
        self._taps.append((fn, skip_ids))

    def remove_frame_tap(self, fn: Callable[[bytes], None]) -> None:
        self._taps = [(f, s) for f, s in self._taps if f != fn]

    # --- sending --------------------------------------------------------------------------------

    def _send(self, msg: Any) -> bool:
        return self.send_raw(msg.pack(self.mav))

    def send_raw(self, data: bytes) -> bool:
        """Send already-framed MAVLink bytes (another client's frames) to PX4; never blocks."""
        if self._udp is not None:
            return self._udp.send(data)
        if self._serial is not None:
            return self._serial.send(data)
        return False

    def time_boot_ms(self) -> int:
        return int((self.clock() - self.t0) * 1000.0) & 0xFFFFFFFF

    def send_heartbeat(self) -> bool:
        return self._send(
            self.mav.heartbeat_encode(
                mav.MAV_TYPE_ONBOARD_CONTROLLER,
                mav.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mav.MAV_STATE_ACTIVE,
            )
        )

    def send_attitude_target(self, q_ned_frd: Vec4, thrust_norm: float) -> bool:
        """One SET_ATTITUDE_TARGET: attitude quaternion (NED <- FRD, w first) and normalised
        thrust 0..1 (``offboard.core.model.thrust_norm_from_force``). Called once per control
        tick and from nowhere else."""
        ok = self._send(
            self.mav.set_attitude_target_encode(
                self.time_boot_ms(),
                self.target_system,
                self.target_component,
                ATT_IGNORE_BODY_RATES,
                list(q_ned_frd),
                0.0,
                0.0,
                0.0,
                min(max(thrust_norm, 0.0), 1.0),
            )
        )
        if ok:
            self.setpoints_sent += 1
            self.last_setpoint_t = self.clock()
        return ok

    def send_vision_position(
        self, t_capture_usec: int, p_ned: Vec3, rpy_ned: Vec3, pos_var_m2: Vec3, ang_var_rad2: float
    ) -> bool:
        """VISION_POSITION_ESTIMATE with its capture time and the upper-triangle covariance
        (x, y, z, roll, pitch, yaw), so EKF2 can fuse it (EKF2_EV_CTRL, EKF2_EV_DELAY)."""
        cov = upper_triangle_cov((*pos_var_m2, ang_var_rad2, ang_var_rad2, ang_var_rad2))
        ok = self._send(
            self.mav.vision_position_estimate_encode(
                t_capture_usec,
                p_ned[0],
                p_ned[1],
                p_ned[2],
                rpy_ned[0],
                rpy_ned[1],
                rpy_ned[2],
                cov,
            )
        )
        self.vision_sent += ok
        return ok

    def send_odometry(
        self,
        t_capture_usec: int,
        p_ned: Vec3,
        q_ned_frd: Vec4,
        v_ned: Vec3,
        pos_var_m2: Vec3,
        vel_var_m2_s2: Vec3,
        ang_var_rad2: float = math.nan,
    ) -> bool:
        """ODOMETRY (pose and velocity in MAV_FRAME_LOCAL_NED) with covariances.
        An unknown attitude covariance is NaN, which tells EKF2 to ignore the attitude."""
        pose_cov = upper_triangle_cov((*pos_var_m2, ang_var_rad2, ang_var_rad2, ang_var_rad2))
        vel_cov = upper_triangle_cov((*vel_var_m2_s2, math.nan, math.nan, math.nan))
        ok = self._send(
            self.mav.odometry_encode(
                t_capture_usec,
                mav.MAV_FRAME_LOCAL_NED,
                mav.MAV_FRAME_LOCAL_NED,
                p_ned[0],
                p_ned[1],
                p_ned[2],
                list(q_ned_frd),
                v_ned[0],
                v_ned[1],
                v_ned[2],
                math.nan,
                math.nan,
                math.nan,
                pose_cov,
                vel_cov,
                0,
                mav.MAV_ESTIMATOR_TYPE_VISION,
                0,
            )
        )
        self.vision_sent += ok
        return ok

    async def command(
        self, command: int, params: Sequence[float] = (), timeout_s: float = 1.0, retries: int = 3
    ) -> int:
        """COMMAND_LONG with retries (confirmation counts up); returns MAV_RESULT_ACCEPTED or
        raises CommandError naming the command and the result."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        loop = asyncio.get_running_loop()
        result: int | None = None
        for attempt in range(retries):
            fut: asyncio.Future[tuple[int, int]] = loop.create_future()
            old = self._acks.get(command)
            if old is not None and not old.done():
                old.cancel()
            self._acks[command] = fut
            self._send(
                self.mav.command_long_encode(
                    self.target_system, self.target_component, command, attempt, *p
                )
            )
            try:
                result, _progress = await asyncio.wait_for(fut, timeout_s)
            except TimeoutError:
                continue
            finally:
                if self._acks.get(command) is fut:
                    del self._acks[command]
            if result == mav.MAV_RESULT_IN_PROGRESS:
                continue
            break
        if result == mav.MAV_RESULT_ACCEPTED:
            return int(mav.MAV_RESULT_ACCEPTED)
        name = _command_name(command)
        if result is None:
            raise CommandError(command, None, f"{name}: no COMMAND_ACK after {retries} tries")
        raise CommandError(command, result, f"{name}: {MAV_RESULT_NAMES.get(result, str(result))}")

    async def arm(self, force: bool = False) -> int:
        return await self.command(
            mav.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 21196.0 if force else 0.0)
        )

    async def disarm(self, force: bool = False) -> int:
        return await self.command(
            mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 21196.0 if force else 0.0)
        )

    async def set_mode(self, main_mode: int, sub_mode: int = 0) -> int:
        """DO_SET_MODE with PX4's custom main/sub mode (see ``offboard.io.px4``)."""
        return await self.command(
            mav.MAV_CMD_DO_SET_MODE,
            (float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main_mode), float(sub_mode)),
        )

    async def land(self) -> int:
        return await self.command(
            mav.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)
        )

    async def request_interval(self, msg_id: int, rate_hz: float) -> int:
        return await self.command(
            mav.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), 1e6 / rate_hz), retries=2
        )

    async def get_param(self, name: str, timeout_s: float = 0.5, retries: int = 3) -> float:
        """PARAM_REQUEST_READ by name; the value (PX4's INT32 decoded bytewise). Raises
        CommandError (command 0) when PX4 never answers."""
        loop = asyncio.get_running_loop()
        for _attempt in range(retries):
            fut = self._param_waits.get(name)
            if fut is None or fut.done():
                fut = loop.create_future()
                self._param_waits[name] = fut
            self._send(
                self.mav.param_request_read_encode(
                    self.target_system, self.target_component, name.encode(), -1
                )
            )
            try:
                return await asyncio.wait_for(asyncio.shield(fut), timeout_s)
            except TimeoutError:
                continue
        self._param_waits.pop(name, None)
        raise CommandError(0, None, f"parameter {name}: no PARAM_VALUE after {retries} tries")

    async def set_param(
        self, name: str, value: float, is_int: bool, timeout_s: float = 0.5, retries: int = 3
    ) -> float:
        """PARAM_SET (INT32 encoded bytewise, as PX4 wants); the value PX4 reports back."""
        loop = asyncio.get_running_loop()
        if is_int:
            raw = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            ptype = mav.MAV_PARAM_TYPE_INT32
        else:
            raw, ptype = float(value), mav.MAV_PARAM_TYPE_REAL32
        for _attempt in range(retries):
            fut: asyncio.Future[float] = loop.create_future()
            self._param_waits[name] = fut
            self._send(
                self.mav.param_set_encode(
                    self.target_system, self.target_component, name.encode(), raw, ptype
                )
            )
            try:
                return await asyncio.wait_for(asyncio.shield(fut), timeout_s)
            except TimeoutError:
                continue
        self._param_waits.pop(name, None)
        raise CommandError(0, None, f"parameter {name}: set not confirmed after {retries} tries")

    # --- receiving ------------------------------------------------------------------------------

    def _on_data(self, data: bytes) -> None:
        t = self.clock()
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # a corrupt frame never stops the link
            self.rx_errors += 1
            return
        for msg in msgs:
            self.rx_count += 1
            try:
                self._dispatch(msg, t)
            except Exception:
                self.rx_errors += 1
        for fn, skip in self._taps:
            try:
                frames = b"".join(
                    m.get_msgbuf() for m in msgs if m.get_msgId() >= 0 and m.get_msgId() not in skip
                )
                if frames:
                    fn(frames)
            except Exception:  # a second client's trouble never stops the link
                self.rx_errors += 1

    def _dispatch(self, msg: Any, t: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.rx_errors += 1
            return
        if msg.get_srcSystem() != self.target_system and kind != "HEARTBEAT":
            return
        if kind == "ATTITUDE_QUATERNION":
            self.attitude.set(
                Attitude(
                    (msg.q1, msg.q2, msg.q3, msg.q4),
                    (msg.rollspeed, msg.pitchspeed, msg.yawspeed),
                    msg.time_boot_ms,
                ),
                t,
            )
        elif kind == "HIGHRES_IMU":
            self.imu.set(
                Imu(
                    (msg.xacc, msg.yacc, msg.zacc), (msg.xgyro, msg.ygyro, msg.zgyro), msg.time_usec
                ),
                t,
            )
        elif kind == "HEARTBEAT":
            if (
                msg.get_srcSystem() == self.target_system
                and msg.autopilot != mav.MAV_AUTOPILOT_INVALID
            ):
                self.heartbeat.set(Heartbeat(msg.base_mode, msg.custom_mode, msg.system_status), t)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state.set(int(msg.landed_state), t)
        elif kind == "LOCAL_POSITION_NED":
            self.local_position.set(
                LocalPosition((msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), msg.time_boot_ms), t
            )
        elif kind == "ATTITUDE_TARGET":
            self.attitude_target.set(msg, t)
        elif kind == "SYS_STATUS":
            mv, rem = int(msg.voltage_battery), int(msg.battery_remaining)
            self.battery.set(
                Battery(
                    mv * 1e-3 if mv not in (0, 0xFFFF) else math.nan,
                    float(rem) if rem >= 0 else math.nan,
                ),
                t,
            )
        elif kind == "COMMAND_ACK":
            # an ACK addressed to another component (MAVSDK on the same link) is not ours
            ts, tc = int(getattr(msg, "target_system", 0)), int(getattr(msg, "target_component", 0))
            fut = self._acks.get(msg.command)
            if (
                fut is not None
                and not fut.done()
                and ts in (0, self.mav.srcSystem)
                and tc in (0, self.mav.srcComponent)
            ):
                fut.set_result((int(msg.result), int(getattr(msg, "progress", 0))))
        elif kind == "PARAM_VALUE":
            pname = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            pname = pname.split("\x00", 1)[0]
            if msg.param_type == mav.MAV_PARAM_TYPE_INT32:
                value = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
            else:
                value = float(msg.param_value)
            self.params[pname] = value
            pfut = self._param_waits.pop(pname, None)
            if pfut is not None and not pfut.done():
                pfut.set_result(value)
        elif kind == "STATUSTEXT":
            text = (
                msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
            )
            if self.statustext.full():
                self.statustext.get_nowait()
            self.statustext.put_nowait(text.rstrip("\x00"))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            # answer PX4's time-sync request so it can map our capture timestamps
            self._send(self.mav.timesync_encode(time.monotonic_ns(), msg.ts1))
        for fn in self._listeners:
            fn(msg, t)


def upper_triangle_cov(diag: Sequence[float]) -> list[float]:
    """The 21-element upper triangle (row-major) of a diagonal 6x6 covariance."""
    out: list[float] = []
    for i in range(6):
        for j in range(i, 6):
            out.append(float(diag[i]) if i == j else 0.0)
    return out


def _command_name(command: int) -> str:
    enum = mav.enums.get("MAV_CMD", {})
    entry = enum.get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"
