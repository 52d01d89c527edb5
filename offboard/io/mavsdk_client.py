"""MAVSDK beside the pymavlink link: actions, parameters and non-critical telemetry (DESIGN 5).

``mavsdk`` 4.x (the native binding, no mavsdk_server) exists for 64-bit boards only, so it is
optional: the flight-critical path (the setpoint stream, vision forwarding, the telemetry the
control loop reads) stays on :class:`offboard.io.mavlink_link.MavlinkLink`. MAVSDK's offboard
plugin is never used (it re-sends stale setpoints on its own), and a setpoint message MAVSDK
might emit is dropped before it reaches PX4.

One port, two clients. PX4 (and the simulated vehicle) talk to one companion port; the service's
pymavlink link owns it. MAVSDK gets a ``raw://`` connection: no socket of its own, the link
shares its traffic the way mavlink-router shares a serial port on a real drone::

    PX4 --udp/serial--> MavlinkLink --frames less the high-rate streams--> [feeder thread]
                                                    --> Mavsdk.pass_received_raw_bytes
    MAVSDK --raw bytes to send--> (MAVSDK's thread) --call_soon_threadsafe--> loop:
                                  parse, drop setpoint messages --> MavlinkLink.send_raw --> PX4

MAVSDK speaks as component :data:`MAVSDK_COMPONENT_ID` (192, MAV_COMP_ID_ONBOARD_COMPUTER2) of
the companion's system, the pymavlink link as 191, so PX4's COMMAND_ACKs find their sender.
MAVSDK's telemetry plugin sets message intervals of its own (EXTENDED_SYS_STATE at 1 Hz, say):
for the streams the service configures (``protected_streams``) that request is answered here
with an ACCEPTED and never reaches PX4, so the control loop's rates stay as it asked.

Never blocking the loop: the loop thread only appends to a bounded drop-oldest queue (the
feeder thread of ``offboard.io.mavsdk_threads`` calls into MAVSDK every 10 ms at most) and
parses MAVSDK's few outgoing frames. Every MAVSDK call runs on this client's own daemon
worker threads and is awaited with a timeout: a hung MAVSDK costs a worker, never the loop,
and never holds the process at exit. The feeder and the workers take the GIL, so with a
real-time loop they run SCHED_FIFO just below it (``rt_priority``, as the vision bridge
does): a busy machine cannot preempt them while they hold the GIL the loop waits for.

Errors come back as :class:`MavsdkRefused` (the vehicle said no: the same answer pymavlink
would get) or :class:`MavsdkFailed` (MAVSDK could not do it: timeout, no system, connection;
the caller falls back to pymavlink).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from offboard.io.mavsdk_threads import Feeder, Workers

log = logging.getLogger("offboard.mavsdk")

MAVSDK_COMPONENT_ID = 192  # MAV_COMP_ID_ONBOARD_COMPUTER2; the pymavlink link is 191
# High-rate streams the control loop reads from the pymavlink link: MAVSDK has no use for them
# here, and leaving them out keeps its share of the CPU small. TIMESYNC too: the link answers
# PX4's time-sync requests (vision timestamps depend on it), and two answers would confuse PX4.
NOT_FORWARDED = frozenset(
    {
        mav.MAVLINK_MSG_ID_TIMESYNC,
        mav.MAVLINK_MSG_ID_ATTITUDE,
        mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mav.MAVLINK_MSG_ID_ATTITUDE_TARGET,
        mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
        mav.MAVLINK_MSG_ID_HIGHRES_IMU,
        mav.MAVLINK_MSG_ID_SCALED_IMU,
        mav.MAVLINK_MSG_ID_RAW_IMU,
        mav.MAVLINK_MSG_ID_ODOMETRY,
    }
)
# Never from MAVSDK to PX4: the setpoint stream belongs to the control loop alone.
SETPOINT_IDS = frozenset(
    {
        mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
        mav.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
        mav.MAVLINK_MSG_ID_MANUAL_CONTROL,
    }
)
# MAVSDK results that are the vehicle's answer (pymavlink would get the same), not a failure of
# MAVSDK itself.
ACTION_REFUSALS = frozenset(
    {
        "BUSY",
        "COMMAND_DENIED",
        "COMMAND_DENIED_LANDED_STATE_UNKNOWN",
        "COMMAND_DENIED_NOT_LANDED",
        "UNSUPPORTED",
        "FAILED",
    }
)
ACTIONS = ("arm", "disarm", "kill", "land", "hold")


class MavsdkUnavailable(RuntimeError):
    """mavsdk 4.x cannot be imported or started here."""


class MavsdkFailed(RuntimeError):
    """MAVSDK could not carry out a request (timeout, no system, connection, internal error)."""


class MavsdkRefused(RuntimeError):
    """The vehicle refused a request MAVSDK delivered (``result`` is MAVSDK's result name)."""

    def __init__(self, what: str, result: str) -> None:
        super().__init__(f"{what}: {result}")
        self.result = result


def mavsdk_import_error() -> str | None:
    """None when ``mavsdk`` 4.x (the native binding) imports, else why not."""
    try:
        import mavsdk  # noqa: F401
        from mavsdk import Configuration, Mavsdk  # noqa: F401
        from mavsdk.plugins.action import Action  # noqa: F401
    except Exception as exc:  # ImportError, or the native library failing to load
        return f"{type(exc).__name__}: {exc}"
    return None


@dataclass(frozen=True, slots=True)
class Px4Status:
    """Non-critical vehicle status as MAVSDK's telemetry plugin reports it."""

    flight_mode: str
    armed: bool
    landed_state: str
    battery_v: float
    battery_pct: float
    local_position_ok: bool
    armable: bool


class MavsdkClient:
    """MAVSDK on a shared :class:`~offboard.io.mavlink_link.MavlinkLink` (see the module doc).

    ``await start()`` (before the loop thread takes a real-time priority), then
    ``await wait_autopilot(timeout_s)``; actions and parameters raise MavsdkRefused or
    MavsdkFailed; ``close()`` always returns at once."""

    def __init__(
        self,
        link: Any,
        *,
        system_id: int = 1,
        component_id: int = MAVSDK_COMPONENT_ID,
        target_system: int = 1,
        call_timeout_s: float = 3.0,
        protected_streams: frozenset[int] = frozenset(),
        rt_priority: int = 0,
    ) -> None:
        self.link = link
        self.protected_streams = protected_streams
        self.rt_priority = rt_priority
        self.blocked_intervals = 0
        self._acker = mav.MAVLink(None, srcSystem=target_system, srcComponent=1)
        self.system_id = system_id
        self.component_id = component_id
        self.target_system = target_system
        self.call_timeout_s = call_timeout_s
        self._sdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._param: Any = None
        self._telemetry: Any = None
        self._workers: Workers | None = None
        self._feeder: Feeder | None = None
        self._closer: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self.sent_frames = 0
        self.blocked_setpoints = 0
        self.version = ""

    @property
    def ready(self) -> bool:
        """The autopilot is discovered: actions and parameters can go through MAVSDK."""
        return self._system is not None

    @property
    def fed(self) -> int:
        return self._feeder.fed if self._feeder is not None else 0

    @property
    def dropped(self) -> int:
        return self._feeder.dropped if self._feeder is not None else 0

    # --- start / stop ---------------------------------------------------------------------------

    async def start(self, timeout_s: float = 5.0) -> None:
        """Create MAVSDK with a ``raw://`` connection on the link; MavsdkUnavailable if not."""
        why = mavsdk_import_error()
        if why is not None:
            raise MavsdkUnavailable(f"mavsdk does not import ({why})")
        self._loop = asyncio.get_running_loop()
        self._workers = Workers(3, self.rt_priority)
        try:
            await self._workers.call(timeout_s, self._create)
        except TimeoutError:
            self.close()
            raise MavsdkUnavailable(f"MAVSDK did not start within {timeout_s:g} s") from None
        except Exception as exc:
            self.close()
            raise MavsdkUnavailable(f"MAVSDK did not start: {exc}") from exc
        self._feeder = Feeder(self._sdk.pass_received_raw_bytes, rt_priority=self.rt_priority)
        self.link.add_frame_tap(self._feeder.put, NOT_FORWARDED)

    def _create(self) -> None:  # worker thread
        from mavsdk import Configuration, ConnectionResult, Mavsdk, log_subscribe

        _route_mavsdk_log(log_subscribe)
        cfg = Configuration.create_manual(self.system_id, self.component_id, True)
        sdk = Mavsdk(cfg)
        self.version = str(sdk.version())
        # subscribe before the connection exists, or MAVSDK's first heartbeat has nowhere to go
        sdk.subscribe_raw_bytes_to_be_sent(self._from_mavsdk)
        res = sdk.add_any_connection("raw://")
        if res != ConnectionResult.SUCCESS:
            sdk.destroy()
            raise MavsdkUnavailable(f"raw connection refused: {ConnectionResult(res).name}")
        self._sdk = sdk

    async def wait_autopilot(self, timeout_s: float) -> bool:
        """Wait until MAVSDK has discovered the vehicle (``target_system``) on the link."""
        if self._sdk is None or self._workers is None:
            return False
        loop = asyncio.get_running_loop()
        t_end = loop.time() + timeout_s
        while loop.time() < t_end:
            try:
                systems = await self._workers.call(1.0, self._sdk.get_systems)
            except (TimeoutError, Exception):
                systems = []
            for s in systems:
                try:
                    if s.has_autopilot() and s.get_system_id() == self.target_system:
                        return bool(await self._workers.call(2.0, self._attach, s))
                except Exception as exc:
                    log.debug("MAVSDK system probe: %s", exc)
            await asyncio.sleep(0.1)
        return False

    def _attach(self, system: Any) -> bool:  # worker thread
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry

        self._action = Action(system)
        self._param = Param(system)
        self._telemetry = Telemetry(system)
        self._system = system
        return True

    def close(self) -> None:
        """Detach from the link and stop MAVSDK; returns at once. The teardown runs on a daemon
        thread: it lets the feeder and the workers finish their call, then destroys the plugins
        and MAVSDK, in that order (a plugin outliving its MAVSDK crashes the process when it is
        collected). :meth:`wait_closed` waits for it (before the process exits)."""
        threads: list[threading.Thread] = []
        if self._feeder is not None:
            self.link.remove_frame_tap(self._feeder.put)
            self._feeder.stop()
            threads.append(self._feeder.thread)
        sdk, self._sdk = self._sdk, None
        plugins = [p for p in (self._action, self._param, self._telemetry) if p is not None]
        self._system = self._action = self._param = self._telemetry = None
        if self._workers is not None:
            self._workers.stop()
            threads += self._workers.threads
            self._workers = None
        if sdk is not None and self._closer is None:
            self._closer = threading.Thread(
                target=_teardown, args=(sdk, plugins, threads), name="mavsdk-close", daemon=True
            )
            self._closer.start()

    def wait_closed(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for the teardown; False if it is still running (blocks:
        call it off the event loop, or once the loop's work is done)."""
        if self._closer is None:
            return True
        self._closer.join(timeout_s)
        return not self._closer.is_alive()

    @property
    def closed(self) -> bool:
        return self._closer is None or not self._closer.is_alive()

    # --- MAVSDK -> PX4 --------------------------------------------------------------------------

    def _from_mavsdk(self, data: bytes) -> None:  # MAVSDK's thread
        loop = self._loop
        if loop is None:
            return
        with contextlib.suppress(RuntimeError):  # loop closed
            loop.call_soon_threadsafe(self._send, bytes(data))

    def _send(self, data: bytes) -> None:  # loop thread
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:
            return
        out = []
        for m in msgs:
            mid = m.get_msgId()
            if mid < 0:
                continue
            if mid in SETPOINT_IDS:
                self.blocked_setpoints += 1
                continue
            if (
                mid == mav.MAVLINK_MSG_ID_COMMAND_LONG
                and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
                and int(m.param1) in self.protected_streams
            ):
                self._ack_locally(m)
                continue
            out.append(bytes(m.get_msgbuf()))
        if out and self.link.send_raw(b"".join(out)):
            self.sent_frames += len(out)

    def _ack_locally(self, m: Any) -> None:
        """Answer MAVSDK's SET_MESSAGE_INTERVAL for a protected stream as PX4 would."""
        self.blocked_intervals += 1
        ack = self._acker.command_ack_encode(
            m.command, mav.MAV_RESULT_ACCEPTED, 0, 0, m.get_srcSystem(), m.get_srcComponent()
        )
        if self._feeder is not None:
            self._feeder.put(bytes(ack.pack(self._acker)))

    # --- actions --------------------------------------------------------------------------------

    async def action(self, name: str, timeout_s: float | None = None) -> None:
        """Run ``name`` (arm, disarm, kill, land, hold) through MAVSDK's action plugin."""
        if name not in ACTIONS:
            raise ValueError(f"unknown action {name!r} (one of {', '.join(ACTIONS)})")
        act = self._action
        if act is None or self._workers is None:
            raise MavsdkFailed(f"{name}: MAVSDK has no autopilot")
        t = timeout_s or self.call_timeout_s
        try:
            await self._workers.call(t, getattr(act, name))
        except TimeoutError:
            raise MavsdkFailed(f"{name}: no answer within {t:g} s") from None
        except Exception as exc:
            result = getattr(getattr(exc, "result", None), "name", None)
            if result in ACTION_REFUSALS:
                raise MavsdkRefused(name, str(result)) from None
            raise MavsdkFailed(f"{name}: {result or exc}") from None

    # --- parameters -----------------------------------------------------------------------------

    async def get_param(
        self, name: str, is_int: bool | None = None, timeout_s: float | None = None
    ) -> float:
        """A parameter's value (INT32 or REAL32, whichever PX4 declares; ``is_int`` is a hint
        that saves a second request)."""
        par = self._param
        if par is None or self._workers is None:
            raise MavsdkFailed(f"parameter {name}: MAVSDK has no autopilot")
        t = timeout_s or self.call_timeout_s
        getters = (par.get_param_float, par.get_param_int)
        for getter in getters[::-1] if is_int else getters:
            try:
                return float(await self._workers.call(t, getter, name))
            except TimeoutError:
                raise MavsdkFailed(f"parameter {name}: no answer within {t:g} s") from None
            except Exception as exc:
                result = getattr(getattr(exc, "result", None), "name", None)
                if result == "WRONG_TYPE":
                    continue
                if result == "DOES_NOT_EXIST":
                    raise MavsdkRefused(f"parameter {name}", result) from None
                raise MavsdkFailed(f"parameter {name}: {result or exc}") from None
        raise MavsdkFailed(f"parameter {name}: neither float nor int")

    async def set_param(
        self, name: str, value: float, is_int: bool, timeout_s: float | None = None
    ) -> None:
        par = self._param
        if par is None or self._workers is None:
            raise MavsdkFailed(f"parameter {name}: MAVSDK has no autopilot")
        t = timeout_s or self.call_timeout_s
        setter = par.set_param_int if is_int else par.set_param_float
        try:
            await self._workers.call(t, setter, name, int(value) if is_int else float(value))
        except TimeoutError:
            raise MavsdkFailed(f"parameter {name}: no answer within {t:g} s") from None
        except Exception as exc:
            result = getattr(getattr(exc, "result", None), "name", None)
            if result in ("DOES_NOT_EXIST", "WRONG_TYPE", "VALUE_OUT_OF_RANGE", "READ_ONLY"):
                raise MavsdkRefused(f"parameter {name}", str(result)) from None
            raise MavsdkFailed(f"parameter {name}: {result or exc}") from None

    # --- telemetry ------------------------------------------------------------------------------

    async def status(self, timeout_s: float = 1.0) -> Px4Status:
        """Flight mode, armed, landed state, battery and health (MAVSDK's latest values)."""
        tel = self._telemetry
        if tel is None or self._workers is None:
            raise MavsdkFailed("status: MAVSDK has no autopilot")
        try:
            return await self._workers.call(timeout_s, _read_status, tel)  # type: ignore[no-any-return]
        except TimeoutError:
            raise MavsdkFailed(f"status: no answer within {timeout_s:g} s") from None
        except Exception as exc:
            raise MavsdkFailed(f"status: {exc}") from None


def _read_status(tel: Any) -> Px4Status:  # worker thread
    bat = tel.battery()
    health = tel.health()
    return Px4Status(
        flight_mode=tel.flight_mode().name,
        armed=bool(tel.armed()),
        landed_state=tel.landed_state().name,
        battery_v=float(bat.voltage_v),
        battery_pct=float(bat.remaining_percent),
        local_position_ok=bool(health.is_local_position_ok),
        armable=bool(health.is_armable),
    )


def _teardown(sdk: Any, plugins: list[Any], threads: list[threading.Thread]) -> None:
    for t in threads:
        t.join(2.0)
    if any(t.is_alive() for t in threads):  # stuck inside MAVSDK: destroying it would crash
        log.warning("MAVSDK: a call never returned; not destroyed")
        return
    try:
        for p in plugins:
            p.destroy()
        sdk.destroy()
    except Exception as exc:
        log.debug("MAVSDK destroy: %s", exc)


_log_lock = threading.Lock()
_log_routed = False


def _route_mavsdk_log(log_subscribe: Callable[[Any], None]) -> None:
    """MAVSDK's log callback is process-wide: set it once. (Subscribing again frees the previous
    ctypes thunk while another instance's thread may be calling it.)"""
    global _log_routed
    with _log_lock:
        if not _log_routed:
            log_subscribe(_mavsdk_log)  # into Python logging, never onto stdout
            _log_routed = True


def _mavsdk_log(level: Any, message: str, _file: str | None, _line: int) -> bool:
    """MAVSDK's own log: warnings and errors to ``offboard.mavsdk``, the rest dropped."""
    lvl = int(level)
    if lvl >= 2 and log.isEnabledFor(logging.INFO):
        log.info("MAVSDK %s: %s", getattr(level, "name", lvl), message)
    return True  # never MAVSDK's default (stdout) logging
