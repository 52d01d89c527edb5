"""Position and velocity of the drone in the lab frame from camera fixes (and the IMU).

Two implementations of :class:`offboard.core.estimation.PositionEstimator`, both pure (every
call carries its time; no clocks):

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
    fused fix is older than ``stale_after_s``. The three axes share one 3x3 covariance block,
    so the filter runs on plain floats (tests/test_estimator_axes.py: equal to filterpy's 9-state
    ``KalmanFilter`` of the same model).

``ConstantVelocityEstimator``
    The position-only baseline (the thesis' Kalman filter, on filterpy's ``KalmanFilter``):
    ``x = [p_L, v_L]`` with white acceleration noise of spectral density ``q_m2_s3``; it ignores
    the IMU. Fixes are fused at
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


# The [p, v, b] model separates into the three axes of L: F, B, Q, H and R act on each axis
# alike (F = kron(F3, I3), ...) and the initial covariance is the same on each, so the 9x9
# covariance stays kron(P3, I3) with ONE 3x3 block P3 for all axes. The filter below runs that
# block (six numbers: it is symmetric) and the three axes' states on plain floats; the 9x9
# matrices of the model (F = I + dt F1 - dt^2/2 F2, B = dt^2/2 B2 + dt B1,
# Q = dt^4/4 Q4 + dt^3/2 Q3 + dt^2 Q2 + dt Q1) are rebuilt from it in the tests.
State9 = tuple[float, float, float, float, float, float, float, float, float]  # p, v, b (x y z)
Cov3 = tuple[float, float, float, float, float, float]  # P3: pp, pv, pb, vv, vb, bb


def _predict(x: State9, P: Cov3, dt: float, a: Vec3, qa: float, qb: float) -> tuple[State9, Cov3]:
    """One Kalman prediction step of dt with the measured acceleration a (per axis:
    p+ = p + dt v + dt^2/2 (a - b), v+ = v + dt (a - b), b+ = b; P+ = F3 P F3' + Q3)."""
    h = 0.5 * dt * dt
    p0, p1, p2, v0, v1, v2, b0, b1, b2 = x
    u0, u1, u2 = a[0] - b0, a[1] - b1, a[2] - b2
    xn: State9 = (
        p0 + dt * v0 + h * u0, p1 + dt * v1 + h * u1, p2 + dt * v2 + h * u2,
        v0 + dt * u0, v1 + dt * u1, v2 + dt * u2,
        b0, b1, b2,
    )
    pp, pv, pb, vv, vb, bb = P
    # A = F3 P with F3 = [[1, dt, -h], [0, 1, -dt], [0, 0, 1]]; then A F3' + Q3
    a00, a01, a02 = pp + dt * pv - h * pb, pv + dt * vv - h * vb, pb + dt * vb - h * bb
    a11, a12 = vv - dt * vb, vb - dt * bb
    Pn: Cov3 = (
        a00 + dt * a01 - h * a02 + h * h * qa,
        a01 - dt * a02 + h * dt * qa,
        a02,
        a11 - dt * a12 + dt * dt * qa,
        a12,
        bb + dt * qb,
    )
    return xn, Pn


def _fuse3(x: State9, P: Cov3, z: Vec3, r: float) -> tuple[State9, Cov3]:
    """The Kalman update with a position fix z of variance r per axis (Joseph form:
    P = (I - k e1') P (I - k e1')' + r k k', k = P e1 / (P00 + r))."""
    pp, pv, pb, vv, vb, bb = P
    s = pp + r
    k0, k1, k2 = pp / s, pv / s, pb / s
    y = (z[0] - x[0], z[1] - x[1], z[2] - x[2])
    xn: State9 = (
        x[0] + k0 * y[0], x[1] + k0 * y[1], x[2] + k0 * y[2],
        x[3] + k1 * y[0], x[4] + k1 * y[1], x[5] + k1 * y[2],
        x[6] + k2 * y[0], x[7] + k2 * y[1], x[8] + k2 * y[2],
    )
    m00, m01, m02 = (1.0 - k0) * pp, (1.0 - k0) * pv, (1.0 - k0) * pb  # rows of (I - k e1') P
    m10, m11, m12 = pv - k1 * pp, vv - k1 * pv, vb - k1 * pb
    m20, m22 = pb - k2 * pp, bb - k2 * pb
    Pn: Cov3 = (
        m00 * (1.0 - k0) + r * k0 * k0,
        m01 - k1 * m00 + r * k0 * k1,
        m02 - k2 * m00 + r * k0 * k2,
        m11 - k1 * m10 + r * k1 * k1,
        m12 - k2 * m10 + r * k1 * k2,
        m22 - k2 * m20 + r * k2 * k2,
    )
    return xn, Pn


def _full_cov(P: Cov3) -> np.ndarray:
    pp, pv, pb, vv, vb, bb = P
    return np.kron(np.array([[pp, pv, pb], [pv, vv, vb], [pb, vb, bb]]), np.eye(3))


class _FixBook:
    """What both filters keep besides their state: the time of the last fused fix, the fixes
    gated in a row, the counters."""

    def __init__(self) -> None:
        self._t_fix = -math.inf
        self._rejects = 0
        self._stats = EstimatorStats()
        self._ready = False
        self.last_nis = float("nan")

    def _restart(self, t: float) -> None:
        self._t_fix = t
        self._rejects = 0
        self._stats = EstimatorStats()
        self._ready = True

    @property
    def stats(self) -> EstimatorStats:
        return self._stats

    def age_s(self, t: float) -> float:
        """Time since the last fused camera fix."""
        return t - self._t_fix


class ImuKalmanEstimator(_FixBook):
    """IMU-aided, latency-compensated Kalman filter (see the module docstring)."""

    def __init__(self, spec: ImuKalmanSpec | None = None) -> None:
        self.spec = spec or ImuKalmanSpec()
        s = self.spec
        self._r = s.pos_sigma_m**2
        self._qa = s.accel_sigma_m_s2**2
        self._qb = s.bias_walk_m_s2_sqrt_s**2
        # history entries: (t, x, P, a used to reach t from the previous entry)
        self._hist: deque[tuple[float, State9, Cov3, Vec3]] = deque()
        _FixBook.__init__(self)

    # --- protocol ---------------------------------------------------------------------------

    def reset(self, t: float, p_L: Vec3, v_L: Vec3 = ZERO3) -> None:
        s = self.spec
        x: State9 = (*_floats(p_L), *_floats(v_L), 0.0, 0.0, 0.0)
        P: Cov3 = (s.pos_sigma0_m**2, 0.0, 0.0, s.vel_sigma0_m_s**2, 0.0, s.bias_sigma0_m_s2**2)
        self._hist.clear()
        self._hist.append((t, x, P, ZERO3))
        self._restart(t)

    def predict_imu(self, t: float, accel_L: Vec3) -> None:
        if not self._ready:
            raise RuntimeError("ImuKalmanEstimator: reset() before predict_imu()")
        t_last, x, P, a_last = self._hist[-1]
        if not (t >= t_last) or not math.isfinite(t):
            return  # out of order or NaN time: ignore, never crash the loop
        a = _floats(accel_L)
        if not (math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])):
            a = a_last  # hold the last good sample
        x, P = self._propagate(x, P, t - t_last, a)
        self._hist.append((t, x, P, a))
        self._trim()

    def update_position(self, t_capture: float, p_L: Vec3) -> bool:
        if not self._ready:
            raise RuntimeError("ImuKalmanEstimator: reset() before update_position()")
        if not _finite3(p_L) or not math.isfinite(t_capture):
            return False
        z = _floats(p_L)
        hist = self._hist
        if t_capture > hist[-1][0]:
            self.predict_imu(t_capture, hist[-1][3])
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
        h = 0.5 * dt * dt
        u = (a[0] - x[6], a[1] - x[7], a[2] - x[8])
        p = (x[0] + dt * x[3] + h * u[0], x[1] + dt * x[4] + h * u[1], x[2] + dt * x[5] + h * u[2])
        v = (x[3] + dt * u[0], x[4] + dt * u[1], x[5] + dt * u[2])
        stale = (t - self._t_fix) > self.spec.stale_after_s
        return p, v, bool(stale)

    # --- extras -----------------------------------------------------------------------------


    def covariance(self) -> np.ndarray:
        """Covariance (9x9) of the newest state [p, v, b]."""
        return _full_cov(self._hist[-1][2])

    def state_vector(self) -> np.ndarray:
        return np.array(self._hist[-1][1], dtype=float)


    # --- internals --------------------------------------------------------------------------

    def _propagate(self, x: State9, P: Cov3, dt: float, a: Vec3) -> tuple[State9, Cov3]:
        remaining = dt
        max_dt, qa, qb = self.spec.max_dt_s, self._qa, self._qb
        while remaining > 1e-12:
            step = min(remaining, max_dt)
            x, P = _predict(x, P, step, a, qa, qb)
            remaining -= step
        return x, P

    def _fuse(
        self, x: State9, P: Cov3, z: Vec3, t: float
    ) -> tuple[bool, State9, Cov3]:
        s, r = self.spec, self._r
        sv = P[0] + r  # the innovation covariance is sv * I3
        d2 = ((z[0] - x[0]) ** 2 + (z[1] - x[1]) ** 2 + (z[2] - x[2]) ** 2) / sv
        self.last_nis = d2
        if d2 > s.gate_chi2:
            self._rejects += 1
            self._stats = _bump(self._stats, gated=1)
            if self._rejects < s.reacquire_after:
                return False, x, P
            # lost track: restart the position on the camera, keep velocity and bias but loose
            x = (z[0], z[1], z[2], *x[3:])
            P = (r, 0.0, 0.0, P[3] + s.vel_sigma0_m_s**2, P[4], P[5])
            self._rejects = 0
            self._t_fix = max(self._t_fix, t)
            self._stats = _bump(self._stats, reacquired=1)
            return True, x, P
        x, P = _fuse3(x, P, z, r)
        self._rejects = 0
        self._t_fix = max(self._t_fix, t)
        self._stats = _bump(self._stats, fused=1)
        return True, x, P

    def _trim(self) -> None:
        h = self._hist
        t_new = h[-1][0]
        while len(h) > 2 and h[1][0] < t_new - self.spec.history_s:
            h.popleft()


def _floats(v: Vec3) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


class ConstantVelocityEstimator(_FixBook):
    """Position-only constant-velocity Kalman filter (the baseline; ignores the IMU)."""

    def __init__(self, spec: CvKalmanSpec | None = None) -> None:
        self.spec = spec or CvKalmanSpec()
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        kf.R = np.eye(3) * self.spec.pos_sigma_m**2
        self.kf = kf
        self._t = 0.0  # time of kf.x
        _FixBook.__init__(self)

    def reset(self, t: float, p_L: Vec3, v_L: Vec3 = ZERO3) -> None:
        s = self.spec
        self.kf.x = np.array([*p_L, *v_L], dtype=float).reshape(6, 1)
        self.kf.P = np.diag([s.pos_sigma0_m**2] * 3 + [s.vel_sigma0_m_s**2] * 3)
        self._t = t
        self._restart(t)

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


    def covariance(self, t: float | None = None) -> np.ndarray:
        if t is None or t <= self._t:
            return np.asarray(self.kf.P).copy()
        F, Q = self._FQ(t - self._t)
        return np.asarray(F @ self.kf.P @ F.T + Q)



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
