"""The px4-sih realism profile: the calibration maths on known signals, the recorded ULogs'
figures, the comparison logic, and the profile vehicle's own figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.core import px4sih


def test_accel_noise_recovers_white_sigma_under_slow_motion() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(20000) * 0.004
    slow = np.stack([3.0 * np.sin(0.7 * t), np.cos(0.3 * t), 9.81 + 0.5 * np.sin(t)], axis=1)
    sig = np.array([0.25, 0.85, 0.7])
    a = slow + rng.standard_normal((len(t), 3)) * sig
    a[5000] += 40.0  # a touch-down impact must not move the figure
    got = px4sih.accel_noise(a)
    assert np.allclose(got, sig, rtol=0.03)


def test_accel_noise_mask_never_differences_across_a_gap() -> None:
    a = np.zeros((200, 3))
    a[100:] = 50.0  # a jump between two selected runs
    mask = np.ones(200, dtype=bool)
    mask[99:101] = False
    assert px4sih.accel_noise(a, mask) == (0.0, 0.0, 0.0)


def test_decorrelation_time_of_an_ou_process() -> None:
    rng = np.random.default_rng(2)
    dt, tau = 0.05, 5.0
    a = math.exp(-dt / tau)
    x = np.zeros(200000)
    for i in range(1, len(x)):
        x[i] = a * x[i - 1] + math.sqrt(1 - a * a) * rng.standard_normal()
    t = np.arange(len(x)) * dt
    assert px4sih.decorrelation_time(t, x) == pytest.approx(tau, rel=0.15)


def test_fit_attitude_step_recovers_a_known_model() -> None:
    rng = np.random.default_rng(3)
    dt = 0.01
    t = np.arange(3000) * dt
    sp = np.repeat(rng.uniform(-0.3, 0.3, 60), 50)[: len(t)]
    y = px4sih._second_order(sp, dt, 12.0, 0.6, 6)
    fit = px4sih.fit_attitude_step(t, sp, y)
    assert fit.delay_s == pytest.approx(0.06, abs=0.011)
    assert fit.wn_rad_s == pytest.approx(12.0, rel=0.05)
    assert fit.zeta == pytest.approx(0.6, abs=0.05)
    assert fit.fit_r2 > 0.99
    rise, _over = px4sih.step_metrics(12.0, 0.6)
    assert fit.rise_s == pytest.approx(rise, rel=0.05)


def test_compare_flags_figures_outside_30_percent_and_missing_ones() -> None:
    rows = px4sih.compare({"a": 1.0, "b": 1.0, "c": -0.27, "d": 2.0}, {"a": 1.29, "b": 0.69,
                                                                      "c": -0.3})
    ok = {r.name: r.ok for r in rows}
    assert ok == {"a": True, "b": False, "c": True, "d": False}
    assert "NO" in px4sih.format_table(rows)


def test_recorded_flight_figures_parse() -> None:
    from offboard.io import px4sih_ulog as ul

    f = ul.flight_figures(ul.DATA_DIR / "service-nogust.ulg.xz", fit_step=False)
    # what the data's README says of these flights
    assert -0.35 < f.ground_z_ned_m < -0.15
    assert 0.15 < f.accel_noise[0] < 0.4 and 0.6 < f.accel_noise[1] < 1.1
    assert 0.3 < f.error.rms_norm_m < 0.8
    assert f.error.rms_m[2] == max(f.error.rms_m)  # mostly height
    assert 0.45 < f.hover_thrust < 0.53
    assert 50.0 < f.flight_s < 70.0
    t, r, _p, th = ul.attitude_setpoints(ul.DATA_DIR / "service-nogust.ulg.xz")
    assert len(t) > 500 and t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert np.all(np.abs(r) < 0.6) and 0.3 < float(np.median(th)) < 0.7


def test_recorded_table_takes_means_and_the_no_gust_step() -> None:
    from offboard.io.px4sih_ulog import FlightFigures, recorded_table

    def fl(name: str, k: float) -> FlightFigures:
        err = px4sih.EstimateError((k, k, 2 * k), 3 * k, (4.0, 6.0, 8.0 * k))
        step = px4sih.StepFit(0.05, 12.0, 0.6, 0.15 * k, 0.1, 0.9)
        return FlightFigures(name, (k, 2 * k, 3 * k), err, -0.2 * k, step, 0.5 * k, 60.0)

    tab = recorded_table([fl("service-nogust.ulg.xz", 1.0), fl("service-gust.ulg.xz", 2.0)])
    assert tab["accel_noise_y"] == pytest.approx(3.0)
    assert tab["ekf_drift_xy"] == pytest.approx(5.0)
    assert tab["ekf_drift_z"] == pytest.approx(12.0)
    assert tab["att_rise"] == pytest.approx(0.15)  # the no-gust flight's, not the mean
    assert tab["hover_thrust"] == pytest.approx(0.5)


def test_sih_vehicle_hovers_at_half_thrust_with_pwm_linear_rotors() -> None:
    from offboard.core import model
    from offboard.sim.vehicle.profiles import sih_vehicle

    vp = sih_vehicle()
    assert model.max_rotor_force(vp) == pytest.approx(5.0)
    assert model.thrust_norm_from_force(vp, vp.hover_thrust_n) == pytest.approx(0.4905, abs=1e-3)
    # per-rotor roll lever 0.2 m, yaw 0.1 N m at 5 N
    mix = model.mixer(vp)
    assert abs(mix[1][0]) == pytest.approx(0.2) and abs(mix[3][0]) * 5.0 == pytest.approx(0.1)


def test_profile_attitude_step_rises_like_px4() -> None:
    from offboard.sim.vehicle.profiles import apply_profile
    from offboard.sim.vehicle.response import attitude_step
    from offboard.sim.vehicle.vehicle import VehicleConfig

    cfg = apply_profile(VehicleConfig(seed=4), "px4-sih")
    m = attitude_step(cfg, axis=0, step_deg=10.0, duration_s=1.5)
    assert 0.10 < m["rise_s"] < 0.25
    assert m["overshoot"] < 0.3


def test_profile_vehicle_ground_offset_and_drag() -> None:
    from offboard.sim.px4sih_sim import profile_vehicle

    v = profile_vehicle(seed=5)
    for _ in range(int(8.0 / v.dt)):
        v.step()
    p, _vel = v.position_estimate_L()
    assert 0.15 < p[2] < 0.4  # the estimate reads above the floor before arming (NED z < 0)
    assert v.true_state.p_L[2] == 0.0
    # drag: a vehicle coasting at 1 m/s decelerates at KDV/m = 1 m/s^2
    v2 = profile_vehicle(seed=5, start_z=20.0)
    x = list(v2.plant.x)
    x[3] = 1.0
    v2.plant.x = tuple(x)  # type: ignore[assignment]
    d = v2.cfg.disturbance.sample(np.array([0.0]))
    assert d[0][0] == pytest.approx(-1.0)


def test_unknown_profile_is_a_clear_error() -> None:
    from offboard.sim.vehicle.profiles import apply_profile
    from offboard.sim.vehicle.vehicle import VehicleConfig

    with pytest.raises(ValueError, match="unknown vehicle profile 'sih'"):
        apply_profile(VehicleConfig(), "sih")


def test_sitl_profile_option_builds_the_sih_vehicle() -> None:
    import argparse

    from offboard.app import cmd_sitl

    p = argparse.ArgumentParser()
    cmd_sitl.add_arguments(p)
    cfg, _ep = cmd_sitl.build(p.parse_args(["--profile", "px4-sih", "--no-persist"]))
    assert cfg.params.mass_kg == 1.0 and cfg.params.name == "px4-sih"
    assert cfg.estimate_error is not None and cfg.imu_noise is not None
    cfg0, _ = cmd_sitl.build(p.parse_args(["--no-persist"]))
    assert cfg0.params.name == "s500" and cfg0.estimate_error is None
    with pytest.raises(SystemExit):
        p.parse_args(["--profile", "gazebo"])


def test_ekf_like_error_is_smooth_enough_to_fuse_with_an_imu() -> None:
    from offboard.sim.vehicle.ekf_like import EkfLikeConfig, EkfLikeError

    e = EkfLikeError(EkfLikeConfig(), seed=7)
    dt = 0.004
    vs = np.array([e.step(dt, True)[1] for _ in range(20000)])
    acc = np.diff(vs, axis=0) / dt
    # the error's own acceleration stays well under the IMU's noise (0.25-0.85 m/s^2)
    assert float(acc.std(axis=0).max()) < 0.2
