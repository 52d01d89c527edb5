"""Quadrotor dynamics with the corrections of docs/design/model.md (thesis eq. 3.1-3.4, 2.28-2.38).

Written with plain floats: these functions run thousands of times per simulated second.

Translational (eq. 3.2a, docs/design/model.md):  p'' = R(Theta) e_z U1 / m - g e_z + d_p
Rotational (eq. 3.2b, docs/design/model.md): Theta'' = Phi + Psi T_prop + d_Theta,
    Psi = (I W)^-1,  Phi = -(I W)^-1 [I N + Omega x (I Omega) + T_g],
    T_g = Omega x [0, 0, J_r omega_r],  omega_r = w1 - w2 + w3 - w4.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from offboard.core.inline import inlined
from offboard.core.types import MotorCurve, Vec3, Vec4, VehicleParams

State12 = tuple[float, ...]  # (x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi)
State12Like = tuple[float, ...] | list[float]


# --- kinematics ----------------------------------------------------------------------------------


def euler_rate_matrix(euler: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """W(Theta) with Omega = W Theta' (eq. 3.1, third row corrected: docs/design/model.md)."""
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
    """N = W' Theta' (docs/design/model.md: the thesis drops c_th in N2 and truncates N3)."""
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    dph, dth, dps = euler_rate
    return (
        -cth * dth * dps,
        -sph * dph * dth + cph * cth * dph * dps - sph * sth * dth * dps,
        -cph * dph * dth - sph * cth * dph * dps - cph * sth * dth * dps,
    )


def phi_term(params: VehicleParams, euler: Vec3, euler_rate: Vec3, omega_r: float) -> Vec3:
    """Phi(Theta, Theta') = -(I W)^-1 [I N + Omega x I Omega + T_g] (eq. 3.2b,
    docs/design/model.md):
    the Euler-angle acceleration with no propeller torque and no disturbance."""
    p = phi_trig(constants(params), euler, euler_rate, omega_r)
    return (p[0], p[1], p[2])


PhiTrig = tuple[float, float, float, float, float, float, float]


def phi_trig(c: Constants, euler: Vec3, euler_rate: Vec3, omega_r: float) -> PhiTrig:
    """(Phi_1, Phi_2, Phi_3, cos phi, sin phi, cos theta, sin theta): :func:`phi_term` with the
    constants pre-extracted and the trigonometry handed back for the caller's W or W^-1.

    :func:`rotational_accel` with T_prop = -0 (``-0.0 - g`` is ``-g`` to the bit, signed zeros
    included), so Phi is the torque-free Euler-angle acceleration of the simulator."""
    ph, th = euler[0], euler[1]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    dph, dth, dps = euler_rate
    e1, e2, e3 = rotational_accel(c, cph, sph, cth, sth, dph, dth, dps, -0.0, -0.0, -0.0, omega_r)
    return (e1, e2, e3, cph, sph, cth, sth)


def euler_accel_c(
    c: Constants, euler: Vec3, euler_rate: Vec3, torque_b: Vec3, omega_r: float
) -> Vec3:
    """Phi + Psi T_prop (eq. 3.2b, 5.6, 5.8): the Euler-angle acceleration without disturbance,
    as ``phi_term`` plus ``psi_apply`` (the same arithmetic) with one set of trigonometry."""
    p0, p1, p2, cph, sph, cth, sth = phi_trig(c, euler, euler_rate, omega_r)
    u = _w_inverse(cph, sph, cth, sth, torque_b[0] / c[1], torque_b[1] / c[2], torque_b[2] / c[3])
    return (p0 + u[0], p1 + u[1], p2 + u[2])


def _w_inverse(
    cph: float, sph: float, cth: float, sth: float, p: float, q: float, r: float
) -> Vec3:
    """W^-1 (p, q, r) (eq. 3.1 inverted; singular at theta = +-pi/2)."""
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
    """Time derivative of the 12-state (eq. 3.2a-b with docs/design/model.md)."""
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
    ph, th, ps = x[6], x[7], x[8]
    dph, dth, dps = x[9], x[10], x[11]
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    ax, ay, az = thrust_accel(c, cph, sph, cth, sth, ps, thrust_n)
    e1, e2, e3 = rotational_accel(
        c, cph, sph, cth, sth, dph, dth, dps, torque_b[0], torque_b[1], torque_b[2], omega_r
    )
    return (
        x[3],
        x[4],
        x[5],
        ax + d_p[0],
        ay + d_p[1],
        az + d_p[2],
        dph,
        dth,
        dps,
        e1 + d_euler[0],
        e2 + d_euler[1],
        e3 + d_euler[2],
    )


