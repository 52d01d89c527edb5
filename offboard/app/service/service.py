"""The flight service: one asyncio TaskGroup on the companion computer, wiring small parts.

Tasks:

- ``control``: the fixed-rate loop (:mod:`.control_loop`; absolute deadlines, overruns counted
  and skipped, jitter measured). The ONLY sender of setpoints: when it stops (finished,
  crashed, cancelled) no setpoint leaves the companion, and PX4 leaves OFFBOARD after
  COM_OF_LOSS_T;
- ``guard``: watches estimate age, geofence, NaN, overruns, U_zd and ground commands through
  :class:`offboard.core.safety.SafetySupervisor`; it only *requests* hold/land/kill;
- ``flight`` (:mod:`.flight`): pre-flight checks, OFFBOARD + arm, mission supervision,
  landing, disarm;
- ``heartbeat``, ``notify`` (systemd READY and WATCHDOG), ``status`` (:mod:`.tasks`);
- ``operator``: the ground station's commands, one at a time (:mod:`.operator`);
- the effects of the flight-phase machine (a kill, NAV_LAND, disarm-then-exit: :mod:`.effects`),
  each a task of the same group, whoever asked for them (a signal, the ground station).

The phase is :class:`offboard.core.flight_phase.FlightPhaseMachine`'s: every change goes through
:meth:`FlightService.fire`. Actions (arm, disarm, land, kill) and parameters go through
:class:`VehicleActions` (MAVSDK when ``link.mavsdk`` allows it, pymavlink otherwise). The link is
anything satisfying :class:`.link.VehicleLink`: MAVLink (:class:`MavlinkLink`), or the simulated
vehicle in-process (:class:`.fake_link.FakeLink`). Link receive, position fixes and vision
forwarding are callbacks on the loop (:mod:`.estimator_feed`); the flight log and events are the
:mod:`.recorder`'s.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.app.service import tasks
from offboard.app.service.actions import MavsdkRequired, VehicleActions, VehicleStatus
from offboard.app.service.control import ControlCore
from offboard.app.service.control_loop import ControlLoop
from offboard.app.service.effects import Effects
from offboard.app.service.estimator_feed import EstimatorFeed
from offboard.app.service.flight import flight_task
from offboard.app.service.link import STREAM_RATES_HZ, VehicleLink
from offboard.app.service.operator import Operator
from offboard.app.service.preflight import PreflightError, Waiter
from offboard.app.service.recorder import Recorder
from offboard.app.service.restart import FlightMarker
from offboard.app.service.sched import raise_helper_threads
from offboard.app.service.sdnotify import Notifier
from offboard.app.service.timing import Ticker
from offboard.config.service import ServiceConfig
from offboard.core.flight_phase import Effect, Event, FlightPhaseMachine, Mode, Phase
from offboard.core.mission import MissionRunner
from offboard.core.safety import SafetySupervisor
from offboard.core.types import State, Vec3
from offboard.io.mavlink_link import MavlinkLink
from offboard.io.px4 import Px4Mode

__all__ = ["STREAM_RATES_HZ", "FlightResult", "FlightService", "Mode", "PreflightError"]

TEARDOWN_TIMEOUT_S = 5.0


@dataclass
class FlightResult:
    ok: bool
    reason: str
    landed: bool
    mission_completed: bool
    log_path: Path | None
    ticks: int
    overruns: int
    jitter_p99_ms: float
    jitter_max_ms: float
    setpoints_sent: int
    events: list[tuple[float, str, str]]
    took_control: bool = False  # this process armed the vehicle (or tried to)


class FlightService:
    """Everything between PX4 and the mission for one flight. ``await service.run()``.
    ``link``: the vehicle's link (default: MAVLink on ``cfg.link.url``)."""

    def __init__(
        self,
        cfg: ServiceConfig,
        *,
        source_factory: Callable[[FlightService], Any] | None = None,
        clock: Callable[[], float] | None = None,
        time_scale: float = 1.0,
        log_path: str | Path | None = None,
        telemetry: Any = None,
        preflight_timeout_s: float = 15.0,
        handle_signals: bool = False,
        restart_marker: bool = True,
        link: VehicleLink | None = None,
    ) -> None:
        self.cfg = cfg
        self.clock: Callable[[], float] = clock or scaled_clock(time_scale)
        self.time_scale = time_scale
        self.link: VehicleLink = link or MavlinkLink(
            cfg.link.url,
            system_id=cfg.link.system_id,
            target_system=cfg.link.target_system,
            clock=self.clock,
        )
        self.rec = Recorder(self.clock, telemetry)
        self.actions = VehicleActions(
            self.link,
            cfg.link.mavsdk,
            self.event,
            system_id=cfg.link.system_id,
            target_system=cfg.link.target_system,
            protected_streams=frozenset(STREAM_RATES_HZ),
            rt_priority=max(cfg.realtime_priority - 10, 0),  # below the control loop
        )
        self.done = asyncio.Event()
        self.phases = FlightPhaseMachine()
        self.feed = EstimatorFeed(cfg, self.link, self.clock, self.rec, self.done.is_set)
        self.core = ControlCore(cfg.vehicle, cfg.controller, cfg.observer, cfg.gains, cfg.safety)
        self.supervisor = SafetySupervisor(cfg.safety)
        self.ticker = Ticker(cfg.rate_hz, clock=self.clock, time_scale=time_scale)
        self.control = ControlLoop(self)
        self.operator = Operator(self)
        self.effects = Effects(self)
        self.wait = Waiter(self.clock, self.done.is_set, lambda: self.kill_requested)
        self.px4_params: dict[str, float | None] = {}
        self.px4_status: VehicleStatus | None = None
        self.source_factory = source_factory
        self.source: Any = None
        self.telemetry = telemetry
        self.preflight_timeout_s = preflight_timeout_s
        self.handle_signals = handle_signals
        self.runner: MissionRunner | None = None
        self.land_requested: str | None = None
        self.kill_requested = False
        self.result_reason = ""
        self.mission_completed = False
        self.log_path = Path(log_path) if log_path is not None else None
        self.notifier = Notifier()
        self.loop_stopped_t = float("nan")
        self.p_takeoff: Vec3 | None = None
        self.z_ground = 0.0  # the estimate's z where the vehicle stood before take-off
        self.took_control = False
        self.signals = 0
        self.signal_name = ""
        self._tg: asyncio.TaskGroup | None = None
        self._pending: list[Effect] = []  # effects asked for before the TaskGroup started
        self._finished = False
        # off where every start meets a freshly started simulated vehicle (offboard demo)
        self.marker = FlightMarker(cfg.log_dir, cfg.vehicle_id, enabled=restart_marker)

    # --- the phase ------------------------------------------------------------------------------

    @property
    def phase(self) -> Phase:
        return self.phases.phase

    @property
    def mode(self) -> Mode:
        """What the control loop streams: the phase machine's output, never set elsewhere."""
        return self.phases.mode

    def fire(self, event: Event) -> None:
        """One event for the phase machine; its effects start as tasks of the TaskGroup."""
        out = self.phases.update(event)
        for effect in out.effects:
            if effect == Effect.EXIT:  # at once: not one more tick of the stream
                self.done.set()
            else:
                self._start(effect)

    def _start(self, effect: Effect) -> None:
        if self._tg is None:
            self._pending.append(effect)
            return
        coro: Coroutine[Any, Any, None] = self.effects.run(effect)
        try:
            self._tg.create_task(coro, name=f"effect-{effect.value}")
        except RuntimeError:  # the TaskGroup is over: nothing left to act on
            coro.close()

    # --- the record, the estimate and PX4's state ------------------------------------------------

    def event(self, name: str, detail: str = "", level: str = "info") -> None:
        self.rec.event(name, detail, level)

    @property
    def events(self) -> list[tuple[float, str, str]]:
        return self.rec.events

    def on_fix(self, t_capture: float, p_L: Vec3, t_received: float | None = None) -> None:
        """A position fix (see :meth:`EstimatorFeed.on_fix`)."""
        self.feed.on_fix(t_capture, p_L, t_received)

    def state_at(self, t: float) -> State:
        return self.feed.state_at(t)

    @property
    def fix_latency(self) -> list[float]:
        return self.feed.fix_latency

    def px4_mode(self) -> Px4Mode | None:
        hb = self.link.heartbeat.value
        return Px4Mode.from_custom_mode(hb.custom_mode) if hb is not None else None

    def armed(self) -> bool:
        hb = self.link.heartbeat.value
        return bool(hb and hb.armed)

    # --- requests: land, kill (the ground's hold / start-mission: self.operator) ----------------

    def request_land(self, reason: str, by_operator: bool = True) -> None:
        """Land (latched). ``by_operator``: a ground command or SIGTERM, not a fault."""
        if self.land_requested is None:
            self.land_requested = reason
            self.event("land-request", reason)
            if not by_operator and not self.result_reason:
                self.result_reason = reason

    def _on_link_lost(self, why: str) -> None:
        """The PX4 device went away (USB unplugged): nothing reaches PX4 any more, and its
        offboard-loss failsafe takes over after COM_OF_LOSS_T. Latch LAND and say why."""
        self.event("link-lost", why, level="error")
        self.request_land(f"PX4 link lost: {why}", by_operator=False)

    def request_kill(self, reason: str) -> None:
        """Emergency motor stop (latched): the stream stops at once, then a forced disarm (a
        task of the TaskGroup; before the flight starts, at its start)."""
        if self.kill_requested:
            return
        self.kill_requested = True
        self.event("kill-request", reason, level="error")
        self.fire(Event.KILL)

    async def kill(self, reason: str) -> tuple[bool, str]:
        """The ground station's ``kill``: stop the setpoint stream and force-disarm now
        (MAV_CMD_COMPONENT_ARM_DISARM param2 21196: motors off, in the air too). Returns
        (motors stopped, how). The service never arms again after it."""
        self.request_kill(reason)
        if self._finished and not self.effects.killed.is_set():  # no TaskGroup to run it
            await self.effects.run(Effect.KILL_MOTORS)
        await self.effects.killed.wait()
        assert self.effects.kill_result is not None
        return self.effects.kill_result

    # --- run ------------------------------------------------------------------------------------

    async def _control_task(self) -> None:
        """The fixed-rate loop: the only place setpoints are sent."""
        period = self.ticker.period
        k_prev = -1
        try:
            while not self.done.is_set():
                k, _due = await self.ticker.wait_next()
                dt = period if k_prev < 0 else (k - k_prev) * period
                k_prev = k
                self._tick(k, dt)
        finally:
            self.loop_stopped_t = self.clock()

    def _tick(self, k: int, dt: float) -> None:
        self.control.tick(k, dt)

    async def _start_up(self, loop: asyncio.AbstractEventLoop) -> None:
        """The link, the log, the restart check, MAVSDK, the fix source, the signals."""
        await self.link.open()
        self.link.add_listener(self.feed.on_msg)
        self.link.add_lost_listener(self._on_link_lost)
        self.rec.open(self.log_path, self.cfg)
        restart = self.marker.found()
        if restart is not None:  # never arm on a restart after an unfinished flight
            self._refuse(f"pre-flight: {restart}")
        try:  # MAVSDK's threads start here, before the loop thread raises its priority
            await self.actions.start()
        except MavsdkRequired as exc:
            self._refuse(f"pre-flight: {exc}")
        if self.source_factory is not None:
            self.source = self.source_factory(self)
            self.source.start(loop, self.on_fix)
        if self.handle_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self._on_signal, sig)
        self._raise_priority()

    def _refuse(self, why: str) -> None:
        self.result_reason = why
        self.event("abort", why, level="error")
        self.done.set()

    async def run(self) -> FlightResult:
        loop = asyncio.get_running_loop()
        await self._start_up(loop)
        try:
            async with asyncio.TaskGroup() as tg:
                self._tg = tg
                tg.create_task(tasks.heartbeat_task(self), name="heartbeat")
                tg.create_task(self._control_task(), name="control")
                tg.create_task(tasks.guard_task(self), name="guard")
                tg.create_task(tasks.notify_task(self), name="notify")
                tg.create_task(tasks.status_task(self), name="status")
                tg.create_task(self.operator.task(), name="operator")
                if not self.done.is_set():
                    tg.create_task(flight_task(self), name="flight")
                pending, self._pending = self._pending, []
                for effect in pending:
                    self._start(effect)
        finally:
            self._tg = None
            self._finished = True
            await self._tear_down(loop)
        return self._result()

    async def _tear_down(self, loop: asyncio.AbstractEventLoop) -> None:
        self.notifier.stopping()
        if self.handle_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)
        if self.source is not None:
            self.source.stop()
        try:  # MAVSDK torn down before the process may exit
            await asyncio.wait_for(self.actions.aclose(), TEARDOWN_TIMEOUT_S)
        except (TimeoutError, Exception) as exc:
            self.event("exit", f"MAVSDK teardown: {exc!r}", level="warning")
        if self.took_control and not self.armed():
            self.marker.clear()  # ended disarmed: the next start is no restart
        self.link.close()
        self.rec.close()

    def _result(self) -> FlightResult:
        st = self.ticker.stats()
        landed = not self.armed()
        done = "mission completed" if self.mission_completed else "landed"
        return FlightResult(
            ok=landed and not self.result_reason,
            reason=self.result_reason or done,
            landed=landed,
            mission_completed=self.mission_completed,
            log_path=self.log_path,
            ticks=st.ticks,
            overruns=st.overruns,
            jitter_p99_ms=st.jitter_p99_s * 1e3,
            jitter_max_ms=st.jitter_max_s * 1e3,
            setpoints_sent=self.link.setpoints_sent,
            events=list(self.events),
            took_control=self.took_control,
        )

    def _raise_priority(self) -> None:
        """SCHED_FIFO for the event-loop thread (the control loop), after the helper threads
        (vision bridge, telemetry, Zenoh) exist, so they do not inherit its priority; they get
        the lowest real-time priority (``sched.raise_helper_threads``)."""
        prio = self.cfg.realtime_priority
        if prio <= 0:
            return
        # A thread waiting for the GIL asks its holder to drop it after this interval (5 ms by
        # default): the loop's wake-up must not wait that long behind the vision worker.
        sys.setswitchinterval(0.0005)
        # the helpers at the lowest real-time priority: none is preempted holding the GIL
        helpers = len(raise_helper_threads(1))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            self.event("scheduling", f"SCHED_FIFO priority {prio}; {helpers} helper threads at 1")
        except (OSError, AttributeError) as exc:
            self.event(
                "scheduling",
                f"SCHED_FIFO {prio} refused ({exc}); normal scheduling",
                level="warning",
            )

    def _on_signal(self, sig: int) -> None:
        """SIGTERM / SIGINT in every phase: on the ground exit now; in the air land first (a
        second signal leaves the landing to PX4 and exits); while PX4 lands exit now."""
        name = self.signal_name = signal.Signals(sig).name
        self.signals += 1
        mode = self.mode
        in_air = mode in (Mode.FLYING, Mode.LANDING)
        if mode == Mode.FLYING and self.signals == 1:
            self.request_land(f"{name}: landing before exit")
        elif in_air and self.signals == 1:
            self.event("exit", f"{name}: exiting once landed (another signal: PX4 lands)")
        elif in_air:
            self.event("exit", f"{name} again: PX4 lands (NAV_LAND), the service exits")
            self.fire(Event.SIGNAL_AGAIN)  # not one more setpoint
        elif mode in (Mode.IDLE, Mode.TOUCHDOWN) and self.armed():  # on the ground: disarm
            self.event("exit", f"{name} while armed on the ground: disarming")
            self.fire(Event.SIGNAL_ARMED)
        else:
            px4 = " (PX4 lands)" if mode == Mode.PX4_LANDING else ""
            self.event("exit", f"{name} in {mode.value}{px4}")
            self.fire(Event.SIGNAL_EXIT)


def scaled_clock(scale: float) -> Callable[[], float]:
    """A monotonic clock running ``scale`` times faster than the wall (sped-up simulation)."""
    if scale == 1.0:
        return time.monotonic
    t0 = time.monotonic()

    def clock() -> float:
        return t0 + (time.monotonic() - t0) * scale

    return clock
