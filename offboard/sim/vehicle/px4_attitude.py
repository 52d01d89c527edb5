"""PX4 v1.16's attitude cascade with its factory parameters, as the ``px4-sih`` profile's inner
loop: ``mc_att_control`` (P on the quaternion error, yaw weighted) then ``mc_rate_control`` (PID
on the filtered gyro, derivative on the measured angular acceleration, normalised torque out),
then the control allocator's scaling of a normalised torque to N m on SIH's quadrotor.

Gains are the parameter values stored in the recorded ULogs (MC_ROLL_P, MC_ROLLRATE_P/I/D/K,
MC_RR_INT_LIM, MC_*RATE_MAX, MC_YAW_WEIGHT, MC_YAW_TQ_CUTOFF, IMU_GYRO_CUTOFF,
IMU_DGYRO_CUTOFF). Body axes FLU; the gains are the same on FRD (per-axis, sign-symmetric).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.core.types import Vec3, VehicleParams
from offboard.sim.vehicle.inner import Px4AttitudeControl, Px4AttitudeGains, Quat


@dataclass(frozen=True, slots=True)
class Px4FactoryGains:
    """PX4 v1.16 factory multicopter attitude and rate gains (normalised torque per rad/s)."""

    att_p: Vec3 = (6.5, 6.5, 2.8)
    yaw_weight: float = 0.4
    max_rate_deg_s: Vec3 = (220.0, 220.0, 200.0)
    rate_p: Vec3 = (0.15, 0.15, 0.2)
    rate_i: Vec3 = (0.2, 0.2, 0.1)
    rate_d: Vec3 = (0.003, 0.003, 0.0)
    rate_k: Vec3 = (1.0, 1.0, 1.0)
    rate_int_lim: Vec3 = (0.3, 0.3, 0.3)
    gyro_cutoff_hz: float = 40.0
    dgyro_cutoff_hz: float = 30.0
    yaw_torque_cutoff_hz: float = 2.0
    # what InnerLoop reads: the thrust set-point reaches the motors unfiltered (SIH_T_TAU is
    # the plant's motor lag) after the offboard pipeline's delay
    thrust_tau_s: float = 0.0
    delay_s: float = 0.02
    yaw_rate_sp_tau_s: float = 0.0


def sih_torque_scale(arm_roll_m: float, arm_pitch_m: float, t_max_n: float, q_max_n_m: float
                     ) -> Vec3:
    """N m per unit normalised torque on SIH's quad X: the allocator's pseudo-inverse, normalised
    as PX4 does (roll/pitch columns scaled to a norm of sqrt(n/2), yaw to its maximum), drives
    each rotor by +-1/sqrt2 per unit roll or pitch and +-1 per unit yaw; SIH turns rotor inputs
    u into torques L T_MAX sum(+-u) and Q_MAX sum(+-u)."""
    k = 4.0 / math.sqrt(2.0)
    return (arm_roll_m * t_max_n * k, arm_pitch_m * t_max_n * k, q_max_n_m * 4.0)


def _lp_alpha(cutoff_hz: float, dt: float) -> float:
    return 1.0 if cutoff_hz <= 0.0 else 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


class Px4FactoryAttitude:
    """Drop-in for ``Px4AttitudeControl`` (``rate_setpoint``, ``rate_control``, ``reset``, ``g``)
    with PX4's factory gains and normalised-torque rate loop."""

    name = "px4-factory"

    def __init__(
        self, params: VehicleParams, torque_scale_n_m: Vec3, gains: Px4FactoryGains | None = None
    ) -> None:
        self.params = params
        self.g = gains or Px4FactoryGains()
        self.torque_scale = torque_scale_n_m
        g = self.g
        self._att = Px4AttitudeControl(
            params,
            Px4AttitudeGains(
                att_p=g.att_p,
                yaw_weight=g.yaw_weight,
                max_rate=(
                    math.radians(g.max_rate_deg_s[0]),
                    math.radians(g.max_rate_deg_s[1]),
                    math.radians(g.max_rate_deg_s[2]),
                ),
            ),
        )
        self.reset()

    def reset(self) -> None:
        self._i = [0.0, 0.0, 0.0]
        self._w_f: list[float] | None = None
        self._dw_f = [0.0, 0.0, 0.0]
        self._yaw_tq = 0.0

    def rate_setpoint(self, q: Quat, q_sp: Quat, yaw_rate_ff: float = 0.0) -> Vec3:
        """mc_att_control: the same law as PX4's AttitudeControl::update."""
        return self._att.rate_setpoint(q, q_sp, yaw_rate_ff)

    def rate_control(self, dt: float, omega: Vec3, rate_sp: Vec3, landed: bool) -> Vec3:
        """mc_rate_control on the gyro -> torque (N m, FLU) through the allocator's scale."""
        g = self.g
        a_w = _lp_alpha(g.gyro_cutoff_hz, dt)
        a_d = _lp_alpha(g.dgyro_cutoff_hz, dt)
        if self._w_f is None:
            self._w_f = list(omega)
        u = [0.0, 0.0, 0.0]
        for i in range(3):
            w_prev = self._w_f[i]
            self._w_f[i] += a_w * (omega[i] - w_prev)
            dw = (self._w_f[i] - w_prev) / dt if dt > 0.0 else 0.0
            self._dw_f[i] += a_d * (dw - self._dw_f[i])
            e = rate_sp[i] - self._w_f[i]
            k = g.rate_k[i]
            out = k * (g.rate_p[i] * e + self._i[i] - g.rate_d[i] * self._dw_f[i])
            if not landed:
                # PX4 RateControl::updateIntegral: the I gain fades with large rate errors
                f = e / math.radians(400.0)
                f = max(0.0, 1.0 - f * f)
                lim = g.rate_int_lim[i]
                self._i[i] = max(-lim, min(lim, self._i[i] + f * g.rate_i[i] * e * dt))
            else:
                self._i[i] = 0.0
            u[i] = max(-1.0, min(1.0, out))
        self._yaw_tq += _lp_alpha(g.yaw_torque_cutoff_hz, dt) * (u[2] - self._yaw_tq)
        s = self.torque_scale
        return (u[0] * s[0], u[1] * s[1], self._yaw_tq * s[2])
