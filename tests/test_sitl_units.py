"""Unit tests of the simulated vehicle's parts: PX4 custom-mode encoding, the inner loop's
step responses against DESIGN 5's measured PX4 SIH figures, the EV estimator's delay handling,
the parameter store. No sockets."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest

from offboard.io import px4
from offboard.io.px4 import Px4Mode
from offboard.sim.vehicle import VehicleConfig
from offboard.sim.vehicle.estimator import EvEstimator
from offboard.sim.vehicle.params import ParamError, ParamStore
from offboard.sim.vehicle.response import attitude_step, thrust_step
from offboard.sim.vehicle.targets import AttitudeTarget

# --- custom mode ---------------------------------------------------------------------------------


def test_custom_mode_golden_numbers() -> None:
    # (sub << 24) | (main << 16), worked out by hand
    assert px4.encode_custom_mode(Px4Mode.OFFBOARD) == 6 << 16 == 393216
    assert px4.encode_custom_mode(Px4Mode.AUTO_LOITER) == (3 << 24) | (4 << 16) == 50593792
    assert px4.encode_custom_mode(Px4Mode.AUTO_TAKEOFF) == (2 << 24) | (4 << 16)
    assert px4.encode_custom_mode(Px4Mode.AUTO_LAND) == (6 << 24) | (4 << 16)
    assert px4.encode_custom_mode(Px4Mode.POSCTL) == 3 << 16
    assert px4.mode_name(393216) == "OFFBOARD"
    assert px4.mode_name((9 << 24) | (77 << 16)) == "UNKNOWN(77,9)"


@pytest.mark.parametrize("mode", list(Px4Mode))
def test_custom_mode_round_trips(mode: Px4Mode) -> None:
    assert Px4Mode.from_custom_mode(px4.encode_custom_mode(mode)) is mode
    assert px4.mode_from_set_mode(*px4.set_mode_params(mode)) is mode
    assert Px4Mode.from_name(mode.name_px4) is mode


def test_set_mode_reading_follows_px4_commander() -> None:
    assert px4.mode_from_set_mode(1, 4, 0) is Px4Mode.AUTO_MISSION  # AUTO without sub mode
    assert px4.mode_from_set_mode(1, 3, 7) is Px4Mode.POSCTL  # unknown POSCTL sub mode
    assert px4.mode_from_set_mode(1, 42, 0) is None
    assert px4.mode_from_set_mode(math.nan, 6, 0) is None
    assert px4.mode_from_set_mode(64 | 8, 0, 0) is Px4Mode.POSCTL  # base mode only
    assert px4.mode_from_set_mode(0, 6, 0) is None  # custom flag missing, no base flags


def test_base_mode_armed_flag_and_names() -> None:
    assert px4.is_armed(px4.base_mode(Px4Mode.OFFBOARD, True))
    assert not px4.is_armed(px4.base_mode(Px4Mode.OFFBOARD, False))
    assert px4.base_mode(Px4Mode.AUTO_LOITER, False) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    with pytest.raises(ValueError, match="unknown PX4 mode"):
        Px4Mode.from_name("AUTO.DANCE")
    with pytest.raises(ValueError):
        px4.encode_custom_mode((300, 0))


# --- inner loop vs measured PX4 SIH (DESIGN 5) -----------------------------------------------


@pytest.mark.parametrize("axis", [0, 1])
def test_roll_and_pitch_steps_respond_like_px4_sih(axis: int) -> None:
    m = attitude_step(VehicleConfig(), axis, 10.0)
    assert 0.04 <= m["dead_s"] <= 0.06  # about 50 ms
    assert 0.160 <= m["rise_s"] <= 0.185  # 165-180 ms
    assert 0.05 <= m["overshoot"] <= 0.15  # about 10 %
    assert m["settle_s"] <= 1.6  # 0.7-1.6 s


def test_yaw_step_is_slower_with_more_overshoot() -> None:
    m = attitude_step(VehicleConfig(), 2, 30.0, 3.0)
    assert 0.14 <= m["dead_s"] <= 0.2  # PX4: 170 ms
    assert 0.35 <= m["rise_s"] <= 0.6  # PX4: 0.5 s
    assert 0.15 <= m["overshoot"] <= 0.35  # PX4: 27 %


def test_thrust_step_is_first_order_75_to_80_ms() -> None:
    assert 0.070 <= thrust_step(VehicleConfig())["tau_s"] <= 0.085


def test_smc_inner_loop_tracks_a_roll_step() -> None:
    m = attitude_step(VehicleConfig(inner="smc"), 0, 10.0)
    assert m["overshoot"] < 0.3 and m["rise_s"] < 0.5


# --- estimator -----------------------------------------------------------------------------------


def _track(ev_delay_s: float, model_delay_s: float) -> float:
    """RMS position error of the EV estimator on a sine, vision delayed by ``ev_delay_s``."""
    rng = random.Random(3)
    est = EvEstimator()
    dt, w, a = 0.004, 2.0, 0.5
    est.reset(0.0, (0.0, 0.0, 0.0), (a * w, 0.0, 0.0))
    est.initialised = True
    errs = []
    next_cam = 0.0
    for k in range(1, 2500):
        t = k * dt
        acc = -a * w * w * math.sin(w * t)
        est.predict(t, (acc + rng.gauss(0, 0.05), 0.0, 0.0))
        if t >= next_cam:
            next_cam += 1 / 30
            tc = t - ev_delay_s
            z = a * math.sin(w * tc) + rng.gauss(0, 0.003)
            est.fuse(t - model_delay_s, (z, 0.0, 0.0), (1e-5, 1e-5, 1e-5))
        if t > 2.0:
            errs.append(est.estimate()[0][0] - a * math.sin(w * t))
    return math.sqrt(sum(e * e for e in errs) / len(errs))


def test_ev_delay_compensation_beats_fusing_late_samples_as_fresh() -> None:
    right = _track(0.06, 0.06)
    wrong = _track(0.06, 0.0)
    assert right < 0.5 * wrong
    assert right < 0.01


def test_estimator_rejects_non_finite_samples() -> None:
    est = EvEstimator()
    assert not est.fuse(0.0, (math.nan, 0.0, 0.0), (1e-4,) * 3)
    assert est.rejected == 1


# --- parameters ----------------------------------------------------------------------------------


def test_param_store_types_errors_and_persistence(tmp_path: Path) -> None:
    path = tmp_path / "p.json"
    ps = ParamStore(path)
    assert ps.get("COM_OF_LOSS_T") == 1.0 and ps.is_int("EKF2_EV_CTRL")
    assert ps.set("EKF2_EV_CTRL", 14.6) == 15.0
    with pytest.raises(ParamError, match="unknown parameter 'NOPE'"):
        ps.set("NOPE", 1.0)
    with pytest.raises(ParamError, match="non-finite"):
        ps.set("COM_OF_LOSS_T", math.nan)
    assert ParamStore(path).get("EKF2_EV_CTRL") == 15.0
    path.write_text("{ not json")
    assert ParamStore(path).get("EKF2_EV_CTRL") == 0.0  # a damaged file falls back to defaults


def test_pwm_range_parameters_shape_the_inverse_motor_curve() -> None:
    from offboard.core import model
    from offboard.sim.vehicle import SimVehicle

    v = SimVehicle(VehicleConfig())
    assert v.params.get("PWM_MAIN_MIN1") == v.vp.motor.pwm_min_us == 1000.0
    assert v.set_attitude_target(AttitudeTarget((1.0, 0.0, 0.0, 0.0), None, 0.5)) is None
    u_default = v.att_sp.thrust_n
    assert u_default == pytest.approx(model.force_from_thrust_norm(v.vp, 0.5))
    v.params.set("PWM_MAIN_MIN1", 1100, persist=False)
    v.set_attitude_target(AttitudeTarget((1.0, 0.0, 0.0, 0.0), None, 0.5))
    assert v.att_sp.thrust_n > u_default  # PWM(0.5) is now 1550 us instead of 1500 us