# --- the one source of the rigid-body accelerations ----------------------------------------------
# Every path (derivative_c, rk4_step, phi_trig and so the controllers and observers) evaluates
# these two functions; the trigonometry of phi and theta is the caller's, computed once per state.


def thrust_accel(
    c: Constants, cph: float, sph: float, cth: float, sth: float, psi: float, thrust_n: float
) -> Vec3:
    """p'' - d_p = R(Theta) e_z U1 / m - g e_z (eq. 3.2a), in the local frame (m/s^2)."""
    a = thrust_n / c[0]
    cps, sps = math.cos(psi), math.sin(psi)
    return (
        (cph * sth * cps + sph * sps) * a,
        (cph * sth * sps - sph * cps) * a,
        cph * cth * a - c[5],
    )


def rotational_accel(
    c: Constants,
    cph: float,
    sph: float,
    cth: float,
    sth: float,
    dph: float,
    dth: float,
    dps: float,
    tau_x: float,
    tau_y: float,
    tau_z: float,
    omega_r: float,
) -> Vec3:
    """Theta'' - d_Theta = W^-1 (I^-1 [T_prop - Omega x (I Omega) - T_g] - N) (eq. 3.2b with
    docs/design/model.md): Phi + Psi T_prop, written as one expression per row."""
    _, ix, iy, iz, jr, _ = c
    # Omega = W Theta' (eq. 3.1, third row corrected)
    p = dph - sth * dps
    q = cph * dth + sph * cth * dps
    r = -sph * dth + cph * cth * dps
    # N = W' Theta' (c_th kept in N2, N3 in full)
    n1 = -cth * dth * dps
    n2 = -sph * dph * dth + cph * cth * dph * dps - sph * sth * dth * dps
    n3 = -cph * dph * dth - sph * cth * dph * dps - cph * sth * dth * dps
    # Omega x (I Omega) + T_g, T_g = Omega x [0, 0, J_r omega_r]
    h = jr * omega_r
    g1 = q * (iz * r) - r * (iy * q) + q * h
    g2 = r * (ix * p) - p * (iz * r) - p * h
    g3 = p * (iy * q) - q * (ix * p)
    b1 = (tau_x - g1) / ix - n1
    b2 = (tau_y - g2) / iy - n2
    b3 = (tau_z - g3) / iz - n3
    # W^-1 (singular at theta = +-pi/2)
    s = b2 * sph + b3 * cph
    return (b1 + s * sth / cth, b2 * cph - b3 * sph, s / cth)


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

    plus (docs/design/model.md): U1 = sum f, tau_x = h (f4 - f2), tau_y = h (f3 - f1),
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


def allocator(params: VehicleParams) -> Callable[[float, Vec3], Vec4]:
    """:func:`allocate` for one vehicle, its constants worked out once (same arithmetic)."""
    h, c = params.arm_m, params.drag_ratio_m
    c4 = 4.0 * c
    if params.layout == "plus":
        h2 = 2.0 * h

        def plus(thrust_n: float, torque_b: Vec3) -> Vec4:
            t0 = thrust_n / 4.0
            tx, ty, tz = torque_b
            yz = tz / c4
            return (t0 - ty / h2 - yz, t0 - tx / h2 + yz, t0 + ty / h2 - yz, t0 + tx / h2 + yz)

        return plus
    k = 4.0 * h / math.sqrt(2.0)

    def x_layout(thrust_n: float, torque_b: Vec3) -> Vec4:
        t0 = thrust_n / 4.0
        tx, ty, tz = torque_b
        yz = tz / c4
        return (
            t0 - tx / k + ty / k - yz,
            t0 - tx / k - ty / k + yz,
            t0 + tx / k - ty / k - yz,
            t0 + tx / k + ty / k + yz,
        )

    return x_layout


def saturate_forces(f: Vec4, f_max: float) -> Vec4:
    """Clamp rotor forces to 0 <= f_i <= f_max (docs/design/model.md)."""
    return (
        min(max(f[0], 0.0), f_max),
        min(max(f[1], 0.0), f_max),
        min(max(f[2], 0.0), f_max),
        min(max(f[3], 0.0), f_max),
    )


