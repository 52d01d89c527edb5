"""Pre-flight and arming: PX4's heartbeat, its parameters, the streams, a fresh estimate at
rest inside the fence, then the idle stream, OFFBOARD and arming. Any failure is a
:class:`PreflightError` naming what was waited for."""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from offboard.app.service.actions import MavsdkRequired
from offboard.app.service.estimator_feed import EstimatorFeed
from offboard.app.service.link import STREAM_RATES_HZ
from offboard.app.service.operator import fmt_p
from offboard.app.service.px4_checks import INT_PARAMS, check_px4_params
from offboard.app.service.px4_checks import PARAMS as PX4_PARAMS
from offboard.core.flight_phase import Event
from offboard.core.safety import geofence_reason, inside_geofence
from offboard.core.types import ZERO3, Vec3
from offboard.io.mavlink_link import CommandError
from offboard.io.px4 import Px4Mode

if TYPE_CHECKING:
    from offboard.app.service.service import FlightService

# the estimate must be fresh and at rest (below this speed) before arming, and a gap in the
# fixes at that moment (a machine stall) is waited through for this long
PREFLIGHT_MAX_SPEED_M_S = 0.2
PREFLIGHT_SETTLE_S = 5.0


class PreflightError(RuntimeError):
    pass


class Waiter:
    """Waits on a condition of the flight, giving up when the flight stops or is killed."""

    def __init__(
        self, clock: Callable[[], float], stopped: Callable[[], bool], killed: Callable[[], bool]
    ) -> None:
        self.clock = clock
        self.stopped = stopped
        self.killed = killed

    async def until(
        self, cond: Callable[[], bool], timeout_s: float, what: str | Callable[[], str]
    ) -> None:
        """Until ``cond()``; else a PreflightError naming ``what`` (a callable: formatted at
        the moment of failure, with the last values it saw)."""
        t_end = self.clock() + timeout_s

        def say() -> str:
            return what() if callable(what) else what

        while not cond():
            if self.stopped():
                raise PreflightError(f"pre-flight: stopped while waiting: {say()}")
            if self.killed():
                raise PreflightError(f"pre-flight: killed while waiting: {say()}")
            if self.clock() > t_end:
                raise PreflightError(f"pre-flight: {say()} (waited {timeout_s:g} s)")
            await asyncio.sleep(0.02)


async def settle_estimate(
    feed: EstimatorFeed, wait: Waiter, timeout_s: float = PREFLIGHT_SETTLE_S
) -> tuple[Vec3, float]:
    """The start position once the estimate is fresh (a fix fused within hold_after_s) and
    at rest, and how long that took after a first 0.5 s of fixes: one stall of the fixes at
    that instant does not refuse a good flight."""
    await asyncio.sleep(0.5)  # let the estimator converge on a few fixes
    t0 = feed.clock()
    seen: list[Any] = [ZERO3, math.nan, True]

    def settled() -> bool:
        seen[:] = feed.estimator.estimate(feed.clock())
        return not seen[2] and math.hypot(*seen[1]) <= PREFLIGHT_MAX_SPEED_M_S

    await wait.until(
        settled,
        timeout_s,
        lambda: f"estimate not converged (speed {math.hypot(*seen[1]):.2f} m/s, stale {seen[2]})",
    )
    p = seen[0]
    return (float(p[0]), float(p[1]), float(p[2])), feed.clock() - t0


async def preflight(svc: FlightService) -> Vec3:
    """The checks before arming; the start position."""
    cfg, link, wait, timeout = svc.cfg, svc.link, svc.wait, svc.preflight_timeout_s
    await wait.until(lambda: link.connected, timeout, f"no PX4 heartbeat on {cfg.link.url}")
    svc.event("link", f"PX4 heartbeat on {cfg.link.url}")
    try:
        await svc.actions.wait_ready(min(5.0, timeout))
    except MavsdkRequired as exc:
        raise PreflightError(f"pre-flight: {exc}") from None
    await check_params(svc)
    for msg_id, hz in STREAM_RATES_HZ.items():
        with contextlib.suppress(CommandError):
            await link.request_interval(msg_id, hz)
    await wait.until(
        lambda: link.attitude.count > 0 and link.imu.count > 0,
        timeout,
        "no ATTITUDE_QUATERNION/HIGHRES_IMU from PX4",
    )
    feed = svc.feed
    await wait.until(
        lambda: feed.ready and feed.estimate_age(svc.clock()) < cfg.safety.hold_after_s,
        timeout,
        "no fresh position fix (camera)",
    )
    p, waited = await settle_estimate(feed, wait, min(PREFLIGHT_SETTLE_S, timeout))
    if svc.armed():
        raise PreflightError("pre-flight: PX4 is already armed; refusing to take over")
    lim = cfg.safety
    if not inside_geofence(p, lim, p[2], lim.fence_margin_m):
        raise PreflightError(
            f"pre-flight: the start {fmt_p(p)} is closer to the fence than "
            f"fence_margin_m {lim.fence_margin_m:g} m "
            f"({geofence_reason(p, lim, p[2], lim.fence_margin_m)})"
        )
    settle = f" (the estimate settled after {waited:.2f} s more)" if waited > 0.05 else ""
    svc.event("preflight", f"ok: start at {tuple(round(c, 3) for c in p)}{settle}")
    return p


async def check_params(svc: FlightService) -> None:
    values, via = await svc.actions.get_params(PX4_PARAMS, INT_PARAMS)
    svc.px4_params = values
    vision_to_px4 = svc.cfg.link.vision_message != "none" and svc.cfg.camera.source != "px4"
    chk = check_px4_params(values, vision_to_px4)
    svc.event("px4-params", f"{chk.summary} (read through {via})")
    for w in chk.warnings:
        svc.event("px4-params", w, level="warning")
    if chk.errors:
        raise PreflightError("pre-flight: " + "; ".join(chk.errors))


def _still_on(svc: FlightService) -> None:
    if svc.kill_requested:
        raise PreflightError("pre-flight: killed before arming")
    if svc.done.is_set():
        raise PreflightError("pre-flight: stopped before arming")


async def _pause(svc: FlightService, seconds: float) -> None:
    """Wait ``seconds`` unless the flight ends first (a signal, a kill): then refuse at once,
    before one more command reaches PX4."""
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(svc.done.wait(), seconds)
    _still_on(svc)


async def enter_offboard_and_arm(svc: FlightService) -> None:
    """The idle stream, OFFBOARD (PX4 wants the stream first), arming."""
    _still_on(svc)
    svc.fire(Event.ARM)
    await _pause(svc, 1.0)  # PX4 wants the stream before OFFBOARD
    for attempt in range(5):
        try:
            await svc.link.set_mode(Px4Mode.OFFBOARD.main, Px4Mode.OFFBOARD.sub)
            break
        except CommandError as exc:
            if attempt == 4:
                raise PreflightError(f"OFFBOARD refused: {exc}") from None
            await _pause(svc, 0.3)
    via = ""
    for attempt in range(5):
        _still_on(svc)
        if not svc.took_control:
            svc.took_control = True
            try:  # a restart will know a flight was on
                svc.marker.write(svc.log_path)
            except OSError as exc:
                svc.event("restart-marker", f"not written: {exc}", level="warning")
        try:
            via = await svc.actions.arm()
            break
        except CommandError as exc:
            if attempt == 4:
                raise PreflightError(f"arming refused: {exc}") from None
            await _pause(svc, 0.3)
    await svc.wait.until(svc.armed, 3.0, "PX4 does not report armed")
    svc.event("armed", f"mode {svc.px4_mode()} (armed through {via})")
