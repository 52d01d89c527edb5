"""The service's background tasks (each in the TaskGroup, each ending when the flight is
done): the companion's heartbeat, the safety guard, systemd's watchdog, PX4's status."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
from typing import TYPE_CHECKING

from offboard.app.service.actions import VehicleStatus
from offboard.app.service.sdnotify import watchdog_period_s
from offboard.core.flight_phase import Mode
from offboard.core.safety import SafetyInputs

if TYPE_CHECKING:
    from offboard.app.service.service import FlightService

log = logging.getLogger("offboard.service")


async def _pause(svc: FlightService, period_s: float) -> None:
    """Sleep ``period_s``, or less when the flight ends."""
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(svc.done.wait(), period_s)


async def heartbeat_task(svc: FlightService) -> None:
    while not svc.done.is_set():
        svc.link.send_heartbeat()
        await _pause(svc, 1.0)


async def guard_task(svc: FlightService) -> None:
    """The safety supervisor at 50 Hz while flying or landing; health telemetry."""
    while not svc.done.is_set():
        t = svc.clock()
        if svc.mode in (Mode.FLYING, Mode.LANDING):
            _assess(svc, t)
        if svc.telemetry is not None:
            _offer_health(svc, t)
        await _pause(svc, 0.02)


def _assess(svc: FlightService, t: float) -> None:
    tk = svc.ticker
    inp = SafetyInputs(
        t=t,
        state=svc.state_at(t),
        estimate_age_s=svc.feed.estimate_age(t),
        overruns_recent=tk.overruns_recent(),
        late_ticks_recent=tk.late_ticks_recent(),
        longest_stall_s=tk.longest_stall_recent_s(),
        u_zd=svc.control.last_u_zd,
        land_requested=svc.land_requested is not None,
        land_reason=svc.land_requested or "",
        kill_requested=svc.kill_requested,
        in_flight=svc.mode == Mode.FLYING,
        z_ground=svc.z_ground,
    )
    svc.supervisor.assess(inp)
    for ev in svc.supervisor.take_events():
        level = "warning" if ev.name != "resume" else "info"
        svc.event(f"safety-{ev.name}", ev.reason, level=level)


def _offer_health(svc: FlightService, t: float) -> None:
    try:
        from offboard.io.telemetry import HealthSample

        jit_p99, jit_max = svc.ticker.recent_jitter_s()
        age = svc.feed.estimate_age(t)
        svc.telemetry.offer_health(
            HealthSample(
                t,
                loop_rate_hz=svc.cfg.rate_hz,
                jitter_p99_s=jit_p99,
                jitter_max_s=jit_max,
                overruns=svc.ticker.overruns,
                link_age_s=svc.link.heartbeat.age(t),
                vision_age_s=age,
                armed=svc.armed(),
                mode=svc.mode.value,
                estimate_ok=age < 0.3,
            )
        )
    except Exception:
        pass


async def notify_task(svc: FlightService) -> None:
    """systemd READY, then WATCHDOG only while the loop ticks on time."""
    wd = watchdog_period_s()
    period = min(wd, 1.0) if wd else 1.0
    svc.notifier.ready(f"flying {svc.cfg.mission.name}")
    tk = svc.ticker
    while not svc.done.is_set():
        t = svc.clock()
        streaming = svc.mode not in (Mode.WAITING, Mode.DONE, Mode.PX4_LANDING)
        healthy = (not streaming) or (
            t - tk.last_tick_t < 5 * tk.period
            and tk.late_ticks_recent() <= svc.cfg.safety.max_late_ticks
        )
        if healthy and math.isnan(svc.loop_stopped_t):
            svc.notifier.watchdog()
        await _pause(svc, period)


async def status_task(svc: FlightService) -> None:
    """PX4's non-critical status at 2 Hz (MAVSDK's telemetry where present): a change of
    flight mode, armed or landed state goes to the flight log and the events, and so do a
    battery below 20 % and a lost local position. Nothing here may end the TaskGroup."""
    last: VehicleStatus | None = None
    battery_warned = False
    while not svc.done.is_set():
        try:
            st = await asyncio.wait_for(svc.actions.status(), 2.0)
            if st is not None:
                battery_warned = _note_status(svc, st, last, battery_warned)
                last = st
        except Exception as exc:  # status is never worth stopping for
            log.debug("status: %s", exc)
        await _pause(svc, 0.5)


def _note_status(
    svc: FlightService, st: VehicleStatus, last: VehicleStatus | None, battery_warned: bool
) -> bool:
    svc.px4_status = st
    key = (st.flight_mode, st.armed, st.landed_state)
    if last is None or key != (last.flight_mode, last.armed, last.landed_state):
        armed = "armed" if st.armed else "disarmed"
        svc.event("px4-status", f"{st.flight_mode}, {armed}, {st.landed_state} ({st.via})")
    if last is None or st != last:
        svc.rec.write({"type": "px4", "t": svc.clock(), **dataclasses.asdict(st)})
    if st.battery_pct < 20.0 and not battery_warned:
        battery_warned = True
        svc.event("battery", f"{st.battery_pct:.0f} % ({st.battery_v:.2f} V)", "warning")
    if st.local_position_ok is False and last is not None and last.local_position_ok:
        svc.event("px4-health", "PX4 reports no local position", level="warning")
    return battery_warned
