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
through ``loop.add_reader`` on a raw tty file descriptor (``offboard.io.mavlink_transport``).
pymavlink is used only as the codec, and on receipt only for the messages something reads
(``offboard.io.mavlink_rx``); the streams are kept by ``offboard.io.mavlink_streams``.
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
import struct
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mav

from offboard.config.links import LinkError, LinkUrl, parse_url
from offboard.core.types import Vec3, Vec4
from offboard.io.mavlink_rx import FrameSplitter, RxMessage, frame_v2
from offboard.io.mavlink_streams import StreamState
from offboard.io.mavlink_transport import Serial, Udp
from offboard.io.mavlink_types import (
    MAV_RESULT_NAMES,
    Attitude,
    Battery,
    CommandError,
    Heartbeat,
    Imu,
    Latest,
    LocalPosition,
    command_name,
    upper_triangle_cov,
)

__all__ = [
    "Attitude",
    "Battery",
    "CommandError",
    "Heartbeat",
    "Imu",
    "Latest",
    "LinkError",
    "LinkUrl",
    "LocalPosition",
    "MavlinkLink",
    "parse_url",
    "upper_triangle_cov",
]

MAV_COMP_ID_ONBOARD_COMPUTER = 191
# SET_ATTITUDE_TARGET type_mask: ignore the three body rates, use attitude + thrust.
ATT_IGNORE_BODY_RATES = 0b0000_0111
# the setpoint's fields in wire order: time_boot_ms, q[4], body rates[3], thrust, target
# system, component, type_mask (pymavlink's own struct for the message)
_PACK_SET_ATTITUDE_TARGET = mav.MAVLink_set_attitude_target_message.unpacker.pack
_ID_SET_ATTITUDE_TARGET = mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET


# --- the link ------------------------------------------------------------------------------------


class MavlinkLink(StreamState):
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
        self.target_component = target_component
        self.mav = mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx = FrameSplitter(mav.MAVLink(None))
        self._udp: Udp | None = None
        self._serial: Serial | None = None
        StreamState.__init__(self, target_system)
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
        self._handlers = self._handler_table()

    # --- open / close ---------------------------------------------------------------------------

    async def open(self) -> None:
        u = self.url
        try:
            if u.kind == "udpin":
                self._udp = Udp((u.host, u.port), self._on_data, None)
            elif u.kind == "udpout":
                self._udp = Udp(("0.0.0.0", 0), self._on_data, (u.host, u.port))
            else:
                self._serial = Serial(u.device, u.baud, self._on_data, self._on_lost)
        except OSError as exc:
            raise LinkError(f"link url {self.url_text!r}: cannot open: {exc.strerror}") from exc

    def close(self) -> None:
        if self._udp is not None:
            self._udp.close()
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
        thrust = min(max(thrust_norm, 0.0), 1.0)
        if self.mav.signing.sign_outgoing:  # pymavlink signs; the fast framing does not
            msg = self.mav.set_attitude_target_encode(
                self.time_boot_ms(), self.target_system, self.target_component,
                ATT_IGNORE_BODY_RATES, list(q_ned_frd), 0.0, 0.0, 0.0, thrust,
            )
            ok = self._send(msg)
        else:
            payload = _PACK_SET_ATTITUDE_TARGET(
                self.time_boot_ms(), *q_ned_frd, 0.0, 0.0, 0.0, thrust,
                self.target_system, self.target_component, ATT_IGNORE_BODY_RATES,
            )
            ok = self.send_raw(frame_v2(self.mav, _ID_SET_ATTITUDE_TARGET, payload))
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
        name = command_name(command)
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
        msg = self.mav.param_request_read_encode(
            self.target_system, self.target_component, name.encode(), -1
        )
        return await self._param_exchange(name, msg, False, timeout_s, retries, "no PARAM_VALUE")

    async def set_param(
        self, name: str, value: float, is_int: bool, timeout_s: float = 0.5, retries: int = 3
    ) -> float:
        """PARAM_SET (INT32 encoded bytewise, as PX4 wants); the value PX4 reports back."""
        if is_int:
            raw = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            ptype = mav.MAV_PARAM_TYPE_INT32
        else:
            raw, ptype = float(value), mav.MAV_PARAM_TYPE_REAL32
        msg = self.mav.param_set_encode(
            self.target_system, self.target_component, name.encode(), raw, ptype
        )
        return await self._param_exchange(name, msg, True, timeout_s, retries, "set not confirmed")

    async def _param_exchange(
        self, name: str, msg: Any, fresh: bool, timeout_s: float, retries: int, fail: str
    ) -> float:
        """Send ``msg`` until the PARAM_VALUE of ``name`` comes back (a read shares the wait of
        one already pending; a set (``fresh``) always waits for the answer to itself)."""
        loop = asyncio.get_running_loop()
        for _attempt in range(retries):
            fut = self._param_waits.get(name)
            if fresh or fut is None or fut.done():
                fut = loop.create_future()
                self._param_waits[name] = fut
            self._send(msg)
            try:
                return await asyncio.wait_for(asyncio.shield(fut), timeout_s)
            except TimeoutError:
                continue
        self._param_waits.pop(name, None)
        raise CommandError(0, None, f"parameter {name}: {fail} after {retries} tries")

    # --- receiving ------------------------------------------------------------------------------

    def _on_data(self, data: bytes) -> None:
        t = self.clock()
        rx = self._rx
        errors, unknown = rx.errors, rx.unknown
        msgs = rx.feed(data)
        bad = rx.errors - errors
        self.rx_errors += bad
        self.rx_count += len(msgs) + bad + rx.unknown - unknown
        for msg in msgs:
            try:
                self._dispatch(msg, t)
            except Exception:
                self.rx_errors += 1
        if not self._taps or not msgs:
            return
        for fn, skip in self._taps:
            try:
                frames = b"".join([m.get_msgbuf() for m in msgs if m.msg_id not in skip])
                if frames:
                    fn(frames)
            except Exception:  # a second client's trouble never stops the link
                self.rx_errors += 1

    def _dispatch(self, msg: RxMessage, t: float) -> None:
        mid = msg.msg_id
        if msg.sys != self.target_system and mid != mav.MAVLINK_MSG_ID_HEARTBEAT:
            return
        handler = self._handlers.get(mid)
        if handler is not None:
            handler(msg, t)
        for fn in self._listeners:
            fn(msg, t)

    def _handler_table(self) -> dict[int, Callable[[RxMessage, float], None]]:
        return {
            **self.stream_handlers(),
            mav.MAVLINK_MSG_ID_COMMAND_ACK: self._on_command_ack,
            mav.MAVLINK_MSG_ID_PARAM_VALUE: self._on_param_value,
            mav.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
        }

    def _on_command_ack(self, msg: RxMessage, _t: float) -> None:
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

    def _on_param_value(self, msg: RxMessage, _t: float) -> None:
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

    def _on_timesync(self, msg: RxMessage, _t: float) -> None:
        if msg.tc1 == 0:  # answer PX4's time-sync request so it can map our capture timestamps
            self._send(self.mav.timesync_encode(time.monotonic_ns(), msg.ts1))
