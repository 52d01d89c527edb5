"""The ground's commands, run by the ``operator`` task of the service's TaskGroup (one at a
time, never inside a tick): ``hold`` and ``start-mission`` check the flight state, then hand the
tick its new reference in one assignment; ``land`` and ``kill`` are the service's own
(:meth:`FlightService.request_land`, :meth:`FlightService.kill`)."""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, TypeVar

from offboard.core.flight_phase import Mode
from offboard.core.mission import Mission, MissionRunner, Phase
from offboard.core.safety import Action, hold_reference
from offboard.core.types import TrajectoryPoint, Vec3

if TYPE_CHECKING:
    from offboard.app.service.service import FlightService

T = TypeVar("T")
Job = tuple[Callable[[], Awaitable[Any]], "asyncio.Future[Any]"]

# ground commands hold / start-mission: accepted this high above the take-off point or higher
OPERATOR_MIN_HEIGHT_M = 0.3

_ON_THE_GROUND = {
    Mode.WAITING: "on the ground (pre-flight, not armed)",
    Mode.IDLE: "on the ground (arming, not flying yet)",
    Mode.LANDING: "landing",
    Mode.PX4_LANDING: "landing (PX4 lands)",
    Mode.TOUCHDOWN: "landed",
    Mode.DONE: "the flight is over",
}


def fmt_p(p: Vec3) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in p) + ") m"


class Operator:
    """The ground's hold point and mission for ``svc``, and the queue of its commands."""

    def __init__(self, svc: FlightService) -> None:
        self.svc = svc
        self.hold: TrajectoryPoint | None = None  # frozen reference while holding
        self.mission_name = svc.cfg.mission.name  # the mission the runner flies
        self.gen = 0  # bumped by every accepted hold / start-mission
        self.jobs: asyncio.Queue[Job] = asyncio.Queue()
        self.running = False  # the operator task takes jobs

    async def submit(self, job: Callable[[], Awaitable[T]]) -> T:
        """Run ``job`` in the operator task (at once when the flight is over) and return its
        result."""
        if not self.running and self.svc.done.is_set():
            return await job()
        fut: asyncio.Future[T] = asyncio.get_running_loop().create_future()
        self.jobs.put_nowait((job, fut))
        return await fut

    async def task(self) -> None:
        """The TaskGroup's ``operator`` task: the jobs in order, until the flight is done."""
        self.running = True
        try:
            while not self.svc.done.is_set():
                with contextlib.suppress(TimeoutError):
                    job = await asyncio.wait_for(self.jobs.get(), 0.1)
                    await self._run(*job)
        finally:
            self.running = False
            while not self.jobs.empty():  # asked for as the flight ended: answered still
                await self._run(*self.jobs.get_nowait())

    @staticmethod
    async def _run(job: Callable[[], Awaitable[Any]], fut: asyncio.Future[Any]) -> None:
        try:
            result = await job()
        except Exception as exc:
            if not fut.done():
                fut.set_exception(exc)
        else:
            if not fut.done():
                fut.set_result(result)

    def refusal(self) -> str | None:
        """Why ``hold`` / ``start-mission`` cannot be accepted now; None when they can: flying
        a mission (or holding) in the air, not landing, not killed."""
        svc = self.svc
        if svc.kill_requested:
            return "killed"
        if svc.land_requested is not None:
            return f"landing ({svc.land_requested})"
        if svc.supervisor.action >= Action.LAND:
            return f"landing (safety: {svc.supervisor.last_reason})"
        if svc.mode != Mode.FLYING:
            return _ON_THE_GROUND[svc.mode]
        r = svc.runner
        if r is None or r.finished or r.aborted:
            return "landing (the mission is over)"
        if self.hold is not None:
            return None
        if r.phase.kind == "landing":
            return "landing (the mission's landing phase)"
        z0 = svc.p_takeoff[2] if svc.p_takeoff is not None else 0.0
        height = svc.state_at(svc.clock()).p_L[2] - z0
        if not height >= OPERATOR_MIN_HEIGHT_M:
            return (
                f"not airborne yet ({height:.2f} m above the take-off point, "
                f"{OPERATOR_MIN_HEIGHT_M:g} m needed)"
            )
        return None

    def hold_here(self, who: str) -> tuple[bool, str]:
        """The ground's ``hold``: freeze the reference at the present position (at rest, inside
        the geofence) until ``start-mission`` or ``land``. Safety keeps precedence: a LAND
        from the supervisor still lands, a stale estimate still holds then lands."""
        why = self.refusal()
        if why is not None:
            return False, why
        if self.hold is not None:
            return True, f"already holding at {fmt_p(self.hold.p)}"
        svc = self.svc
        assert svc.runner is not None
        ph, t_ph = svc.runner.phase, svc.runner.t_phase
        p = svc.state_at(svc.clock()).p_L
        ref = hold_reference(p, svc.control.yaw_hold, svc.cfg.safety)
        self.hold = ref
        self.gen += 1
        where = f"holding at {fmt_p(ref.p)}"
        svc.event(
            "operator-hold",
            f"{where}, yaw {math.degrees(ref.yaw):.0f} deg; {self.mission_name} paused in "
            f"{ph.name} at {t_ph:.1f}/{ph.duration_s:.1f} s ({who})",
        )
        return True, where

    def mission_start_point(self) -> tuple[Vec3, float, int] | str:
        """Where a ``start-mission`` would start (position, yaw, generation), or why not: the
        hold point while holding, the present position otherwise."""
        why = self.refusal()
        if why is not None:
            return why
        if self.hold is not None:
            return self.hold.p, self.hold.yaw, self.gen
        svc = self.svc
        return svc.state_at(svc.clock()).p_L, svc.control.yaw_hold, self.gen

    def start_mission(
        self, mission: Mission, phases: tuple[Phase, ...], start: Vec3, gen: int, who: str
    ) -> tuple[bool, str]:
        """Hand the runner of ``phases`` (planned from ``start`` by
        :meth:`mission_start_point`'s generation ``gen``) to the loop: one assignment between
        two ticks, the hold released in the same step."""
        why = self.refusal()
        if why is not None:
            return False, why
        if gen != self.gen:
            return False, "another hold / start-mission came first; send it again"
        svc = self.svc
        if self.hold is None:  # flying on: the start point must still be here
            d = math.dist(svc.state_at(svc.clock()).p_L, start)
            if d > 0.1:
                return False, f"the vehicle moved {d:.2f} m while the mission loaded; send again"
        svc.runner = MissionRunner(phases)
        self.hold = None
        self.mission_name = mission.name
        self.gen += 1
        total = sum(ph.duration_s for ph in phases)
        how = f"flying {mission.name} from {fmt_p(start)} ({len(phases)} phases, {total:.1f} s)"
        svc.event("mission-start", f"{how}: {', '.join(ph.name for ph in phases)} ({who})")
        return True, how
