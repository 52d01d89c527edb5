"""A small EKF2-like estimator for the simulated vehicle: external vision (VISION_POSITION_ESTIMATE
or ODOMETRY) fused with the accelerometer, on a delayed time horizon as EKF2 does.

Per axis (lab frame) a two-state Kalman filter x = (p, v), driven by the measured acceleration
(specific force rotated to the lab, gravity removed) as its process input:

    predict:  x <- F x + B a,  F = [[1, dt], [0, 1]],  B = [dt^2/2, dt],  P <- F P F^T + Q
    update:   K = P H^T (H P H^T + R)^-1,  x <- x + K (z - H x),  P <- (I - K H) P

A measurement taken at t_m = t_stamp - EKF2_EV_DELAY is fused at its own time: the filter rolls
back to the buffered state at t_m, fuses, and re-propagates the stored IMU samples to now (EKF2's
delayed horizon plus output predictor, done exactly).
"""

from __future__ import annotations

import math
from collections import deque

from offboard.core.types import Vec3

_Axis = tuple[float, float, float, float, float]  # p, v, P00, P01, P11


def _predict(s: _Axis, a: float, dt: float, q_acc: float) -> _Axis:
    p, v, p00, p01, p11 = s
    p = p + v * dt + 0.5 * a * dt * dt
    v = v + a * dt
    # P <- F P F^T + Q (Q from white acceleration noise q_acc^2)
    n00 = p00 + 2.0 * dt * p01 + dt * dt * p11
    n01 = p01 + dt * p11
    n11 = p11
    qa = q_acc * q_acc
    n00 += qa * dt**4 / 4.0
    n01 += qa * dt**3 / 2.0
    n11 += qa * dt * dt
    return (p, v, n00, n01, n11)


def _update_pos(s: _Axis, z: float, r: float) -> _Axis:
    p, v, p00, p01, p11 = s
    k_s = p00 + r
    k0, k1 = p00 / k_s, p01 / k_s
    y = z - p
    return (p + k0 * y, v + k1 * y, (1 - k0) * p00, (1 - k0) * p01, p11 - k1 * p01)


def _update_vel(s: _Axis, z: float, r: float) -> _Axis:
    p, v, p00, p01, p11 = s
    k_s = p11 + r
    k0, k1 = p01 / k_s, p11 / k_s
    y = z - v
    return (p + k0 * y, v + k1 * y, p00 - k0 * p01, p01 - k0 * p11, (1 - k1) * p11)


class EvEstimator:
    """Vision + IMU position/velocity estimate (lab frame)."""

    def __init__(self, horizon_s: float = 0.5, q_acc: float = 0.5, reset_after: int = 10) -> None:
        self.horizon_s = horizon_s
        self.q_acc = q_acc
        self.reset_after = reset_after
        self.reset(0.0, (0.0, 0.0, 0.0))

    def reset(self, t: float, p: Vec3, v: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self.t = t
        self.x: list[_Axis] = [(p[i], v[i], 1.0, 0.0, 1.0) for i in range(3)]
        # history: (t_after, state after the step, accel used, dt)
        self._hist: deque[tuple[float, list[_Axis], Vec3, float]] = deque()
        self.t_last_fused = -math.inf
        self.fused = 0
        self.rejected = 0
        self.resets = 0
        self._gate_fails = 0
        self.initialised = False

    def _reset_to(self, p: Vec3, v: Vec3 | None) -> None:
        vel = v if v is not None else self.estimate()[1]
        self.x = [(p[i], vel[i], 0.01, 0.0, self.x[i][4]) for i in range(3)]
        self._hist.clear()
        self.resets += 1
        self._gate_fails = 0
        self.t_last_fused = self.t

    def predict(self, t: float, accel_L: Vec3) -> None:
        dt = t - self.t
        if dt <= 0.0:
            return
        before = list(self.x)
        self.x = [_predict(self.x[i], accel_L[i], dt, self.q_acc) for i in range(3)]
        self._hist.append((self.t, before, accel_L, dt))
        self.t = t
        while self._hist and self._hist[0][0] < t - self.horizon_s:
            self._hist.popleft()

    def fuse(
        self,
        t_meas: float,
        p: Vec3 | None,
        pos_var: Vec3,
        v: Vec3 | None = None,
        vel_var: Vec3 = (0.01, 0.01, 0.01),
        axes: tuple[bool, bool, bool] = (True, True, True),
    ) -> bool:
        """Fuse a position (and optionally velocity) measured at t_meas; False if rejected."""
        vals = [*(p or ()), *(v or ())]
        if not all(math.isfinite(c) for c in vals) or (p is None and v is None):
            self.rejected += 1
            return False
        if not self.initialised and p is not None:
            self.reset(self.t, p, v or (0.0, 0.0, 0.0))
            self.initialised = True
            self.t_last_fused = self.t
            self.fused += 1
            return True
        if t_meas > self.t:
            t_meas = self.t
        oldest = self._hist[0][0] if self._hist else self.t
        if t_meas < oldest - 1e-9:  # older than the delayed horizon: useless, as in EKF2
            self.rejected += 1
            return False
        # roll back to the buffered state at t_meas
        k = None
        for j, (t0, _x, _a, _dt) in enumerate(self._hist):
            if t0 >= t_meas:
                k = j
                break
        replay: list[tuple[float, list[_Axis], Vec3, float]] = []
        if k is not None:
            x = list(self._hist[k][1])
            replay = list(self._hist)[k:]
        else:
            x = list(self.x)
        for i in range(3):
            if not axes[i]:
                continue
            s = x[i]
            if p is not None:
                # innovation gate (5 sigma)
                innov = p[i] - s[0]
                if innov * innov > 25.0 * (s[2] + pos_var[i]) and s[2] < 1.0:
                    self.rejected += 1
                    self._gate_fails += 1
                    if self._gate_fails < self.reset_after:
                        return False
                    # EKF2 resets to the vision position after repeated rejections
                    self._reset_to(p, v)
                    return True
                s = _update_pos(s, p[i], max(pos_var[i], 1e-8))
            if v is not None:
                s = _update_vel(s, v[i], max(vel_var[i], 1e-8))
            x[i] = s
        # re-propagate the stored IMU samples
        new_hist: deque[tuple[float, list[_Axis], Vec3, float]] = deque(
            list(self._hist)[: k if k is not None else len(self._hist)]
        )
        for t0, _x, a, dt in replay:
            new_hist.append((t0, list(x), a, dt))
            x = [_predict(x[i], a[i], dt, self.q_acc) for i in range(3)]
        self._hist = new_hist
        self.x = x
        self.t_last_fused = self.t
        self.fused += 1
        self._gate_fails = 0
        return True

    def estimate(self) -> tuple[Vec3, Vec3]:
        x = self.x
        return (x[0][0], x[1][0], x[2][0]), (x[0][1], x[1][1], x[2][1])

    def variance(self) -> tuple[Vec3, Vec3]:
        x = self.x
        return (x[0][2], x[1][2], x[2][2]), (x[0][4], x[1][4], x[2][4])
