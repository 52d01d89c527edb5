"""The simulated vehicle's mission (PX4's navigator, the part a MAVSDK mission uses): the stored
items, the current one, and what AUTO.MISSION flies for it. Pure: no MAVLink here (the
transfer protocol is ``offboard.sim.vehicle.mavlink.mission``), lab frame (z up) for positions.

Items as MAVLink's MISSION_ITEM_INT: NAV_WAYPOINT (hold time param1, acceptance radius param2),
NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_LOITER_TIME / NAV_DELAY (wait param1 s),
DO_CHANGE_SPEED (param2 m/s); other DO_* items are passed over, as PX4 passes over what it
cannot act on. A mission started on the ground climbs vertically to its first altitude first
(PX4 inserts a take-off); after the last item the vehicle holds (PX4: Hold, mission complete).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.core import frames
from offboard.core.geo import GeoOrigin, to_local
from offboard.core.types import Vec3

NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_CHANGE_SPEED = 178
NAV_COMMANDS = {NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF,
                NAV_DELAY}
SUPPORTED = NAV_COMMANDS | {DO_CHANGE_SPEED}

FRAME_GLOBAL = (0, 5)  # MAV_FRAME_GLOBAL, GLOBAL_INT: altitude AMSL
FRAME_GLOBAL_RELATIVE = (3, 6)  # GLOBAL_RELATIVE_ALT(_INT): altitude above home
FRAME_MISSION = 2

# MISSION_STATE
STATE_NO_MISSION = 1
STATE_NOT_STARTED = 2
STATE_ACTIVE = 3
STATE_COMPLETE = 5

ALT_ACCEPT_M = 0.8  # PX4's NAV_MC_ALT_RAD
DEFAULT_ACCEPT_M = 2.0  # PX4's NAV_ACC_RAD for multicopters when the item gives none


@dataclass(frozen=True, slots=True)
class Item:
    """One MISSION_ITEM_INT (x, y: lat/lon 1e-7 deg for global frames)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1


@dataclass(frozen=True, slots=True)
class Target:
    """What AUTO.MISSION asks of the vehicle now: fly to ``p`` (lab, NaN = keep) at up to
    ``speed`` m/s horizontally, or ``action`` "land" / "rtl" / "hold"."""

    p: Vec3
    speed: float
    action: str = "goto"


def check(items: list[Item]) -> str | None:
    """None when the vehicle can fly ``items``, else why not (PX4's feasibility check)."""
    for it in items:
        if it.command not in SUPPORTED and it.command < 176:  # an unknown NAV_* command
            return f"item {it.seq}: command {it.command} not supported"
        if it.command in (NAV_WAYPOINT, NAV_TAKEOFF) and it.frame not in (
            *FRAME_GLOBAL, *FRAME_GLOBAL_RELATIVE
        ):
            return f"item {it.seq}: frame {it.frame} not supported"
    return None


