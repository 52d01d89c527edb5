"""Kernel disturbance observer: kernels, regression, reconstruction, the observer
(docs/design/kdo.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.core.gains import KDOGains, ObserverGains
from offboard.core.observers import make_observer
from offboard.core.observers.kdo import KDO
from offboard.core.observers.kdo_core import naive_window, solve_window
from offboard.core.observers.kdo_kernels import build_bank, quadrature_weights
from offboard.core.types import AppliedInput, Measurement, State, VehicleParams

PARAMS = VehicleParams()
ZERO4 = np.zeros(4)

# an exact 4th-order LTI signal: roots -1, 2, +-3i (physical time)
ROOTS = np.array([-1.0, 2.0, 3j, -3j])
COEF = np.array([1.0, 0.5, 0.7 - 0.2j, 0.7 + 0.2j])
A_PHYS = np.poly(ROOTS).real[1:][::-1]  # a_0 .. a_3


def lti(t: np.ndarray, d: int = 0) -> np.ndarray:
    return np.asarray((COEF * ROOTS**d * np.exp(np.outer(t, ROOTS))).sum(axis=1).real)


def window(t0: float, T: float, n_s: int) -> tuple[np.ndarray, np.ndarray]:
    t = t0 + np.linspace(0.0, T, n_s)
    return t, lti(t)[:, None]


def solve(bank, y, lam=ZERO4, rho=0.0, cond_max=1e16, fit=True):  # type: ignore[no-untyped-def]
    alpha, yk = solve_window(bank, y.T @ bank.Bt, lam, rho, cond_max, fit=fit)
    return alpha, np.asarray(yk)


# --- quadrature ----------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [1, 2, 3, 5, 6, 7, 13, 100])
def test_quadrature_is_exact_for_polynomials_up_to_its_degree(k: int) -> None:
    x = np.linspace(0.0, 0.7, k + 1)
    w = quadrature_weights(k, 0.7 / k, order=6)
    deg = min(k, 6)
    for p in range(deg + 1):
        assert w @ x**p == pytest.approx(0.7 ** (p + 1) / (p + 1), rel=1e-12, abs=1e-15)


# --- exact LTI signals ---------------------------------------------------------------------------


@pytest.mark.parametrize("eval_point", [1.0, 0.5])
def test_exact_lti_signal_recovers_parameters_and_derivatives(eval_point: float) -> None:
    T, n_s = 1.0, 1001
    bank = build_bank(4, n_s, 20, eval_point)
    t0 = 0.3
    _, y = window(t0, T, n_s)
    alpha, yk = solve(bank, y)
    alpha_true = A_PHYS * T ** (4 - np.arange(4))  # alpha_i = a_i T^(n-i)
    np.testing.assert_allclose(alpha[0], alpha_true, rtol=1e-6)
    te = np.array([t0 + bank.eval_point * T])
    for k in range(4):
        expect = lti(te, k)[0] * T**k  # Y^(k) = T^k y^(k)
        assert yk[0, k] == pytest.approx(expect, rel=1e-6)


def test_with_parameters_fixed_at_zero_a_cubic_is_reproduced_exactly() -> None:
    n_s = 101
    bank = build_bank(4, n_s, 20, 1.0)
    s = np.linspace(0.0, 1.0, n_s)
    c = np.array([0.3, -1.2, 2.5, 4.0])  # Y(s) = c0 + c1 s + c2 s^2 + c3 s^3
    y = (c[0] + c[1] * s + c[2] * s**2 + c[3] * s**3)[:, None]
    _, yk = solve(bank, y, fit=False)
    expect = [c.sum(), c[1] + 2 * c[2] + 3 * c[3], 2 * c[2] + 6 * c[3], 6 * c[3]]
    np.testing.assert_allclose(yk[0], expect, rtol=1e-10, atol=1e-10)


def test_precomputed_and_naive_kernels_agree() -> None:
    rng = np.random.default_rng(3)
    n_s = 61
    bank = build_bank(4, n_s, 20, 1.0)
    _, y = window(0.1, 0.6, n_s)
    y = np.hstack([y, y + rng.normal(0, 1e-3, y.shape), np.cos(np.linspace(0, 2, n_s))[:, None]])
    lam = np.full(4, 1e-6)
    a1, y1 = solve_window(bank, y.T @ bank.Bt, lam, 1e-3, 1e10)
    a2, y2 = naive_window(4, 20, 1.0, y, lam, 1e-3, 1e10)
    np.testing.assert_allclose(a1, a2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(y1), np.asarray(y2), rtol=1e-12, atol=1e-12)


def _explicit_moments(y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """I^(m)_i of docs/design/kdo.md at s = 1 from its printed polynomials (an independent
    check)."""
    x = s
    hf = {
        4: [
            x**4 * (1 - x) ** 3 / 6,
            x**3 * (1 - x) ** 2 * (4 - 7 * x) / 6,
            x**2 * (1 - x) * (2 - 8 * x + 7 * x**2),
            x * (4 - 30 * x + 60 * x**2 - 35 * x**3),
            4 * (1 - 15 * x + 45 * x**2 - 35 * x**3),
        ],
        3: [
            x**4 * (1 - x) ** 2 / 2,
            x**3 * (1 - x) * (2 - 3 * x),
            x**2 * (6 - 20 * x + 15 * x**2),
            12 * x * (1 - 5 * x + 5 * x**2),
            12 * (1 - 10 * x + 15 * x**2),
        ],
        2: [
            x**4 * (1 - x),
            x**3 * (4 - 5 * x),
            4 * x**2 * (3 - 5 * x),
            12 * x * (2 - 5 * x),
            24 * (1 - 5 * x),
        ],
        1: [x**4, 4 * x**3, 12 * x**2, 24 * x, 24 + 0 * x],
    }
    w = quadrature_weights(s.size - 1, 1.0 / (s.size - 1), order=6)
    out = np.zeros((5, 5))
    for m, polys in hf.items():
        for i, p in enumerate(polys):
            out[m, i] = (-1.0) ** i * np.sum(w * p * y)
    return out


def test_generic_kernels_match_the_explicit_n4_formulas_of_kdo_md() -> None:
    n_s = 201
    bank = build_bank(4, n_s, 20, 1.0)
    s = np.linspace(0.0, 1.0, n_s)
    y = np.sin(3.0 * s) + 0.2 * s**2
    alpha = np.array([0.7, -0.4, 1.3, 2.1])
    af = np.r_[alpha, 1.0]
    mom = _explicit_moments(y, s)
    S = {m: af @ mom[m] for m in (1, 2, 3, 4)}
    _, a1, a2, a3 = alpha
    Y0 = -S[4]
    Y1 = -S[3] - (a3 - 12) * Y0
    Y2 = -S[2] - (a3 - 8) * Y1 - (a2 - 8 * a3 + 36) * Y0
    Y3 = -S[1] - (a3 - 4) * Y2 - (a2 - 4 * a3 + 12) * Y1 - (a1 - 4 * a2 + 12 * a3 - 24) * Y0
    from offboard.core.observers.kdo_core import reconstruct

    mine = reconstruct(bank, (y[:, None]).T @ bank.Bt, alpha[None, :])[0]
    np.testing.assert_allclose(mine, [Y0, Y1, Y2, Y3], rtol=1e-9, atol=1e-9)


# --- noise and conditioning ----------------------------------------------------------------------


def test_noisy_signal_error_stays_within_the_linear_filter_bound() -> None:
    """With alpha = 0 the estimator is a fixed linear filter: its y'' noise is sigma |w|. The
    regularised fit must not blow this up (at most 3x) on a noisy LTI signal."""
    rng = np.random.default_rng(7)
    T, n_s, sigma = 0.5, 251, 1e-3
    bank = build_bank(4, n_s, 20, 1.0)
    t, y = window(0.2, T, n_s)
    # the filter's weights on the samples for Y'' (alpha = 0): response to unit vectors
    eye = np.eye(n_s)
    w2 = np.asarray(solve_window(bank, eye @ bank.Bt, ZERO4, 0.0, 1e16, fit=False)[1])[:, 2]
    bound = sigma * np.linalg.norm(w2) / T**2
    truth = lti(t[-1:], 2)[0]
    noisy = y + rng.normal(0.0, sigma, (n_s, 400))
    _, yk0 = solve(bank, noisy, fit=False)
    _, yk = solve(bank, noisy, lam=np.full(4, (sigma / 1.0) ** 2), rho=1e-2, cond_max=1e10)
    rms0 = float(np.sqrt(np.mean((yk0[:, 2] / T**2 - truth) ** 2)))
    rms = float(np.sqrt(np.mean((yk[:, 2] / T**2 - truth) ** 2)))
    bias0 = abs(float(np.mean(yk0[:, 2] / T**2 - truth)))
    assert rms0 <= 1.15 * math.hypot(bound, bias0)
    assert rms <= 3.0 * rms0
    assert np.isfinite(yk).all()


@pytest.mark.parametrize("noise", [0.0, 1e-12, 1e-6])
def test_ill_conditioned_window_gives_no_nan_and_no_spike(noise: float) -> None:
    """A hovering vehicle: a constant signal makes P rank-deficient (any alpha with alpha_0 = 0
    fits). The estimate must stay finite and near the alpha = 0 filter's."""
    rng = np.random.default_rng(1)
    n_s = 101
    bank = build_bank(4, n_s, 20, 1.0)
    y = 0.2 + noise * rng.normal(size=(n_s, 50))
    _, yk0 = solve(bank, y, fit=False)
    g = KDOGains()
    _, out = solve_window(
        bank, y.T @ bank.Bt, ZERO4, g.rho, g.cond_max, root_max=g.root_max, gain_min=g.fit_gain_min
    )
    yk = np.asarray(out)
    assert np.isfinite(yk).all()
    spread0 = np.abs(yk0[:, 1:]).max() + 1e-9
    assert np.abs(yk[:, 1:]).max() <= 10.0 * spread0
    _, zero = solve(bank, np.zeros((n_s, 3)), rho=0.0, cond_max=1e16)  # P = 0 exactly
    assert np.isfinite(zero).all() and np.abs(zero).max() == 0.0


