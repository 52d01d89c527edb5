"""Quadrotor dynamics with the corrections of DESIGN section 3 (thesis eq. 3.1-3.4, 2.28-2.38).

Written with plain floats: these functions run thousands of times per simulated second.

Translational (eq. 3.2a, DESIGN 3.6):  p'' = R(Theta) e_z U1 / m - g e_z + d_p
Rotational (eq. 3.2b, DESIGN 3.1-3.3): Theta'' = Phi + Psi T_prop + d_Theta,
    Psi = (I W)^-1,  Phi = -(I W)^-1 [I N + Omega x (I Omega) + T_g],
    T_g = Omega x [0, 0, J_r omega_r],  omega_r = w1 - w2 + w3 - w4.
"""

from __future__ import annotations

import math

from offboard.core.types import ZERO3, MotorCurve, Vec3, Vec4, VehicleParams

State12 = tuple[float, ...]  # (x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi)
State12Like = tuple[float, ...] | list[float]


# --- kinematics ----------------------------------------------------------------------------------


def euler_rate_matrix(euler: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """W(Theta) with Omega = W Theta' (eq. 3.1, third row corrected: DESIGN 3.1)."""
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    return ((1.0, 0.0, -sth), (0.0, cph, sph * cth), (0.0, -sph, cph * cth))


def body_rates(euler: Vec3, euler_rate: Vec3) -> Vec3:
    """Omega = W Theta' (eq. 3.1), body FLU rates in rad/s."""
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    dph, dth, dps = euler_rate
    return (dph - sth * dps, cph * dth + sph * cth * dps, -sph * dth + cph * cth * dps)


def euler_rates_from_body(euler: Vec3, omega: Vec3) -> Vec3:
    """Theta' = W^-1 Omega (singular at theta = +-pi/2)."""
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    p, q, r = omega
    a = q * sph + r * cph
    return (p + a * sth / cth, q * cph - r * sph, a / cth)


def n_term(euler: Vec3, euler_rate: Vec3) -> Vec3:
    """N = W' Theta' (DESIGN 3.2: the thesis drops c_th in N2 and truncates N3)."""
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    dph, dth, dps = euler_rate
    return (
        -cth * dth * dps,
        -sph * dph * dth + cph * cth * dph * dps - sph * sth * dth * dps,
        -cph * dph * dth - sph * cth * dph * dps - cph * sth * dth * dps,
    )


def phi_term(params: VehicleParams, euler: Vec3, euler_rate: Vec3, omega_r: float) -> Vec3:
    """Phi(Theta, Theta') = -(I W)^-1 [I N + Omega x I Omega + T_g] (eq. 3.2b, DESIGN 3.3):
    the Euler-angle acceleration with no propeller torque and no disturbance."""
    x = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *euler, *euler_rate)
    dx = derivative_c(constants(params), x, 0.0, ZERO3, omega_r, ZERO3, ZERO3)
    return (dx[9], dx[10], dx[11])


def _w_inverse(
    cph: float, sph: float, cth: float, sth: float, p: float, q: float, r: float
) -> Vec3:
    a = q * sph + r * cph
    return (p + a * sth / cth, q * cph - r * sph, a / cth)


def psi_apply(params: VehicleParams, euler: Vec3, torque_b: Vec3) -> Vec3:
    """U_Theta = Psi T_prop = (I W)^-1 T_prop (eq. 3.2b, 5.8)."""
    ix, iy, iz = params.inertia_kg_m2
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    return _w_inverse(cph, sph, cth, sth, torque_b[0] / ix, torque_b[1] / iy, torque_b[2] / iz)


def psi_inverse_apply(params: VehicleParams, euler: Vec3, u_theta: Vec3) -> Vec3:
    """T_prop = I W U_Theta: the torques that realise an Euler-angle acceleration (eq. 4.92)."""
    ix, iy, iz = params.inertia_kg_m2
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    u1, u2, u3 = u_theta
    return (
        ix * (u1 - sth * u3),
        iy * (cph * u2 + sph * cth * u3),
        iz * (-sph * u2 + cph * cth * u3),
    )


def thrust_direction(euler: Vec3) -> Vec3:
    """R(Theta) e_z: the third column of eq. (3.1)-(3.2)."""
    ph, th, ps = euler
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    cps, sps = math.cos(ps), math.sin(ps)
    return (cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth)


# --- full dynamics -------------------------------------------------------------------------------


