"""Position and velocity of the drone in the lab frame from camera fixes (and the IMU).

Two implementations of :class:`offboard.core.estimation.PositionEstimator`, both built on
filterpy's ``KalmanFilter`` and both pure (every call carries its time; no clocks):

``ImuKalmanEstimator``
    State ``x = [p_L, v_L, b_L]`` (position, velocity, accelerometer bias in L). The measured
    acceleration ``a_m`` (PX4 specific force rotated into L by the attitude, gravity removed: see
    :func:`accel_lab_from_specific_force`) is the process input::

        p+ = p + dt v + dt^2/2 (a_m - b)        v+ = v + dt (a_m - b)        b+ = b

    with white acceleration noise ``accel_sigma_m_s2`` and a bias random walk. Camera fixes are
    fused at their capture time: the filter keeps ``history_s`` of (t, x, P, a_m); a fix taken at
    ``t_c`` restarts from the entry just before ``t_c``, is fused there, and the stored IMU inputs
    are replayed up to the newest time. Innovations with squared Mahalanobis distance above
    ``gate_chi2`` (chi-square, 3 dof) are rejected; after ``reacquire_after`` rejections in a
    row the filter re-initialises on the camera (the track was lost, not the camera wrong).
    Without fixes it keeps predicting (its covariance grows) and reports ``stale`` once the last
    fused fix is older than ``stale_after_s``.

``ConstantVelocityEstimator``
    The position-only baseline (the thesis' Kalman filter): ``x = [p_L, v_L]`` with white
    acceleration noise of spectral density ``q_m2_s3``; it ignores the IMU. Fixes are fused at
    their capture time and the estimate is predicted forward to the query time.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from offboard.core.estimation import PositionEstimator
from offboard.core.frames import apply, rotation_from_euler
from offboard.core.types import ZERO3, Vec3

CHI2_3DOF_999 = 16.266  # chi-square 99.9 % quantile, 3 degrees of freedom


def accel_lab_from_specific_force(f_B: Vec3, euler: Vec3, g: float = 9.81) -> Vec3:
    """a_L = R(Theta) f_B - g e_z: the accelerometer's specific force (body FLU, m/s^2) as an
    acceleration in the lab frame (eq. 3.1-3.2a: p'' = R e_z U1/m - g e_z + d_p)."""
    a = apply(rotation_from_euler(euler), f_B)
    return (a[0], a[1], a[2] - g)


@dataclass(frozen=True, slots=True)
class ImuKalmanSpec:
    pos_sigma_m: float = 0.01  # camera fix noise (1 sigma, per axis)
    accel_sigma_m_s2: float = 0.35  # process noise on the measured acceleration
    bias_walk_m_s2_sqrt_s: float = 0.02
    bias_sigma0_m_s2: float = 0.1
    pos_sigma0_m: float = 0.05
    vel_sigma0_m_s: float = 0.2
    gate_chi2: float = CHI2_3DOF_999
    reacquire_after: int = 8
    stale_after_s: float = 0.25
    history_s: float = 0.5
    max_dt_s: float = 0.05  # longer prediction gaps are split into steps of this size


@dataclass(frozen=True, slots=True)
class CvKalmanSpec:
    pos_sigma_m: float = 0.01
    q_m2_s3: float = 2.0  # white-acceleration spectral density
    pos_sigma0_m: float = 0.05
    vel_sigma0_m_s: float = 0.2
    gate_chi2: float = CHI2_3DOF_999
    reacquire_after: int = 8
    stale_after_s: float = 0.25


@dataclass(frozen=True, slots=True)
class EstimatorStats:
    fused: int = 0
    gated: int = 0
    too_old: int = 0
    reacquired: int = 0


def _finite3(v: Vec3) -> bool:
    return len(v) == 3 and all(math.isfinite(float(c)) for c in v)


def _mahalanobis2(y: np.ndarray, S: np.ndarray) -> float:
    return float((y.T @ np.linalg.solve(S, y)).item())


def _patterns(s: ImuKalmanSpec) -> tuple[np.ndarray, ...]:
    """The constant parts of the [p, v, b] model: F = I + dt F1 - dt^2/2 F2, B = dt^2/2 B2 +
    dt B1, Q = dt^4/4 Q4 + dt^3/2 Q3 + dt^2 Q2 + dt Q1 (white acceleration, piecewise constant
    over dt, plus the bias random walk)."""
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    qa = s.accel_sigma_m_s2**2
    F1 = np.block([[Z3, I3, Z3], [Z3, Z3, -I3], [Z3, Z3, Z3]])
    F2 = np.block([[Z3, Z3, I3], [Z3, Z3, Z3], [Z3, Z3, Z3]])
    B1 = np.vstack([Z3, I3, Z3])
    B2 = np.vstack([I3, Z3, Z3])
    Q4 = np.block([[qa * I3, Z3, Z3], [Z3, Z3, Z3], [Z3, Z3, Z3]])
    Q3 = np.block([[Z3, qa * I3, Z3], [qa * I3, Z3, Z3], [Z3, Z3, Z3]])
    Q2 = np.block([[Z3, Z3, Z3], [Z3, qa * I3, Z3], [Z3, Z3, Z3]])
    Q1 = np.block([[Z3, Z3, Z3], [Z3, Z3, Z3], [Z3, Z3, s.bias_walk_m_s2_sqrt_s**2 * I3]])
    return np.eye(9), F1, F2, B1, B2, Q4, Q3, Q2, Q1


class ImuKalmanEstimator:
    """IMU-aided, latency-compensated Kalman filter (see the module docstring)."""

    def __init__(self, spec: ImuKalmanSpec | None = None) -> None:
        self.spec = spec or ImuKalmanSpec()
        s = self.spec
        kf = KalmanFilter(dim_x=9, dim_z=3, dim_u=3)
        kf.H = np.hstack([np.eye(3), np.zeros((3, 6))])
        kf.R = np.eye(3) * s.pos_sigma_m**2
        self.kf = kf
        self._mats: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._pat: tuple[np.ndarray, ...] | None = None
        # history entries: (t, x, P, a used to reach t from the previous entry)
        self._hist: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._t_fix = -math.inf
        self._rejects = 0
        self._stats = EstimatorStats()
        self._ready = False
        self.last_nis = float("nan")

    # --- protocol ---------------------------------------------------------------------------

    def reset(self, t: float, p_L: Vec3, v_L: Vec3 = ZERO3) -> None:
        s = self.spec
        self.kf.x = np.array([*p_L, *v_L, 0.0, 0.0, 0.0], dtype=float).reshape(9, 1)
        self.kf.P = np.diag(
            [s.pos_sigma0_m**2] * 3 + [s.vel_sigma0_m_s**2] * 3 + [s.bias_sigma0_m_s2**2] * 3
        )
        self._hist.clear()
        self._hist.append((t, self.kf.x.copy(), self.kf.P.copy(), np.zeros((3, 1))))
        self._t_fix = t
        self._rejects = 0
        self._stats = EstimatorStats()
        self._ready = True

    def predict_imu(self, t: float, accel_L: Vec3) -> None:
        if not self._ready:
            raise RuntimeError("ImuKalmanEstimator: reset() before predict_imu()")
        t_last = self._hist[-1][0]
        if not (t >= t_last) or not math.isfinite(t):
            return  # out of order or NaN time: ignore, never crash the loop
        a = np.asarray(accel_L, dtype=float).reshape(3, 1)
        if not np.all(np.isfinite(a)):
            a = self._hist[-1][3]  # hold the last good sample
        x, P = self._propagate(self._hist[-1][1], self._hist[-1][2], t - t_last, a)
        self._hist.append((t, x, P, a))
        self._trim()

    def update_position(self, t_capture: float, p_L: Vec3) -> bool:
        if not self._ready:
            raise RuntimeError("ImuKalmanEstimator: reset() before update_position()")
        if not _finite3(p_L) or not math.isfinite(t_capture):
            return False
        z = np.asarray(p_L, dtype=float).reshape(3, 1)
        hist = self._hist
        if t_capture > hist[-1][0]:
            a = hist[-1][3].ravel()
            self.predict_imu(t_capture, (float(a[0]), float(a[1]), float(a[2])))
        if t_capture < hist[0][0]:
            self._stats = _bump(self._stats, too_old=1)
            return False
        # the last entry at or before t_capture
        j = len(hist) - 1
        while hist[j][0] > t_capture:
            j -= 1
        tj, xj, Pj, _ = hist[j]
        a_next = hist[j + 1][3] if j + 1 < len(hist) else hist[j][3]
        x, P = self._propagate(xj, Pj, t_capture - tj, a_next)
        ok, x, P = self._fuse(x, P, z, t_capture)
        if not ok:
            return False
        # replay the stored inputs after t_capture, rewriting the history
        later = list(hist)[j + 1:]
        while len(hist) > j + 1:
            hist.pop()
        if t_capture > tj:
            hist.append((t_capture, x, P, a_next))
        else:
            hist[j] = (tj, x, P, hist[j][3])
        t_prev = t_capture
        for tk, _, _, ak in later:
            if tk <= t_prev:
                continue
            x, P = self._propagate(x, P, tk - t_prev, ak)
            hist.append((tk, x, P, ak))
            t_prev = tk
        return True

    def estimate(self, t: float) -> tuple[Vec3, Vec3, bool]:
        if not self._ready:
            raise RuntimeError("ImuKalmanEstimator: reset() before estimate()")
        tn, x, _, a = self._hist[-1]
        dt = t - tn if math.isfinite(t) else 0.0
        dt = min(max(dt, 0.0), 1.0)
        acc = a.ravel() - x[6:9].ravel()
        p = x[0:3].ravel() + dt * x[3:6].ravel() + 0.5 * dt * dt * acc
        v = x[3:6].ravel() + dt * acc
        stale = (t - self._t_fix) > self.spec.stale_after_s
        return (
            (float(p[0]), float(p[1]), float(p[2])),
            (float(v[0]), float(v[1]), float(v[2])),
            bool(stale),
        )

    # --- extras -----------------------------------------------------------------------------

    @property
    def stats(self) -> EstimatorStats:
        return self._stats

    def covariance(self) -> np.ndarray:
        """Covariance (9x9) of the newest state [p, v, b]."""
        return self._hist[-1][2].copy()

    def state_vector(self) -> np.ndarray:
        return self._hist[-1][1].ravel().copy()

    def age_s(self, t: float) -> float:
        """Time since the last fused camera fix."""
        return t - self._t_fix

    # --- internals --------------------------------------------------------------------------

    def _matrices(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """F, B, Q for a step of dt: sums of constant 9x9 patterns times powers of dt (the
        fixes' and the IMU's receive times jitter, so a cache keyed by dt would always miss)."""
        m = self._mats.get(dt)
        if m is not None:
            return m
        if self._pat is None:
            self._pat = _patterns(self.spec)
        I9, F1, F2, B1, B2, Q4, Q3, Q2, Q1 = self._pat
        h = 0.5 * dt * dt
        F = I9 + dt * F1 - h * F2
        B = h * B2 + dt * B1
        Q = (0.25 * dt**4) * Q4 + (0.5 * dt**3) * Q3 + (dt * dt) * Q2 + dt * Q1
        if len(self._mats) > 64:
            self._mats.clear()
        self._mats[dt] = (F, B, Q)
        return F, B, Q

    def _propagate(
        self, x: np.ndarray, P: np.ndarray, dt: float, a: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        remaining = dt
        while remaining > 1e-12:
            step = min(remaining, self.spec.max_dt_s)
            F, B, Q = self._matrices(step)
            x = F @ x + B @ a  # the Kalman prediction: x = F x + B u;  P = F P F' + Q
            P = (F @ P) @ F.T + Q
            remaining -= step
        return x.copy(), P.copy()

    def _fuse(
        self, x: np.ndarray, P: np.ndarray, z: np.ndarray, t: float
    ) -> tuple[bool, np.ndarray, np.ndarray]:
        kf, s = self.kf, self.spec
        y = z - kf.H @ x  # innovation
        S = kf.H @ P @ kf.H.T + kf.R  # its covariance
        d2 = _mahalanobis2(y, S)
        self.last_nis = d2
        if d2 > s.gate_chi2:
            self._rejects += 1
            self._stats = _bump(self._stats, gated=1)
            if self._rejects < s.reacquire_after:
                return False, x, P
            # lost track: restart the position on the camera, keep velocity and bias but loose
            x = x.copy()
            x[0:3] = z
            P = P.copy()
            P[0:3, :] = 0.0
            P[:, 0:3] = 0.0
            P[0:3, 0:3] = kf.R.copy()
            P[3:6, 3:6] += np.eye(3) * s.vel_sigma0_m_s**2
            self._rejects = 0
            self._t_fix = max(self._t_fix, t)
            self._stats = _bump(self._stats, reacquired=1)
            return True, x, P
        kf.x, kf.P = x, P
        kf.update(z)  # K = P H' S^-1;  x += K y;  P = (I - K H) P (I - K H)' + K R K'
        self._rejects = 0
        self._t_fix = max(self._t_fix, t)
        self._stats = _bump(self._stats, fused=1)
        return True, kf.x.copy(), kf.P.copy()

    def _trim(self) -> None:
        h = self._hist
        t_new = h[-1][0]
        while len(h) > 2 and h[1][0] < t_new - self.spec.history_s:
            h.popleft()


class ConstantVelocityEstimator:
    """Position-only constant-velocity Kalman filter (the baseline; ignores the IMU)."""

    def __init__(self, spec: CvKalmanSpec | None = None) -> None:
        self.spec = spec or CvKalmanSpec()
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        kf.R = np.eye(3) * self.spec.pos_sigma_m**2
        self.kf = kf
        self._t = 0.0  # time of kf.x
        self._t_fix = -math.inf
        self._rejects = 0
        self._stats = EstimatorStats()
        self._ready = False
        self.last_nis = float("nan")

    def reset(self, t: float, p_L: Vec3, v_L: Vec3 = ZERO3) -> None:
        s = self.spec
        self.kf.x = np.array([*p_L, *v_L], dtype=float).reshape(6, 1)
        self.kf.P = np.diag([s.pos_sigma0_m**2] * 3 + [s.vel_sigma0_m_s**2] * 3)
        self._t = t
        self._t_fix = t
        self._rejects = 0
        self._stats = EstimatorStats()
        self._ready = True

    def predict_imu(self, t: float, accel_L: Vec3) -> None:
        """Position-only: the IMU is ignored (the state is predicted lazily)."""
        if not self._ready:
            raise RuntimeError("ConstantVelocityEstimator: reset() before predict_imu()")

    def _FQ(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        I3 = np.eye(3)
        F = np.block([[I3, dt * I3], [np.zeros((3, 3)), I3]])
        q = self.spec.q_m2_s3
        # continuous white-noise acceleration, discretised exactly
        Q = q * np.block([[dt**3 / 3 * I3, dt**2 / 2 * I3], [dt**2 / 2 * I3, dt * I3]])
        return F, Q

    def update_position(self, t_capture: float, p_L: Vec3) -> bool:
        if not self._ready:
            raise RuntimeError("ConstantVelocityEstimator: reset() before update_position()")
        if not _finite3(p_L) or not math.isfinite(t_capture):
            return False
        if t_capture < self._t:
            self._stats = _bump(self._stats, too_old=1)
            return False
        kf, s = self.kf, self.spec
        F, Q = self._FQ(t_capture - self._t)
        x = F @ kf.x
        P = F @ kf.P @ F.T + Q
        z = np.asarray(p_L, dtype=float).reshape(3, 1)
        y = z - kf.H @ x
        S = kf.H @ P @ kf.H.T + kf.R
        d2 = _mahalanobis2(y, S)
        self.last_nis = d2
        if d2 > s.gate_chi2:
            self._rejects += 1
            self._stats = _bump(self._stats, gated=1)
            if self._rejects < s.reacquire_after:
                return False
            x = x.copy()
            x[0:3] = z
            P = np.diag([s.pos_sigma_m**2] * 3 + [s.vel_sigma0_m_s**2] * 3)
            kf.x, kf.P = x, P
            self._stats = _bump(self._stats, reacquired=1)
        else:
            kf.x, kf.P = x, P
            kf.update(z)
            self._stats = _bump(self._stats, fused=1)
        self._rejects = 0
        self._t = t_capture
        self._t_fix = t_capture
        return True

    def estimate(self, t: float) -> tuple[Vec3, Vec3, bool]:
        if not self._ready:
            raise RuntimeError("ConstantVelocityEstimator: reset() before estimate()")
        dt = min(max(t - self._t, 0.0), 1.0) if math.isfinite(t) else 0.0
        x = self.kf.x.ravel()
        p = x[0:3] + dt * x[3:6]
        return (
            (float(p[0]), float(p[1]), float(p[2])),
            (float(x[3]), float(x[4]), float(x[5])),
            bool((t - self._t_fix) > self.spec.stale_after_s),
        )

    @property
    def stats(self) -> EstimatorStats:
        return self._stats

    def covariance(self, t: float | None = None) -> np.ndarray:
        if t is None or t <= self._t:
            return np.asarray(self.kf.P).copy()
        F, Q = self._FQ(t - self._t)
        return np.asarray(F @ self.kf.P @ F.T + Q)

    def age_s(self, t: float) -> float:
        return t - self._t_fix


def _bump(s: EstimatorStats, fused: int = 0, gated: int = 0, too_old: int = 0,
          reacquired: int = 0) -> EstimatorStats:
    return EstimatorStats(s.fused + fused, s.gated + gated, s.too_old + too_old,
                          s.reacquired + reacquired)


def make_estimator(
    name: str, pos_sigma_m: float = 0.01
) -> ImuKalmanEstimator | ConstantVelocityEstimator:
    """By name: "imu" (IMU-aided) or "cv" (position-only constant velocity)."""
    if name == "imu":
        return ImuKalmanEstimator(ImuKalmanSpec(pos_sigma_m=pos_sigma_m))
    if name == "cv":
        return ConstantVelocityEstimator(CvKalmanSpec(pos_sigma_m=pos_sigma_m))
    raise ValueError(f"estimator: unknown name {name!r} (choose 'imu' or 'cv')")


def _conforms(a: ImuKalmanEstimator, b: ConstantVelocityEstimator) -> list[PositionEstimator]:
    """Static check (mypy): both classes implement the estimator protocol."""
    return [a, b]
