"""Pieces shared by the position and attitude laws (thesis chapters 3-5, DESIGN 4)."""

from __future__ import annotations

import math

from offboard.core import model
from offboard.core.gains import AttitudeGains, PositionGains
from offboard.core.types import AttitudeCommand, State, TrajectoryPoint, Vec3, VehicleParams


def position_law(
    g: PositionGains, gravity: float, state: State, ref: TrajectoryPoint, d_hat: Vec3
) -> Vec3:
    """Desired acceleration U_p / m (m/s^2, L) of the backstepping position law.

    ch3 (eq. 3.52 as corrected in DESIGN 4), e1 = p_r - p, e2 = e1' + K1 e1:
        U_p / m = e1 + K2 e2 + K1 e1' + p_r'' + g e_z - d_hat
    ch5 (eq. 5.79):  U_p = (K1 + K2) e1' + K1 K2 e1 + p_r'' - d_hat - G
    """
    p, v = state.p_L, state.v_L
    rp, rv, ra = ref.p, ref.v, ref.a
    gk1, gk2 = g.k1, g.k2
    out = [0.0, 0.0, 0.0]
    ch3 = g.form == "ch3"
    for i in (0, 1, 2):
        e1 = rp[i] - p[i]
        de1 = rv[i] - v[i]
        k1, k2 = gk1[i], gk2[i]
        if ch3:
            out[i] = e1 + k2 * (de1 + k1 * e1) + k1 * de1 + ra[i] - d_hat[i]
        else:
            out[i] = (k1 + k2) * de1 + k1 * k2 * e1 + ra[i] - d_hat[i]
    return (out[0], out[1], out[2] + gravity)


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
    for the attitude law (DESIGN 4: the thesis never says how to get them). Discretised exactly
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


def attitude_smc(
    params: VehicleParams,
    g: AttitudeGains,
    form: str,
    state: State,
    ref: tuple[Vec3, Vec3, Vec3],
    d_hat: Vec3,
    rotor_speed_sum: float,
    sliding: bool = True,
) -> Vec3:
    """Attitude law -> body torques T_prop = I W U_Theta (eq. 4.92).

    form "ch3" (eq. 3.74 with 3.69 corrected): s = e3' + K3 e3,
        U_Theta = e3 + K3 e3' - Phi + Theta_r'' - d_hat + K4 s + A sign(s)
    form "ch5" (eq. 5.81): U_Theta = (K1 + K2) e' + K1 K2 e + Theta_r'' - d_hat - Phi
        + A sign(e' + K1 e)
    ``sliding=False`` drops the A sign(s) term: the standard backstepping attitude law.
    ref = (Theta_r, Theta_r', Theta_r'').
    """
    return attitude_smc_c(
        model.constants(params), g, form == "ch3", state, ref, d_hat, rotor_speed_sum, sliding
    )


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
    """:func:`attitude_smc` with the model constants pre-extracted (the controllers' hot path)."""
    th_r, dth_r, ddth_r = ref
    euler, rate = state.euler, state.euler_rate
    phi0, phi1, phi2, cph, sph, cth, sth = model.phi_trig(c, euler, rate, rotor_speed_sum)
    phi = (phi0, phi1, phi2)
    gk1, gk2, ga, vs = g.k1, g.k2, g.a, g.varsigma
    u = [0.0, 0.0, 0.0]
    for i in (0, 1, 2):
        e = th_r[i] - euler[i]
        if i == 2:  # yaw error on the circle
            e = (e + math.pi) % (2.0 * math.pi) - math.pi
        de = dth_r[i] - rate[i]
        k1, k2 = gk1[i], gk2[i]
        s = de + k1 * e
        if ch3:
            ui = e + k1 * de + k2 * s
        else:
            ui = (k1 + k2) * de + k1 * k2 * e
        if sliding:
            ui += ga[i] * (s / (abs(s) + vs))  # A sat(s), eq. 3.75
        u[i] = ui + ddth_r[i] - d_hat[i] - phi[i]
    # T_prop = I W U_Theta (eq. 4.92): model.psi_inverse_apply with the trigonometry above
    u1, u2, u3 = u
    return (
        c[1] * (u1 - sth * u3),
        c[2] * (cph * u2 + sph * cth * u3),
        c[3] * (-sph * u2 + cph * cth * u3),
    )


def make_command(
    g: PositionGains,
    params: VehicleParams,
    state: State,
    ref: TrajectoryPoint,
    d_hat: Vec3,
    thrust_measured: bool,
) -> AttitudeCommand:
    """Position law -> virtual attitude -> thrust: the outer loop of bsmc, smc, backstepping."""
    m = params.mass_kg
    u = position_law(g, params.gravity_m_s2, state, ref, d_hat)
    phi_r, theta_r, uzd, feasible = virtual_attitude(g, m, u, ref.yaw)
    if thrust_measured:
        thrust = thrust_from_measured(m, uzd, state.euler, g.max_tilt_rad)
    else:
        thrust = thrust_from_reference(m, uzd, phi_r, theta_r)
    return AttitudeCommand(
        (phi_r, theta_r, ref.yaw), thrust, uzd, feasible, ref.yaw_rate, ref.yaw_acc
    )
