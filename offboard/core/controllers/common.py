"""Pieces shared by the position and attitude laws (thesis chapters 3-5, docs/design/control.md)."""

from __future__ import annotations

import math
from collections.abc import Callable

from offboard.core import model
from offboard.core.gains import AttitudeGains, PositionGains
from offboard.core.types import AttitudeCommand, State, TrajectoryPoint, Vec3, VehicleParams


def position_law(
    g: PositionGains, gravity: float, state: State, ref: TrajectoryPoint, d_hat: Vec3
) -> Vec3:
    """Desired acceleration U_p / m (m/s^2, L) of the backstepping position law.

    ch3 (eq. 3.52 as corrected in docs/design/control.md), e1 = p_r - p, e2 = e1' + K1 e1:
        U_p / m = e1 + K2 e2 + K1 e1' + p_r'' + g e_z - d_hat
    ch5 (eq. 5.79):  U_p = (K1 + K2) e1' + K1 K2 e1 + p_r'' - d_hat - G
    """
    p0, p1, p2 = state.p_L
    v0, v1, v2 = state.v_L
    r0, r1, r2 = ref.p
    w0, w1, w2 = ref.v
    a0, a1, a2 = ref.a
    k10, k11, k12 = g.k1
    k20, k21, k22 = g.k2
    e0, e1, e2 = r0 - p0, r1 - p1, r2 - p2  # e1 of each axis
    d0, d1, d2 = w0 - v0, w1 - v1, w2 - v2  # its derivative e1'
    if g.form == "ch3":
        return (
            e0 + k20 * (d0 + k10 * e0) + k10 * d0 + a0 - d_hat[0],
            e1 + k21 * (d1 + k11 * e1) + k11 * d1 + a1 - d_hat[1],
            e2 + k22 * (d2 + k12 * e2) + k12 * d2 + a2 - d_hat[2] + gravity,
        )
    return (
        (k10 + k20) * d0 + k10 * k20 * e0 + a0 - d_hat[0],
        (k11 + k21) * d1 + k11 * k21 * e1 + a1 - d_hat[1],
        (k12 + k22) * d2 + k12 * k22 * e2 + a2 - d_hat[2] + gravity,
    )


def virtual_attitude(
    g: PositionGains, mass: float, u: Vec3, yaw_r: float
) -> tuple[float, float, float, bool]:
    """(phi_r, theta_r, u_zd, feasible) from the desired acceleration (eq. 5.87-5.88).

    The principal arctan branch needs U_zd > 0 (Remark 4.4/4.6): below ``u_zd_min`` it is
    clamped and the command flagged infeasible; the tilt is saturated to ``max_tilt_rad``.
    """
    uxd, uyd, uzd = u
    feasible = True
    if not uzd > g.u_zd_min_m_s2:  # also catches NaN
        uzd = g.u_zd_min_m_s2
        feasible = False
    cps, sps = math.cos(yaw_r), math.sin(yaw_r)
    theta_r = math.atan((cps * uxd + sps * uyd) / uzd)  # eq. 5.87
    phi_r = math.atan(math.cos(theta_r) * (sps * uxd - cps * uyd) / uzd)  # eq. 5.88
    lim = g.max_tilt_rad
    if abs(theta_r) > lim or abs(phi_r) > lim:
        theta_r = max(-lim, min(lim, theta_r))
        phi_r = max(-lim, min(lim, phi_r))
        feasible = False
    return phi_r, theta_r, uzd, feasible


def thrust_from_reference(mass: float, uzd: float, phi_r: float, theta_r: float) -> float:
    """U1 = m U_zd / (c_phi_r c_theta_r) (eq. 5.92)."""
    return mass * uzd / (math.cos(phi_r) * math.cos(theta_r))


def thrust_from_measured(mass: float, uzd: float, euler: Vec3, max_tilt: float) -> float:
    """U1 = m U_z / (c_phi c_theta) with the measured angles (eq. 3.53), tilt-limited."""
    c = math.cos(min(abs(euler[0]), max_tilt)) * math.cos(min(abs(euler[1]), max_tilt))
    return mass * uzd / c


class CommandFilter:
    """Second-order, critically damped filter on (phi_r, theta_r) giving Theta_r' and Theta_r''
    for the attitude law (docs/design/control.md: the thesis never says how to get them).
    Discretised exactly
    for a zero-order-held input; the yaw reference's rates come from the trajectory."""

    def __init__(self, omega_rad_s: float) -> None:
        self.omega = omega_rad_s
        self._dt = -1.0
        self._ad: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 1.0)
        self._bd: tuple[float, float] = (0.0, 0.0)
        self.x: list[float] | None = None  # phi, dphi, theta, dtheta

    def reset(self) -> None:
        self.x = None

    def _discretise(self, dt: float) -> None:
        w = self.omega
        e = math.exp(-w * dt)
        # x' = [[0, 1], [-w^2, -2w]] x + [0, w^2] u  (double pole at -w)
        a11 = e * (1.0 + w * dt)
        a12 = e * dt
        a21 = -e * w * w * dt
        a22 = e * (1.0 - w * dt)
        self._ad = (a11, a12, a21, a22)
        self._bd = (1.0 - a11, -a21)
        self._dt = dt

    def step(self, dt: float, phi_r: float, theta_r: float) -> tuple[Vec3, Vec3]:
        """Returns ((phi_f, dphi_f, ddphi_f), (theta_f, dtheta_f, ddtheta_f))."""
        x = self.x
        if x is None:
            x = self.x = [phi_r, 0.0, theta_r, 0.0]
        elif dt > 0.0:
            if dt != self._dt:
                self._discretise(dt)
            a11, a12, a21, a22 = self._ad
            b1, b2 = self._bd
            p, d = x[0], x[1]
            x[0] = a11 * p + a12 * d + b1 * phi_r
            x[1] = a21 * p + a22 * d + b2 * phi_r
            p, d = x[2], x[3]
            x[2] = a11 * p + a12 * d + b1 * theta_r
            x[3] = a21 * p + a22 * d + b2 * theta_r
        w2, w2x = self.omega * self.omega, 2.0 * self.omega
        dd_phi = w2 * (phi_r - x[0]) - w2x * x[1]
        dd_th = w2 * (theta_r - x[2]) - w2x * x[3]
        return (x[0], x[1], dd_phi), (x[2], x[3], dd_th)


