"""A PX4-style cascade (the stock alternative): P position -> PID velocity -> acceleration,
virtual attitude and thrust as in eq. 5.87-5.92; P attitude -> PID body rates -> torques.

A disturbance estimate, when an observer is combined with it, enters as acceleration
feed-forward (position) and angular-acceleration feed-forward (attitude).
"""

from __future__ import annotations

import math

from offboard.core import model
from offboard.core.controllers.common import thrust_from_reference, virtual_attitude
from offboard.core.gains import ControllerGains
from offboard.core.types import AttitudeCommand, State, TrajectoryPoint, Vec3, VehicleParams


class PID:
    name = "pid"

    def __init__(self, params: VehicleParams, gains: ControllerGains) -> None:
        self.params = params
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        self._vel_i = [0.0, 0.0, 0.0]
        self._vel_err_prev: list[float] | None = None
        self._rate_i = [0.0, 0.0, 0.0]
        self._rate_err_prev: list[float] | None = None

    def position(
        self, dt: float, state: State, ref: TrajectoryPoint, d_hat_p: Vec3
    ) -> AttitudeCommand:
        g = self.gains.pid
        acc = [0.0, 0.0, 0.0]
        err = [0.0, 0.0, 0.0]
        for i in range(3):
            v_sp = ref.v[i] + g.pos_p[i] * (ref.p[i] - state.p_L[i])
            err[i] = v_sp - state.v_L[i]
        prev = self._vel_err_prev if self._vel_err_prev is not None else err
        lim = g.vel_i_limit_m_s2
        for i in range(3):
            self._vel_i[i] = max(-lim, min(lim, self._vel_i[i] + g.vel_i[i] * err[i] * dt))
            de = (err[i] - prev[i]) / dt if dt > 0.0 else 0.0
            acc[i] = ref.a[i] + g.vel_p[i] * err[i] + self._vel_i[i] + g.vel_d[i] * de - d_hat_p[i]
        self._vel_err_prev = err
        acc[2] += self.params.gravity_m_s2
        pg = self.gains.position
        phi_r, theta_r, uzd, feasible = virtual_attitude(
            pg, self.params.mass_kg, (acc[0], acc[1], acc[2]), ref.yaw
        )
        thrust = thrust_from_reference(self.params.mass_kg, uzd, phi_r, theta_r)
        return AttitudeCommand(
            (phi_r, theta_r, ref.yaw), thrust, uzd, feasible, ref.yaw_rate, ref.yaw_acc
        )

    def attitude(
        self,
        dt: float,
        state: State,
        cmd: AttitudeCommand,
        d_hat_euler: Vec3,
        rotor_speed_sum: float = 0.0,
    ) -> Vec3:
        g = self.gains.pid
        e = [cmd.euler_r[i] - state.euler[i] for i in range(3)]
        e[2] = (e[2] + math.pi) % (2.0 * math.pi) - math.pi
        # P attitude gives Euler-rate set-points (yaw rate feed-forward), mapped to body rates.
        rate_sp_euler = (g.att_p[0] * e[0], g.att_p[1] * e[1], g.att_p[2] * e[2] + cmd.yaw_rate_r)
        rate_sp = model.body_rates(state.euler, rate_sp_euler)
        omega = model.body_rates(state.euler, state.euler_rate)
        err = [rate_sp[i] - omega[i] for i in range(3)]
        prev = self._rate_err_prev if self._rate_err_prev is not None else err
        alpha = [0.0, 0.0, 0.0]
        for i in range(3):
            self._rate_i[i] = max(-5.0, min(5.0, self._rate_i[i] + g.rate_i[i] * err[i] * dt))
            de = (err[i] - prev[i]) / dt if dt > 0.0 else 0.0
            alpha[i] = g.rate_p[i] * err[i] + self._rate_i[i] + g.rate_d[i] * de
        self._rate_err_prev = err
        # Angular-acceleration feed-forward of the Euler-rate disturbance, in body axes.
        dff = model.body_rates(state.euler, d_hat_euler)
        ix, iy, iz = self.params.inertia_kg_m2
        return (
            ix * (alpha[0] - dff[0]),
            iy * (alpha[1] - dff[1]),
            iz * (alpha[2] - dff[2]),
        )
