"""A PX4-style cascade (the stock alternative): P position -> PID velocity -> acceleration,
virtual attitude and thrust as in eq. 5.87-5.92; P attitude -> PID body rates -> torques.

A disturbance estimate, when an observer is combined with it, enters as acceleration
feed-forward (position) and angular-acceleration feed-forward (attitude).
"""

from __future__ import annotations

import math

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
        rp, rv, ra = ref.p, ref.v, ref.a
        p, v = state.p_L, state.v_L
        pos_p = g.pos_p
        err = [
            rv[0] + pos_p[0] * (rp[0] - p[0]) - v[0],
            rv[1] + pos_p[1] * (rp[1] - p[1]) - v[1],
            rv[2] + pos_p[2] * (rp[2] - p[2]) - v[2],
        ]
        prev = self._vel_err_prev if self._vel_err_prev is not None else err
        lim = g.vel_i_limit_m_s2
        acc = [0.0, 0.0, 0.0]
        vi = self._vel_i
        vel_p, vel_i, vel_d = g.vel_p, g.vel_i, g.vel_d
        for i in (0, 1, 2):
            vi[i] = max(-lim, min(lim, vi[i] + vel_i[i] * err[i] * dt))
            de = (err[i] - prev[i]) / dt if dt > 0.0 else 0.0
            acc[i] = ra[i] + vel_p[i] * err[i] + vi[i] + vel_d[i] * de - d_hat_p[i]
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
        self, dt: float, state: State, cmd: AttitudeCommand, d_hat_a: Vec3, omega_r: float = 0.0
    ) -> Vec3:
        g = self.gains.pid
        ph, th, ps = state.euler
        r = cmd.euler_r
        e0, e1 = r[0] - ph, r[1] - th
        e2 = (r[2] - ps + math.pi) % (2.0 * math.pi) - math.pi
        # P attitude gives Euler-rate set-points (yaw rate feed-forward), mapped to body rates
        # Omega = W Theta' (eq. 3.1: model.body_rates, one set of trigonometry for the three)
        cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
        kp = g.att_p
        a, b, c = kp[0] * e0, kp[1] * e1, kp[2] * e2 + cmd.yaw_rate_r
        rate_sp = (a - sth * c, cph * b + sph * cth * c, -sph * b + cph * cth * c)
        a, b, c = state.euler_rate
        omega = (a - sth * c, cph * b + sph * cth * c, -sph * b + cph * cth * c)
        err = [rate_sp[0] - omega[0], rate_sp[1] - omega[1], rate_sp[2] - omega[2]]
        prev = self._rate_err_prev if self._rate_err_prev is not None else err
        alpha = [0.0, 0.0, 0.0]
        ri = self._rate_i
        rate_p, rate_i, rate_d = g.rate_p, g.rate_i, g.rate_d
        for i in (0, 1, 2):
            ri[i] = max(-5.0, min(5.0, ri[i] + rate_i[i] * err[i] * dt))
            de = (err[i] - prev[i]) / dt if dt > 0.0 else 0.0
            alpha[i] = rate_p[i] * err[i] + ri[i] + rate_d[i] * de
        self._rate_err_prev = err
        # Angular-acceleration feed-forward of the Euler-rate disturbance, in body axes.
        a, b, c = d_hat_a
        dff = (a - sth * c, cph * b + sph * cth * c, -sph * b + cph * cth * c)
        ix, iy, iz = self.params.inertia_kg_m2
        return (
            ix * (alpha[0] - dff[0]),
            iy * (alpha[1] - dff[1]),
            iz * (alpha[2] - dff[2]),
        )
