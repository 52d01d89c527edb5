"""The simulated vehicle in-process, as a :class:`~offboard.app.service.link.VehicleLink`: the
very vehicle ``offboard sitl`` serves over UDP (``offboard.sim.vehicle.SimVehicle``: PX4's
commander, modes, failsafes, land detector and parameters, the S500's physics), without a
socket. The service's tests fly through it.

The vehicle is stepped on the event loop up to the service's clock (a timer, like a transport's
callback), and PX4's streams are published at their rates of simulated time: the newest value
of each (:class:`offboard.io.mavlink_link.Latest`) and a message to every listener. Commands
are answered as PX4 would (a refusal raises ``CommandError`` naming the command and result).
"""

from __future__ import annotations

import asyncio
import math
import selectors
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

from offboard.app.service.link import (
    MSG_ATTITUDE_QUATERNION,
    MSG_EXTENDED_SYS_STATE,
    MSG_HIGHRES_IMU,
    MSG_LOCAL_POSITION_NED,
)
from offboard.core import frames
from offboard.core.types import Vec3, Vec4
from offboard.io import px4
from offboard.io.mavlink_link import (
    Attitude,
    Battery,
    CommandError,
    Heartbeat,
    Imu,
    Latest,
    LocalPosition,
)
from offboard.io.px4 import ARM_FORCE_MAGIC, MavCmd, MavResult
from offboard.sim.vehicle import SimVehicle, VehicleConfig
from offboard.sim.vehicle.targets import AttitudeTarget, VisionSample

T = TypeVar("T")
MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
# PX4's default stream rates (Hz) until the service asks for others
DEFAULT_RATES_HZ = {
    MSG_HEARTBEAT: 1.0,
    MSG_SYS_STATUS: 1.0,
    MSG_ATTITUDE_QUATERNION: 50.0,
    MSG_HIGHRES_IMU: 50.0,
    MSG_LOCAL_POSITION_NED: 30.0,
    MSG_EXTENDED_SYS_STATE: 5.0,
}
_NAMES = {
    MSG_HEARTBEAT: "HEARTBEAT",
    MSG_SYS_STATUS: "SYS_STATUS",
    MSG_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
    MSG_HIGHRES_IMU: "HIGHRES_IMU",
    MSG_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    MSG_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
}
PUMP_PERIOD_S = 0.004  # wall time between two catch-ups of the vehicle
MAX_STEPS_PER_PUMP = 8  # a stalled loop catches up over several pumps, not in one burst
MAX_LAG_S = 0.25  # further behind the clock than this: the vehicle drops the time (a lag)


class Msg:
    """A received message as listeners see it: ``get_type()`` and its fields."""

    def __init__(self, kind: str, **fields: Any) -> None:
        self._kind = kind
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._kind


