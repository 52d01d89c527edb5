"""PX4 commander behaviour of the simulated vehicle: arming rules, mode requirements, the land
detector, auto-disarm and the offboard-loss failsafe. What real PX4 v1.16.0 SITL does (DESIGN 5,
issue 5), reproduced here:

- boots disarmed in AUTO.LOITER, landed state ON_GROUND;
- arming is refused (TEMPORARILY_REJECTED) without a local position estimate, in a mode whose
  requirements are not met (OFFBOARD without a set-point stream, AUTO.* without a global
  position, manual modes without RC); disarming in the air only when forced (param2 21196);
- disarmed, any known mode is accepted (DO_SET_MODE(OFFBOARD) without set-points too); armed,
  a mode whose requirements fail is refused and the mode does not change;
- OFFBOARD is available while the newest set-point is younger than COM_OF_LOSS_T (PX4's
  ``OffboardChecks``: ``now < offboard_control_mode.timestamp + COM_OF_LOSS_T``); once it is
  older, the failsafe switches to the COM_OBL_RC_ACT mode at once (no RC: no COM_FAIL_ACT_T
  hold), announcing it;
- auto-disarm COM_DISARM_LAND after touchdown and COM_DISARM_PRFLT when armed without take-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.io.px4 import OBL_ACTIONS, LandedState, MavResult, Px4Mode
from offboard.sim.vehicle.params import ParamStore

NEEDS_GLOBAL = {
    Px4Mode.AUTO_TAKEOFF,
    Px4Mode.AUTO_LOITER,
    Px4Mode.AUTO_MISSION,
    Px4Mode.AUTO_RTL,
    Px4Mode.AUTO_FOLLOW_TARGET,
    Px4Mode.AUTO_PRECLAND,
    Px4Mode.ORBIT,
}
NEEDS_LOCAL = {Px4Mode.POSCTL, Px4Mode.AUTO_LAND}
NEEDS_RC = {Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ALTCTL, Px4Mode.ACRO, Px4Mode.POSCTL}
SUPPORTED = {
    Px4Mode.POSCTL,
    Px4Mode.ALTCTL,
    Px4Mode.MANUAL,
    Px4Mode.STABILIZED,
    Px4Mode.ACRO,
    Px4Mode.OFFBOARD,
    Px4Mode.AUTO_TAKEOFF,
    Px4Mode.AUTO_LOITER,
    Px4Mode.AUTO_MISSION,
    Px4Mode.AUTO_RTL,
    Px4Mode.AUTO_LAND,
    Px4Mode.TERMINATION,
}


@dataclass(slots=True)
class Health:
    """What the commander knows about the estimator and the links at one instant."""

    local_position_valid: bool = True
    global_position_valid: bool = True
    rc_available: bool = False
    offboard_position: bool = False  # the offboard stream is a position/velocity one
    mission_valid: bool = False  # a mission is stored that passed the feasibility check


class Commander:
    """Mode and arming state machine. Messages for the ground go to ``self.messages``."""

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.mode = Px4Mode.AUTO_LOITER
        self.armed = False
        self.landed = True
        self.has_flown = False
        self.t_armed = 0.0
        self.t_landed = 0.0
        self.t_last_setpoint = -math.inf
        self.t_stream_lost: float | None = None
        self.failsafe = False
        self.messages: list[tuple[int, str]] = []  # (MAV_SEVERITY, text)
        self.mode_changes = 0

    # --- helpers --------------------------------------------------------------------------------

    def say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text[:50]))

    def offboard_available(self, t: float) -> bool:
        return t - self.t_last_setpoint < self.params.get("COM_OF_LOSS_T")

    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.mode == Px4Mode.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode == Px4Mode.AUTO_LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def _requirements(self, mode: Px4Mode, t: float, h: Health) -> str | None:
        """None when ``mode`` can run now, else the reason (PX4's wording where it has one)."""
        if mode not in SUPPORTED:
            return f"{mode.name_px4} not supported"
        if mode == Px4Mode.OFFBOARD and not self.offboard_available(t):
            return "no offboard signal"
        if mode == Px4Mode.OFFBOARD and h.offboard_position and not h.local_position_valid:
            return "no local position"
        if mode in NEEDS_GLOBAL and not h.global_position_valid:
            return "no global position"
        if mode == Px4Mode.AUTO_MISSION and not h.mission_valid:
            return "no valid mission"
        if mode in NEEDS_LOCAL and not h.local_position_valid:
            return "no local position"
        if mode in NEEDS_RC and not h.rc_available and mode != Px4Mode.POSCTL:
            return "no manual control input"
        return None

    def _set_mode(self, mode: Px4Mode) -> None:
        if mode != self.mode:
            self.mode = mode
            self.mode_changes += 1
        if mode != Px4Mode.OFFBOARD:
            self.t_stream_lost = None

    # --- commands -------------------------------------------------------------------------------

    def request_mode(self, mode: Px4Mode | None, t: float, h: Health) -> MavResult:
        if mode is None or mode not in SUPPORTED:
            self.say(3, "Unsupported mode")
            return MavResult.TEMPORARILY_REJECTED
        if self.armed and mode != Px4Mode.AUTO_LAND:  # LAND is always allowed (PX4: forced)
            why = self._requirements(mode, t, h)
            if why is not None:
                self.say(4, f"Switching to {mode.name_px4} is currently not possible")
                return MavResult.TEMPORARILY_REJECTED
        self._set_mode(mode)
        self.failsafe = False
        return MavResult.ACCEPTED

    def arm_check(self, t: float, h: Health) -> str | None:
        """None when arming would pass now (SYS_STATUS' PREARM_CHECK health), else why not."""
        if not h.local_position_valid:
            return "no local position estimate"
        if self.mode == Px4Mode.POSCTL and not h.rc_available:
            return "manual control lost"
        why = self._requirements(self.mode, t, h)
        return None if why is None else f"{self.mode.name_px4}: {why}"

    def arm(self, t: float, h: Health, forced: bool) -> MavResult:
        if self.armed:
            return MavResult.ACCEPTED
        if not forced:
            why = self.arm_check(t, h)
            if why is not None:
                self.say(2, f"Arming denied: {why}")
                return MavResult.TEMPORARILY_REJECTED
        self.armed = True
        self.t_armed = t
        self.has_flown = False
        self.t_landed = t
        self.say(6, "Armed by external command")
        return MavResult.ACCEPTED

    def disarm(self, t: float, forced: bool, reason: str = "external command") -> MavResult:
        if not self.armed:
            return MavResult.ACCEPTED
        if not forced and not self.landed:
            self.say(2, "Disarming denied: not landed")
            return MavResult.TEMPORARILY_REJECTED
        self.armed = False
        self.say(6, f"Disarmed by {reason}")
        if self.mode in (Px4Mode.AUTO_LAND, Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_RTL):
            self._set_mode(Px4Mode.AUTO_LOITER)  # PX4 falls back to Hold once on the ground
        if self.mode == Px4Mode.TERMINATION:
            self._set_mode(Px4Mode.AUTO_LOITER)
        return MavResult.ACCEPTED

    def takeoff(self, t: float, h: Health) -> MavResult:
        if not h.global_position_valid:
            self.say(4, "Switching to Takeoff is currently not possible")
            return MavResult.TEMPORARILY_REJECTED
        self._set_mode(Px4Mode.AUTO_TAKEOFF)
        return MavResult.ACCEPTED

    def land(self) -> MavResult:
        self._set_mode(Px4Mode.AUTO_LAND)
        self.say(6, "Landing at current position")
        return MavResult.ACCEPTED

    # --- periodic -------------------------------------------------------------------------------

    def update(self, t: float, on_ground: bool, h: Health) -> None:
        """Land detector hysteresis, auto-disarm and the offboard-loss failsafe."""
        if on_ground != self.landed:
            self.landed = on_ground
            self.t_landed = t
            if not on_ground and self.armed:
                self.has_flown = True
        if self.armed and self.landed:
            landed_for = t - self.t_landed
            if self.has_flown:
                t_land = self.params.get("COM_DISARM_LAND")
                if t_land > 0.0 and landed_for >= t_land:
                    self.disarm(t, True, "auto disarm on land")
            else:
                t_pre = self.params.get("COM_DISARM_PRFLT")
                if t_pre > 0.0 and t - self.t_armed >= t_pre:
                    self.disarm(t, True, "auto preflight disarming")
        needs_pos = (
            self.mode in NEEDS_GLOBAL
            or self.mode == Px4Mode.POSCTL
            or (self.mode == Px4Mode.OFFBOARD and h.offboard_position)
        )
        if self.armed and not self.landed and needs_pos and not h.local_position_valid:
            # PX4 descends (reported as AUTO.LAND) when the position estimate is gone
            self.say(2, "Failsafe: no local position, descending")
            self.failsafe = True
            self._set_mode(Px4Mode.AUTO_LAND)
        if self.mode == Px4Mode.OFFBOARD and self.armed and not self.offboard_available(t):
            # PX4 acts at once: COM_FAIL_ACT_T holds first only while RC could take over
            self.t_stream_lost = t
            act = OBL_ACTIONS.get(self.params.get_int("COM_OBL_RC_ACT"), Px4Mode.POSCTL)
            if act in NEEDS_GLOBAL and not h.global_position_valid:
                act = Px4Mode.AUTO_LAND
            if act in NEEDS_LOCAL and not h.local_position_valid:
                act = Px4Mode.AUTO_LAND
            self.say(4, "Offboard signal lost")
            self.say(2, f"Failsafe: offboard lost, activating {act.name_px4}")
            self.failsafe = True
            self._set_mode(act)
