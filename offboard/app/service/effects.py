"""The flight-phase machine's effects (``offboard.core.flight_phase.Effect``), each a task of
the service's TaskGroup: the kill, PX4's NAV_LAND, disarm-then-exit. Nothing here raises into
the TaskGroup: a refusal is an event."""

from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING

from offboard.core.flight_phase import Effect, Event, Phase
from offboard.io.mavlink_link import CommandError

if TYPE_CHECKING:
    from offboard.app.service.service import FlightService


class Effects:
    """Runs ``svc``'s effects; the kill's outcome is kept (latched) for whoever asks."""

    def __init__(self, svc: FlightService) -> None:
        self.svc = svc
        self.px4_land_tried = False  # NAV_LAND is asked for once per flight
        self.kill_result: tuple[bool, str] | None = None
        self.killed = asyncio.Event()

    async def run(self, effect: Effect) -> None:
        svc = self.svc
        try:
            if effect == Effect.KILL_MOTORS:
                stopped, how = await self.kill_motors()
                self.kill_result = (stopped, how)
                self.killed.set()
                svc.fire(Event.KILLED if stopped else Event.KILL_FAILED)
            elif effect == Effect.NAV_LAND:
                await self.nav_land()
            elif effect == Effect.FAILSAFE_LAND:
                if not self.px4_land_tried:  # PX4's failsafe may only hold: make sure it lands
                    await self.px4_land_without_stream("PX4's failsafe")
            elif effect == Effect.KILL_LAND:
                await self.px4_land_without_stream("a failed kill")
            elif effect == Effect.LAND_THEN_EXIT:
                try:
                    await self.px4_land_without_stream(svc.signal_name)
                finally:
                    svc.done.set()
            elif effect == Effect.DISARM_THEN_EXIT:
                await self.disarm_then_exit()
            elif effect == Effect.EXIT:
                svc.done.set()
        except Exception as exc:  # an effect never takes the TaskGroup down
            svc.event("effect", f"{effect.value} failed: {exc!r}", level="error")
            if effect == Effect.KILL_MOTORS and not self.killed.is_set():
                self.kill_result = (False, f"kill failed: {exc!r}")
                self.killed.set()

    async def kill_motors(self) -> tuple[bool, str]:
        """Forced disarm (through MAVSDK first, then pymavlink), until PX4 reports disarmed;
        (motors stopped, how)."""
        svc = self.svc
        if not svc.armed():
            svc.result_reason = svc.result_reason or "killed"
            svc.event("killed", "not armed: motors already stopped", level="error")
            return True, "not armed: motors already stopped"
        via = ""
        for attempt in range(3):
            try:
                if attempt == 0:
                    via = await svc.actions.kill()
                else:  # PX4 still armed: straight through pymavlink
                    await svc.link.disarm(force=True)
                    via = "pymavlink"
            except Exception as exc:  # refused (CommandError), or anything else: try again
                svc.event("kill", f"forced disarm failed: {exc}", level="error")
            else:
                t_end = svc.clock() + 1.0
                while svc.armed() and svc.clock() < t_end:  # noqa: ASYNC110 (PX4's heartbeat)
                    await asyncio.sleep(0.02)
                if not svc.armed():
                    break
        svc.result_reason = svc.result_reason or "killed"
        if svc.armed():
            svc.event(
                "killed",
                "PX4 still armed after the kill: stream stopped, PX4's failsafe takes over",
                level="error",
            )
            return False, "PX4 still armed (stream stopped: PX4's failsafe takes over)"
        svc.event("killed", f"motors stopped (forced disarm through {via})", level="error")
        return True, f"motors stopped (through {via})"

    async def nav_land(self) -> None:
        """The companion lands: ask PX4 to (once); refused, the companion descends."""
        svc = self.svc
        if self.px4_land_tried:
            return
        self.px4_land_tried = True
        try:
            via = await svc.actions.land()
        except CommandError as exc:
            svc.event("px4-land", f"{exc}; landing from the companion")
            return
        svc.fire(Event.PX4_LANDS)
        if svc.phase == Phase.PX4_LANDING:
            svc.event("px4-land", f"NAV_LAND accepted: PX4 lands (through {via})")
        else:  # the companion's descent reached the ground first
            svc.event("px4-land", f"NAV_LAND accepted in {svc.phase.value} (through {via})")

    async def px4_land_without_stream(self, after: str) -> None:
        """Ask PX4 to land when the stream is already off; a refusal leaves PX4's failsafe."""
        svc = self.svc
        self.px4_land_tried = True
        try:
            via = await svc.actions.land()
            svc.event("px4-land", f"NAV_LAND accepted after {after} ({via})")
        except CommandError as exc:
            svc.event("px4-land", f"{exc}; PX4's failsafe flies on", "warning")

    async def disarm_then_exit(self) -> None:
        svc = self.svc
        try:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(svc.actions.disarm(), 3.0)
            if svc.armed():
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(svc.actions.disarm(force=True), 3.0)
        finally:
            svc.fire(Event.SIGNAL_EXIT)