class FakeLink:
    """``FakeLink(clock=svc_clock)``; ``vehicle``: the SimVehicle to fly (default S500)."""

    def __init__(
        self,
        *,
        clock: Callable[[], float],
        vehicle: SimVehicle | None = None,
        max_lag_s: float = MAX_LAG_S,
        max_steps: int = MAX_STEPS_PER_PUMP,
    ) -> None:
        self.clock = clock
        self.vehicle = vehicle or SimVehicle(VehicleConfig())
        self.max_lag_s = max_lag_s  # virtual time: no lag (the vehicle is never slower)
        self.max_steps = max_steps
        self.attitude: Latest[Attitude] = Latest()
        self.imu: Latest[Imu] = Latest()
        self.heartbeat: Latest[Heartbeat] = Latest()
        self.landed_state: Latest[int] = Latest()
        self.local_position: Latest[LocalPosition] = Latest()
        self.battery: Latest[Battery] = Latest()
        self.setpoints_sent = 0
        self.vision_sent = 0
        self.commands: list[tuple[int, tuple[float, ...], int]] = []  # command, params, result
        self.lost: str | None = None
        self.lag_s = 0.0  # simulated time dropped because the vehicle fell behind the clock
        self.silent = False  # PX4 stops talking (a cable cut that the OS does not report)
        self.rates_hz = dict(DEFAULT_RATES_HZ)
        self._next_due = dict.fromkeys(self.rates_hz, 0.0)
        self._listeners: list[Callable[[Any, float], None]] = []
        self._lost_listeners: list[Callable[[str], None]] = []
        self._timer: asyncio.Handle | None = None
        self._t0 = 0.0
        self._last_hb: tuple[int, int] | None = None

    # --- open / close / listeners ---------------------------------------------------------------

    async def open(self) -> None:
        self._t0 = self.clock() - self.vehicle.t
        self._timer = asyncio.get_running_loop().call_soon(self._pump)

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    @property
    def connected(self) -> bool:
        return self.heartbeat.count > 0 and self.lost is None

    def add_listener(self, fn: Callable[[Any, float], None]) -> None:
        self._listeners.append(fn)

    def add_lost_listener(self, fn: Callable[[str], None]) -> None:
        self._lost_listeners.append(fn)

    def lose(self, why: str) -> None:
        """The device goes away (a serial port unplugged): listeners hear it, PX4 no more."""
        self.lost = why
        self.silent = True
        for fn in list(self._lost_listeners):
            fn(why)

    # --- the vehicle ----------------------------------------------------------------------------

    def _pump(self) -> None:
        v = self.vehicle
        t_rx = self.clock()  # what PX4 sent meanwhile is received now (a socket's backlog)
        target = t_rx - self._t0
        lag = target - v.t - self.max_lag_s
        if lag > 0.0:  # fell behind (a loaded machine): drop the time, as SitlRunner does
            self.lag_s += lag
            self._t0 += lag
            target -= lag
        for _ in range(self.max_steps):
            if v.t + 0.5 * v.dt > target:
                break
            v.step()
            if not self.silent:
                self._publish(t_rx)
        self._timer = asyncio.get_running_loop().call_later(PUMP_PERIOD_S, self._pump)

    def _publish(self, t: float) -> None:
        v = self.vehicle
        hb = (px4.base_mode(v.mode, v.armed), px4.encode_custom_mode(v.mode))
        if hb != self._last_hb:  # PX4 reports a change of mode or armed at once
            self._last_hb = hb
            self._send(MSG_HEARTBEAT, t)
        for msg_id, hz in self.rates_hz.items():
            if hz <= 0.0 or v.t + 1e-9 < self._next_due[msg_id]:
                continue
            self._next_due[msg_id] = max(self._next_due[msg_id] + 1.0 / hz, v.t)
            self._send(msg_id, t)

    def _send(self, msg_id: int, t: float) -> None:
        """Message ``msg_id`` of the vehicle's present state, received at ``t``."""
        v = self.vehicle
        t_ms = int(v.t * 1000) & 0xFFFFFFFF
        fields: dict[str, Any] = {}
        if msg_id == MSG_HEARTBEAT:
            base, custom = px4.base_mode(v.mode, v.armed), px4.encode_custom_mode(v.mode)
            self.heartbeat.set(Heartbeat(base, custom, 4 if v.armed else 3), t)
        elif msg_id == MSG_ATTITUDE_QUATERNION:
            euler_L, omega_flu = v.attitude_estimate()
            q = frames.quat_lab_to_ned(frames.quat_from_euler(euler_L))
            self.attitude.set(Attitude(q, frames.flu_to_frd(omega_flu), t_ms), t)
        elif msg_id == MSG_HIGHRES_IMU:
            imu = v.imu
            self.imu.set(Imu(imu.accel_frd, imu.gyro_frd, int(v.t * 1e6)), t)
        elif msg_id == MSG_LOCAL_POSITION_NED:
            p_L, v_L = v.position_estimate_L()
            p, vel = frames.lab_to_ned(p_L), frames.lab_to_ned(v_L)
            self.local_position.set(LocalPosition(p, vel, t_ms), t)
            fields = {"x": p[0], "y": p[1], "z": p[2], "vx": vel[0], "vy": vel[1], "vz": vel[2]}
        elif msg_id == MSG_EXTENDED_SYS_STATE:
            self.landed_state.set(int(v.landed_state), t)
        elif msg_id == MSG_SYS_STATUS:
            volt, _amps, rem = v.battery()
            self.battery.set(Battery(volt, float(rem)), t)
        msg = Msg(_NAMES[msg_id], **fields)
        for fn in list(self._listeners):
            fn(msg, t)

    # --- sending --------------------------------------------------------------------------------

    def send_heartbeat(self) -> bool:
        return self.lost is None

    def send_attitude_target(self, q_ned_frd: Vec4, thrust_norm: float) -> bool:
        if self.lost is not None:
            return False
        self.setpoints_sent += 1
        self.vehicle.set_attitude_target(AttitudeTarget(q_ned_frd, None, thrust_norm))
        return True

    def send_vision_position(
        self, t_capture_usec: int, p_ned: Vec3, rpy_ned: Vec3, pos_var_m2: Vec3, ang_var_rad2: float
    ) -> bool:
        self.vision_sent += 1
        self.vehicle.vision(VisionSample(self._vehicle_usec(t_capture_usec), p_ned, pos_var_m2))
        return self.lost is None

    def send_odometry(
        self, t_capture_usec: int, p_ned: Vec3, q_ned_frd: Vec4, v_ned: Vec3, pos_var_m2: Vec3,
        vel_var_m2_s2: Vec3, ang_var_rad2: float = math.nan,
    ) -> bool:
        self.vision_sent += 1
        t_usec = self._vehicle_usec(t_capture_usec)
        self.vehicle.vision(VisionSample(t_usec, p_ned, pos_var_m2, v_ned, vel_var_m2_s2))
        return self.lost is None

    def _vehicle_usec(self, t_capture_usec: int) -> int:
        """A capture time on the service's clock in the vehicle's time base (PX4 maps it
        through TIMESYNC)."""
        return int(round((t_capture_usec * 1e-6 - self._t0) * 1e6))

    # --- commands -------------------------------------------------------------------------------

    async def command(self, command: int, params: tuple[float, ...]) -> int:
        """COMMAND_LONG as PX4 answers it; CommandError when refused (or the link is gone)."""
        await asyncio.sleep(0)  # an answer is never synchronous
        p = (*params, *(0.0,) * (7 - len(params)))
        name = MavCmd(command).name if command in MavCmd._value2member_map_ else str(command)
        if self.silent:
            raise CommandError(command, None, f"MAV_CMD_{name}: no COMMAND_ACK after 3 tries")
        if command == MavCmd.SET_MESSAGE_INTERVAL:
            self.rates_hz[int(p[0])] = 1e6 / p[1] if p[1] > 0 else 0.0
            self._next_due.setdefault(int(p[0]), 0.0)
            result = MavResult.ACCEPTED
        else:
            result = self.vehicle.command(command, p)
        self.commands.append((command, p, int(result)))
        if result == MavResult.ACCEPTED:
            self._send(MSG_HEARTBEAT, self.clock())  # PX4 reports the state change at once
            return 0
        raise CommandError(command, int(result), f"MAV_CMD_{name}: {MavResult(result).name}")

    async def arm(self, force: bool = False) -> int:
        return await self.command(MavCmd.COMPONENT_ARM_DISARM, (1.0, ARM_FORCE_MAGIC * force))

    async def disarm(self, force: bool = False) -> int:
        return await self.command(MavCmd.COMPONENT_ARM_DISARM, (0.0, ARM_FORCE_MAGIC * force))

    async def set_mode(self, main_mode: int, sub_mode: int = 0) -> int:
        flag = float(px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        return await self.command(MavCmd.DO_SET_MODE, (flag, float(main_mode), float(sub_mode)))

    async def land(self) -> int:
        nan = math.nan
        return await self.command(MavCmd.NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan))

    async def request_interval(self, msg_id: int, rate_hz: float) -> int:
        return await self.command(MavCmd.SET_MESSAGE_INTERVAL, (float(msg_id), 1e6 / rate_hz))

    async def get_param(self, name: str, timeout_s: float = 0.5, retries: int = 3) -> float:
        await asyncio.sleep(0)
        try:
            return self.vehicle.params.get(name)
        except Exception:
            raise CommandError(0, None, f"parameter {name}: no PARAM_VALUE") from None


