"""The KDO's real-time path (kdo_core.WindowSolver, kdo_window.SampleRing, the observer's window
product) against the reference path (solve_window, the thesis-form products)."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.core.gains import KDOGains, ObserverGains
from offboard.core.observers.kdo import KDO, window_matrices
from offboard.core.observers.kdo_core import WindowSolver, solve_window
from offboard.core.observers.kdo_kernels import build_bank
from offboard.core.observers.kdo_window import SampleRing
from offboard.core.types import AppliedInput, Measurement, State, Vec3, VehicleParams

PARAMS = VehicleParams()


def _windows(n_s: int, rng: np.random.Generator) -> list[np.ndarray]:
    """3-channel windows of every kind the observer meets: smooth oscillations, noise, a
    constant (rank-deficient P), exact zeros (P = 0), huge and tiny values, and a NaN."""
    s = np.linspace(0.0, 1.0, n_s)[:, None]
    out = [
        np.hstack([np.sin(3 * s + 0.2), np.cos(5 * s), np.exp(-2 * s)]),
        rng.normal(size=(n_s, 3)),
        np.sin(4 * s) + 1e-3 * rng.normal(size=(n_s, 3)),
        np.full((n_s, 3), 0.2),
        np.zeros((n_s, 3)),
        1e6 * np.hstack([s**3, s**2, np.sin(7 * s)]),
        1e-150 * np.hstack([s**3, s, np.cos(2 * s)]),
    ]
    bad = np.hstack([np.sin(3 * s), np.cos(s), s])
    bad[17, 1] = np.nan
    out.append(bad)
    return out


@pytest.mark.parametrize(
    ("eval_point", "lam", "rho", "cond_max", "root_max", "gain_min"),
    [
        (1.0, 0.0, 1e-5, 1e10, 20.0, 0.9),  # the defaults
        (1.0, 1e-6, 1e-3, 1e10, np.inf, 0.0),
        (0.5, 0.0, 0.0, 1e16, 20.0, 0.5),
    ],
)
def test_window_solver_matches_solve_window(
    eval_point: float, lam: float, rho: float, cond_max: float, root_max: float, gain_min: float
) -> None:
    """Same alpha and Y, Y', Y'' bit for bit (the same products, ridge and checks); Y''' to
    rounding (one of its boundary coefficients is summed by a different product)."""
    rng = np.random.default_rng(7)
    n_s = 101
    bank = build_bank(4, n_s, 20, eval_point)
    lam_v = np.full(4, lam)
    solver = WindowSolver(bank, 3, lam_v, rho, cond_max, root_max, gain_min, extra=1)
    nr = bank.n_regression_rows
    bt_e = solver.columns(bank.Bt)
    for y in _windows(n_s, rng):
        with np.errstate(invalid="ignore"):
            a_ref, y_ref = solve_window(
                bank, y.T @ bank.Bt, lam_v, rho, cond_max, root_max=root_max, gain_min=gain_min
            )
            np.matmul(y.T, bt_e, out=solver.mu)
            y_new, fitted = solver.solve()
        np.testing.assert_array_equal(np.asarray(solver.alpha), a_ref)
        yr, yn = np.asarray(y_ref), np.asarray(y_new)
        if eval_point == 1.0:
            np.testing.assert_array_equal(yn[:, :3], yr[:, :3])
        scale = float(np.nanmax(np.abs(yr))) + 1e-300
        np.testing.assert_allclose(yn, yr, rtol=1e-12, atol=1e-12 * scale)
        assert fitted == bool(a_ref.any())
        if np.isfinite(y).all():  # (a NaN sample poisons its channel's integrals either way)
            assert np.isfinite(yn).all()
            # the extra (mean) column sits after the regression rows and stays out of the fit
            assert np.all(solver.mu[:, nr] == 0.0)


def test_generic_order_path_matches_solve_window() -> None:
    rng = np.random.default_rng(2)
    n_s = 61
    bank = build_bank(3, n_s, 12, 1.0)
    solver = WindowSolver(bank, 3, np.zeros(3), 1e-4, 1e10, 20.0, 0.9)
    for y in _windows(n_s, rng)[:4]:
        a_ref, y_ref = solve_window(
            bank, y.T @ bank.Bt, np.zeros(3), 1e-4, 1e10, root_max=20.0, gain_min=0.9
        )
        np.matmul(y.T, solver.columns(bank.Bt), out=solver.mu)
        y_new, _ = solver.solve()
        np.testing.assert_array_equal(np.asarray(solver.alpha), a_ref)
        np.testing.assert_allclose(np.asarray(y_new), np.asarray(y_ref), rtol=1e-12, atol=1e-14)


def test_sample_ring_keeps_the_newest_rows_contiguous_across_compactions() -> None:
    ring = SampleRing(6, 2, slack=7)
    for k in range(40):
        ring.push([float(k), 10.0 * k, -float(k)])
        n = min(k + 1, 6)
        assert ring.count == n
        np.testing.assert_array_equal(ring.last(n)[:, 0], np.arange(k + 1 - n, k + 1))
        np.testing.assert_array_equal(ring.data[:, 1], 10.0 * np.arange(k + 1 - n, k + 1))
        assert np.shares_memory(ring.last(n), ring.buffer)
    ring.clear()
    assert ring.count == 0


def test_both_observers_share_the_window_matrices() -> None:
    g = ObserverGains(kdo=KDOGains(window_s=0.05))
    kp, ka = KDO(PARAMS, g, "position"), KDO(PARAMS, g, "attitude")
    _run(kp, 80)
    _run(ka, 80)
    assert kp._bt_e is ka._bt_e and kp._r_anchor is ka._r_anchor
    bt_e, r_anchor = window_matrices(4, kp._bt_e.shape[0], 20, 1.0, False, 1e-3)
    assert bt_e is kp._bt_e and r_anchor is kp._r_anchor and not bt_e.flags.writeable


def _run_step(kdo: KDO, k: int) -> Vec3:
    """Sample k of a manoeuvring vehicle: numpy-scalar inputs, held thrust, tilting attitude."""
    t = k * 1e-3
    p = np.array([np.sin(2 * t), 0.3 * t**2, np.cos(t)])
    e = np.array([0.1 * np.sin(3 * t), 0.05 * np.cos(2 * t), 0.2 * t])
    meas = Measurement(t, State(p_L=tuple(p), euler=tuple(e)))
    return kdo.update(1e-3, meas, AppliedInput(13.0, (0.01, -0.02, 0.003), 1500.0))


def _run(kdo: KDO, n: int) -> np.ndarray:
    return np.asarray([_run_step(kdo, k) for k in range(n)])


@pytest.mark.parametrize("subsystem", ["position", "attitude"])
def test_plain_float_and_numpy_scalar_inputs_give_the_same_estimates(subsystem: str) -> None:
    g = ObserverGains(kdo=KDOGains(window_s=0.05))
    a = _run(KDO(PARAMS, g, subsystem), 200)  # type: ignore[arg-type]

    class _FloatState(KDO):
        def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
            s = meas.state
            p, e = s.p_L, s.euler
            f = State(
                (float(p[0]), float(p[1]), float(p[2])),
                s.v_L,
                (float(e[0]), float(e[1]), float(e[2])),
                s.euler_rate,
            )
            return super().update(dt, Measurement(meas.t, f), applied)

    b = _run(_FloatState(PARAMS, g, subsystem), 200)  # type: ignore[arg-type]
    np.testing.assert_array_equal(a, b)
    assert all(type(v) is float for v in a[-1].tolist())
    assert np.isfinite(a).all() and np.abs(a[-1]).max() > 0.0


def test_a_rebase_keeps_the_estimate_on_track() -> None:
    g = ObserverGains(kdo=KDOGains(window_s=0.05))
    ref, kdo = KDO(PARAMS, g, "attitude"), KDO(PARAMS, g, "attitude")
    a = _run(ref, 200)
    b = []
    for k in range(200):
        if k == 150:
            kdo._rebase()
        b.append(_run_step(kdo, k))
    np.testing.assert_array_equal(np.asarray(b)[:150], a[:150])
    np.testing.assert_allclose(np.asarray(b)[150:], a[150:], rtol=0, atol=1e-9)


def test_the_anchor_add_leaves_the_constant_part_of_the_store_unchanged() -> None:
    g = ObserverGains(kdo=KDOGains(window_s=0.05))
    kdo = KDO(PARAMS, g, "attitude")
    _run(kdo, 60)
    assert kdo._solver is not None
    solver = kdo._solver
    const = solver.store[:, solver.mu.shape[1] :].copy()
    for k in range(60, 360):
        _run_step(kdo, k)
    assert kdo.n_windows > 250
    np.testing.assert_array_equal(solver.store[:, solver.mu.shape[1] :], const)
    assert not np.signbit(const[const == 0.0]).any()