def derivative(
    params: VehicleParams,
    x: State12Like,
    thrust_n: float,
    torque_b: Vec3,
    omega_r: float,
    d_p: Vec3,
    d_euler: Vec3,
) -> State12:
    """Time derivative of the 12-state (eq. 3.2a-b with DESIGN 3.1-3.6)."""
    return derivative_c(constants(params), x, thrust_n, torque_b, omega_r, d_p, d_euler)


Constants = tuple[float, float, float, float, float, float]


def constants(params: VehicleParams) -> Constants:
    """(m, Ix, Iy, Iz, J_r, g): what :func:`derivative_c` reads, looked up once per caller."""
    ix, iy, iz = params.inertia_kg_m2
    return (
        params.mass_kg, ix, iy, iz, params.rotor_inertia_kg_m2, params.gravity_m_s2
    )


def derivative_c(
    c: Constants,
    x: State12Like,
    thrust_n: float,
    torque_b: Vec3,
    omega_r: float,
    d_p: Vec3,
    d_euler: Vec3,
) -> State12:
    """:func:`derivative` with the constants pre-extracted (the simulator's hot path)."""
    m, ix, iy, iz, jr, gravity = c
    ph, th, ps = x[6], x[7], x[8]
    dph, dth, dps = x[9], x[10], x[11]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    cps, sps = math.cos(ps), math.sin(ps)
    a = thrust_n / m
    ax = (cph * sth * cps + sph * sps) * a + d_p[0]
    ay = (cph * sth * sps - sph * cps) * a + d_p[1]
    az = cph * cth * a - gravity + d_p[2]
    p = dph - sth * dps
    q = cph * dth + sph * cth * dps
    r = -sph * dth + cph * cth * dps
    n1 = -cth * dth * dps
    n2 = -sph * dph * dth + cph * cth * dph * dps - sph * sth * dth * dps
    n3 = -cph * dph * dth - sph * cth * dph * dps - cph * sth * dth * dps
    h = jr * omega_r
    g1 = q * (iz * r) - r * (iy * q) + q * h
    g2 = r * (ix * p) - p * (iz * r) - p * h
    g3 = p * (iy * q) - q * (ix * p)
    b1 = (torque_b[0] - g1) / ix - n1
    b2 = (torque_b[1] - g2) / iy - n2
    b3 = (torque_b[2] - g3) / iz - n3
    s = b2 * sph + b3 * cph
    return (
        x[3],
        x[4],
        x[5],
        ax,
        ay,
        az,
        dph,
        dth,
        dps,
        b1 + s * sth / cth + d_euler[0],
        b2 * cph - b3 * sph + d_euler[1],
        s / cth + d_euler[2],
    )


def kinetic_energy(params: VehicleParams, x: State12) -> float:
    """Translational plus rotational kinetic energy (J): 1/2 m v.v + 1/2 Omega^T I Omega."""
    m = params.mass_kg
    ix, iy, iz = params.inertia_kg_m2
    p, q, r = body_rates((x[6], x[7], x[8]), (x[9], x[10], x[11]))
    return 0.5 * m * (x[3] ** 2 + x[4] ** 2 + x[5] ** 2) + 0.5 * (
        ix * p * p + iy * q * q + iz * r * r
    )


# --- allocation (plus layout of chapters 3-5, X layout of eq. 2.28/2.32) --------------------------


def mixer(params: VehicleParams) -> tuple[Vec4, Vec4, Vec4, Vec4]:
    """Rows map rotor forces (f1..f4) to (U1, tau_x, tau_y, tau_z).

    plus (DESIGN 3.5): U1 = sum f, tau_x = h (f4 - f2), tau_y = h (f3 - f1),
    tau_z = c (-f1 + f2 - f3 + f4).
    X (eq. 2.28): tau_x = l/sqrt2 (f3 + f4 - f1 - f2), tau_y = l/sqrt2 (f1 + f4 - f2 - f3),
    tau_z = c (-f1 + f2 - f3 + f4).
    """
    h, c = params.arm_m, params.drag_ratio_m
    if params.layout == "plus":
        return (
            (1.0, 1.0, 1.0, 1.0),
            (0.0, -h, 0.0, h),
            (-h, 0.0, h, 0.0),
            (-c, c, -c, c),
        )
    k = h / math.sqrt(2.0)
    return (
        (1.0, 1.0, 1.0, 1.0),
        (-k, -k, k, k),
        (k, -k, -k, k),
        (-c, c, -c, c),
    )


def wrench_from_forces(params: VehicleParams, f: Vec4) -> tuple[float, Vec3]:
    """(U1, torque_b) produced by rotor forces f."""
    M = mixer(params)
    u = [M[i][0] * f[0] + M[i][1] * f[1] + M[i][2] * f[2] + M[i][3] * f[3] for i in range(4)]
    return u[0], (u[1], u[2], u[3])


