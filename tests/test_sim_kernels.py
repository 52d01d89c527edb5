"""The simulator's fused hot paths against the generic forms they replace, bit for bit.

``model.rk4_step``, ``Plant.step``, ``model.phi_trig`` / ``euler_accel_c``, ``model.allocator``
and the observers' ``known_accel_c`` are written for speed (one function over plain floats);
each must give exactly the floats of the readable form: four ``derivative_c`` evaluations
combined by RK4, ``phi_term + psi_apply``, ``allocate``, ``thrust_direction``.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core import model
from offboard.core.observers.common import known_accel_c
from offboard.core.types import ZERO3, AppliedInput, State, Vec3, Vec4, VehicleParams
from offboard.sim.plant import Plant

P = VehicleParams(layout="plus")
PX = VehicleParams(layout="x")
angles = st.floats(-1.2, 1.2)
rates = st.floats(-3.0, 3.0)
small = st.floats(-0.5, 0.5)
forces = st.floats(-1.0, 9.0)
vec3s = st.tuples(small, small, small)
# Euler angles and rates, a torque, omega_r and a thrust
known_inputs = (st.tuples(angles, angles, angles), st.tuples(rates, rates, rates), vec3s,
                st.floats(-400.0, 400.0), st.floats(0.0, 30.0))


def _generic_rk4(
    c: model.Constants,
    x: tuple[float, ...],
    dt: float,
    w: list[tuple[float, Vec3, float]],
    dp: list[Vec3],
    de: list[Vec3],
) -> list[float]:
    """RK4 as the simulator wrote it before the fused kernel: four derivative_c calls."""
    hh = 0.5 * dt
    d = model.derivative_c
    k1 = d(c, x, w[0][0], w[0][1], w[0][2], dp[0], de[0])
    k2 = d(c, [a + hh * b for a, b in zip(x, k1)], w[1][0], w[1][1], w[1][2], dp[1], de[1])
    k3 = d(c, [a + hh * b for a, b in zip(x, k2)], w[1][0], w[1][1], w[1][2], dp[1], de[1])
    k4 = d(c, [a + dt * b for a, b in zip(x, k3)], w[2][0], w[2][1], w[2][2], dp[2], de[2])
    h6 = dt / 6.0
    return [a + h6 * (p + 2.0 * q + 2.0 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4)]


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(small, small, small, rates, rates, rates, angles, angles, angles, rates, rates,
              rates),
    st.floats(0.0, 30.0), vec3s, st.floats(-400.0, 400.0), vec3s, vec3s, vec3s, vec3s,
)
def test_rk4_step_is_the_generic_rk4_bit_for_bit(
    x: tuple[float, ...], u1: float, tau: Vec3, wr: float, dp: Vec3, dpm: Vec3, de: Vec3,
    dem: Vec3,
) -> None:
    c = model.constants(P)
    tau_m = (tau[0] * 0.9, tau[1] * 1.1, -tau[2])
    w = [(u1, tau, wr), (u1 * 1.01, tau_m, wr * 0.99), (u1 * 0.98, tau, -wr)]
    ref = _generic_rk4(c, x, 0.001, w, [dp, dpm, de], [de, dem, dp])
    got = model.rk4_step(
        c, x, 0.001,
        (u1, tau[0], tau[1], tau[2], wr, dp, de),
        (u1 * 1.01, tau_m[0], tau_m[1], tau_m[2], wr * 0.99, dpm, dem),
        (u1 * 0.98, tau[0], tau[1], tau[2], -wr, de, dp),
    )
    assert list(got) == ref


def _old_plant_step(
    p: Plant, dt: float, f_cmd: Vec4, dp: list[Vec3], de: list[Vec3]
) -> tuple[tuple[float, ...], Vec4, Vec4]:
    """Plant.step as written before the fused kernel (no floor contact: tested airborne)."""
    fm = p.f_max
    fc = tuple(0.0 if v < 0.0 else fm if v > fm else v for v in f_cmd)
    tau_m = p.params.motor_time_constant_s
    dh, df = math.exp(-0.5 * dt / tau_m), math.exp(-dt / tau_m)
    f0 = p.forces
    fh = model.motor_lag_step(f0, fc, dh)  # type: ignore[arg-type]
    fe = model.motor_lag_step(f0, fc, df)  # type: ignore[arg-type]
    m = model.mixer(p.params)
    inv_b = 1.0 / p.params.thrust_factor
    e = p.efficiency

    def wrench(f: Vec4) -> tuple[float, Vec3, float]:
        g = [f[i] * e[i] for i in range(4)]
        wr = (math.sqrt(max(f[0], 0.0) * inv_b) - math.sqrt(max(f[1], 0.0) * inv_b)
              + math.sqrt(max(f[2], 0.0) * inv_b) - math.sqrt(max(f[3], 0.0) * inv_b))
        t = [m[r][0] * g[0] + m[r][1] * g[1] + m[r][2] * g[2] + m[r][3] * g[3]
             for r in (1, 2, 3)]
        return g[0] + g[1] + g[2] + g[3], (t[0], t[1], t[2]), wr

    x = _generic_rk4(model.constants(p.params), p.x, dt, [wrench(f0), wrench(fh), wrench(fe)],
                     dp, de)
    mean = tuple((f0[i] + 4.0 * fh[i] + fe[i]) / 6.0 for i in range(4))
    return tuple(x), fe, mean  # type: ignore[return-value]


@settings(max_examples=40, deadline=None)
@given(st.tuples(forces, forces, forces, forces), st.tuples(forces, forces, forces, forces),
       vec3s, vec3s, vec3s, st.sampled_from([P, PX]),
       st.tuples(st.floats(0.5, 1.0), st.floats(0.5, 1.0), st.floats(0.5, 1.0),
                 st.floats(0.5, 1.0)))
def test_plant_step_is_the_generic_step_bit_for_bit(
    f_start: Vec4, f_cmd: Vec4, dp: Vec3, dpm: Vec3, de: Vec3, params: VehicleParams,
    eff: Vec4,
) -> None:
    p = Plant(params, ground=False)
    p.reset(State((0.1, -0.2, 2.0), (0.3, 0.1, -0.2), (0.1, -0.2, 0.5), (0.4, -0.3, 0.2)))
    p.forces = tuple(max(v, 0.0) for v in f_start)  # type: ignore[assignment]
    p.efficiency = eff
    for _ in range(3):  # the first step computes the start wrench, later ones reuse the cache
        x, fe, mean = _old_plant_step(p, 0.001, f_cmd, [dp, dpm, de], [de, dpm, dp])
        p.step(0.001, f_cmd, dp, de, dpm, dpm, de, dp)
        assert p.x == x
        assert p.forces == fe
        assert p.mean_forces == mean


@settings(max_examples=60, deadline=None)
@given(*known_inputs)
def test_known_accelerations_are_the_generic_forms(
    e: Vec3, de: Vec3, tau: Vec3, wr: float, u1: float
) -> None:
    c = model.constants(P)
    x = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *e, *de)
    phi_old = model.derivative_c(c, x, 0.0, ZERO3, wr, ZERO3, ZERO3)[9:]
    assert model.phi_term(P, e, de, wr) == phi_old
    psi = model.psi_apply(P, e, tau)
    expected = (phi_old[0] + psi[0], phi_old[1] + psi[1], phi_old[2] + psi[2])
    assert model.euler_accel_c(c, e, de, tau, wr) == expected
    s = State((0.0, 0.0, 1.0), (0.1, 0.2, 0.3), e, de)
    applied = AppliedInput(u1, tau, wr)
    assert known_accel_c(c, False, s, applied) == expected
    ez = model.thrust_direction(e)
    a = u1 / P.mass_kg
    assert known_accel_c(c, True, s, applied) == (ez[0] * a, ez[1] * a, ez[2] * a - 9.81)


@given(st.floats(0.0, 30.0), vec3s)
def test_allocator_is_allocate(thrust: float, tau: Vec3) -> None:
    for params in (P, PX):
        assert model.allocator(params)(thrust, tau) == model.allocate(params, thrust, tau)


@settings(max_examples=60, deadline=None)
@given(*known_inputs)
def test_the_one_source_is_the_matrix_form_of_eq_3_2(
    e: Vec3, de: Vec3, tau: Vec3, wr: float, u1: float
) -> None:
    """thrust_accel and rotational_accel, which every fast path evaluates, against eq. (3.2a-b)
    written with matrices: p'' = R e_z U1/m - g e_z, Theta'' = (I W)^-1 [T - I N - Omega x I
    Omega - T_g]."""
    import numpy as np

    from offboard.core.frames import rotation_from_euler

    c = model.constants(P)
    inertia = np.diag(P.inertia_kg_m2)
    w = np.array(model.euler_rate_matrix(e))
    omega = w @ np.array(de)
    t_g = np.cross(omega, [0.0, 0.0, P.rotor_inertia_kg_m2 * wr])
    rhs = np.array(tau) - inertia @ np.array(model.n_term(e, de)) - np.cross(
        omega, inertia @ omega) - t_g
    expected_rot = np.linalg.solve(inertia @ w, rhs)
    cph, sph, cth, sth = math.cos(e[0]), math.sin(e[0]), math.cos(e[1]), math.sin(e[1])
    got_rot = model.rotational_accel(c, cph, sph, cth, sth, *de, *tau, wr)
    np.testing.assert_allclose(got_rot, expected_rot, rtol=1e-9, atol=1e-9)
    expected_tr = np.array(rotation_from_euler(e))[:, 2] * u1 / P.mass_kg - [0.0, 0.0, 9.81]
    got_tr = model.thrust_accel(c, cph, sph, cth, sth, e[2], u1)
    np.testing.assert_allclose(got_tr, expected_tr, rtol=1e-12, atol=1e-12)
    # the controllers' Phi is the same source with no torque, to the bit
    phi = model.phi_trig(c, e, de, wr)
    assert phi[:3] == model.rotational_accel(c, cph, sph, cth, sth, *de, -0.0, -0.0, -0.0, wr)


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(small, small, small, rates, rates, rates, angles, angles, angles, rates, rates,
              rates),
    st.tuples(st.floats(0.0, 30.0), small, small, small, st.floats(-400.0, 400.0), vec3s,
              vec3s),
)
def test_the_derived_rk4_step_is_the_readable_one(x: tuple[float, ...], s: tuple) -> None:
    """rk4_step is rk4_step_readable with the one source inlined (offboard.core.inline), not
    the readable function itself, and gives its floats to the bit."""
    assert model.rk4_step is not model.rk4_step_readable
    s_mid = (s[0] * 1.01, s[2], s[3], s[1], -s[4], s[6], s[5])
    got = model.rk4_step(model.constants(PX), x, 0.002, s, s_mid, s)
    assert got == model.rk4_step_readable(model.constants(PX), x, 0.002, s, s_mid, s)