# --- the observer --------------------------------------------------------------------------------


def _position_run(
    kdo: KDO,
    p0: np.ndarray,
    v0: np.ndarray,
    d0: np.ndarray,
    d1: np.ndarray,
    times: np.ndarray,
    thrust: float = 13.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Level flight with held thrust: p'' = (0, 0, U1/m - g) + d(t), d = d0 + d1 t."""
    a_m = np.array([0.0, 0.0, thrust / PARAMS.mass_kg - PARAMS.gravity_m_s2])
    out, truth = [], []
    prev = None
    for t in times:
        p = p0 + v0 * t + 0.5 * (a_m + d0) * t**2 + d1 * t**3 / 6.0
        meas = Measurement(float(t), State(p_L=tuple(p)))
        dt = 0.0 if prev is None else float(t - prev)
        out.append(kdo.update(dt, meas, AppliedInput(thrust_n=thrust)))
        truth.append(d0 + d1 * t)
        prev = t
    return np.asarray(out), np.asarray(truth)


def _gains(**kw: float) -> ObserverGains:
    return ObserverGains(kdo=KDOGains(**kw), d0=0.45)  # type: ignore[arg-type]


def test_deadbeat_right_one_window_after_start_whatever_the_initial_state() -> None:
    rng = np.random.default_rng(11)
    times = np.arange(0, 301) * 1e-3
    for _ in range(4):
        kdo = KDO(PARAMS, _gains(window_s=0.1), "position")
        p0, v0 = rng.normal(0, 2, 3), rng.normal(0, 1, 3)
        d0, d1 = rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3)
        est, truth = _position_run(kdo, p0, v0, d0, d1, times)
        first = int(round(kdo.window_length_s / 1e-3))
        assert kdo.window_length_s == pytest.approx(0.1)
        np.testing.assert_array_equal(est[:first], 0.45)  # d0 until one window of data
        np.testing.assert_allclose(est[first:], truth[first:], rtol=0, atol=1e-6)


def test_registry_builds_the_kdo_for_both_subsystems() -> None:
    g = _gains()
    for sub in ("position", "attitude"):
        obs = make_observer("kdo", PARAMS, g, sub)  # type: ignore[arg-type]
        assert obs.name == "kdo" and obs.subsystem == sub
        meas = Measurement(0.0, State())
        assert obs.update(0.0, meas, AppliedInput(thrust_n=13.0)) == (0.45, 0.45, 0.45)


def test_attitude_channel_recovers_the_disturbance_through_the_corrected_model() -> None:
    """Angles from a torque-driven airframe (RK4 plant, motor lag): d = Theta'' - Phi - Psi T
    (eq. 5.18), given the mean rotor forces over each step as the simulator gives them."""
    from offboard.sim.plant import Plant, state_of

    plant = Plant(PARAMS, ground=False)
    plant.reset(State(p_L=(0.0, 0.0, 1.0)), 0.0, hover=True)
    kdo = KDO(PARAMS, _gains(window_s=0.1), "attitude")
    h, tau_m = 1e-3, PARAMS.motor_time_constant_s
    lag = tau_m / h * (1.0 - math.exp(-h / tau_m))  # mean of the exponential over one step
    errs = []
    applied = AppliedInput(13.0)
    d_prev = (0.0, 0.0, 0.0)
    for k in range(400):
        t = k * h
        est = kdo.update(h, Measurement(t, state_of(plant.x)), applied)
        if t > 0.1 + 1e-9:
            errs.append(np.subtract(est, d_prev))
        d_e = (0.2 * math.sin(2 * t), -0.1 + 0.3 * t, 0.05 * math.cos(3 * t))
        f = 3.3 + 0.3 * math.sin(9 * t)
        cmd = (f, 3.3, 6.6 - f, 3.3 + 0.1 * math.sin(5 * t))
        f0 = plant.forces
        mean = tuple(c + (a - c) * lag for a, c in zip(f0, cmd))
        plant.step(h, cmd, (0.0, 0.0, 0.0), d_e)
        applied = AppliedInput(*plant.wrench(mean))  # held over the step that ends next
        d_prev = d_e
    assert np.abs(errs).max() < 1e-3


def test_dropped_samples_are_resampled_and_long_gaps_hold_the_estimate() -> None:
    rng = np.random.default_rng(5)
    times = np.arange(0, 601) * 1e-3
    keep = rng.random(times.size) > 0.2  # 20 % of the frames dropped
    keep[:12] = True
    kdo = KDO(PARAMS, _gains(window_s=0.1), "position")
    d0, d1 = np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.0, -0.1])
    est, truth = _position_run(kdo, np.zeros(3), np.ones(3), d0, d1, times[keep])
    sel = times[keep] > 0.15
    assert kdo.n_resampled > 0
    np.testing.assert_allclose(est[sel], truth[sel], atol=1e-5)
    # a gap longer than max_gap_frac * T: the estimate is held, not extrapolated
    gap = np.r_[times[:300], times[300:] + 0.2]
    kdo2 = KDO(PARAMS, _gains(window_s=0.1), "position")
    est2, _ = _position_run(kdo2, np.zeros(3), np.zeros(3), d0, d1, gap)
    assert kdo2.n_held > 0
    np.testing.assert_array_equal(est2[300], est2[299])
    assert np.isfinite(est2).all()


def test_bad_samples_and_time_going_back_never_crash() -> None:
    kdo = KDO(PARAMS, _gains(window_s=0.05), "position")
    times = np.arange(0, 120) * 1e-3
    est, _ = _position_run(kdo, np.zeros(3), np.zeros(3), np.full(3, 0.1), np.zeros(3), times)
    last = kdo.d_hat
    nan = Measurement(0.2, State(p_L=(math.nan, 0.0, 0.0)))
    assert kdo.update(1e-3, nan, AppliedInput(13.0)) == last
    back = Measurement(0.01, State())
    assert kdo.update(1e-3, back, AppliedInput(13.0)) == last
    assert np.isfinite(est).all()
    # and it carries on from there: a fresh window, then estimates again
    est2, truth2 = _position_run(
        kdo, np.zeros(3), np.zeros(3), np.full(3, 0.2), np.zeros(3), 0.02 + np.arange(0, 200) * 1e-3
    )
    np.testing.assert_allclose(est2[-50:], truth2[-50:], atol=1e-6)


def test_a_new_sample_rate_rebuilds_the_kernels() -> None:
    kdo = KDO(PARAMS, _gains(window_s=0.1), "position")
    t1 = np.arange(0, 200) * 1e-3
    t2 = t1[-1] + np.arange(1, 301) * 2e-3
    d0, d1 = np.array([0.1, -0.2, 0.3]), np.zeros(3)
    est, truth = _position_run(kdo, np.zeros(3), np.zeros(3), d0, d1, np.r_[t1, t2])
    assert kdo.dt_nominal == pytest.approx(2e-3)
    assert kdo.bank is not None and kdo.bank.n_samples == 51
    np.testing.assert_allclose(est[-50:], truth[-50:], atol=1e-6)


def test_bad_gains_are_refused_with_a_clear_error() -> None:
    with pytest.raises(ValueError, match="kdo"):
        KDO(PARAMS, _gains(window_s=0.0), "position")
    with pytest.raises(ValueError, match="subsystem"):
        KDO(PARAMS, _gains(), "yaw")  # type: ignore[arg-type]


def test_thesis_form_without_input_compensation_recovers_an_exact_lti_acceleration() -> None:
    """The thesis' form (no input compensation, no mean removal, no ridge) fits y itself: hover
    thrust and level attitude make the model term zero, so d_hat = y'' of a 4th-order signal."""
    g = _gains(window_s=0.5, input_compensation=False, remove_mean=False, rho=0.0)
    kdo = KDO(PARAMS, g, "position")
    hover = AppliedInput(thrust_n=PARAMS.mass_kg * PARAMS.gravity_m_s2)
    times = np.arange(0, 801) * 1e-3
    est = []
    for t in times:
        x = float(lti(np.array([t]))[0])
        est.append(kdo.update(1e-3, Measurement(float(t), State(p_L=(x, 0.2, 1.0))), hover))
    truth = lti(times, 2)
    sel = times > 0.5 + 1e-9
    np.testing.assert_allclose(np.asarray(est)[sel, 0], truth[sel], rtol=2e-6, atol=1e-5)
    np.testing.assert_allclose(np.asarray(est)[sel, 1:], 0.0, atol=1e-8)
    assert kdo.n_fallback < kdo.n_windows  # the surrogate was fitted, not the cubic fall-back


@pytest.mark.parametrize("remove_mean", [False, True])
def test_the_estimated_outputs_match_the_signal(remove_mean: bool) -> None:
    """y, y', y'' of the last window (diagnostics) with and without the window-mean removal."""
    kdo = KDO(PARAMS, _gains(window_s=0.1, remove_mean=remove_mean), "position")
    p0, v0, d0, d1 = np.array([3.0, -1.0, 0.5]), np.array([0.2, 0.0, -0.1]), np.full(3, 0.1), 0.0
    times = np.arange(0, 201) * 1e-3
    _position_run(kdo, p0, v0, d0, np.zeros(3) + d1, times)
    t = times[-1]
    a_m = np.array([0.0, 0.0, 13.0 / PARAMS.mass_kg - PARAMS.gravity_m_s2])
    pos, vel, acc = (np.asarray(v) for v in kdo.estimate)
    np.testing.assert_allclose(pos, p0 + v0 * t + 0.5 * (a_m + d0) * t**2, atol=1e-9)
    np.testing.assert_allclose(vel, v0 + (a_m + d0) * t, atol=1e-7)
    np.testing.assert_allclose(acc, a_m + d0, atol=1e-5)


def test_a_burst_of_samples_does_not_build_a_huge_bank() -> None:
    kdo = KDO(PARAMS, _gains(window_s=0.1), "position")
    times = np.r_[np.arange(0, 20) * 1e-7, 2e-6 + np.arange(1, 300) * 1e-3]
    est, truth = _position_run(kdo, np.zeros(3), np.zeros(3), np.full(3, 0.1), np.zeros(3), times)
    assert kdo.bank is not None and kdo.bank.n_samples <= 2001
    assert np.isfinite(est).all()
    np.testing.assert_allclose(est[-20:], truth[-20:], atol=1e-3)
