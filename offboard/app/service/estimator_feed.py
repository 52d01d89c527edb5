"""The estimator's feed, as callbacks on the loop (cheap, never blocking): PX4's IMU predicts,
position fixes correct, fixes go on to PX4 (VISION_POSITION_ESTIMATE or ODOMETRY), and a gap
in the IMU samples (the process stalled) is never predicted across."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from offboard.app.service.link import VehicleLink
from offboard.app.service.recorder import Recorder
from offboard.config.service import ServiceConfig
from offboard.core import frames, model
from offboard.core.types import ZERO3, State, Vec3


class EstimatorFeed:
    """The state estimate of one flight. ``stopped()``: the flight is over (fixes ignored)."""

    def __init__(
        self,
        cfg: ServiceConfig,
        link: VehicleLink,
        clock: Callable[[], float],
        recorder: Recorder,
        stopped: Callable[[], bool] = lambda: False,
    ) -> None:
        self.cfg = cfg
        self.link = link
        self.clock = clock
        self.rec = recorder
        self.stopped = stopped
        self.estimator = make_estimator(cfg)
        self.ready = False
        self.t_pred = -math.inf  # the estimate is predicted up to here
        self.t_fix = -math.inf  # the newest fix fused
        self.last_accel_L: Vec3 = ZERO3
        self.t_vision_sent = -math.inf
        self.gap = False  # the IMU samples stopped (a stall): restart at the next fix
        self.t_gap = -math.inf
        self.t_restart = -math.inf  # the estimator restarted here (the observer waits)
        self.t_last_ctl = math.inf  # service clock of the last control tick
        self.fix_latency: list[float] = []  # capture -> setpoint of the first tick using it (s)
        self.fix_pending_t = math.nan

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

    def on_msg(self, msg: Any, t: float) -> None:
        """Every message from PX4: a HIGHRES_IMU predicts the estimate."""
        if msg.get_type() != "HIGHRES_IMU":
            return
        imu = self.link.imu.value
        if imu is None:
            return
        euler, _ = self.attitude_L()
        f_B = frames.frd_to_flu(imu.accel_frd)
        a = frames.apply(frames.rotation_from_euler(euler), f_B)
        accel_L = (a[0], a[1], a[2] - self.cfg.vehicle.gravity_m_s2)
        if not all(math.isfinite(c) for c in accel_L):
            return
        self.last_accel_L = accel_L
        if self.ready and t > self.t_pred:
            stall = self.cfg.safety.max_stall_s
            # the service itself stalled (no control tick either), not a late vehicle
            if t - self.t_pred > stall and t - self.t_last_ctl > stall and not self.gap:
                self.start_gap(t)
            elif not self.gap:
                self.estimator.predict_imu(t, accel_L)
                self.t_pred = t
        if self.rec.logging:
            gyro = frames.frd_to_flu(imu.gyro_frd)
            self.rec.write({"type": "imu", "t": t, "accel_b": f_B, "gyro_b": gyro, "euler": euler})

    def on_fix(self, t_capture: float, p_L: Vec3, t_received: float | None = None) -> None:
        """A camera (or PX4) position fix, captured at t_capture on the service clock; the frame
        reached the companion at t_received."""
        if self.stopped() or not all(math.isfinite(c) for c in p_L):
            return
        ok = True
        if not self.ready or self.gap:
            if self.gap:
                self.rec.event("estimator", "restarted at a fix after a gap in the IMU samples")
                self.t_restart = self.clock()  # the observer holds while the new one converges
            self.estimator.reset(t_capture, p_L)
            self.ready = True
            self.gap = False
            self.t_pred = t_capture
        else:
            if t_capture > self.t_pred:
                self.estimator.predict_imu(t_capture, self.last_accel_L)
                self.t_pred = t_capture
            ok = bool(self.estimator.update_position(t_capture, p_L))
        if ok:
            self.t_fix = max(self.t_fix, t_capture)
            self.fix_pending_t = t_capture if t_received is None else t_received
        if self.rec.logging:
            t = self.clock()
            self.rec.write({"type": "vision", "t": t, "t_capture": t_capture, "p_L": p_L, "ok": ok})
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
            q_unknown = (math.nan, 0.0, 0.0, 0.0)
            v_ned = frames.lab_to_ned(v_est)
            self.link.send_odometry(
                t_us, p_ned, q_unknown, v_ned, (var, var, var), (0.01, 0.01, 0.01)
            )
        else:
            nan3 = (math.nan, math.nan, math.nan)
            self.link.send_vision_position(t_us, p_ned, nan3, (var, var, var), math.nan)

    def state_at(self, t: float) -> State:
        """The estimate at ``t``; after a gap, until the estimator restarts, the last one before
        it (never extrapolated across the gap)."""
        if self.gap:
            t = min(t, self.t_pred)
        p, v, _stale = self.estimator.estimate(t) if self.ready else (ZERO3, ZERO3, True)
        euler, rate = self.attitude_L()
        return State(p, v, euler, rate)

    def estimate_age(self, t: float) -> float:
        return t - self.t_fix

    def start_gap(self, t: float) -> None:
        """A gap in the IMU samples (the process stalled): the estimate is not predicted across
        it; the estimator restarts at the next fix."""
        self.gap = True
        self.t_gap = t

    def restart_at_rest(self, t: float) -> None:
        """No fix came after a gap: restart where the estimate was, at rest."""
        p, _v, _stale = self.estimator.estimate(self.t_pred)
        self.estimator.reset(t, p)
        self.t_pred = t
        self.t_restart = t
        self.gap = False
        self.rec.event("estimator", "no fix after a gap: restarted where it was, at rest")

    def setpoint_sent(self) -> None:
        """A computed setpoint left: the camera-to-setpoint latency of the fix it used."""
        if not math.isnan(self.fix_pending_t):
            self.fix_latency.append(self.clock() - self.fix_pending_t)
            self.fix_pending_t = math.nan


def make_estimator(cfg: ServiceConfig) -> Any:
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
