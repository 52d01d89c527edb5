"""The IMU-aided Kalman filter and the constant-velocity baseline (vision.estimator).

The truth is generated with the filter's own discrete model (acceleration held over each IMU
interval), so a consistent filter must show NEES with the chi-square statistics of its state.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.stats import chi2

from offboard.core.frames import apply, rotation_from_euler, transpose
from vision.estimator import (
    ConstantVelocityEstimator,
    CvKalmanSpec,
    ImuKalmanEstimator,
    ImuKalmanSpec,
    accel_lab_from_specific_force,
    make_estimator,
)

IMU_HZ = 250.0
DT = 1.0 / IMU_HZ
CAM_EVERY = 8  # camera fix every 8 IMU samples (31.25 Hz)
LAG = 7  # delivered 7 IMU samples (28 ms) after capture
SIG_A, SIG_P, SIG_B0 = 0.2, 0.01, 0.05


def _truth(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """p, v (n+1, 3) and the held accelerations a (n, 3) of a wandering 3-D flight."""
    t = np.arange(n) * DT
    a = np.zeros((n, 3))
    for k in range(3):
        for _ in range(3):
            w, ph, amp = rng.uniform(0.5, 5.0), rng.uniform(0, 6.3), rng.uniform(0.2, 1.0)
            a[:, k] += amp * np.sin(w * t + ph)
    p = np.zeros((n + 1, 3))
    v = np.zeros((n + 1, 3))
    v[0] = rng.normal(0, 0.3, 3)
    for i in range(n):
        p[i + 1] = p[i] + DT * v[i] + 0.5 * DT * DT * a[i]
        v[i + 1] = v[i] + DT * a[i]
    return p, v, a


def _run(
    seed: int, n: int, compensate: bool = True, spec: ImuKalmanSpec | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """NEES (position+velocity, 6 dof) at every IMU step and the velocity errors."""
    rng = np.random.default_rng(seed)
    p, v, a = _truth(rng, n)
    bias = rng.normal(0, SIG_B0, 3)
    f = ImuKalmanEstimator(spec or ImuKalmanSpec(
        pos_sigma_m=SIG_P, accel_sigma_m_s2=SIG_A, bias_sigma0_m_s2=SIG_B0,
        bias_walk_m_s2_sqrt_s=1e-5, pos_sigma0_m=0.01, vel_sigma0_m_s=0.3))
    x0p = p[0] + rng.normal(0, 0.01, 3)
    x0v = v[0] + rng.normal(0, 0.3, 3)
    f.reset(0.0, tuple(x0p), tuple(x0v))
    pending: list[tuple[int, float, np.ndarray]] = []
    nees, verr = [], []
    for i in range(n):
        a_m = a[i] + bias + rng.normal(0, SIG_A, 3)
        f.predict_imu((i + 1) * DT, tuple(a_m))
        k = i + 1
        if k % CAM_EVERY == 0:
            pending.append((k + LAG, k * DT, p[k] + rng.normal(0, SIG_P, 3)))
        while pending and pending[0][0] <= k:
            _, tc, z = pending.pop(0)
            f.update_position(tc if compensate else k * DT, tuple(z))
        x = f.state_vector()
        P = f.covariance()
        e = np.concatenate([p[k] - x[0:3], v[k] - x[3:6]])
        nees.append(float(e @ np.linalg.solve(P[:6, :6], e)))
        verr.append(v[k] - x[3:6])
    return np.array(nees), np.array(verr)


def test_nees_is_consistent_with_the_chi_square_bounds() -> None:
    runs, n = 25, int(4.0 * IMU_HZ)
    nees = np.array([_run(s, n)[0] for s in range(runs)])[:, int(0.5 * IMU_HZ):]
    avg = nees.mean(axis=0)  # average over runs at each step: chi2(6 runs)/runs
    lo, hi = chi2.ppf([0.025, 0.975], 6 * runs) / runs
    inside = float(np.mean((avg > lo) & (avg < hi)))
    assert inside > 0.85, f"only {inside:.0%} of steps inside [{lo:.2f}, {hi:.2f}]"
    assert 0.85 * 6 < float(avg.mean()) < 1.15 * 6


def test_without_latency_compensation_the_filter_is_inconsistent() -> None:
    runs, n = 10, int(4.0 * IMU_HZ)
    good = np.mean([_run(s, n)[0][200:].mean() for s in range(runs)])
    late = np.mean([_run(s, n, compensate=False)[0][200:].mean() for s in range(runs)])
    assert late > 2.0 * good


def test_latency_compensation_reproduces_the_zero_latency_filter_exactly() -> None:
    rng = np.random.default_rng(7)
    n = 62 * CAM_EVERY + LAG  # ends just after the last fix arrived
    p, _, a = _truth(rng, n)
    a_m = a + rng.normal(0, SIG_A, (n, 3))
    z = p + rng.normal(0, SIG_P, p.shape)
    online, delayed = ImuKalmanEstimator(), ImuKalmanEstimator()
    for f in (online, delayed):
        f.reset(0.0, tuple(p[0]))
    pending: list[tuple[int, int]] = []
    for i in range(n):
        k = i + 1
        for f in (online, delayed):
            f.predict_imu(k * DT, tuple(a_m[i]))
        if k % CAM_EVERY == 0:
            online.update_position(k * DT, tuple(z[k]))
            pending.append((k + LAG, k))
        while pending and pending[0][0] <= k:
            _, kc = pending.pop(0)
            delayed.update_position(kc * DT, tuple(z[kc]))
    assert np.allclose(online.state_vector(), delayed.state_vector(), atol=1e-10)
    assert np.allclose(online.covariance(), delayed.covariance(), atol=1e-12)


def _hover_filter() -> ImuKalmanEstimator:
    f = ImuKalmanEstimator()
    f.reset(0.0, (0.0, 0.0, 1.0))
    for k in range(1, 251):
        f.predict_imu(k * DT, (0.0, 0.0, 0.0))
        if k % 8 == 0:
            assert f.update_position(k * DT, (0.0, 0.0, 1.0))
    return f


def test_an_outlier_is_gated_and_leaves_the_estimate_alone() -> None:
    f = _hover_filter()
    before, _, _ = f.estimate(1.0)
    f.predict_imu(1.0 + DT, (0.0, 0.0, 0.0))
    assert f.update_position(1.0, (0.5, 0.0, 1.0)) is False
    after, _, _ = f.estimate(1.0 + DT)
    assert np.linalg.norm(np.subtract(after, before)) < 1e-3
    assert f.stats.gated == 1


def test_a_real_jump_is_reacquired_after_repeated_rejections() -> None:
    f = _hover_filter()
    t = 1.0
    accepted = []
    for _ in range(12):
        t += 8 * DT
        f.predict_imu(t, (0.0, 0.0, 0.0))
        accepted.append(f.update_position(t, (0.6, 0.0, 1.0)))
    assert accepted[:7] == [False] * 7 and accepted[7]
    p, _, _ = f.estimate(t)
    assert abs(p[0] - 0.6) < 0.02
    assert f.stats.reacquired == 1


def test_a_dropout_is_bridged_with_growing_covariance_and_flagged_stale() -> None:
    rng = np.random.default_rng(3)
    f = _hover_filter()
    t = 1.0
    traces, stale = [], []
    for k in range(1, 251):  # one second without the camera; the IMU keeps coming
        t = 1.0 + k * DT
        f.predict_imu(t, tuple(rng.normal(0, 0.05, 3)))
        traces.append(np.trace(f.covariance()[:3, :3]))
        stale.append(f.estimate(t)[2])
    assert all(b > a for a, b in itertools.pairwise(traces))
    assert not stale[0] and stale[-1]
    assert stale.index(True) == pytest.approx(0.25 * IMU_HZ, abs=3)  # stale_after_s = 0.25
    p, _, _ = f.estimate(t)
    assert np.linalg.norm(np.subtract(p, (0.0, 0.0, 1.0))) < 0.05  # still a useful estimate
    t += DT
    f.predict_imu(t, (0.0, 0.0, 0.0))
    assert f.update_position(t, (0.0, 0.0, 1.0))
    assert not f.estimate(t)[2]
    assert np.trace(f.covariance()[:3, :3]) < traces[-1] / 10


def test_bad_inputs_never_raise_and_are_ignored() -> None:
    f = _hover_filter()
    x = f.state_vector()
    f.predict_imu(0.5, (0.0, 0.0, 0.0))  # older than the newest sample
    f.predict_imu(float("nan"), (0.0, 0.0, 0.0))
    assert np.allclose(f.state_vector(), x)
    f.predict_imu(1.0 + DT, (float("nan"), 0.0, 0.0))  # holds the last good sample
    assert np.all(np.isfinite(f.state_vector()))
    assert f.update_position(1.0, (float("nan"), 0.0, 1.0)) is False
    assert f.update_position(-5.0, (0.0, 0.0, 1.0)) is False  # older than the history
    assert f.stats.too_old == 1
    with pytest.raises(RuntimeError, match="reset"):
        ImuKalmanEstimator().predict_imu(0.0, (0.0, 0.0, 0.0))


def test_the_accelerometer_conversion_removes_gravity_in_the_lab_frame() -> None:
    g = 9.81
    euler = (0.1, -0.2, 0.7)
    a_true = (0.3, -0.4, 0.5)
    R = rotation_from_euler(euler)
    f_B = apply(transpose(R), (a_true[0], a_true[1], a_true[2] + g))
    assert np.allclose(accel_lab_from_specific_force(f_B, euler, g), a_true)
    # at rest and level the accelerometer reads +g up (FLU) and the lab acceleration is zero
    assert np.allclose(accel_lab_from_specific_force((0.0, 0.0, g), (0.0, 0.0, 0.0), g), 0.0)


def test_the_imu_filter_beats_the_constant_velocity_filter_on_velocity() -> None:
    rng = np.random.default_rng(5)
    n = int(6 * IMU_HZ)
    p, v, a = _truth(rng, n)
    imu, cv = make_estimator("imu"), make_estimator("cv")
    for f in (imu, cv):
        f.reset(0.0, tuple(p[0]), tuple(v[0]))
    e_imu, e_cv = [], []
    for i in range(n):
        k = i + 1
        a_m = tuple(a[i] + rng.normal(0, 0.1, 3) + 0.03)
        for f in (imu, cv):
            f.predict_imu(k * DT, a_m)
        if k % CAM_EVERY == 0:
            z = tuple(p[k] + rng.normal(0, SIG_P, 3))
            for f in (imu, cv):
                f.update_position(k * DT, z)
        if k > IMU_HZ:
            e_imu.append(np.subtract(imu.estimate(k * DT)[1], v[k]))
            e_cv.append(np.subtract(cv.estimate(k * DT)[1], v[k]))
    rms = [float(np.sqrt(np.mean(np.sum(np.square(e), axis=1)))) for e in (e_imu, e_cv)]
    assert rms[0] < 0.05
    assert rms[1] > 3 * rms[0]


def test_constant_velocity_filter_tracks_a_straight_line_and_predicts_to_the_query_time() -> None:
    rng = np.random.default_rng(6)
    f = ConstantVelocityEstimator(CvKalmanSpec(pos_sigma_m=0.005, q_m2_s3=0.01))
    f.reset(0.0, (0.0, 0.0, 1.0))
    vel = np.array([0.4, -0.2, 0.1])
    for k in range(1, 200):
        t = k / 30
        f.update_position(t - 0.03, tuple(np.array([0, 0, 1.0]) + vel * (t - 0.03)
                                          + rng.normal(0, 0.005, 3)))
    t = 199 / 30
    p, v, stale = f.estimate(t)
    assert np.allclose(v, vel, atol=0.03)
    assert np.allclose(p, np.array([0, 0, 1.0]) + vel * t, atol=0.01)  # latency removed
    assert not stale and f.estimate(t + 0.5)[2]
    assert f.update_position(t, (5.0, 0.0, 1.0)) is False  # gated
    assert f.update_position(0.0, (0.0, 0.0, 1.0)) is False  # older than its state


def test_make_estimator_refuses_unknown_names() -> None:
    with pytest.raises(ValueError, match="unknown name 'ekf'"):
        make_estimator("ekf")
    assert math.isnan(ImuKalmanEstimator().last_nis)
