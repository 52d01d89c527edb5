"""The simulated vehicle's inner loop: PX4's attitude cascade (default) or the thesis' attitude SMC.

PX4 cascade (``mc_att_control`` + ``mc_rate_control``), in the lab frame with body FLU:
quaternion attitude error -> P -> body-rate set-point (yaw weighted as PX4 does with
``MC_YAW_WEIGHT``) -> PID on body rates (derivative on the measurement, low-passed) -> angular
acceleration -> torque ``I alpha + Omega x I Omega``. The collective thrust follows its set-point
through a first-order lag, and set-points reach the controller after a fixed pipeline delay, so
that the closed loop responds like PX4 v1.16.0 SIH toward an offboard client (DESIGN 5: roll or
pitch +10 deg: dead time about 50 ms, 10-90 % rise 165-180 ms, overshoot about 10 %; yaw +30 deg:
dead 170 ms, rise 0.5 s, overshoot 27 % (a low-pass on the yaw-rate set-point gives the late
start); thrust first order, 75-80 ms).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from offboard.core import frames, model
from offboard.core.gains import Gains
from offboard.core.types import ZERO3, AttitudeCommand, State, Vec3, Vec4, VehicleParams

Quat = Vec4


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalise(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_between(u: Vec3, v: Vec3) -> Quat:
    """Shortest rotation taking unit vector u to unit vector v."""
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    c = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    if d < -0.999999:  # opposite: any perpendicular axis
        ax = (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0)
        c = (u[1] * ax[2] - u[2] * ax[1], u[2] * ax[0] - u[0] * ax[2], u[0] * ax[1] - u[1] * ax[0])
        return quat_normalise((0.0, c[0], c[1], c[2]))
    return quat_normalise((1.0 + d, c[0], c[1], c[2]))


@dataclass(frozen=True, slots=True)
class Px4AttitudeGains:
    """SI gains of the PX4-style cascade (tuned against DESIGN 5's measured SIH response)."""

    att_p: Vec3 = (7.5, 7.5, 2.5)  # (rad/s) per rad
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    rate_p: Vec3 = (16.5, 16.5, 4.5)  # (rad/s^2) per (rad/s)
    rate_i: Vec3 = (12.0, 12.0, 1.0)
    rate_d: Vec3 = (0.35, 0.35, 0.0)
    rate_i_limit: float = 8.0  # rad/s^2
    rate_d_cutoff_hz: float = 30.0
    max_rate: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    thrust_tau_s: float = 0.035  # thrust set-point lag (plus the 20 ms motor lag)
    delay_s: float = 0.02  # set-point pipeline delay
    yaw_rate_sp_tau_s: float = 0.15  # low-pass on the yaw-rate set-point (attitude mode)


class Px4AttitudeControl:
    """P attitude on the quaternion error, PID body rates: setpoints in, torques out."""

    name = "px4"

    def __init__(self, params: VehicleParams, gains: Px4AttitudeGains | None = None) -> None:
        self.params = params
        self.g = gains or Px4AttitudeGains()
        self.reset()

    def reset(self) -> None:
        self._i = [0.0, 0.0, 0.0]
        self._w_prev: Vec3 | None = None
        self._d_filt = [0.0, 0.0, 0.0]

    def rate_setpoint(self, q: Quat, q_sp: Quat, yaw_rate_ff: float = 0.0) -> Vec3:
        """PX4 AttitudeControl::update: reduced (tilt-first) attitude error, yaw weighted."""
        g = self.g
        R = frames.rotation_from_quat(q)
        Rd = frames.rotation_from_quat(q_sp)
        e_z = (R[0][2], R[1][2], R[2][2])
        e_z_d = (Rd[0][2], Rd[1][2], Rd[2][2])
        qd_red = quat_mul(quat_between(e_z, e_z_d), q)
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            qd = q_sp  # roll or pitch at 180 deg: take the full set-point
        else:
            # mix in the yaw part with MC_YAW_WEIGHT
            qmix = quat_mul(quat_conj(qd_red), q_sp)
            if qmix[0] < 0.0:
                qmix = (-qmix[0], -qmix[1], -qmix[2], -qmix[3])
            w = max(-1.0, min(1.0, qmix[0]))
            z = max(-1.0, min(1.0, qmix[3]))
            yw = g.yaw_weight
            a = yw * math.acos(w)
            b = yw * math.asin(z)
            qd = quat_mul(qd_red, (math.cos(a), 0.0, 0.0, math.sin(b)))
        qe = quat_mul(quat_conj(q), qd)
        s = 2.0 if qe[0] >= 0.0 else -2.0
        kz = g.att_p[2] / g.yaw_weight if g.yaw_weight > 0.0 else 0.0
        rate = [s * qe[1] * g.att_p[0], s * qe[2] * g.att_p[1], s * qe[3] * kz]
        # yaw-rate feed-forward about the world z axis, expressed in body axes
        if yaw_rate_ff != 0.0:
            rate[0] += R[2][0] * yaw_rate_ff
            rate[1] += R[2][1] * yaw_rate_ff
            rate[2] += R[2][2] * yaw_rate_ff
        for i in range(3):
            m = g.max_rate[i]
            rate[i] = max(-m, min(m, rate[i]))
        return (rate[0], rate[1], rate[2])

    def rate_control(self, dt: float, omega: Vec3, rate_sp: Vec3, landed: bool) -> Vec3:
        """PID on the body rates -> torques (N m, FLU)."""
        g = self.g
        prev = self._w_prev if self._w_prev is not None else omega
        a_d = 1.0 - math.exp(-2.0 * math.pi * g.rate_d_cutoff_hz * dt)
        ix, iy, iz = self.params.inertia_kg_m2
        inertia = (ix, iy, iz)
        alpha = [0.0, 0.0, 0.0]
        for i in range(3):
            e = rate_sp[i] - omega[i]
            dw = (omega[i] - prev[i]) / dt if dt > 0.0 else 0.0
            self._d_filt[i] += a_d * (dw - self._d_filt[i])
            if not landed:
                lim = g.rate_i_limit
                self._i[i] = max(-lim, min(lim, self._i[i] + g.rate_i[i] * e * dt))
            else:
                self._i[i] = 0.0
            alpha[i] = g.rate_p[i] * e + self._i[i] - g.rate_d[i] * self._d_filt[i]
        self._w_prev = omega
        p, q, r = omega
        # Omega x I Omega (gyroscopic feed-forward)
        gx = q * iz * r - r * iy * q
        gy = r * ix * p - p * iz * r
        gz = p * iy * q - q * ix * p
        return (inertia[0] * alpha[0] + gx, inertia[1] * alpha[1] + gy, inertia[2] * alpha[2] + gz)


@dataclass(frozen=True, slots=True)
class InnerSetpoint:
    """What the inner loop is asked to track (lab frame, FLU body).

    q_sp: attitude (None: rate mode); rates_sp: body rates (used when q_sp is None, else a
    yaw-rate feed-forward only); thrust_n: collective thrust U1.
    """

    q_sp: Quat | None
    rates_sp: Vec3
    thrust_n: float
    yaw_rate_ff: float = 0.0


class InnerLoop:
    """The vehicle's inner loop at its own rate: set-point delay line, thrust lag, attitude law,
    allocation. ``kind`` "px4" (default) or "smc" (the thesis' attitude SMC with its observer)."""

    def __init__(
        self,
        params: VehicleParams,
        rate_hz: float,
        kind: str = "px4",
        gains: Px4AttitudeGains | None = None,
        observer: str = "ndo",
        smc_gains: Gains | None = None,
        attitude: Any = None,
    ) -> None:
        """``attitude``: a controller with ``Px4AttitudeControl``'s interface to use instead (a
        realism profile's PX4 factory cascade)."""
        self.params = params
        self.kind = kind
        self.dt = 1.0 / rate_hz
        self.px4: Any = attitude if attitude is not None else Px4AttitudeControl(params, gains)
        self.g = self.px4.g
        n_delay = max(0, int(round(self.g.delay_s / self.dt)))
        self._line: deque[InnerSetpoint] = deque(maxlen=n_delay + 1)
        self._thrust = 0.0
        self._smc = None
        self._obs = None
        if kind == "smc":
            from offboard.core.controllers import make_controller
            from offboard.core.observers import make_observer

            g = smc_gains if smc_gains is not None else Gains()  # Table 3.2 by default
            self._smc = make_controller("smc", params, g.controller)
            self._obs = make_observer(observer, params, g.observer, "attitude")
        elif kind != "px4":
            raise ValueError(f"unknown inner loop {kind!r} (choose from px4, smc)")
        self._t = 0.0
        self.reset()

    def reset(self) -> None:
        self.px4.reset()
        self._line.clear()
        self._thrust = 0.0
        self._yaw_sp = 0.0
        self._t = 0.0
        self._last_torque: Vec3 = ZERO3
        self._last_thrust_applied = 0.0
        if self._smc is not None:
            self._smc.reset()
        if self._obs is not None:
            self._obs.reset(0.0)

    @property
    def thrust_n(self) -> float:
        return self._thrust

    def step(
        self,
        sp: InnerSetpoint,
        state: State,
        omega: Vec3,
        wr: float,
        landed: bool,
        applied: tuple[float, Vec3] | None = None,
    ) -> Vec4:
        """One inner tick: returns rotor-force commands (before the plant's saturation).

        ``state``/``omega`` are the vehicle's own (noisy, biased) attitude and gyro;
        ``applied`` = (U1, torque) the rotors produce now (after lag, saturation and faults),
        the input the SMC's observer sees (default: the last command)."""
        dt = self.dt
        self._t += dt
        self._line.append(sp)
        cur = self._line[0]
        a_thr = 1.0 - math.exp(-dt / self.g.thrust_tau_s) if self.g.thrust_tau_s > 0 else 1.0
        self._thrust += a_thr * (cur.thrust_n - self._thrust)
        thrust = self._thrust
        if self._smc is not None and self._obs is not None:
            from offboard.core.types import AppliedInput, Measurement

            if cur.q_sp is not None:
                euler_r = frames.euler_from_quat(cur.q_sp)
            else:  # rate mode: integrate the rates from the present attitude
                d = model.euler_rates_from_body(state.euler, cur.rates_sp)
                euler_r = (
                    state.euler[0] + d[0] * dt,
                    state.euler[1] + d[1] * dt,
                    state.euler[2] + d[2] * dt,
                )
            d_hat = self._obs.update(
                dt,
                Measurement(self._t, state),
                AppliedInput(*(applied or (self._last_thrust_applied, self._last_torque)), wr),
            )
            cmd = AttitudeCommand(euler_r, thrust, self.params.gravity_m_s2, True, cur.yaw_rate_ff)
            tau = self._smc.attitude(dt, state, cmd, d_hat, wr)
        else:
            if cur.q_sp is not None:
                q = frames.quat_from_euler(state.euler)
                rate_sp = self.px4.rate_setpoint(q, cur.q_sp, cur.yaw_rate_ff)
                tau_y = self.g.yaw_rate_sp_tau_s
                if tau_y > 0.0:  # PX4's yaw answers later than roll/pitch (DESIGN 5: 170 ms)
                    self._yaw_sp += (1.0 - math.exp(-dt / tau_y)) * (rate_sp[2] - self._yaw_sp)
                    rate_sp = (rate_sp[0], rate_sp[1], self._yaw_sp)
            else:
                rate_sp = cur.rates_sp
            tau = self.px4.rate_control(dt, omega, rate_sp, landed)
        if landed and thrust < 0.2 * self.params.hover_thrust_n:
            tau = ZERO3  # idle on the ground: no attitude authority demanded
        self._last_torque = tau
        self._last_thrust_applied = thrust
        return model.allocate(self.params, thrust, tau)