# --- virtual time ---------------------------------------------------------------------------------


class VirtualClock:
    """Simulated seconds for a service flying a fake link: every read advances ``step_s`` (the
    time work takes), and an idle event loop jumps to its next timer."""

    def __init__(self, t0: float = 1000.0, step_s: float = 2e-5) -> None:
        self.t = t0
        self.step_s = step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t


class _VirtualSelector:
    """A selector that polls the real file descriptors (signals, other threads' wake-ups)
    without blocking, and advances the virtual clock by the timeout instead of waiting."""

    def __init__(self, clock: VirtualClock) -> None:
        self._inner = selectors.DefaultSelector()
        self._clock = clock

    def select(self, timeout: float | None = None) -> list[Any]:
        events = self._inner.select(0)
        if events:
            return events
        if timeout is None:  # nothing scheduled: only I/O can wake the loop
            return self._inner.select(None)
        if timeout > 0:
            self._clock.t += timeout
        return events

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop on a :class:`VirtualClock`: a flight through a :class:`FakeLink` runs as
    fast as the machine computes it, the same whatever the load (no socket may be involved)."""

    def __init__(self, clock: VirtualClock) -> None:
        self._vclock = clock
        super().__init__(selector=_VirtualSelector(clock))  # type: ignore[arg-type]

    def time(self) -> float:
        return self._vclock.t


def run_virtual(main: Callable[[], Coroutine[Any, Any, T]], clock: VirtualClock) -> T:
    """``asyncio.run`` on a :class:`VirtualTimeLoop`."""
    loop = VirtualTimeLoop(clock)
    asyncio.set_event_loop(loop)
    try:
        return loop.run_until_complete(main())
    finally:
        asyncio.set_event_loop(None)
        loop.close()