def allocate(params: VehicleParams, thrust_n: float, torque_b: Vec3) -> Vec4:
    """Rotor forces that realise (U1, torque_b), before saturation (the mixer inverse)."""
    h, c = params.arm_m, params.drag_ratio_m
    t0 = thrust_n / 4.0
    tx, ty, tz = torque_b
    yz = tz / (4.0 * c)
    if params.layout == "plus":
        return (
            t0 - ty / (2.0 * h) - yz,
            t0 - tx / (2.0 * h) + yz,
            t0 + ty / (2.0 * h) - yz,
            t0 + tx / (2.0 * h) + yz,
        )
    k = 4.0 * h / math.sqrt(2.0)
    return (
        t0 - tx / k + ty / k - yz,
        t0 - tx / k - ty / k + yz,
        t0 + tx / k - ty / k - yz,
        t0 + tx / k + ty / k + yz,
    )


def saturate_forces(f: Vec4, f_max: float) -> Vec4:
    """Clamp rotor forces to 0 <= f_i <= f_max (DESIGN 3.7)."""
    return (
        min(max(f[0], 0.0), f_max),
        min(max(f[1], 0.0), f_max),
        min(max(f[2], 0.0), f_max),
        min(max(f[3], 0.0), f_max),
    )


def rotor_speed_sum(params: VehicleParams, f: Vec4) -> float:
    """omega_r = w1 - w2 + w3 - w4 with w_i = sqrt(f_i / b) (DESIGN 3.4)."""
    b = params.thrust_factor
    w = [math.sqrt(max(fi, 0.0) / b) for fi in f]
    return w[0] - w[1] + w[2] - w[3]


# --- motor curve (eq. 2.37) and PX4 normalised thrust (DESIGN 5) ---------------------------------


def pwm_from_force(curve: MotorCurve, f: float) -> float:
    """PWM_us(f) = a2 f^2 + a1 f + a0 (eq. 2.37)."""
    return (curve.a2 * f + curve.a1) * f + curve.a0


def force_from_pwm(curve: MotorCurve, pwm_us: float) -> float:
    """Inverse of eq. (2.37) on its rising branch; 0 below the curve's zero-force PWM."""
    a, b, c = curve.a2, curve.a1, curve.a0 - pwm_us
    if pwm_us <= curve.a0:
        return 0.0
    if a == 0.0:
        return -c / b
    disc = b * b - 4.0 * a * c
    if disc <= 0.0:  # beyond the vertex: the maximum force of the curve
        return -b / (2.0 * a)
    return (-b + math.sqrt(disc)) / (2.0 * a)


def max_rotor_force(params: VehicleParams) -> float:
    """Force per rotor at PWM_MAX (eq. 2.37 inverted): about 7.26 N for the S500."""
    return force_from_pwm(params.motor, params.motor.pwm_max_us)


def thrust_norm_from_force(params: VehicleParams, thrust_n: float) -> float:
    """U1 (N) -> PX4 normalised thrust: f = U1/4 -> PWM(f) -> (PWM - MIN)/(MAX - MIN), clamped."""
    curve = params.motor
    # clamp to the rising branch: beyond the PWM_MAX force the quadratic would turn back down
    f = min(max(thrust_n, 0.0) / 4.0, force_from_pwm(curve, curve.pwm_max_us))
    pwm = pwm_from_force(curve, f) if f > 0.0 else curve.pwm_min_us
    u = (pwm - curve.pwm_min_us) / (curve.pwm_max_us - curve.pwm_min_us)
    return min(max(u, 0.0), 1.0)


def force_from_thrust_norm(params: VehicleParams, thrust_norm: float) -> float:
    """PX4 normalised thrust -> U1 (N): the simulated vehicle's inverse of the same curve."""
    curve = params.motor
    u = min(max(thrust_norm, 0.0), 1.0)
    pwm = curve.pwm_min_us + u * (curve.pwm_max_us - curve.pwm_min_us)
    return 4.0 * force_from_pwm(curve, pwm)


def motor_lag_step(f: Vec4, f_cmd: Vec4, decay: float) -> Vec4:
    """Exact first-order lag over one step: f + (f_cmd - f)(1 - decay), decay = exp(-dt/tau)."""
    k = 1.0 - decay
    return (
        f[0] + (f_cmd[0] - f[0]) * k,
        f[1] + (f_cmd[1] - f[1]) * k,
        f[2] + (f_cmd[2] - f[2]) * k,
        f[3] + (f_cmd[3] - f[3]) * k,
    )