class Mission:
    """Stored items and their execution."""

    def __init__(self) -> None:
        self.items: list[Item] = []
        self.current = 0
        self.state = STATE_NO_MISSION
        self.reached: list[int] = []  # seqs reached since the last drain (MISSION_ITEM_REACHED)
        self._t_reached: float | None = None  # when the current item's position was reached
        self._climb_first = False
        self._speed = math.nan
        self._start_xy: Vec3 | None = None
        self._final: Vec3 | None = None  # where a completed mission holds (its last position)

    @property
    def valid(self) -> bool:
        return bool(self.items)

    def set_items(self, items: list[Item]) -> None:
        self.items = list(items)
        self.current = 0
        self.state = STATE_NOT_STARTED if items else STATE_NO_MISSION
        self._t_reached = None

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.items):
            return False
        self.current = seq
        self._t_reached = None
        if self.state == STATE_COMPLETE:
            self.state = STATE_NOT_STARTED
        return True

    def start(self, landed: bool) -> None:
        """AUTO.MISSION entered: go on from the current item (from 0 after a completed one)."""
        if self.state == STATE_COMPLETE:
            self.current = 0
        self.state = STATE_ACTIVE if self.items else STATE_NO_MISSION
        self._t_reached = None
        self._final = None
        self._climb_first = landed
        self._start_xy = None
        self._speed = math.nan

    def drain_reached(self) -> list[int]:
        r, self.reached = self.reached, []
        return r

    def _position(self, it: Item, origin: GeoOrigin | None, home_L: Vec3, p_L: Vec3) -> Vec3:
        """The item's position in the lab frame (NaN lat/lon: where the vehicle is)."""
        lat, lon = it.x * 1e-7, it.y * 1e-7
        has_xy = origin is not None and not (it.x == 0 and it.y == 0)
        if it.frame in FRAME_GLOBAL_RELATIVE:
            z = home_L[2] + it.z
        elif it.frame in FRAME_GLOBAL and origin is not None:
            z = it.z - origin.alt_m
        else:
            z = p_L[2]
        if has_xy and origin is not None:
            n, e, _d = to_local(origin, lat, lon, origin.alt_m)
            x, y, _z = frames.ned_to_lab((n, e, 0.0))
            return (x, y, z)
        return (p_L[0], p_L[1], z)

    def _advance(self, t: float) -> None:
        self.reached.append(self.items[self.current].seq)
        self._t_reached = None
        if self.current + 1 >= len(self.items):
            self.state = STATE_COMPLETE
        else:
            self.current += 1

    def target(
        self, t: float, p_L: Vec3, origin: GeoOrigin | None, home_L: Vec3, cruise: float
    ) -> Target:
        """What to fly now; advances over reached items. ``cruise``: MPC_XY_CRUISE."""
        if self.state == STATE_COMPLETE and self._final is not None:
            return Target(self._final, cruise, "hold")
        hold = Target(p_L, cruise, "hold")
        for _ in range(len(self.items) + 1):  # DO_* items pass at once, NAV items wait
            if self.state != STATE_ACTIVE or not self.items:
                return hold
            it = self.items[self.current]
            speed = self._speed if math.isfinite(self._speed) else cruise
            if it.command == DO_CHANGE_SPEED:
                if math.isfinite(it.param2) and it.param2 > 0.0:
                    self._speed = it.param2
                self._advance(t)
                continue
            if it.command not in NAV_COMMANDS:
                self._advance(t)
                continue
            if it.command == NAV_RETURN_TO_LAUNCH:
                self._advance(t)
                return Target(p_L, speed, "rtl")
            if it.command == NAV_LAND:
                goal = self._position(it, origin, home_L, p_L)
                if math.hypot(goal[0] - p_L[0], goal[1] - p_L[1]) > DEFAULT_ACCEPT_M / 4:
                    return Target((goal[0], goal[1], p_L[2]), speed)
                return Target(p_L, speed, "land")
            if it.command in (NAV_LOITER_TIME, NAV_DELAY):
                if self._t_reached is None:
                    self._t_reached = t
                if t - self._t_reached >= max(0.0, it.param1 if math.isfinite(it.param1) else 0):
                    self._advance(t)
                    continue
                return Target(p_L, speed, "hold")
            goal = self._position(it, origin, home_L, p_L)
            if it.command == NAV_TAKEOFF:
                if self._start_xy is None:
                    self._start_xy = p_L
                goal = (self._start_xy[0], self._start_xy[1], goal[2])
            if self._climb_first:
                if p_L[2] < goal[2] - ALT_ACCEPT_M / 2:
                    if self._start_xy is None:
                        self._start_xy = p_L
                    return Target((self._start_xy[0], self._start_xy[1], goal[2]), speed)
                self._climb_first = False
            radius = it.param2 if it.command == NAV_WAYPOINT and it.param2 > 0 else DEFAULT_ACCEPT_M
            near = (
                math.hypot(goal[0] - p_L[0], goal[1] - p_L[1]) <= radius
                and abs(goal[2] - p_L[2]) <= ALT_ACCEPT_M
            )
            if near and self._t_reached is None:
                self._t_reached = t
            if self._t_reached is not None:
                wait = it.param1 if it.command == NAV_WAYPOINT and math.isfinite(it.param1) else 0
                if t - self._t_reached >= max(0.0, wait):
                    self._advance(t)
                    if self.state == STATE_COMPLETE:
                        self._final = goal
                        return Target(goal, speed, "hold")
                    continue
            return Target(goal, speed)
        return hold