def sat(s: float, varsigma: float) -> float:
    """sign(s) smoothed as s / (|s| + varsigma) (eq. 3.75)."""
    return s / (abs(s) + varsigma)


def attitude_smc_c(
    c: model.Constants,
    g: AttitudeGains,
    ch3: bool,
    state: State,
    ref: tuple[Vec3, Vec3, Vec3],
    d_hat: Vec3,
    rotor_speed_sum: float,
    sliding: bool = True,
) -> Vec3:
    """Attitude law -> body torques T_prop = I W U_Theta (eq. 4.92), with the model constants
    ``c`` pre-extracted (the controllers' hot path).

    ch3 (eq. 3.74 with 3.69 corrected): s = e3' + K3 e3,
        U_Theta = e3 + K3 e3' - Phi + Theta_r'' - d_hat + K4 s + A sign(s)
    otherwise (eq. 5.81): U_Theta = (K1 + K2) e' + K1 K2 e + Theta_r'' - d_hat - Phi
        + A sign(e' + K1 e)
    ``sliding=False`` drops the A sign(s) term: the standard backstepping attitude law.
    ref = (Theta_r, Theta_r', Theta_r'')."""
    (r0, r1, r2), (w0, w1, w2), (a0, a1, a2) = ref
    ph, th, ps = state.euler
    dph, dth, dps = state.euler_rate
    phi0, phi1, phi2, cph, sph, cth, sth = model.phi_trig(
        c, state.euler, state.euler_rate, rotor_speed_sum
    )
    k10, k11, k12 = g.k1
    k20, k21, k22 = g.k2
    # e3 = Theta_r - Theta (the yaw error on the circle) and its derivative, per axis
    e0, e1 = r0 - ph, r1 - th
    e2 = (r2 - ps + math.pi) % (2.0 * math.pi) - math.pi
    d0, d1, d2 = w0 - dph, w1 - dth, w2 - dps
    s0, s1, s2 = d0 + k10 * e0, d1 + k11 * e1, d2 + k12 * e2
    if ch3:
        u0 = e0 + k10 * d0 + k20 * s0
        u1 = e1 + k11 * d1 + k21 * s1
        u2 = e2 + k12 * d2 + k22 * s2
    else:
        u0 = (k10 + k20) * d0 + k10 * k20 * e0
        u1 = (k11 + k21) * d1 + k11 * k21 * e1
        u2 = (k12 + k22) * d2 + k12 * k22 * e2
    if sliding:  # A sat(s), eq. 3.75
        A0, A1, A2 = g.a
        vs = g.varsigma
        u0 += A0 * (s0 / (abs(s0) + vs))
        u1 += A1 * (s1 / (abs(s1) + vs))
        u2 += A2 * (s2 / (abs(s2) + vs))
    u0 = u0 + a0 - d_hat[0] - phi0
    u1 = u1 + a1 - d_hat[1] - phi1
    u2 = u2 + a2 - d_hat[2] - phi2
    # T_prop = I W U_Theta (eq. 4.92): model.psi_inverse_apply with the trigonometry above
    return (
        c[1] * (u0 - sth * u2),
        c[2] * (cph * u1 + sph * cth * u2),
        c[3] * (-sph * u1 + cph * cth * u2),
    )


def make_command(
    g: PositionGains,
    params: VehicleParams,
    state: State,
    ref: TrajectoryPoint,
    d_hat: Vec3,
    thrust_measured: bool,
    lead: Callable[[Vec3], Vec3] | None = None,
) -> AttitudeCommand:
    """Position law -> virtual attitude -> thrust: the outer loop of bsmc, smc, backstepping.
    ``lead``: predicts the disturbance estimate over the inner loop's lag (controllers.lag)."""
    m = params.mass_kg
    if lead is not None:
        d_hat = lead(d_hat)
    u = position_law(g, params.gravity_m_s2, state, ref, d_hat)
    phi_r, theta_r, uzd, feasible = virtual_attitude(g, m, u, ref.yaw)
    if thrust_measured:
        thrust = thrust_from_measured(m, uzd, state.euler, g.max_tilt_rad)
    else:
        thrust = thrust_from_reference(m, uzd, phi_r, theta_r)
    return AttitudeCommand(
        (phi_r, theta_r, ref.yaw), thrust, uzd, feasible, ref.yaw_rate, ref.yaw_acc
    )
