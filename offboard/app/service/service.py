"""The flight service: one asyncio TaskGroup (STYLE 7) on the companion computer.

Tasks:

- ``control``: the fixed-rate loop (absolute deadlines, overruns counted and skipped, jitter
  measured). The ONLY sender of setpoints: when it stops (finished, crashed, cancelled) no
  setpoint leaves the companion, and PX4 leaves OFFBOARD after COM_OF_LOSS_T (DESIGN 5);
- ``guard``: watches estimate age, geofence, NaN, overruns, U_zd and ground commands through
  :class:`offboard.core.safety.SafetySupervisor`; it only *requests* hold/land/kill;
- ``flight``: pre-flight checks, OFFBOARD + arm, mission supervision, landing, disarm;
- ``heartbeat``: the companion's 1 Hz HEARTBEAT; ``notify``: systemd READY and WATCHDOG (petted
  only while the loop ticks on time);
- ``status``: PX4's flight mode, armed, landed state, battery and health at 2 Hz (MAVSDK's
  telemetry where present): changes go to the flight log and the events.

Actions (arm, disarm, land, kill) and parameters go through :class:`VehicleActions`: MAVSDK when
``link.mavsdk`` allows it and it is up (sharing the pymavlink link's port through a ``raw://``
connection), pymavlink otherwise or when MAVSDK fails (an event says which). The setpoint
stream, vision forwarding and the telemetry the loop reads are pymavlink's alone.

Link receive, position fixes (vision worker bridge), the estimator's IMU prediction and vision
forwarding to PX4 run as callbacks on the loop (cheap, never blocking); telemetry goes to the
Zenoh publisher's bounded drop-oldest queue (never blocking).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import enum
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.app.service.actions import MavsdkRequired, VehicleActions, VehicleStatus
from offboard.app.service.control import (
    ControlCore,
    cmd_record,
    idle_setpoint,
    ref_record,
    state_record,
)
from offboard.app.service.px4_checks import INT_PARAMS, check_px4_params
from offboard.app.service.px4_checks import PARAMS as PX4_PARAMS
from offboard.app.service.restart import FlightMarker
from offboard.app.service.sched import raise_helper_threads
from offboard.app.service.sdnotify import Notifier, watchdog_period_s
from offboard.app.service.timing import Ticker
from offboard.config.service import ServiceConfig
from offboard.core import frames, model
from offboard.core.mission import Mission, MissionRunner, Phase, plan
from offboard.core.safety import (
    Action,
    SafetyInputs,
    SafetySupervisor,
    geofence_reason,
    hold_reference,
    inside_geofence,
    landing_reference,
)
from offboard.core.types import ZERO3, State, TrajectoryPoint, Vec3
from offboard.io.flightlog import QueuedFlightLog
from offboard.io.mavlink_link import CommandError, MavlinkLink
from offboard.io.px4 import LandedState, Px4Mode

log = logging.getLogger("offboard.service")

# ground commands hold / start-mission: accepted this high above the take-off point or higher
OPERATOR_MIN_HEIGHT_M = 0.3
# pre-flight: the estimate must be fresh and at rest (below this speed) before arming, and
# a gap in the fixes at that moment (a machine stall) is waited through for this long
PREFLIGHT_MAX_SPEED_M_S = 0.2
PREFLIGHT_SETTLE_S = 5.0
# control ticks further apart than this: a gap (the process stalled). The observer resumes
# from its last estimate, the mission clock advances one period; tick jitter stays below it
GAP_S = 0.1
# after a gap the state estimate re-converges on the fixes buffered meanwhile: the disturbance
# observer holds its estimate this long, not reading that jump as a force
EST_SETTLE_S = 0.3
# PX4 lands (AUTO.LAND) but does not disarm: the vehicle at rest on the ground this long, then
# a disarm, a forced disarm; the service exits after GIVE_UP_S on the ground however it ends
GROUND_REST_SPEED_M_S = 0.1
GROUND_DISARM_AFTER_S = 3.0
GROUND_FORCE_AFTER_S = 6.0
GROUND_GIVE_UP_S = 9.0
TEARDOWN_TIMEOUT_S = 5.0

MSG_ATTITUDE_QUATERNION = 31
MSG_HIGHRES_IMU = 105
MSG_LOCAL_POSITION_NED = 32
MSG_EXTENDED_SYS_STATE = 245
# the streams the service asks PX4 for (message id -> Hz); MAVSDK may not change them
STREAM_RATES_HZ = {
    MSG_ATTITUDE_QUATERNION: 100.0,
    MSG_HIGHRES_IMU: 100.0,
    MSG_LOCAL_POSITION_NED: 50.0,
    MSG_EXTENDED_SYS_STATE: 10.0,
}


class Mode(enum.Enum):
    WAITING = "waiting"  # no setpoints
    IDLE = "idle"  # level, zero thrust: the stream PX4 needs before OFFBOARD/arming
    FLYING = "flying"  # mission (or hold) reference
    LANDING = "landing"  # companion-side descent
    PX4_LANDING = "px4-landing"  # PX4 flies AUTO.LAND: no setpoints
    TOUCHDOWN = "touchdown"  # idle stream until PX4 disarms
    DONE = "done"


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


class PreflightError(RuntimeError):
    pass


class FlightService:
    """Everything between PX4 and the mission for one flight. ``await service.run()``."""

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
    ) -> None:
        self.cfg = cfg
        self.params = cfg.vehicle
        self.clock: Callable[[], float] = clock or scaled_clock(time_scale)
        self.time_scale = time_scale
        self.link = MavlinkLink(
            cfg.link.url,
            system_id=cfg.link.system_id,
            target_system=cfg.link.target_system,
            clock=self.clock,
        )
        self.actions = VehicleActions(
            self.link,
            cfg.link.mavsdk,
            self.event,
            system_id=cfg.link.system_id,
            target_system=cfg.link.target_system,
            protected_streams=frozenset(STREAM_RATES_HZ),
            rt_priority=max(cfg.realtime_priority - 10, 0),  # below the control loop
        )
        self.px4_params: dict[str, float | None] = {}
        self.px4_status: VehicleStatus | None = None
        self._kill_task: asyncio.Future[tuple[bool, str]] | None = None
        self.core = ControlCore(cfg.vehicle, cfg.controller, cfg.observer, cfg.gains, cfg.safety)
        self.supervisor = SafetySupervisor(cfg.safety)
        self.ticker = Ticker(cfg.rate_hz, clock=self.clock, time_scale=time_scale)
        self.estimator = _make_estimator(cfg)
        self.est_ready = False
        self.t_pred = -math.inf
        self.t_fix = -math.inf
        self.last_accel_L: Vec3 = ZERO3
        self.t_vision_sent = -math.inf
        self.source_factory = source_factory
        self.source: Any = None
        self.telemetry = telemetry
        self.preflight_timeout_s = preflight_timeout_s
        self.handle_signals = handle_signals
        self.mode = Mode.WAITING
        self.runner: MissionRunner | None = None
        self.land_requested: str | None = None
        self.kill_requested = False
        self.land_t0 = math.nan
        self.land_p0: Vec3 = ZERO3
        self.yaw_hold = cfg.mission.yaw
        self.last_u_zd = 1.0
        self.done = asyncio.Event()
        self.result_reason = ""
        self.mission_completed = False
        self.events: list[tuple[float, str, str]] = []
        self.log_path = Path(log_path) if log_path is not None else None
        self.writer: QueuedFlightLog | None = None
        self.notifier = Notifier()
        self.loop_stopped_t = math.nan
        self.fix_latency: list[float] = []  # capture -> setpoint of the first tick using it (s)
        self._fix_pending_t = math.nan
        # the ground's hold / start-mission (set on the loop between two ticks, read by _tick)
        self.operator_hold: TrajectoryPoint | None = None  # frozen reference while holding
        self.mission_name = cfg.mission.name  # the mission the runner flies
        self.p_takeoff: Vec3 | None = None
        self._operator_gen = 0  # bumped by every accepted hold / start-mission
        self.took_control = False
        self._exit_task: asyncio.Future[None] | None = None
        self.signals = 0
        self._est_gap = False
        self._t_last_ctl = math.inf  # service clock of the last control tick
        self._t_est_gap = -math.inf
        self._t_est_restart = -math.inf
        self._resume_core = False
        self._last_sp: tuple[Any, float, dict[str, Any]] | None = None  # q, thrust, cmd record
        self.z_ground = 0.0  # the estimate's z where the vehicle stood before take-off
        # off where every start meets a freshly started simulated vehicle (offboard demo)
        self.marker = FlightMarker(cfg.log_dir, cfg.vehicle_id, enabled=restart_marker)

    # --- events and logging ---------------------------------------------------------------------

    def event(self, name: str, detail: str = "", level: str = "info") -> None:
        t = self.clock()
        self.events.append((t, name, detail))
        log.info("event %s: %s", name, detail)
        if self.writer is not None:
            # flushed: an event survives a crash, and whoever watches the log sees it at once
            self.writer.write({"type": "event", "t": t, "name": name, "detail": detail}, True)
        if self.telemetry is not None:
            with contextlib.suppress(Exception):
                self.telemetry.event(name, detail, level=level)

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
        """Emergency motor stop (latched): the stream stops, then a forced disarm."""
        with contextlib.suppress(RuntimeError):  # no loop running: the flag alone
            self._start_kill(reason)
        self.kill_requested = True

    async def kill(self, reason: str) -> tuple[bool, str]:
        """The ground station's ``kill``: stop the setpoint stream and force-disarm now
        (MAV_CMD_COMPONENT_ARM_DISARM param2 21196: motors off, in the air too). Returns
        (motors stopped, how). The service never arms again after it."""
        return await asyncio.shield(self._start_kill(reason))

    def _start_kill(self, reason: str) -> asyncio.Future[tuple[bool, str]]:
        if self._kill_task is None:
            self.kill_requested = True
            self.event("kill-request", reason, level="error")
            self._kill_task = asyncio.ensure_future(self._kill_motors())
        return self._kill_task

    async def _kill_motors(self) -> tuple[bool, str]:
        self.mode = Mode.DONE  # not one more setpoint
        if not self.armed():
            self.result_reason = self.result_reason or "killed"
            self.event("killed", "not armed: motors already stopped", level="error")
            return True, "not armed: motors already stopped"
        via = ""
        for attempt in range(3):
            try:
                if attempt == 0:
                    via = await self.actions.kill()
                else:  # PX4 still armed: straight through pymavlink
                    await self.link.disarm(force=True)
                    via = "pymavlink"
            except Exception as exc:  # refused (CommandError), or anything else: try again
                self.event("kill", f"forced disarm failed: {exc}", level="error")
            else:
                t_end = self.clock() + 1.0
                while self.armed() and self.clock() < t_end:  # noqa: ASYNC110 (PX4's heartbeat)
                    await asyncio.sleep(0.02)
                if not self.armed():
                    break
        self.result_reason = self.result_reason or "killed"
        if self.armed():
            self.event(
                "killed",
                "PX4 still armed after the kill: stream stopped, PX4's failsafe takes over",
                level="error",
            )
            return False, "PX4 still armed (stream stopped: PX4's failsafe takes over)"
        self.event("killed", f"motors stopped (forced disarm through {via})", level="error")
        return True, f"motors stopped (through {via})"

    # --- ground commands: operator hold and start-mission (on the loop, never in _tick) --------

    def operator_refusal(self) -> str | None:
        """Why ``hold`` / ``start-mission`` cannot be accepted now; None when they can: flying
        a mission (or holding) in the air, not landing, not killed."""
        if self.kill_requested:
            return "killed"
        if self.land_requested is not None:
            return f"landing ({self.land_requested})"
        if self.supervisor.action >= Action.LAND:
            return f"landing (safety: {self.supervisor.last_reason})"
        if self.mode != Mode.FLYING:
            return {
                Mode.WAITING: "on the ground (pre-flight, not armed)",
                Mode.IDLE: "on the ground (arming, not flying yet)",
                Mode.LANDING: "landing",
                Mode.PX4_LANDING: "landing (PX4 lands)",
                Mode.TOUCHDOWN: "landed",
                Mode.DONE: "the flight is over",
            }[self.mode]
        r = self.runner
        if r is None or r.finished or r.aborted:
            return "landing (the mission is over)"
        if self.operator_hold is not None:
            return None
        if r.phase.kind == "landing":
            return "landing (the mission's landing phase)"
        z0 = self.p_takeoff[2] if self.p_takeoff is not None else 0.0
        height = self.state_at(self.clock()).p_L[2] - z0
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
        why = self.operator_refusal()
        if why is not None:
            return False, why
        if self.operator_hold is not None:
            return True, f"already holding at {fmt_p(self.operator_hold.p)}"
        assert self.runner is not None
        ph, t_ph = self.runner.phase, self.runner.t_phase
        ref = hold_reference(self.state_at(self.clock()).p_L, self.yaw_hold, self.cfg.safety)
        self.operator_hold = ref
        self._operator_gen += 1
        where = f"holding at {fmt_p(ref.p)}"
        self.event(
            "operator-hold",
            f"{where}, yaw {math.degrees(ref.yaw):.0f} deg; {self.mission_name} paused in "
            f"{ph.name} at {t_ph:.1f}/{ph.duration_s:.1f} s ({who})",
        )
        return True, where

    def mission_start_point(self) -> tuple[Vec3, float, int] | str:
        """Where a ``start-mission`` would start (position, yaw, generation), or why not: the
        hold point while holding, the present position otherwise."""
        why = self.operator_refusal()
        if why is not None:
            return why
        if self.operator_hold is not None:
            return self.operator_hold.p, self.operator_hold.yaw, self._operator_gen
        return self.state_at(self.clock()).p_L, self.yaw_hold, self._operator_gen

    def start_mission(
        self, mission: Mission, phases: tuple[Phase, ...], start: Vec3, gen: int, who: str
    ) -> tuple[bool, str]:
        """Hand the runner of ``phases`` (planned from ``start`` by
        :meth:`mission_start_point`'s generation ``gen``) to the loop: one assignment between
        two ticks, the hold released in the same step."""
        why = self.operator_refusal()
        if why is not None:
            return False, why
        if gen != self._operator_gen:
            return False, "another hold / start-mission came first; send it again"
        if self.operator_hold is None:  # flying on: the start point must still be here
            d = math.dist(self.state_at(self.clock()).p_L, start)
            if d > 0.1:
                return False, f"the vehicle moved {d:.2f} m while the mission loaded; send again"
        self.runner = MissionRunner(phases)
        self.operator_hold = None
        self.mission_name = mission.name
        self._operator_gen += 1
        total = sum(ph.duration_s for ph in phases)
        how = f"flying {mission.name} from {fmt_p(start)} ({len(phases)} phases, {total:.1f} s)"
        self.event("mission-start", f"{how}: {', '.join(ph.name for ph in phases)} ({who})")
        return True, how

    # --- estimator feed (callbacks on the loop) -------------------------------------------------

    def attitude_L(self) -> tuple[Vec3, Vec3]:
        """(euler, euler_rate) in L/FLU from PX4's ATTITUDE_QUATERNION."""
        att = self.link.attitude.value
        if att is None:
            return ZERO3, ZERO3
        euler = frames.euler_from_quat(frames.quat_ned_to_lab(att.q_ned_frd))
        omega = frames.frd_to_flu(att.rates_frd)
        try:
            rate = model.euler_rates_from_body(euler, omega)
        except ZeroDivisionError:
            rate = ZERO3
        return euler, rate

    def _on_msg(self, msg: Any, t: float) -> None:
        if msg.get_type() != "HIGHRES_IMU":
            return
        imu = self.link.imu.value
        if imu is None:
            return
        euler, _ = self.attitude_L()
        f_B = frames.frd_to_flu(imu.accel_frd)
        a = frames.apply(frames.rotation_from_euler(euler), f_B)
        accel_L = (a[0], a[1], a[2] - self.params.gravity_m_s2)
        if not all(math.isfinite(c) for c in accel_L):
            return
        self.last_accel_L = accel_L
        if self.est_ready and t > self.t_pred:
            stall = self.cfg.safety.max_stall_s
            # the service itself stalled (no control tick either), not a late vehicle
            if t - self.t_pred > stall and t - self._t_last_ctl > stall and not self._est_gap:
                self._start_est_gap(t)
            elif not self._est_gap:
                self.estimator.predict_imu(t, accel_L)
                self.t_pred = t
        if self.writer is not None:
            self.writer.write(
                {
                    "type": "imu",
                    "t": t,
                    "accel_b": f_B,
                    "gyro_b": frames.frd_to_flu(imu.gyro_frd),
                    "euler": euler,
                }
            )

    def on_fix(self, t_capture: float, p_L: Vec3, t_received: float | None = None) -> None:
        """A camera (or PX4) position fix, captured at t_capture on the service clock; the frame
        reached the companion at t_received."""
        if self.done.is_set() or not all(math.isfinite(c) for c in p_L):
            return
        ok = True
        if not self.est_ready or self._est_gap:
            if self._est_gap:
                self.event("estimator", "restarted at a fix after a gap in the IMU samples")
            self.estimator.reset(t_capture, p_L)
            self.est_ready = True
            if self._est_gap:  # the observer holds its estimate while the new one converges
                self._t_est_restart = self.clock()
            self._est_gap = False
            self.t_pred = t_capture
        else:
            if t_capture > self.t_pred:
                self.estimator.predict_imu(t_capture, self.last_accel_L)
                self.t_pred = t_capture
            ok = bool(self.estimator.update_position(t_capture, p_L))
        if ok:
            self.t_fix = max(self.t_fix, t_capture)
            self._fix_pending_t = t_capture if t_received is None else t_received
        if self.writer is not None:
            self.writer.write(
                {"type": "vision", "t": self.clock(), "t_capture": t_capture, "p_L": p_L, "ok": ok}
            )
        self._forward_vision(t_capture, p_L)

    def _forward_vision(self, t_capture: float, p_L: Vec3) -> None:
        lk = self.cfg.link
        if lk.vision_message == "none" or self.cfg.camera.source == "px4":
            return
        if t_capture - self.t_vision_sent < 0.9 / lk.vision_rate_hz:
            return
        self.t_vision_sent = t_capture
        t_us = int(t_capture * 1e6)
        p_ned = frames.lab_to_ned(p_L)
        var = self.cfg.camera.pos_sigma_m**2
        if lk.vision_message == "odometry":
            _p, v_est, _ = self.estimator.estimate(t_capture)
            self.link.send_odometry(
                t_us,
                p_ned,
                (math.nan, 0.0, 0.0, 0.0),
                frames.lab_to_ned(v_est),
                (var, var, var),
                (0.01, 0.01, 0.01),
            )
        else:
            self.link.send_vision_position(
                t_us, p_ned, (math.nan, math.nan, math.nan), (var, var, var), math.nan
            )

    def state_at(self, t: float) -> State:
        """The estimate at ``t``; after a gap, until the estimator restarts, the last one before
        it (never extrapolated across the gap)."""
        if self._est_gap:
            t = min(t, self.t_pred)
        p, v, _stale = self.estimator.estimate(t) if self.est_ready else (ZERO3, ZERO3, True)
        euler, rate = self.attitude_L()
        return State(p, v, euler, rate)

    def estimate_age(self, t: float) -> float:
        return t - self.t_fix

    # --- tasks ----------------------------------------------------------------------------------

    async def _heartbeat_task(self) -> None:
        while not self.done.is_set():
            self.link.send_heartbeat()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.done.wait(), 1.0)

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
        mode = self.mode
        if mode in (Mode.WAITING, Mode.DONE, Mode.PX4_LANDING):
            return
        t = self.clock()
        if mode in (Mode.IDLE, Mode.TOUCHDOWN):
            q, thr = idle_setpoint(self.yaw_hold)
            self.link.send_attitude_target(q, thr)
            if self.writer is not None:
                self.writer.write(
                    {"type": "tick", "t": t, "k": k, "mode": mode.value, "thrust_norm": thr}
                )
            return
        # ticks were missed (a stall, wherever it stopped the process: the time since the last
        # control tick tells): nothing integrates across the gap
        period = self.ticker.period
        gap = max(dt, t - self._t_last_ctl) > GAP_S
        self._t_last_ctl = t
        if gap:
            dt = period
            self._t_est_restart = t
            if t - self.t_pred > self.cfg.safety.max_stall_s and not self._est_gap:
                self._start_est_gap(t)
        if self._est_gap and self._resend_last(t, k, mode):
            return
        if t - self._t_est_restart < EST_SETTLE_S:  # the restarted estimate still converges
            self._resume_core = True
        gap, self._resume_core = self._resume_core, False
        state = self.state_at(t)
        action = self.supervisor.action
        phase = ""
        scored = False
        if mode == Mode.LANDING or action >= Action.LAND:
            if math.isnan(self.land_t0):
                self.land_t0 = t
                self.land_p0 = state.p_L
            ref = landing_reference(
                self.land_p0, self.yaw_hold, self.land_t0, t, self.cfg.safety, self.z_ground
            )
            phase = "landing"
        elif self.operator_hold is not None:  # the ground's hold: the mission clock stops
            ref, phase = self.operator_hold, "operator-hold"
        else:
            assert self.runner is not None
            step = self.runner.step(dt, state.p_L, hold=action == Action.HOLD, v_L=state.v_L)
            ref, phase, scored = step.ref, step.phase, step.scored
            if step.event:
                self.event("mission", step.event)
            if step.abort:
                self.event("mission-abort", step.abort, level="warning")
                self.request_land(step.abort, by_operator=False)
            if step.done:
                self.mission_completed = True
                self.mode = Mode.TOUCHDOWN
        self.yaw_hold = ref.yaw
        out = self.core.step(t, dt, state, ref, gap)
        self.link.send_attitude_target(out.q_ned_frd, out.thrust_norm)
        self._last_sp = (out.q_ned_frd, out.thrust_norm, cmd_record(out.limited.cmd))
        if not math.isnan(self._fix_pending_t):
            self.fix_latency.append(self.clock() - self._fix_pending_t)
            self._fix_pending_t = math.nan
        self.last_u_zd = out.raw.u_zd
        if self.writer is not None:
            att = self.link.attitude
            t_px4 = (att.value.t_boot_ms * 1e-3 + (t - att.t)) if att.value is not None else None
            self.writer.write(
                {
                    "type": "tick",
                    "t": t,
                    "t_px4": t_px4,
                    "k": k,
                    "dt": dt,
                    "gap": gap,
                    "mode": mode.value,
                    "ctl": True,
                    "phase": phase,
                    "scored": scored,
                    "action": action.name.lower(),
                    "state": state_record(state),
                    "ref": ref_record(ref),
                    "cmd": cmd_record(out.limited.cmd),
                    "raw_cmd": cmd_record(out.raw),
                    "thrust_norm": out.thrust_norm,
                    "d_hat_p": out.d_hat_p,
                }
            )
        if self.telemetry is not None:
            self._offer_telemetry(t, state, ref, out)

    def _start_est_gap(self, t: float) -> None:
        """A gap in the IMU samples (the process stalled): the estimate is not predicted across
        it; the estimator restarts at the next fix."""
        self._est_gap = True
        self._t_est_gap = t

    def _resend_last(self, t: float, k: int, mode: Mode) -> bool:
        """After a gap, until a fix restarts the estimator (at most ``hold_after_s``): the last
        setpoint sent before the gap again, nothing computed from a state not yet known. Past
        that the estimator restarts where it was, at rest, and the usual rules apply (a stale
        estimate holds, then lands). False when the tick is to be computed."""
        if self._last_sp is None or t - self._t_est_gap >= self.cfg.safety.hold_after_s:
            p, _v, _stale = self.estimator.estimate(self.t_pred)
            self.estimator.reset(t, p)
            self.t_pred = t
            self._t_est_restart = t
            self._est_gap = False
            self.event("estimator", "no fix after a gap: restarted where it was, at rest")
            return False
        q, thr, cmd = self._last_sp
        self.link.send_attitude_target(q, thr)
        if self.writer is not None:
            self.writer.write(
                {
                    "type": "tick",
                    "t": t,
                    "k": k,
                    "mode": mode.value,
                    "resent": True,
                    "cmd": cmd,
                    "thrust_norm": thr,
                }
            )
        return True

    def _offer_telemetry(self, t: float, state: State, ref: TrajectoryPoint, out: Any) -> None:
        from offboard.core.types import DisturbanceEstimate

        tel = self.telemetry
        try:
            hb = self.link.heartbeat.value
            tel.offer_state(t, state, armed=bool(hb and hb.armed), mode=self.mode.value)
            tel.offer_setpoint(t, ref, out.limited.cmd, thrust_norm=out.thrust_norm)
            tel.offer_observer(t, DisturbanceEstimate(d_p=out.d_hat_p))
        except Exception:  # telemetry never takes the loop down
            pass

    async def _guard_task(self) -> None:
        period = 0.02
        while not self.done.is_set():
            t = self.clock()
            if self.mode in (Mode.FLYING, Mode.LANDING):
                inp = SafetyInputs(
                    t=t,
                    state=self.state_at(t),
                    estimate_age_s=self.estimate_age(t),
                    overruns_recent=self.ticker.overruns_recent(),
                    late_ticks_recent=self.ticker.late_ticks_recent(),
                    longest_stall_s=self.ticker.longest_stall_recent_s(),
                    u_zd=self.last_u_zd,
                    land_requested=self.land_requested is not None,
                    land_reason=self.land_requested or "",
                    kill_requested=self.kill_requested,
                    in_flight=self.mode == Mode.FLYING,
                    z_ground=self.z_ground,
                )
                self.supervisor.assess(inp)
                for ev in self.supervisor.take_events():
                    self.event(
                        f"safety-{ev.name}",
                        ev.reason,
                        level="warning" if ev.name != "resume" else "info",
                    )
            if self.telemetry is not None:
                self._offer_health(t)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.done.wait(), period)

    def _offer_health(self, t: float) -> None:
        try:
            from offboard.io.telemetry import HealthSample

            jit_p99, jit_max = self.ticker.recent_jitter_s()
            hb = self.link.heartbeat.value
            self.telemetry.offer_health(
                HealthSample(
                    t,
                    loop_rate_hz=self.cfg.rate_hz,
                    jitter_p99_s=jit_p99,
                    jitter_max_s=jit_max,
                    overruns=self.ticker.overruns,
                    link_age_s=self.link.heartbeat.age(t),
                    vision_age_s=self.estimate_age(t),
                    armed=bool(hb and hb.armed),
                    mode=self.mode.value,
                    estimate_ok=self.estimate_age(t) < 0.3,
                )
            )
        except Exception:
            pass

    async def _notify_task(self) -> None:
        wd = watchdog_period_s()
        period = min(wd, 1.0) if wd else 1.0
        self.notifier.ready(f"flying {self.cfg.mission.name}")
        while not self.done.is_set():
            t = self.clock()
            streaming = self.mode not in (Mode.WAITING, Mode.DONE, Mode.PX4_LANDING)
            healthy = (not streaming) or (
                t - self.ticker.last_tick_t < 5 * self.ticker.period
                and self.ticker.late_ticks_recent() <= self.cfg.safety.max_late_ticks
            )
            if healthy and math.isnan(self.loop_stopped_t):
                self.notifier.watchdog()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.done.wait(), period)

    async def _status_task(self) -> None:
        """PX4's non-critical status at 2 Hz (MAVSDK's telemetry where present): a change of
        flight mode, armed or landed state goes to the flight log and the events, and so do a
        battery below 20 % and a lost local position. Nothing here may end the TaskGroup."""
        last: VehicleStatus | None = None
        battery_warned = False
        while not self.done.is_set():
            try:
                st = await asyncio.wait_for(self.actions.status(), 2.0)
                if st is not None:
                    battery_warned = self._note_status(st, last, battery_warned)
                    last = st
            except Exception as exc:  # status is never worth stopping for
                log.debug("status: %s", exc)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.done.wait(), 0.5)

    def _note_status(
        self, st: VehicleStatus, last: VehicleStatus | None, battery_warned: bool
    ) -> bool:
        self.px4_status = st
        key = (st.flight_mode, st.armed, st.landed_state)
        if last is None or key != (last.flight_mode, last.armed, last.landed_state):
            self.event(
                "px4-status",
                f"{st.flight_mode}, {'armed' if st.armed else 'disarmed'}, "
                f"{st.landed_state} ({st.via})",
            )
        if self.writer is not None and (last is None or st != last):
            self.writer.write({"type": "px4", "t": self.clock(), **dataclasses.asdict(st)})
        if st.battery_pct < 20.0 and not battery_warned:
            battery_warned = True
            self.event("battery", f"{st.battery_pct:.0f} % ({st.battery_v:.2f} V)", "warning")
        if st.local_position_ok is False and last is not None and last.local_position_ok:
            self.event("px4-health", "PX4 reports no local position", level="warning")
        return battery_warned

    # --- the flight -----------------------------------------------------------------------------

    def px4_mode(self) -> Px4Mode | None:
        hb = self.link.heartbeat.value
        if hb is None:
            return None
        return Px4Mode.from_custom_mode(hb.custom_mode)

    def armed(self) -> bool:
        hb = self.link.heartbeat.value
        return bool(hb and hb.armed)

    async def _wait(
        self, cond: Callable[[], bool], timeout_s: float, what: str | Callable[[], str]
    ) -> None:
        """Until ``cond()``; else a PreflightError naming ``what`` (a callable: formatted at
        the moment of failure, with the last values it saw)."""
        t_end = self.clock() + timeout_s

        def say() -> str:
            return what() if callable(what) else what

        while not cond():
            if self.done.is_set():
                raise PreflightError(f"pre-flight: stopped while waiting: {say()}")
            if self.kill_requested:
                raise PreflightError(f"pre-flight: killed while waiting: {say()}")
            if self.clock() > t_end:
                raise PreflightError(f"pre-flight: {say()} (waited {timeout_s:g} s)")
            await asyncio.sleep(0.02)

    async def _settle_estimate(self, timeout_s: float = PREFLIGHT_SETTLE_S) -> tuple[Vec3, float]:
        """The start position once the estimate is fresh (a fix fused within hold_after_s) and
        at rest, and how long that took after a first 0.5 s of fixes. The check used to be one
        instant: one stall of the fixes then (a fresh-clone CI run) refused a good flight."""
        await asyncio.sleep(0.5)  # let the estimator converge on a few fixes
        t0 = self.clock()
        seen: list[Any] = [ZERO3, math.nan, True]

        def settled() -> bool:
            seen[:] = self.estimator.estimate(self.clock())
            return not seen[2] and math.hypot(*seen[1]) <= PREFLIGHT_MAX_SPEED_M_S

        await self._wait(
            settled,
            timeout_s,
            lambda: (
                f"estimate not converged (speed {math.hypot(*seen[1]):.2f} m/s, stale {seen[2]})"
            ),
        )
        p = seen[0]
        return (float(p[0]), float(p[1]), float(p[2])), self.clock() - t0

    async def _preflight(self) -> Vec3:
        await self._wait(
            lambda: self.link.connected,
            self.preflight_timeout_s,
            f"no PX4 heartbeat on {self.cfg.link.url}",
        )
        self.event("link", f"PX4 heartbeat on {self.cfg.link.url}")
        try:
            await self.actions.wait_ready(min(5.0, self.preflight_timeout_s))
        except MavsdkRequired as exc:
            raise PreflightError(f"pre-flight: {exc}") from None
        await self._check_px4_params()
        for msg_id, hz in STREAM_RATES_HZ.items():
            with contextlib.suppress(CommandError):
                await self.link.request_interval(msg_id, hz)
        await self._wait(
            lambda: self.link.attitude.count > 0 and self.link.imu.count > 0,
            self.preflight_timeout_s,
            "no ATTITUDE_QUATERNION/HIGHRES_IMU from PX4",
        )
        await self._wait(
            lambda: (
                self.est_ready and self.estimate_age(self.clock()) < self.cfg.safety.hold_after_s
            ),
            self.preflight_timeout_s,
            "no fresh position fix (camera)",
        )
        p, waited = await self._settle_estimate(min(PREFLIGHT_SETTLE_S, self.preflight_timeout_s))
        if self.armed():
            raise PreflightError("pre-flight: PX4 is already armed; refusing to take over")
        lim = self.cfg.safety
        if not inside_geofence(p, lim, p[2], lim.fence_margin_m):
            raise PreflightError(
                f"pre-flight: the start {fmt_p(p)} is closer to the fence than "
                f"fence_margin_m {lim.fence_margin_m:g} m "
                f"({geofence_reason(p, lim, p[2], lim.fence_margin_m)})"
            )
        settle = f" (the estimate settled after {waited:.2f} s more)" if waited > 0.05 else ""
        self.event("preflight", f"ok: start at {tuple(round(c, 3) for c in p)}{settle}")
        return p

    async def _check_px4_params(self) -> None:
        values, via = await self.actions.get_params(PX4_PARAMS, INT_PARAMS)
        self.px4_params = values
        vision_to_px4 = self.cfg.link.vision_message != "none" and self.cfg.camera.source != "px4"
        chk = check_px4_params(values, vision_to_px4)
        self.event("px4-params", f"{chk.summary} (read through {via})")
        for w in chk.warnings:
            self.event("px4-params", w, level="warning")
        if chk.errors:
            raise PreflightError("pre-flight: " + "; ".join(chk.errors))

    async def _enter_offboard_and_arm(self) -> None:
        if self.kill_requested:
            raise PreflightError("pre-flight: killed before arming")
        if self.done.is_set():
            raise PreflightError("pre-flight: stopped before arming")
        self.mode = Mode.IDLE
        await asyncio.sleep(1.0)  # PX4 wants the stream before OFFBOARD
        for attempt in range(5):
            try:
                await self.link.set_mode(Px4Mode.OFFBOARD.main, Px4Mode.OFFBOARD.sub)
                break
            except CommandError as exc:
                if attempt == 4:
                    raise PreflightError(f"OFFBOARD refused: {exc}") from None
                await asyncio.sleep(0.3)
        via = ""
        for attempt in range(5):
            if self.kill_requested:
                raise PreflightError("pre-flight: killed before arming")
            if self.done.is_set():
                raise PreflightError("pre-flight: stopped before arming")
            if not self.took_control:
                self.took_control = True
                try:  # a restart will know a flight was on
                    self.marker.write(self.log_path)
                except OSError as exc:
                    self.event("restart-marker", f"not written: {exc}", level="warning")
            try:
                via = await self.actions.arm()
                break
            except CommandError as exc:
                if attempt == 4:
                    raise PreflightError(f"arming refused: {exc}") from None
                await asyncio.sleep(0.3)
        await self._wait(self.armed, 3.0, "PX4 does not report armed")
        self.event("armed", f"mode {self.px4_mode()} (armed through {via})")

    async def _flight_task(self) -> None:
        try:
            p0 = await self._preflight()
            self.p_takeoff = p0
            self.z_ground = p0[2]
            yaw0 = self.attitude_L()[0][2]  # take off holding the present heading
            self.runner = MissionRunner(plan(self.cfg.mission, p0, yaw0))
            self.yaw_hold = yaw0
            await self._enter_offboard_and_arm()
            self.core.reset()
            self.supervisor.reset()
            if self.writer is not None:
                self.writer.write(
                    {
                        "type": "event",
                        "t": self.clock(),
                        "name": "core-reset",
                        "detail": "",
                        "thrust_n": self.core.last_thrust_n,
                    }
                )
            self.mode = Mode.FLYING
            self.event("flying", self.cfg.mission.name)
            await self._supervise()
        except PreflightError as exc:
            self.result_reason = str(exc)
            self.event("abort", str(exc), level="error")
            if self.took_control and self.armed():  # armed by this process: bring it down
                self.mode = Mode.TOUCHDOWN  # on the ground: idle stream, then disarm
                await self._supervise()
            else:  # never took the vehicle: nothing to supervise, exit now
                self.mode = Mode.DONE
        finally:
            self.done.set()

    async def _supervise(self) -> None:
        """Watch the flight until the vehicle is down and disarmed."""
        px4_land_tried = False
        kill_tried = False
        t_touch = math.nan
        disarm_tries = 0
        t_rest = math.nan  # PX4 lands: since when the vehicle has been at rest on the ground
        while True:
            await asyncio.sleep(0.05)
            t = self.clock()
            if self.done.is_set():  # a signal left the rest to PX4
                return
            if (self.kill_requested or self.supervisor.action == Action.KILL) and not kill_tried:
                kill_tried = True
                stopped, _how = await self._start_kill(
                    self.supervisor.last_reason or "kill requested"
                )
                if stopped:
                    self.mode = Mode.DONE
                    return
                self.mode = Mode.PX4_LANDING  # still armed, no stream: watch PX4's failsafe
                px4_land_tried = True
                await self._px4_land_without_stream("a failed kill")
            if self.supervisor.action >= Action.LAND and self.mode == Mode.FLYING:
                self.mode = Mode.LANDING
                why = self.supervisor.last_reason
                if self.land_requested is None and not self.result_reason:
                    self.result_reason = why  # a fault, not an operator's request
                self.event("landing", self.land_requested or why)
            if self.mode == Mode.LANDING and not px4_land_tried:
                px4_land_tried = True
                try:
                    via = await self.actions.land()
                    self.mode = Mode.PX4_LANDING
                    self.event("px4-land", f"NAV_LAND accepted: PX4 lands (through {via})")
                except CommandError as exc:
                    self.event("px4-land", f"{exc}; landing from the companion")
            if self.mode == Mode.LANDING:
                s = self.state_at(t)
                if self.link.landed_state.value == LandedState.ON_GROUND or (
                    s.p_L[2] < 0.05 and abs(s.v_L[2]) < 0.15 and t - self.land_t0 > 1.0
                ):
                    self.mode = Mode.TOUCHDOWN
                    self.event("touchdown", "companion landing done")
            if self.mode == Mode.TOUCHDOWN:
                if math.isnan(t_touch):
                    t_touch = t
                if not self.armed():
                    self.mode = Mode.DONE
                    self.event("disarmed", "landed")
                    return
                if t - t_touch > 1.0 and disarm_tries == 0:
                    disarm_tries = 1
                    with contextlib.suppress(CommandError):
                        via = await self.actions.disarm()
                        self.event("disarm", f"disarm accepted (through {via})")
                if t - t_touch > 5.0 and disarm_tries == 1:
                    disarm_tries = 2
                    with contextlib.suppress(CommandError):
                        via = await self.actions.disarm(force=True)
                        self.event("disarm", f"forced disarm on the ground (through {via})")
                if t - t_touch > GROUND_GIVE_UP_S:
                    self._give_up("on the ground")
                    return
            if self.mode == Mode.PX4_LANDING and not self.armed():
                self.mode = Mode.DONE
                self.event("disarmed", "PX4 landed")
                return
            if self.mode == Mode.PX4_LANDING:
                # PX4's land detector may never fire (a drifting estimate): at rest on the
                # ground, disarm, then force it, then exit however it ends
                s = self.state_at(t)
                low = s.p_L[2] < self.z_ground + 0.15
                px4_ground = self.link.landed_state.value == LandedState.ON_GROUND
                if (px4_ground or low) and math.hypot(*s.v_L) < GROUND_REST_SPEED_M_S:
                    t_rest = t if math.isnan(t_rest) else t_rest
                else:
                    t_rest = math.nan
                    disarm_tries = 0
                rest = t - t_rest if not math.isnan(t_rest) else 0.0
                if rest > GROUND_DISARM_AFTER_S and disarm_tries == 0:
                    disarm_tries = 1
                    with contextlib.suppress(CommandError):
                        via = await self.actions.disarm()
                        self.event("disarm", f"PX4 landed but stayed armed: disarm ({via})")
                if rest > GROUND_FORCE_AFTER_S and disarm_tries == 1 and low:
                    disarm_tries = 2
                    with contextlib.suppress(CommandError):
                        via = await self.actions.disarm(force=True)
                        self.event("disarm", f"forced disarm on the ground (through {via})")
                if rest > GROUND_GIVE_UP_S:
                    self._give_up("at rest on the ground after PX4's landing")
                    return
            if self.mode == Mode.FLYING and self.armed() is False:
                self.mode = Mode.DONE
                self.event("disarmed", "PX4 disarmed in flight", level="error")
                self.result_reason = "PX4 disarmed in flight"
                return
            pm = self.px4_mode()
            if (
                self.mode in (Mode.FLYING, Mode.LANDING)
                and pm is not None
                and pm != Px4Mode.OFFBOARD
                and self.armed()
            ):
                # PX4 left OFFBOARD on its own (failsafe, RC): stop streaming, watch it land
                self.event(
                    "px4-mode", f"PX4 left OFFBOARD for {pm.name}; stream stopped", level="warning"
                )
                self.result_reason = self.result_reason or f"PX4 took over ({pm.name})"
                self.mode = Mode.PX4_LANDING
                if not px4_land_tried:  # PX4's failsafe may only hold: make sure it lands
                    px4_land_tried = True
                    await self._px4_land_without_stream("PX4's failsafe")

    def _give_up(self, where: str) -> None:
        self.mode = Mode.DONE
        self.event("exit", f"PX4 still armed {where}: the service exits", level="error")
        self.result_reason = self.result_reason or f"PX4 still armed {where}"

    async def _px4_land_without_stream(self, after: str) -> None:
        """Ask PX4 to land when the stream is already off; a refusal leaves PX4's failsafe."""
        try:
            via = await self.actions.land()
            self.event("px4-land", f"NAV_LAND accepted after {after} ({via})")
        except CommandError as exc:
            self.event("px4-land", f"{exc}; PX4's failsafe flies on", "warning")

    # --- run ------------------------------------------------------------------------------------

    def _open_log(self) -> None:
        if self.log_path is None:
            return
        from offboard.config.gains import gains_to_dict

        cfg = self.cfg
        # encoding and writing on a thread of its own: nothing blocking on the loop's thread
        self.writer = QueuedFlightLog(
            self.log_path,
            {
                "source": "service",
                "vehicle": dataclasses.asdict(cfg.vehicle),
                "controller": cfg.controller,
                "observer": cfg.observer,
                "gains": gains_to_dict(cfg.gains),
                "safety": dataclasses.asdict(cfg.safety),
                "rate_hz": cfg.rate_hz,
                "mission": cfg.mission.name,
                "config": str(cfg.path),
                "link": cfg.link.url,
            },
            priority=max(cfg.realtime_priority - 20, 1) if cfg.realtime_priority > 0 else 0,
        )

    async def run(self) -> FlightResult:
        loop = asyncio.get_running_loop()
        await self.link.open()
        self.link.add_listener(self._on_msg)
        self.link.add_lost_listener(self._on_link_lost)
        self._open_log()
        restart = self.marker.found()
        if restart is not None:  # never arm on a restart after an unfinished flight
            self.result_reason = f"pre-flight: {restart}"
            self.event("abort", self.result_reason, level="error")
            self.done.set()
        try:  # MAVSDK's threads start here, before the loop thread raises its priority
            await self.actions.start()
        except MavsdkRequired as exc:
            self.result_reason = f"pre-flight: {exc}"
            self.event("abort", self.result_reason, level="error")
            self.done.set()
        if self.source_factory is not None:
            self.source = self.source_factory(self)
            self.source.start(loop, self.on_fix)
        if self.handle_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self._on_signal, sig)
        self._raise_priority()
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._heartbeat_task(), name="heartbeat")
                tg.create_task(self._control_task(), name="control")
                tg.create_task(self._guard_task(), name="guard")
                tg.create_task(self._notify_task(), name="notify")
                tg.create_task(self._status_task(), name="status")
                if not self.done.is_set():
                    tg.create_task(self._flight_task(), name="flight")
        finally:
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
            if self.writer is not None:
                writer, self.writer = self.writer, None  # fixes still queued are not logged
                writer.close()
                if writer.dropped:
                    self.event("log-dropped", f"{writer.dropped} flight-log records dropped",
                               level="warning")
        st = self.ticker.stats()
        landed = not self.armed()
        return FlightResult(
            ok=landed and not self.result_reason,
            reason=self.result_reason
            or ("mission completed" if self.mission_completed else "landed"),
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
        name = signal.Signals(sig).name
        self.signals += 1
        mode = self.mode
        if mode == Mode.FLYING and self.signals == 1:
            self.request_land(f"{name}: landing before exit")
            return
        if mode in (Mode.FLYING, Mode.LANDING) and self.signals == 1:
            self.event("exit", f"{name}: exiting once landed (another signal: PX4 lands)")
            return
        if mode in (Mode.FLYING, Mode.LANDING):
            self.event("exit", f"{name} again: PX4 lands (NAV_LAND), the service exits")
            self.mode = Mode.PX4_LANDING  # not one more setpoint
            self._exit_task = asyncio.ensure_future(self._px4_land_without_stream(name))
            self._exit_task.add_done_callback(lambda _t: self.done.set())
            return
        if mode in (Mode.IDLE, Mode.TOUCHDOWN) and self.armed():  # on the ground: disarm first
            self.event("exit", f"{name} while armed on the ground: disarming")
            self.mode = Mode.TOUCHDOWN
            self._exit_task = asyncio.ensure_future(self._disarm_then_exit())
            return
        self.event(
            "exit", f"{name} in {mode.value}" + (" (PX4 lands)" if mode == Mode.PX4_LANDING else "")
        )
        self.mode = Mode.DONE
        self.done.set()

    async def _disarm_then_exit(self) -> None:
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self.actions.disarm(), 3.0)
        if self.armed():
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.actions.disarm(force=True), 3.0)
        self.mode = Mode.DONE
        self.done.set()


def fmt_p(p: Vec3) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in p) + ") m"


def scaled_clock(scale: float) -> Callable[[], float]:
    """A monotonic clock running ``scale`` times faster than the wall (sped-up simulation)."""
    if scale == 1.0:
        return time.monotonic
    t0 = time.monotonic()

    def clock() -> float:
        return t0 + (time.monotonic() - t0) * scale

    return clock


def _make_estimator(cfg: ServiceConfig) -> Any:
    from vision.estimator import (
        ConstantVelocityEstimator,
        CvKalmanSpec,
        ImuKalmanEstimator,
        ImuKalmanSpec,
    )

    sigma = cfg.camera.pos_sigma_m
    stale = cfg.safety.hold_after_s
    if cfg.estimator == "cv":
        return ConstantVelocityEstimator(CvKalmanSpec(pos_sigma_m=sigma, stale_after_s=stale))
    return ImuKalmanEstimator(ImuKalmanSpec(pos_sigma_m=sigma, stale_after_s=stale))
