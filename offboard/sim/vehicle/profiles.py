"""Realism profiles of the simulated vehicle. ``px4-sih``: the vehicle as PX4 v1.16's SIH
simulator flies it (airframe 10040 ``sihsim_quadx``, factory parameters), calibrated on the
recorded flights in ``tests/data/px4-sih`` (``python -m benchmarks px4sih`` prints recorded
against simulated figures):

- SIH's airframe: 1.0 kg, inertia 0.025 / 0.025 / 0.030 kg m^2, 5 N per rotor (linear in the
  normalised input: hover thrust 0.49), 0.1 N m rotor torque, 0.2 m roll/pitch arms, motor lag
  SIH_T_TAU 0.05 s, linear drag 1.0 N/(m/s) and angular damping 0.025 N m/(rad/s);
- the IMU as PX4 sees SIH's (white noise per FRD axis at 250 Hz, larger once armed, no bias);
- an EKF2-like local position (``ekf_like``) when external vision is not fused;
- PX4's attitude cascade with factory gains (``px4_attitude``) as the inner loop.

The flight service keeps its own vehicle file (the S500's 1.354 kg): flying one vehicle with
another's model is the model error the recorded flights had.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from offboard.core.types import MotorCurve, Vec3, VehicleParams
from offboard.sim.vehicle.ekf_like import EkfLikeConfig
from offboard.sim.vehicle.px4_attitude import Px4FactoryAttitude, sih_torque_scale

PROFILES = ("default", "px4-sih")

SIH_MASS_KG = 1.0
SIH_INERTIA = (0.025, 0.025, 0.030)
SIH_T_MAX_N = 5.0
SIH_Q_MAX_N_M = 0.1
SIH_L_ROLL_M = 0.2
SIH_KDV = 1.0  # N/(m/s)
SIH_KDW = 0.025  # N m/(rad/s)
SIH_T_TAU_S = 0.05


def sih_vehicle() -> VehicleParams:
    """SIH's quadrotor in our airframe model: X layout whose per-rotor roll/pitch lever is
    SIH_L_ROLL, thrust linear in the normalised input over PWM 1000-2000 us."""
    return VehicleParams(
        mass_kg=SIH_MASS_KG,
        inertia_kg_m2=SIH_INERTIA,
        arm_m=SIH_L_ROLL_M * math.sqrt(2.0),
        drag_ratio_m=SIH_Q_MAX_N_M / SIH_T_MAX_N,
        motor=MotorCurve(a2=0.0, a1=1000.0 / SIH_T_MAX_N, a0=1000.0),
        motor_time_constant_s=SIH_T_TAU_S,
        layout="x",
        name="px4-sih",
    )


@dataclass(frozen=True, slots=True)
class ImuNoise:
    """White-noise sigma per FRD axis, motors stopped / armed (accelerometer m/s^2, gyro
    rad/s), at the vehicle's inner rate (250 Hz, as PX4's sensor_combined)."""

    accel_idle: Vec3 = (0.049, 0.050, 0.049)
    accel_armed: Vec3 = (0.254, 0.851, 0.708)
    gyro_idle: Vec3 = (0.0049, 0.0049, 0.0050)
    gyro_armed: Vec3 = (0.076, 0.044, 0.015)

    def sigmas(self, armed: bool) -> tuple[Vec3, Vec3]:
        return (self.accel_armed, self.gyro_armed) if armed else (self.accel_idle, self.gyro_idle)


class SihDrag:
    """SIH's linear drag -KDV v (lab) and angular damping -KDW omega on the vehicle's true state,
    added to an optional inner disturbance (the gust). Small-angle: the damping acts on the Euler
    rates. Held over one inner tick (4 ms against time constants of 1 s)."""

    def __init__(self, inner: Any = None) -> None:
        self.inner = inner
        self.vehicle: Any = None

    def bind(self, vehicle: Any) -> None:
        self.vehicle = vehicle
        if self.inner is not None and hasattr(self.inner, "vehicle"):
            self.inner.vehicle = vehicle

    def sample(self, ts: Any) -> Any:
        ts = np.asarray(ts, dtype=float)
        out = (
            np.asarray(self.inner.sample(ts), dtype=float)
            if self.inner is not None
            else np.zeros((len(ts), 6))
        )
        v = self.vehicle
        if v is None:
            return out
        x = v.plant.x
        m = v.vp.mass_kg
        ix, iy, iz = v.vp.inertia_kg_m2
        drag = np.array(
            [
                -SIH_KDV / m * x[3],
                -SIH_KDV / m * x[4],
                -SIH_KDV / m * x[5],
                -SIH_KDW / ix * x[9],
                -SIH_KDW / iy * x[10],
                -SIH_KDW / iz * x[11],
            ]
        )
        return out + drag


def apply_profile(cfg: Any, name: str) -> Any:
    """``cfg`` (a VehicleConfig) as profile ``name`` flies it; "default" returns it unchanged."""
    if name == "default":
        return cfg
    if name != "px4-sih":
        raise ValueError(f"unknown vehicle profile {name!r} (choose from {', '.join(PROFILES)})")
    vp = sih_vehicle()
    scale = sih_torque_scale(SIH_L_ROLL_M, SIH_L_ROLL_M, SIH_T_MAX_N, SIH_Q_MAX_N_M)
    return replace(
        cfg,
        params=vp,
        inner="px4",
        inner_rate_hz=250.0,
        disturbance=SihDrag(cfg.disturbance),
        accel_bias_m_s2=(0.0, 0.0, 0.0),
        gyro_bias_rad_s=(0.0, 0.0, 0.0),
        imu_noise=ImuNoise(),
        estimate_error=EkfLikeConfig(),
        attitude=lambda params: Px4FactoryAttitude(params, scale),
    )
