"""The simulator's noisy and Kinect sensing models (offboard.sim.sensing_vision)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from offboard.core.types import SensingSpec, VehicleParams
from offboard.sim.sensing_vision import KinectSensing, NoisySensing

G = 9.81


def _truth(t: float) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    """Eq. 3.83's circle with a 4 rad/s wobble (a gust response), attitude from the thrust."""
    w, wg, A = 2 * math.pi / 40, 4.0, 0.03
    p = (0.5 * math.sin(w * t) + A * math.sin(wg * t), 0.5 * math.cos(w * t) + A * math.sin(wg * t),
         1.0 + 0.01 * math.sin(wg * t))
    v = (0.5 * w * math.cos(w * t) + A * wg * math.cos(wg * t),
         -0.5 * w * math.sin(w * t) + A * wg * math.cos(wg * t), 0.01 * wg * math.cos(wg * t))
    a = (-0.5 * w * w * math.sin(w * t) - A * wg * wg * math.sin(wg * t),
         -0.5 * w * w * math.cos(w * t) - A * wg * wg * math.sin(wg * t),
         -0.01 * wg * wg * math.sin(wg * t))
    f = np.array([a[0], a[1], a[2] + G])
    n = f / np.linalg.norm(f)
    theta, phi = math.atan2(n[0], n[2]), math.asin(-n[1])
    return (*p, *v, phi, theta, 0.0, 0.0, 0.0, 0.0), a


def _fly(sensing: NoisySensing, seconds: float, seed: int = 1) -> dict[str, float]:
    h = 0.001
    x0, _ = _truth(0.0)
    sensing.reset(seed, 0.0, x0)
    for k in range(1, int(seconds / h) + 1):
        t = k * h
        x, a = _truth(t)
        sensing.step(t, x, a)
        if k % 10 == 0:
            s = sensing.state(t)
            assert all(math.isfinite(c) for c in (*s.p_L, *s.v_L, *s.euler, *s.euler_rate))
    return sensing.metrics()


KEYS = {"est_pos_rms_m", "est_vel_rms_m_s", "detection_rate"}


@pytest.mark.parametrize("estimator, pos_rms", [("imu", 0.01), ("cv", 0.04)])
def test_noisy_sensing_reports_its_metrics(estimator: str, pos_rms: float) -> None:
    spec = SensingSpec(kind="noisy", estimator=estimator)  # type: ignore[arg-type]
    m = _fly(NoisySensing(spec, VehicleParams()), 6.0)
    assert set(m) >= KEYS
    assert m["detection_rate"] == 1.0
    assert m["meas_pos_rms_m"] == pytest.approx(math.sqrt(3) * spec.pos_sigma_m, rel=0.2)
    assert m["est_pos_rms_m"] < pos_rms


def test_the_imu_filter_gives_much_better_velocity_than_the_cv_filter() -> None:
    imu = _fly(NoisySensing(SensingSpec(kind="noisy", estimator="imu"), VehicleParams()), 8.0)
    cv = _fly(NoisySensing(SensingSpec(kind="noisy", estimator="cv"), VehicleParams()), 8.0)
    assert imu["est_vel_rms_m_s"] < 0.05
    assert cv["est_vel_rms_m_s"] > 3 * imu["est_vel_rms_m_s"]


def test_dropouts_lower_the_detection_rate_and_are_bridged() -> None:
    spec = SensingSpec(kind="noisy", dropout_prob=0.3)
    m = _fly(NoisySensing(spec, VehicleParams()), 6.0)
    assert 0.6 < m["detection_rate"] < 0.8
    assert m["est_pos_rms_m"] < 0.02
    assert m["stale_fraction"] == 0.0


def test_a_camera_that_never_sees_the_drone_makes_the_estimate_stale() -> None:
    spec = SensingSpec(kind="noisy", dropout_prob=1.0)
    m = _fly(NoisySensing(spec, VehicleParams()), 2.0)
    assert m["detection_rate"] == 0.0
    assert m["stale_fraction"] > 0.8


def test_kinect_sensing_renders_detects_and_fuses() -> None:
    sensing = KinectSensing(SensingSpec(kind="kinect"), VehicleParams())
    m = _fly(sensing, 3.0)
    assert m["detection_rate"] >= 0.99
    assert m["meas_pos_rms_m"] < 0.015
    assert m["est_pos_rms_m"] < 0.01
    assert m["est_vel_rms_m_s"] < 0.05
    assert m["vision_ms_mean"] > 0.0


def test_the_same_seed_gives_the_same_run() -> None:
    spec = replace(SensingSpec(kind="noisy"), dropout_prob=0.1)
    a = _fly(NoisySensing(spec, VehicleParams()), 2.0, seed=4)
    b = _fly(NoisySensing(spec, VehicleParams()), 2.0, seed=4)
    assert a == b
    c = _fly(NoisySensing(spec, VehicleParams()), 2.0, seed=5)
    assert c != a


def test_bad_rates_are_refused() -> None:
    with pytest.raises(ValueError, match="camera_rate_hz"):
        NoisySensing(SensingSpec(kind="noisy", camera_rate_hz=0.0), VehicleParams())


def test_kinect_sensing_in_the_closed_loop_simulator() -> None:
    from offboard.config.scenario import load_scenario
    from offboard.sim.closed_loop import run

    sc = load_scenario("ch3-circle-gust")
    sc = replace(sc, sensing=replace(sc.sensing, kind="kinect", estimator="imu"))
    res = run(sc, controller="bsmc", observer="ndo", rate_hz=100, inner_rate_hz=500,
              duration_s=6.0, keep_series=False)
    m = res.metrics
    assert not m["diverged"]
    assert m["detection_rate"] >= 0.99
    assert m["est_vel_rms_m_s"] < 0.05
    assert m["pos_max_m"]["norm"] < 0.15