def rotor_speed_sum(params: VehicleParams, f: Vec4) -> float:
    """omega_r = w1 - w2 + w3 - w4 with w_i = sqrt(f_i / b) (docs/design/model.md)."""
    b = params.thrust_factor
    w = [math.sqrt(max(fi, 0.0) / b) for fi in f]
    return w[0] - w[1] + w[2] - w[3]


# --- motor curve (eq. 2.37) and PX4 normalised thrust (docs/operations/px4.md) ------------------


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


# --- one RK4 step of the full dynamics (the simulator's hot path) ---------------------------------

#: What one RK4 stage holds: (U1, tau_x, tau_y, tau_z, omega_r, d_p, d_Theta).
StageInput = tuple[float, float, float, float, float, Vec3, Vec3]


def rk4_step_readable(
    c: Constants,
    x: State12Like,
    h: float,
    s0: StageInput,
    s_mid: StageInput,
    s_end: StageInput,
) -> State12:
    """One classical RK4 step of eq. (3.2a-b) (docs/design/model.md): the stages at t, t + h/2
    (twice) and t + h take the inputs ``s0``, ``s_mid``, ``s_mid``, ``s_end``.

    Four :func:`derivative_c` evaluations combined by ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``, the
    same arithmetic operation for operation, over plain floats: the stage states are never
    built as 12-tuples (the positions do not enter the derivative). The accelerations are those
    of :func:`thrust_accel` and :func:`rotational_accel`; ``tests/test_sim_kernels.py`` holds
    this to the generic form bit for bit.
    """
    x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11 = x
    hh = 0.5 * h
    cos, sin = math.cos, math.sin
    # the stage state (velocities, angles, Euler rates); the stage-1 state is x itself
    vx, vy, vz, ph, th, ps, dph, dth, dps = x3, x4, x5, x6, x7, x8, x9, x10, x11
    # k1 + 2 k2 + 2 k3 + k4, accumulated left to right like the generic sum
    q0 = q1 = q2 = q3 = q4 = q5 = q6 = q7 = q8 = q9 = q10 = q11 = 0.0
    for i, stage in enumerate((s0, s_mid, s_mid, s_end)):
        thrust_n, t0, t1, t2, omega_r, d_p, d_euler = stage
        cph, sph, cth, sth = cos(ph), sin(ph), cos(th), sin(th)
        ax, ay, az = thrust_accel(c, cph, sph, cth, sth, ps, thrust_n)
        e1, e2, e3 = rotational_accel(c, cph, sph, cth, sth, dph, dth, dps, t0, t1, t2, omega_r)
        ax, ay, az = ax + d_p[0], ay + d_p[1], az + d_p[2]
        e1, e2, e3 = e1 + d_euler[0], e2 + d_euler[1], e3 + d_euler[2]
        if i == 0:
            q0, q1, q2, q3, q4, q5 = vx, vy, vz, ax, ay, az
            q6, q7, q8, q9, q10, q11 = dph, dth, dps, e1, e2, e3
        else:
            w = 2.0 if i < 3 else 1.0  # 1.0 * k is k to the bit
            q0, q1, q2 = q0 + w * vx, q1 + w * vy, q2 + w * vz
            q3, q4, q5 = q3 + w * ax, q4 + w * ay, q5 + w * az
            q6, q7, q8 = q6 + w * dph, q7 + w * dth, q8 + w * dps
            q9, q10, q11 = q9 + w * e1, q10 + w * e2, q11 + w * e3
            if i == 3:
                break
        w = hh if i < 2 else h
        vx, vy, vz = x3 + w * ax, x4 + w * ay, x5 + w * az
        ph, th, ps = x6 + w * dph, x7 + w * dth, x8 + w * dps
        dph, dth, dps = x9 + w * e1, x10 + w * e2, x11 + w * e3
    h6 = h / 6.0
    return (
        x0 + h6 * q0,
        x1 + h6 * q1,
        x2 + h6 * q2,
        x3 + h6 * q3,
        x4 + h6 * q4,
        x5 + h6 * q5,
        x6 + h6 * q6,
        x7 + h6 * q7,
        x8 + h6 * q8,
        x9 + h6 * q9,
        x10 + h6 * q10,
        x11 + h6 * q11,
    )


#: :func:`rk4_step_readable` with :func:`thrust_accel` and :func:`rotational_accel` inlined: the
#: same operations in the same order (bit-identical), without eight Python calls per step.
rk4_step = inlined(rk4_step_readable, (thrust_accel, rotational_accel))
