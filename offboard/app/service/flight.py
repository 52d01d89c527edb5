"""The flight task: pre-flight, arming, then watching the flight until the vehicle is down and
disarmed. What it sees becomes events for the flight-phase machine; the machine decides the
phase (``offboard.core.flight_phase``)."""

from __future__ import annotations

import asyncio
import contextlib
import math
from typing import TYPE_CHECKING

from offboard.app.service.preflight import PreflightError, enter_offboard_and_arm, preflight
from offboard.core.flight_phase import Event, Phase
from offboard.core.mission import MissionRunner, plan
from offboard.core.safety import Action
from offboard.io.mavlink_link import CommandError
from offboard.io.px4 import LandedState, Px4Mode

if TYPE_CHECKING:
    from offboard.app.service.service import FlightService

# PX4 lands (AUTO.LAND) but does not disarm: the vehicle at rest on the ground this long, then
# a disarm, a forced disarm; the service exits after GIVE_UP_S on the ground however it ends
GROUND_REST_SPEED_M_S = 0.1
GROUND_DISARM_AFTER_S = 3.0
GROUND_FORCE_AFTER_S = 6.0
GROUND_GIVE_UP_S = 9.0
# the companion's touchdown: PX4 says on the ground, or low and slow this long after landing
TOUCHDOWN_Z_M = 0.05
TOUCHDOWN_VZ_M_S = 0.15


async def flight_task(svc: FlightService) -> None:
    try:
        p0 = await preflight(svc)
        svc.p_takeoff = p0
        svc.z_ground = p0[2]
        yaw0 = svc.feed.attitude_L()[0][2]  # take off holding the present heading
        svc.runner = MissionRunner(plan(svc.cfg.mission, p0, yaw0))
        svc.control.yaw_hold = yaw0
        await enter_offboard_and_arm(svc)
        svc.core.reset()
        svc.supervisor.reset()
        rec = {"type": "event", "t": svc.clock(), "name": "core-reset", "detail": ""}
        svc.rec.write({**rec, "thrust_n": svc.core.last_thrust_n})
        svc.fire(Event.ARMED)
        svc.event("flying", svc.cfg.mission.name)
        await FlightWatch(svc).run()
    except PreflightError as exc:
        svc.result_reason = str(exc)
        svc.event("abort", str(exc), level="error")
        if svc.took_control and svc.armed():  # armed by this process: bring it down
            svc.fire(Event.ABORT_ARMED)  # on the ground: idle stream, then disarm
            await FlightWatch(svc).run()
        else:  # never took the vehicle: nothing to supervise, exit now
            svc.fire(Event.ABORT)
    finally:
        svc.done.set()


