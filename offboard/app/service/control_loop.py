"""The control task's tick: the reference of the phase the flight is in, one control step,
the setpoint, the flight log's tick record, telemetry. The tick never changes the phase: a
mission that ends is an event for the flight-phase machine (``offboard.core.flight_phase``)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from offboard.app.service.control import (
    TickOutput,
    cmd_record,
    idle_setpoint,
    ref_record,
    state_record,
)
from offboard.core.flight_phase import Event, Mode
from offboard.core.safety import Action, landing_reference
from offboard.core.types import ZERO3, DisturbanceEstimate, State, TrajectoryPoint, Vec3
from offboard.io.px4 import LandedState

if TYPE_CHECKING:
    from offboard.app.service.service import FlightService

# control ticks further apart than this: a gap (the process stalled). The observer resumes
# from its last estimate, the mission clock advances one period; tick jitter stays below it
GAP_S = 0.1
# after a gap the state estimate re-converges on the fixes buffered meanwhile: the disturbance
# observer holds its estimate this long, not reading that jump as a force
EST_SETTLE_S = 0.3


class ControlLoop:
    """What the control task runs every tick for ``svc`` (the only sender of setpoints)."""

    def __init__(self, svc: FlightService) -> None:
        self.svc = svc
        self.yaw_hold = svc.cfg.mission.yaw
        self.land_t0 = math.nan
        self.land_p0: Vec3 = ZERO3
        self.last_u_zd = 1.0
        self._resume_core = False
        self._last_sp: tuple[Any, float, dict[str, Any]] | None = None  # q, thrust, cmd record

    def tick(self, k: int, dt: float) -> None:
        svc = self.svc
        mode = svc.mode
        if mode in (Mode.WAITING, Mode.DONE, Mode.PX4_LANDING):
            return
        t = svc.clock()
        if mode in (Mode.IDLE, Mode.TOUCHDOWN):
            q, thr = idle_setpoint(self.yaw_hold)
            svc.link.send_attitude_target(q, thr)
            svc.rec.write({"type": "tick", "t": t, "k": k, "mode": mode.value, "thrust_norm": thr})
            return
        dt = self._gap(t, dt)
        if svc.feed.gap and self._resend_last(t, k, mode):
            return
        gap = self._settling(t)
        state = svc.feed.state_at(t)
        action = svc.supervisor.action
        ref, phase, scored = self._reference(t, dt, state, action, mode)
        self.yaw_hold = ref.yaw
        out = svc.core.step(t, dt, state, ref, gap)
        svc.link.send_attitude_target(out.q_ned_frd, out.thrust_norm)
        self._last_sp = (out.q_ned_frd, out.thrust_norm, cmd_record(out.limited.cmd))
        svc.feed.setpoint_sent()
        self.last_u_zd = out.raw.u_zd
        if svc.rec.logging:
            rec = self._record(t, k, dt, gap, mode, state, ref, out)
            svc.rec.write({**rec, "phase": phase, "scored": scored, "action": action.name.lower()})
        if svc.telemetry is not None:
            self._offer_telemetry(t, state, ref, out)

    def _gap(self, t: float, dt: float) -> float:
        """Ticks were missed (a stall, wherever it stopped the process: the time since the last
        control tick tells): nothing integrates across the gap. The dt to integrate."""
        feed = self.svc.feed
        gap = max(dt, t - feed.t_last_ctl) > GAP_S
        feed.t_last_ctl = t
        if gap:
            dt = self.svc.ticker.period
            # this tick the observer resumes at the present state; it holds through a settle
            # only after the estimator restarted (held EST_SETTLE_S, it would miss the gust's
            # change of 1-2 m/s^2 in that time)
            self._resume_core = True
            if t - feed.t_pred > self.svc.cfg.safety.max_stall_s and not feed.gap:
                feed.start_gap(t)
        return dt

    def _settling(self, t: float) -> bool:
        """The core resumes (the observer holds its estimate) while a restarted estimate still
        converges."""
        if t - self.svc.feed.t_restart < EST_SETTLE_S:
            self._resume_core = True
        resume, self._resume_core = self._resume_core, False
        return resume

    def _reference(
        self, t: float, dt: float, state: State, action: Action, mode: Mode
    ) -> tuple[TrajectoryPoint, str, bool]:
        """The reference of the phase flown (landing, the ground's hold, the mission)."""
        svc = self.svc
        if mode == Mode.LANDING or action >= Action.LAND:
            if math.isnan(self.land_t0):
                self.land_t0 = t
                self.land_p0 = state.p_L
            lim = svc.cfg.safety
            ref = landing_reference(self.land_p0, self.yaw_hold, self.land_t0, t, lim, svc.z_ground)
            return ref, "landing", False
        hold = svc.operator.hold
        if hold is not None:  # the ground's hold: the mission clock stops
            return hold, "operator-hold", False
        assert svc.runner is not None
        on_ground = svc.link.landed_state.value == LandedState.ON_GROUND
        step = svc.runner.step(
            dt, state.p_L, hold=action == Action.HOLD, v_L=state.v_L, on_ground=on_ground
        )
        if step.event:
            svc.event("mission", step.event)
        if step.abort:
            svc.event("mission-abort", step.abort, level="warning")
            svc.request_land(step.abort, by_operator=False)
        if step.done:
            svc.mission_completed = True
            svc.fire(Event.MISSION_DONE)
        return step.ref, step.phase, step.scored

    def _resend_last(self, t: float, k: int, mode: Mode) -> bool:
        """After a gap, until a fix restarts the estimator (at most ``hold_after_s``): the last
        setpoint sent before the gap again, nothing computed from a state not yet known. Past
        that the estimator restarts where it was, at rest, and the usual rules apply (a stale
        estimate holds, then lands). False when the tick is to be computed."""
        svc = self.svc
        if self._last_sp is None or t - svc.feed.t_gap >= svc.cfg.safety.hold_after_s:
            svc.feed.restart_at_rest(t)
            return False
        q, thr, cmd = self._last_sp
        svc.link.send_attitude_target(q, thr)
        svc.rec.write(
            {"type": "tick", "t": t, "k": k, "mode": mode.value, "resent": True, "cmd": cmd,
             "thrust_norm": thr}
        )
        return True

    def _record(
        self, t: float, k: int, dt: float, gap: bool, mode: Mode, state: State,
        ref: TrajectoryPoint, out: TickOutput,
    ) -> dict[str, Any]:
        att = self.svc.link.attitude
        t_px4 = (att.value.t_boot_ms * 1e-3 + (t - att.t)) if att.value is not None else None
        return {
            "type": "tick",
            "t": t,
            "t_px4": t_px4,
            "k": k,
            "dt": dt,
            "gap": gap,
            "mode": mode.value,
            "ctl": True,
            "state": state_record(state),
            "ref": ref_record(ref),
            "cmd": cmd_record(out.limited.cmd),
            "raw_cmd": cmd_record(out.raw),
            "thrust_norm": out.thrust_norm,
            "d_hat_p": out.d_hat_p,
        }

    def _offer_telemetry(
        self, t: float, state: State, ref: TrajectoryPoint, out: TickOutput
    ) -> None:
        svc = self.svc
        tel = svc.telemetry
        try:
            tel.offer_state(t, state, armed=svc.armed(), mode=svc.mode.value)
            tel.offer_setpoint(t, ref, out.limited.cmd, thrust_norm=out.thrust_norm)
            tel.offer_observer(t, DisturbanceEstimate(d_p=out.d_hat_p))
        except Exception:  # telemetry never takes the loop down
            pass
