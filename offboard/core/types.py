"""Typed values shared by every part of offboard.

Frames (docs/design/frames.md): lab frame L is ENU, z up; body frame B is FLU. Euler angles are
ZYX, stored as ``(phi, theta, psi)`` = (roll, pitch, yaw) in rad. Everything is SI.

Vectors are tuples of three floats: fixed length (checked by the type checker and by
:func:`vec3`), immutable, and fast in the scalar hot paths of the controllers and the simulator.
Convert with ``np.asarray`` where a batch computation wants arrays.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)


def vec3(values: Iterable[float], name: str = "vector") -> Vec3:
    """Validate and convert to a Vec3: exactly three finite floats."""
    out = tuple(float(v) for v in values)
    if len(out) != 3:
        raise ValueError(f"{name}: expected 3 components, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name}: non-finite component in {out}")
    return (out[0], out[1], out[2])


def is_finite3(v: Vec3) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


@dataclass(frozen=True, slots=True)
class MotorCurve:
    """Per-motor PWM(f) = a2 f^2 + a1 f + a0 (eq. 2.37, f in N, PWM in us) and PX4's PWM range."""

    a2: float = -13.0701
    a1: float = 227.6249
    a0: float = 1036.3
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Physical parameters of the vehicle (thesis chapter 2-3; docs/design/model.md).

    ``arm_m`` is h, the centre-to-rotor distance; ``drag_ratio_m`` is c in U4 = c sum (-1)^i f_i
    (eq. 2.38 gives c = 1/72.17 m); ``thrust_factor`` is b in f = b w^2.
    """

    mass_kg: float = 1.354
    inertia_kg_m2: Vec3 = (0.0126, 0.0125, 0.0235)
    arm_m: float = 0.225
    rotor_inertia_kg_m2: float = 3.357e-5
    gravity_m_s2: float = 9.81
    thrust_factor: float = 1.4e-5
    drag_ratio_m: float = 1.0 / 72.17
    motor: MotorCurve = field(default_factory=MotorCurve)
    motor_time_constant_s: float = 0.02
    layout: Literal["plus", "x"] = "plus"
    name: str = "s500"

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2


@dataclass(frozen=True, slots=True)
class State:
    """Rigid-body state in the lab frame.

    p_L, v_L: position (m) and velocity (m/s) of the centre of mass in L.
    euler: (phi, theta, psi) ZYX Euler angles of B relative to L (rad).
    euler_rate: their time derivatives (rad/s); body rates are W(euler) euler_rate (eq. 3.1).
    """

    p_L: Vec3 = ZERO3
    v_L: Vec3 = ZERO3
    euler: Vec3 = ZERO3
    euler_rate: Vec3 = ZERO3


@dataclass(frozen=True, slots=True)
class TrajectoryPoint:
    """Reference at one instant: position, velocity, acceleration (L) and yaw with its rates."""

    p: Vec3 = ZERO3
    v: Vec3 = ZERO3
    a: Vec3 = ZERO3
    yaw: float = 0.0
    yaw_rate: float = 0.0
    yaw_acc: float = 0.0


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """Output of a position law: virtual attitude (eq. 5.87-5.88) and collective thrust (5.92).

    euler_r: (phi_r, theta_r, psi_r) rad; thrust_n: U1 in N (>= 0);
    u_zd: the desired vertical acceleration term (m/s^2, must be > 0: Remark 4.6);
    feasible: False when u_zd <= 0 or the tilt had to be saturated.
    yaw_rate_r/yaw_acc_r: the yaw reference's derivatives (phi/theta rates come from the
    attitude command filter).
    """

    euler_r: Vec3
    thrust_n: float
    u_zd: float
    feasible: bool = True
    yaw_rate_r: float = 0.0
    yaw_acc_r: float = 0.0


@dataclass(frozen=True, slots=True)
class DisturbanceEstimate:
    """Disturbance estimates as accelerations (docs/design/model.md): d_p in m/s^2 (L), d_euler in
    rad/s^2."""

    d_p: Vec3 = ZERO3
    d_euler: Vec3 = ZERO3


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the controller and the observers see at time ``t`` (s): the measured or estimated
    state. Observers that need only positions and angles (KDO) ignore the rates."""

    t: float
    state: State


@dataclass(frozen=True, slots=True)
class AppliedInput:
    """The input applied over the interval that ends at the measurement time.

    thrust_n: U1 (N); torque_b: body torques (h U2, h U3, U4) in N m (FLU);
    rotor_speed_sum: omega_r = w1 - w2 + w3 - w4 (rad/s) for the gyroscopic term.
    """

    thrust_n: float
    torque_b: Vec3 = ZERO3
    rotor_speed_sum: float = 0.0


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """Full output of one controller step: the attitude command and the body torques."""

    command: AttitudeCommand
    torque_b: Vec3


@dataclass(frozen=True, slots=True)
class SensingSpec:
    """How the simulated controller sees the vehicle (``--sensing``).

    ideal: the true state. noisy: camera position at ``camera_rate_hz`` with ``pos_sigma_m``
    noise and ``latency_s``, attitude/rate noise, IMU specific force with noise and bias, fused by
    the estimator named by ``estimator`` ("imu": IMU-aided Kalman filter; "cv": position-only
    constant-velocity filter). kinect: the same through rendered frames and blob detection.
    """

    kind: Literal["ideal", "noisy", "kinect"] = "ideal"
    camera_rate_hz: float = 30.0
    pos_sigma_m: float = 0.01
    latency_s: float = 0.03
    att_sigma_rad: float = 0.002
    rate_sigma_rad_s: float = 0.01
    imu_rate_hz: float = 250.0
    accel_sigma_m_s2: float = 0.05
    accel_bias_m_s2: Vec3 = (0.02, -0.015, 0.03)
    gyro_sigma_rad_s: float = 0.005
    dropout_prob: float = 0.0
    estimator: Literal["imu", "cv"] = "imu"
    # the estimator fuses this long on the hovering vehicle before the controller takes over, as
    # in a flight (it fuses through PX4's take-off); 0: both start cold at t = 0
    warmup_s: float = 2.0


@dataclass(frozen=True, slots=True)
class ModelError:
    """How the simulated airframe differs from the vehicle file the controller uses."""

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    thrust_scale: float = 1.0  # actual rotor force per commanded force
