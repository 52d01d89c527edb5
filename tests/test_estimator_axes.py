"""The IMU-aided filter runs one 3x3 covariance block for the three axes on plain floats: here it
is checked against filterpy's 9-state ``KalmanFilter`` of the same model (F = I + dt F1 -
dt^2/2 F2, B = dt^2/2 B2 + dt B1, Q = dt^4/4 Q4 + dt^3/2 Q3 + dt^2 Q2 + dt Q1, H = [I 0 0])
through predictions, fixes and a gated fix."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from filterpy.kalman import KalmanFilter

from vision.estimator import ImuKalmanEstimator, ImuKalmanSpec


def _reference(
    s: ImuKalmanSpec, p0: np.ndarray
) -> tuple[KalmanFilter, Callable[[float, np.ndarray], None]]:
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    qa, qb = s.accel_sigma_m_s2**2, s.bias_walk_m_s2_sqrt_s**2
    F1 = np.block([[Z3, I3, Z3], [Z3, Z3, -I3], [Z3, Z3, Z3]])
    F2 = np.block([[Z3, Z3, I3], [Z3, Z3, Z3], [Z3, Z3, Z3]])
    B1, B2 = np.vstack([Z3, I3, Z3]), np.vstack([I3, Z3, Z3])
    Q4 = np.block([[qa * I3, Z3, Z3], [Z3, Z3, Z3], [Z3, Z3, Z3]])
    Q3 = np.block([[Z3, qa * I3, Z3], [qa * I3, Z3, Z3], [Z3, Z3, Z3]])
    Q2 = np.block([[Z3, Z3, Z3], [Z3, qa * I3, Z3], [Z3, Z3, Z3]])
    Q1 = np.block([[Z3, Z3, Z3], [Z3, Z3, Z3], [Z3, Z3, qb * I3]])
    kf = KalmanFilter(dim_x=9, dim_z=3, dim_u=3)
    kf.H = np.hstack([I3, np.zeros((3, 6))])
    kf.R = I3 * s.pos_sigma_m**2
    kf.x = np.concatenate([p0, np.zeros(6)]).reshape(9, 1)
    sig0 = [s.pos_sigma0_m**2] * 3 + [s.vel_sigma0_m_s**2] * 3 + [s.bias_sigma0_m_s2**2] * 3
    kf.P = np.diag(sig0)

    def predict(dt: float, a: np.ndarray) -> None:
        h = 0.5 * dt * dt
        F = np.eye(9) + dt * F1 - h * F2
        kf.predict(u=a.reshape(3, 1), B=h * B2 + dt * B1, F=F,
                   Q=(0.25 * dt**4) * Q4 + (0.5 * dt**3) * Q3 + (dt * dt) * Q2 + dt * Q1)

    return kf, predict


def test_the_per_axis_filter_equals_filterpy_on_the_nine_state_model() -> None:
    rng = np.random.default_rng(3)
    s = ImuKalmanSpec()
    p0 = np.array([0.1, -0.2, 1.0])
    f = ImuKalmanEstimator(s)
    f.reset(0.0, tuple(p0))
    kf, predict = _reference(s, p0)
    t = 0.0
    for k in range(300):
        dt = 0.01 + 0.002 * rng.random()  # the receive times jitter
        t += dt
        a = rng.normal(0.0, 0.5, 3)
        f.predict_imu(t, tuple(a))
        predict(dt, a)
        if k % 3 == 2:
            z = kf.x[:3, 0] + rng.normal(0.0, 0.01, 3)
            if k == 150:
                z = z + 1.0  # an outlier: gated by both
            ok = f.update_position(t, tuple(z))
            y = z.reshape(3, 1) - kf.H @ kf.x
            S = kf.H @ kf.P @ kf.H.T + kf.R
            gated = float((y.T @ np.linalg.solve(S, y)).item()) > s.gate_chi2
            assert ok != gated
            if not gated:
                kf.update(z.reshape(3, 1))
        assert np.allclose(f.state_vector(), kf.x.ravel(), rtol=0, atol=1e-9)
        assert np.allclose(f.covariance(), kf.P, rtol=1e-9, atol=1e-12)
