"""Sensing models of the simulator that go through the vision estimator (``--sensing``).

``NoisySensing``: a camera fix of the true position every 1/``camera_rate_hz`` s with
``pos_sigma_m`` white noise, delivered ``latency_s`` later (dropped with ``dropout_prob``);
PX4-like IMU samples at ``imu_rate_hz``: specific force ``f_B = R^T (a_L + g e_z) + b_B + n``
(``accel_bias_m_s2``, ``accel_sigma_m_s2``), rotated back into L with the *measured* attitude
(eq. 3.1: the true one plus ``att_sigma_rad`` noise), gravity removed; all fused by the estimator
``spec.estimator`` ("imu" or "cv", :mod:`vision.estimator`). Attitude and Euler rates reach the
controller with ``att_sigma_rad`` / ``rate_sigma_rad_s`` white noise.

``KinectSensing``: the same, but each camera fix comes from a rendered synthetic Kinect v2
frame of the true pose (marker ``marker_offset_B`` above the centre of mass), the colour-blob
detector, depth, deprojection and T_LC; the marker offset is removed with the measured attitude.

Metrics (merged into ``offboard sim --json``): est_pos_rms_m, est_vel_rms_m_s, est_pos_max_m,
est_vel_max_m_s (estimate minus truth at every control query), detection_rate (camera fixes
delivered / frames), meas_pos_rms_m (fix error), gated, stale_fraction, and for the Kinect
vision_ms_mean (render + detect time per frame, wall clock).
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import ClassVar

import numpy as np

from offboard.core.frames import apply, rotation_from_euler, transpose
from offboard.core.model import State12
from offboard.core.types import SensingSpec, State, Vec3, VehicleParams
from offboard.sim.sensing import Sensing
from vision.estimator import (
    ConstantVelocityEstimator,
    ImuKalmanEstimator,
    accel_lab_from_specific_force,
    make_estimator,
)


class NoisySensing:
    """Camera + IMU noise model fused by the vision estimator (see the module docstring)."""

    name: str = "noisy"

    def __init__(self, spec: SensingSpec, params: VehicleParams) -> None:
        if spec.camera_rate_hz <= 0 or spec.imu_rate_hz <= 0:
            raise ValueError("sensing: camera_rate_hz and imu_rate_hz must be > 0")
        self.spec = spec
        self.params = params
        self.estimator: ImuKalmanEstimator | ConstantVelocityEstimator = make_estimator(
            spec.estimator, self._fix_sigma()
        )
        self.rng = np.random.default_rng(0)
        self._x: State12 = (0.0,) * 12
        self._pending: deque[tuple[float, float, Vec3]] = deque()
        self._next_imu = 0.0
        self._next_cam = 0.0
        self._reset_counters()

    def _fix_sigma(self) -> float:
        return self.spec.pos_sigma_m

    def _reset_counters(self) -> None:
        self._n_frames = 0
        self._n_fixes = 0
        self._meas_se = 0.0
        self._n_q = 0
        self._pos_se = 0.0
        self._vel_se = 0.0
        self._pos_max = 0.0
        self._vel_max = 0.0
        self._n_stale = 0

    # --- Sensing protocol -------------------------------------------------------------------

    def reset(self, seed: int, t0: float, x0: State12) -> None:
        self.rng = np.random.default_rng(seed)
        self._x = tuple(x0)
        t_start = t0 - self.spec.warmup_s
        self.estimator.reset(t_start, (x0[0], x0[1], x0[2]), (x0[3], x0[4], x0[5]))
        self._pending.clear()
        self._next_imu = t_start
        self._next_cam = t_start
        self._reset_camera(seed)
        self._warm_up(t_start, t0, x0)
        self._reset_counters()

    def _warm_up(self, t_start: float, t0: float, x0: State12) -> None:
        """Fuse IMU samples and camera fixes from ``t_start`` to ``t0`` of the vehicle arriving
        at ``x0`` with its velocity and attitude held (hovering, for the scenarios). Started
        cold, the filter's first corrections (large P, bias unknown) step the velocity estimate,
        the virtual attitude and its filtered derivatives, and the rotors saturate in the first
        0.5 s: an artefact of the simulation, not of a flight."""
        dt = 1.0 / self.spec.imu_rate_hz
        n = int(round((t0 - t_start) / dt))
        vx, vy, vz = x0[3], x0[4], x0[5]
        for k in range(n):
            t = t_start + k * dt
            back = t - t0
            x = (x0[0] + vx * back, x0[1] + vy * back, x0[2] + vz * back, *x0[3:])
            self.step(t, x, (0.0, 0.0, 0.0))

    def step(self, t: float, x: State12, accel_L: Vec3) -> None:
        self._x = x
        s = self.spec
        while t >= self._next_imu - 1e-9:
            self.estimator.predict_imu(t, self._imu_accel_L(x, accel_L))
            self._next_imu += 1.0 / s.imu_rate_hz
        if t >= self._next_cam - 1e-9:
            self._next_cam += 1.0 / s.camera_rate_hz
            self._n_frames += 1
            if not (s.dropout_prob > 0 and self.rng.random() < s.dropout_prob):
                fix = self._camera_fix(t, x)
                if fix is not None:
                    self._n_fixes += 1
                    e = (fix[0] - x[0], fix[1] - x[1], fix[2] - x[2])
                    self._meas_se += e[0] ** 2 + e[1] ** 2 + e[2] ** 2
                    self._pending.append((t + s.latency_s, t, fix))
        while self._pending and self._pending[0][0] <= t + 1e-9:
            _, t_c, p = self._pending.popleft()
            self.estimator.update_position(t_c, p)

    def state(self, t: float) -> State:
        x = self._x
        p, v, stale = self.estimator.estimate(t)
        s = self.spec
        ep = (p[0] - x[0]) ** 2 + (p[1] - x[1]) ** 2 + (p[2] - x[2]) ** 2
        ev = (v[0] - x[3]) ** 2 + (v[1] - x[4]) ** 2 + (v[2] - x[5]) ** 2
        self._n_q += 1
        self._pos_se += ep
        self._vel_se += ev
        self._pos_max = max(self._pos_max, ep)
        self._vel_max = max(self._vel_max, ev)
        self._n_stale += int(stale)
        n = self.rng.normal(0.0, 1.0, 6)
        euler = (x[6] + s.att_sigma_rad * n[0], x[7] + s.att_sigma_rad * n[1],
                 x[8] + s.att_sigma_rad * n[2])
        rates = (x[9] + s.rate_sigma_rad_s * n[3], x[10] + s.rate_sigma_rad_s * n[4],
                 x[11] + s.rate_sigma_rad_s * n[5])
        return State(p_L=p, v_L=v, euler=euler, euler_rate=rates)

    def metrics(self) -> dict[str, float]:
        nq = max(self._n_q, 1)
        st = self.estimator.stats
        return {
            "est_pos_rms_m": math.sqrt(self._pos_se / nq),
            "est_vel_rms_m_s": math.sqrt(self._vel_se / nq),
            "est_pos_max_m": math.sqrt(self._pos_max),
            "est_vel_max_m_s": math.sqrt(self._vel_max),
            "detection_rate": self._n_fixes / max(self._n_frames, 1),
            "meas_pos_rms_m": math.sqrt(self._meas_se / max(self._n_fixes, 1)),
            "gated": float(st.gated),
            "reacquired": float(st.reacquired),
            "stale_fraction": self._n_stale / nq,
        }

    # --- models -----------------------------------------------------------------------------

    def _measured_euler(self, x: State12) -> Vec3:
        a = self.spec.att_sigma_rad
        n = self.rng.normal(0.0, a, 3) if a > 0 else np.zeros(3)
        return (x[6] + float(n[0]), x[7] + float(n[1]), x[8] + float(n[2]))

    def _imu_accel_L(self, x: State12, accel_L: Vec3) -> Vec3:
        """One PX4-like accelerometer sample turned into a lab acceleration (what the flight
        service does with HIGHRES_IMU): f_B = R^T (a_L + g e_z) + b + n, then R_meas f_B - g e_z."""
        s, g = self.spec, self.params.gravity_m_s2
        R = rotation_from_euler((x[6], x[7], x[8]))
        f = apply(transpose(R), (accel_L[0], accel_L[1], accel_L[2] + g))
        n = self.rng.normal(0.0, s.accel_sigma_m_s2, 3)
        b = s.accel_bias_m_s2
        f_meas = (f[0] + b[0] + float(n[0]), f[1] + b[1] + float(n[1]), f[2] + b[2] + float(n[2]))
        return accel_lab_from_specific_force(f_meas, self._measured_euler(x), g)

    def _reset_camera(self, seed: int) -> None:
        return None

    def _camera_fix(self, t: float, x: State12) -> Vec3 | None:
        sg = self.spec.pos_sigma_m
        n = self.rng.normal(0.0, sg, 3)
        return (x[0] + float(n[0]), x[1] + float(n[1]), x[2] + float(n[2]))


class KinectSensing(NoisySensing):
    """Camera fixes from rendered synthetic Kinect frames and the blob detector."""

    name: str = "kinect"
    marker_offset_B: ClassVar[Vec3] = (0.0, 0.0, 0.07)

    def __init__(self, spec: SensingSpec, params: VehicleParams) -> None:
        super().__init__(spec, params)
        from vision.camera import load_extrinsic, load_rig
        from vision.detect import DetectorSpec, MarkerTracker
        from vision.synthetic import SceneSpec, SyntheticKinect

        self.rig = load_rig()
        self.T_LC = load_extrinsic().T_LC
        self.scene = SceneSpec()
        self.camera = SyntheticKinect(self.rig, self.T_LC, self.scene, seed=0)
        self.tracker = MarkerTracker(
            self.rig, self.T_LC, DetectorSpec(marker_radius_m=self.scene.marker_radius_m)
        )

    def _fix_sigma(self) -> float:
        return self.spec.pos_sigma_m

    def _reset_camera(self, seed: int) -> None:
        self.camera.rng = np.random.default_rng(seed + 1)
        self.camera.seq = 0
        self.tracker.reset()

    def _reset_counters(self) -> None:
        super()._reset_counters()
        self._vision_s = 0.0
        self._reasons: dict[str, int] = {}

    def _camera_fix(self, t: float, x: State12) -> Vec3 | None:
        R = rotation_from_euler((x[6], x[7], x[8]))
        off = apply(R, self.marker_offset_B)
        p_marker = np.array([x[0] + off[0], x[1] + off[1], x[2] + off[2]])
        v = np.array([x[3], x[4], x[5]])
        w0 = time.perf_counter()
        frame = self.camera.render(t, p_marker, v)
        p_est, _, _ = self.estimator.estimate(t)
        pred = np.array(p_est) + np.array(off)
        det = self.tracker.process(frame, pred)
        self._vision_s += time.perf_counter() - w0
        if not det.ok or det.p_L is None:
            key = det.reason.split(":")[0]
            self._reasons[key] = self._reasons.get(key, 0) + 1
            return None
        off_m = apply(rotation_from_euler(self._measured_euler(x)), self.marker_offset_B)
        return (det.p_L[0] - off_m[0], det.p_L[1] - off_m[1], det.p_L[2] - off_m[2])

    def metrics(self) -> dict[str, float]:
        m = super().metrics()
        m["vision_ms_mean"] = 1000.0 * self._vision_s / max(self._n_frames, 1)
        return m




def _conforms(a: NoisySensing, b: KinectSensing) -> list[Sensing]:
    """Static check (mypy): both models implement the simulator's sensing protocol."""
    return [a, b]


__all__ = ["KinectSensing", "NoisySensing"]
