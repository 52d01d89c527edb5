"""What makes one simulated vehicle (``VehicleConfig``), the faults injected into it, the
counters of refused input and the IMU sample it reports."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.core.types import ZERO3, Vec3, Vec4, VehicleParams

EV_FRESH_S = 1.0  # local position stays valid this long after the last fused vision sample
MAX_ABS_M = 1.0e4  # anything farther is not a set-point


@dataclass(frozen=True, slots=True)
class Faults:
    """Fault injection. motor_efficiency: per motor (1 = healthy); imu biases are added to the
    nominal ones; link: one-way delay (s) and loss probability for every datagram."""

    motor_efficiency: Vec4 = (1.0, 1.0, 1.0, 1.0)
    accel_bias_m_s2: Vec3 = ZERO3
    gyro_bias_rad_s: Vec3 = ZERO3
    link_delay_s: float = 0.0
    link_loss: float = 0.0


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Everything that makes one simulated vehicle."""

    params: VehicleParams = field(default_factory=lambda: VehicleParams(layout="x"))
    inner: str = "px4"
    inner_rate_hz: float = 250.0
    gains: Any = None  # offboard.core.gains.Gains for the ``smc`` inner loop (None: Table 3.2)
    plant_rate_hz: float = 1000.0
    seed: int = 0
    disturbance: Any = None  # offboard.core.disturbances.Disturbance
    faults: Faults = field(default_factory=Faults)
    param_file: Path | None = None
    param_overrides: dict[str, float] = field(default_factory=dict)
    start_p_L: Vec3 = ZERO3
    start_yaw_L: float = math.pi / 2.0  # nose North (PX4 boots with yaw 0 NED)
    # sensor noise (1 sigma)
    pos_sigma_m: float = 0.002  # the position estimate without vision (PX4 SIH's GPS-like)
    vel_sigma_m_s: float = 0.005  # and its velocity
    att_sigma_rad: float = 0.001  # the AHRS' Euler angles
    accel_sigma_m_s2: float = 0.05  # accelerometer, per axis
    accel_bias_m_s2: Vec3 = (0.02, -0.015, 0.03)  # accelerometer bias (FLU), before faults
    gyro_sigma_rad_s: float = 0.005  # gyro, per axis
    gyro_bias_rad_s: Vec3 = ZERO3
    battery_cells: int = 4
    battery_capacity_mah: float = 5000.0
    # realism profile hooks (``offboard.sim.vehicle.profiles``): per-axis IMU noise (ImuNoise),
    # an EKF-like local position error (EkfLikeConfig), the inner attitude controller's factory
    imu_noise: Any = None
    estimate_error: Any = None
    attitude: Any = None


@dataclass(slots=True)
class Counters:
    """Bad or refused input, by kind (reported on exit and by the tests)."""

    bad_frames: int = 0  # undecodable, truncated, or a handler's error
    unknown_messages: int = 0  # not a message this vehicle knows
    rejected_setpoints: int = 0  # SET_ATTITUDE_TARGET / SET_POSITION_TARGET refused
    rejected_commands: int = 0  # COMMAND_ACK other than ACCEPTED or UNSUPPORTED
    unsupported_commands: int = 0  # COMMAND_ACK UNSUPPORTED
    rejected_params: int = 0  # unknown name, wrong type, out of PX4's range
    rejected_vision: int = 0  # vision sample not finite, gated out, or in a foreign frame
    dropped_link: int = 0  # datagrams lost to an injected link fault

    def as_dict(self) -> dict[str, int]:
        return {k: int(getattr(self, k)) for k in self.__slots__}


@dataclass(slots=True)
class ImuSample:
    t: float
    accel_frd: Vec3
    gyro_frd: Vec3