class FlightWatch:
    """Every 50 ms, what PX4 and the supervisor say, as events for the phase machine, and the
    disarm ladder on the ground."""

    def __init__(self, svc: FlightService) -> None:
        self.svc = svc
        self.kill_tried = False
        self.t_touch = math.nan
        self.disarm_tries = 0
        self.t_rest = math.nan  # PX4 lands: since when the vehicle has been at rest on the ground

    async def run(self) -> None:
        """Until the vehicle is down and disarmed (or a signal left the rest to PX4)."""
        svc = self.svc
        while True:
            await asyncio.sleep(0.05)
            if self._over():
                return
            t = svc.clock()
            await self._kill()
            self._land()
            if svc.phase == Phase.LANDING:
                self._touchdown(t)
            if svc.phase == Phase.TOUCHDOWN:
                await self._on_the_ground(t)
            elif svc.phase == Phase.PX4_LANDING:
                await self._px4_landing(t)
            if svc.phase == Phase.FLYING and not svc.armed():
                svc.result_reason = "PX4 disarmed in flight"
                svc.fire(Event.DISARMED)
                svc.event("disarmed", "PX4 disarmed in flight", level="error")
            self._px4_took_over()
            if self._over():
                return

    def _over(self) -> bool:
        return self.svc.done.is_set() or self.svc.phase == Phase.DONE

    async def _kill(self) -> None:
        svc = self.svc
        if self.kill_tried or not (svc.kill_requested or svc.supervisor.action == Action.KILL):
            return
        self.kill_tried = True
        # the kill runs in the TaskGroup; a failed one leaves PX4 landing without a stream
        await svc.kill(svc.supervisor.last_reason or "kill requested")

    def _land(self) -> None:
        svc = self.svc
        if svc.supervisor.action >= Action.LAND and svc.phase == Phase.FLYING:
            why = svc.supervisor.last_reason
            if svc.land_requested is None and not svc.result_reason:
                svc.result_reason = why  # a fault, not an operator's request
            svc.fire(Event.LAND)
            svc.event("landing", svc.land_requested or why)

    def _touchdown(self, t: float) -> None:
        svc = self.svc
        s = svc.state_at(t)
        low = s.p_L[2] < TOUCHDOWN_Z_M and abs(s.v_L[2]) < TOUCHDOWN_VZ_M_S
        if svc.link.landed_state.value == LandedState.ON_GROUND or (
            low and t - svc.control.land_t0 > 1.0
        ):
            svc.fire(Event.TOUCHDOWN)
            svc.event("touchdown", "companion landing done")

    async def _disarm(self, force: bool, text: str) -> None:
        """A disarm (``force``: the forced one); accepted: the event ``text`` with {via}."""
        with contextlib.suppress(CommandError):
            via = await self.svc.actions.disarm(force=force)
            self.svc.event("disarm", text.format(via=via))

    async def _on_the_ground(self, t: float) -> None:
        """Idle stream on the ground: a disarm after 1 s, forced after 5 s, give up later."""
        svc = self.svc
        if math.isnan(self.t_touch):
            self.t_touch = t
        if not svc.armed():
            svc.fire(Event.DISARMED)
            svc.event("disarmed", "landed")
            return
        since = t - self.t_touch
        if since > 1.0 and self.disarm_tries == 0:
            self.disarm_tries = 1
            await self._disarm(False, "disarm accepted (through {via})")
        if since > 5.0 and self.disarm_tries == 1:
            self.disarm_tries = 2
            await self._disarm(True, "forced disarm on the ground (through {via})")
        if since > GROUND_GIVE_UP_S:
            self._give_up("on the ground")

    async def _px4_landing(self, t: float) -> None:
        """PX4's land detector may never fire (a drifting estimate): at rest on the ground,
        disarm, then force it, then exit however it ends."""
        svc = self.svc
        if not svc.armed():
            svc.fire(Event.DISARMED)
            svc.event("disarmed", "PX4 landed")
            return
        s = svc.state_at(t)
        low = s.p_L[2] < svc.z_ground + 0.15
        px4_ground = svc.link.landed_state.value == LandedState.ON_GROUND
        if (px4_ground or low) and math.hypot(*s.v_L) < GROUND_REST_SPEED_M_S:
            self.t_rest = t if math.isnan(self.t_rest) else self.t_rest
        else:
            self.t_rest = math.nan
            self.disarm_tries = 0
        rest = t - self.t_rest if not math.isnan(self.t_rest) else 0.0
        if rest > GROUND_DISARM_AFTER_S and self.disarm_tries == 0:
            self.disarm_tries = 1
            await self._disarm(False, "PX4 landed but stayed armed: disarm ({via})")
        if rest > GROUND_FORCE_AFTER_S and self.disarm_tries == 1 and low:
            self.disarm_tries = 2
            await self._disarm(True, "forced disarm on the ground (through {via})")
        if rest > GROUND_GIVE_UP_S:
            self._give_up("at rest on the ground after PX4's landing")

    def _px4_took_over(self) -> None:
        svc = self.svc
        pm = svc.px4_mode()
        if (
            svc.phase in (Phase.FLYING, Phase.LANDING)
            and pm is not None
            and pm != Px4Mode.OFFBOARD
            and svc.armed()
        ):
            # PX4 left OFFBOARD on its own (failsafe, RC): stop streaming, watch it land
            svc.event(
                "px4-mode", f"PX4 left OFFBOARD for {pm.name}; stream stopped", level="warning"
            )
            svc.result_reason = svc.result_reason or f"PX4 took over ({pm.name})"
            svc.fire(Event.PX4_TOOK_OVER)

    def _give_up(self, where: str) -> None:
        svc = self.svc
        svc.fire(Event.GIVE_UP)
        svc.event("exit", f"PX4 still armed {where}: the service exits", level="error")
        svc.result_reason = svc.result_reason or f"PX4 still armed {where}"
