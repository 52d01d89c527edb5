"""Physics invariants of the corrected model (docs/design/model.md)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core import frames, model
from offboard.core.types import ZERO3, State, VehicleParams
from offboard.sim.plant import Plant

P = VehicleParams(layout="plus")
angles = st.floats(-1.2, 1.2)
rates = st.floats(-3.0, 3.0)


def test_hover_is_an_equilibrium() -> None:
    f = P.hover_thrust_n / 4.0
    u1, tau = model.wrench_from_forces(P, (f, f, f, f))
    dx = model.derivative(P, (0.0, 0.0, 1.0) + (0.0,) * 9, u1, tau, 0.0, ZERO3, ZERO3)
    assert max(abs(v) for v in dx) < 1e-12


def test_free_fall_follows_half_g_t_squared() -> None:
    plant = Plant(P, ground=False, motor_lag=False)
    plant.reset(State((0.0, 0.0, 10.0)))
    for _ in range(1000):
        plant.step(0.001, (0.0, 0.0, 0.0, 0.0))
    assert math.isclose(plant.x[2], 10.0 - 0.5 * 9.81 * 1.0**2, abs_tol=1e-9)
    assert math.isclose(plant.x[5], -9.81, abs_tol=1e-9)


def test_floor_holds_a_resting_vehicle_and_lets_it_take_off() -> None:
    plant = Plant(P)
    plant.reset(State())
    for _ in range(200):
        plant.step(0.001, (0.0,) * 4)
    assert plant.x[2] == 0.0
    f = 1.2 * P.hover_thrust_n / 4.0
    for _ in range(1000):
        plant.step(0.001, (f, f, f, f))
    assert plant.x[2] > 0.2


def _rk4(x: tuple[float, ...], h: float, omega_r: float) -> tuple[float, ...]:
    def d(y: tuple[float, ...]) -> tuple[float, ...]:
        return model.derivative(P, y, 0.0, ZERO3, omega_r, (0.0, 0.0, 9.81), ZERO3)

    k1 = d(x)
    k2 = d(tuple(a + 0.5 * h * b for a, b in zip(x, k1)))
    k3 = d(tuple(a + 0.5 * h * b for a, b in zip(x, k2)))
    k4 = d(tuple(a + h * b for a, b in zip(x, k3)))
    return tuple(a + h / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4))


def test_torque_free_spin_with_gyroscopic_term_conserves_energy() -> None:
    # docs/design/model.md: with omega_r = 800 rad/s the gyroscopic torque does no work.
    x: tuple[float, ...] = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.1, -0.2, 0.3, 1.5, -2.0, 3.0)
    e0 = model.kinetic_energy(P, x)
    for _ in range(5000):
        x = _rk4(x, 1e-4, 800.0)
    assert abs(model.kinetic_energy(P, x) - e0) / e0 < 1e-9
    # and the gyroscopic term is not a no-op: it changes the motion
    z = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.1, -0.2, 0.3, 1.5, -2.0, 3.0)
    for _ in range(5000):
        z = _rk4(z, 1e-4, 0.0)
    assert max(abs(a - b) for a, b in zip(x[9:], z[9:])) > 1e-3


@settings(max_examples=60, deadline=None)
@given(angles, angles, st.floats(-3.1, 3.1))
def test_rotation_is_orthonormal(ph: float, th: float, ps: float) -> None:
    R = np.array(frames.rotation_from_euler((ph, th, ps)))
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(R), 1.0, abs_tol=1e-12)


@settings(max_examples=60, deadline=None)
@given(angles, angles, angles, rates, rates, rates)
def test_euler_rate_matrix_matches_finite_differences_of_R(
    ph: float, th: float, ps: float, a: float, b: float, c: float
) -> None:
    # Omega^ = R^T R' (body rates), R' by central differences along Theta + Theta' dt (eq. 3.1)
    e, de, h = np.array([ph, th, ps]), np.array([a, b, c]), 1e-6
    R = np.array(frames.rotation_from_euler(tuple(e)))
    Rp = np.array(frames.rotation_from_euler(tuple(e + h * de)))
    Rm = np.array(frames.rotation_from_euler(tuple(e - h * de)))
    S = R.T @ (Rp - Rm) / (2 * h)
    omega_fd = np.array([S[2, 1], S[0, 2], S[1, 0]])
    omega = np.array(model.body_rates(tuple(e), tuple(de)))
    assert np.allclose(omega, omega_fd, atol=1e-6)
    W = np.array(model.euler_rate_matrix(tuple(e)))
    assert np.allclose(W @ de, omega, atol=1e-12)
    back = model.euler_rates_from_body(tuple(e), tuple(omega))
    assert np.allclose(back, de, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(angles, angles, angles, rates, rates, rates)
def test_n_term_is_the_derivative_of_w(
    ph: float, th: float, ps: float, a: float, b: float, c: float
) -> None:
    e, de, h = np.array([ph, th, ps]), np.array([a, b, c]), 1e-6
    Wp = np.array(model.euler_rate_matrix(tuple(e + h * de)))
    Wm = np.array(model.euler_rate_matrix(tuple(e - h * de)))
    n_fd = (Wp - Wm) / (2 * h) @ de
    assert np.allclose(model.n_term(tuple(e), tuple(de)), n_fd, atol=1e-6)


def test_phi_and_psi_reproduce_the_full_derivative() -> None:
    # Theta'' = Phi + Psi T_prop (eq. 3.2b)
    e, de, tau, wr = (0.2, -0.1, 0.4), (0.5, -0.7, 0.3), (0.01, -0.02, 0.005), 300.0
    x = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, *e, *de)
    dd = model.derivative(P, x, 10.0, tau, wr, ZERO3, ZERO3)[9:]
    phi = model.phi_term(P, e, de, wr)
    psi = model.psi_apply(P, e, tau)
    assert np.allclose(dd, np.add(phi, psi), atol=1e-12)
    assert np.allclose(model.psi_inverse_apply(P, e, psi), tau, atol=1e-12)


def test_allocation_inverts_the_mixer_for_both_layouts() -> None:
    for layout in ("plus", "x"):
        p = VehicleParams(layout=layout)  # type: ignore[arg-type]
        f = model.allocate(p, 14.0, (0.05, -0.03, 0.01))
        u1, tau = model.wrench_from_forces(p, f)
        assert math.isclose(u1, 14.0, abs_tol=1e-12)
        assert np.allclose(tau, (0.05, -0.03, 0.01), atol=1e-12)


def test_x_layout_matches_eq_2_28() -> None:
    p = VehicleParams(layout="x")
    l = p.arm_m / math.sqrt(2)
    f = (1.0, 2.0, 3.0, 4.0)
    _, tau = model.wrench_from_forces(p, f)
    assert math.isclose(tau[0], l * (3 + 4 - 1 - 2))
    assert math.isclose(tau[1], l * (1 + 4 - 2 - 3))
    assert math.isclose(tau[2], p.drag_ratio_m * (2 + 4 - 1 - 3))


def test_motor_curve_round_trip_and_hover_throttle() -> None:
    for f in (0.5, 2.0, 3.3, 6.0, 7.0):
        pwm = model.pwm_from_force(P.motor, f)
        assert math.isclose(model.force_from_pwm(P.motor, pwm), f, rel_tol=1e-12)
    assert math.isclose(model.max_rotor_force(P), 7.26, abs_tol=0.01)
    hover = model.thrust_norm_from_force(P, P.hover_thrust_n)
    assert 0.63 < hover < 0.67  # docs/operations/px4.md: hover is about 0.65
    assert math.isclose(model.force_from_thrust_norm(P, hover), P.hover_thrust_n, rel_tol=1e-9)
    assert model.thrust_norm_from_force(P, 1e6) == 1.0
    assert model.thrust_norm_from_force(P, -5.0) == 0.0
