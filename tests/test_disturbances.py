"""Disturbance models: golden values by hand, determinism, composition."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from offboard.core.disturbances import (
    Chaotic,
    Constant,
    Gust,
    Linear,
    Scaled,
    Sum,
    Turbulence,
    Zero,
    make_disturbance,
)
from offboard.core.spec import SpecError

M = 1.354


def _row(d: object, t: float) -> np.ndarray:
    dp, de = d.at(t)  # type: ignore[attr-defined]
    return np.array([*dp, *de])


def test_gust_golden_values_section_3_8() -> None:
    g = Gust(M)
    dp, de = g.at(0.0)
    assert dp == pytest.approx((1.5 / M, 1.5 / M, 1.5 / M))  # 1.1078 m/s^2
    assert dp[0] == pytest.approx(1.10782865583)
    assert de == (0.0, 0.0, 0.0)
    dp, de = g.at(math.pi / 8)  # sin(4 t) = 1
    assert dp == pytest.approx((4.0 / M, 4.0 / M, 1.5 / M))
    assert de == pytest.approx((2.5, math.sin(math.pi / 80), math.sin(math.pi / 80)))
    _, de = g.at(5 * math.pi)  # sin(0.1 t) = sin(pi/2) = 1, sin(20 pi) = 0
    assert de == pytest.approx((0.0, 1.0, 1.0), abs=1e-12)


def test_linear_and_constant_golden_values() -> None:
    assert _row(Linear(), 10.0) == pytest.approx([0.01, -0.03, 0.02, 0.015, 0.025, -0.025])
    assert _row(Linear(), 0.0) == pytest.approx([0.0] * 6)
    c = [0.1, 0.3, -0.2, -0.05, -0.25, 0.15]
    assert _row(Constant(), 0.0) == pytest.approx(c)
    assert _row(Constant(), 123.0) == pytest.approx(c)
    assert _row(Zero(), 3.0) == pytest.approx([0.0] * 6)


@pytest.mark.parametrize(
    "dist",
    [Zero(), Gust(M), Linear(), Constant(), Chaotic(1, horizon_s=30), Chaotic(2, horizon_s=30),
     Turbulence(seed=4, horizon_s=30, sigma_euler=(0.1, 0.1, 0.05))],
    ids=lambda d: type(d).__name__,
)
def test_sample_equals_at(dist: object) -> None:
    t = np.linspace(-1.0, 35.0, 777)
    s = dist.sample(t)  # type: ignore[attr-defined]
    assert s.shape == (t.size, 6)
    for i, ti in enumerate(t):
        np.testing.assert_allclose(s[i], _row(dist, float(ti)), atol=1e-12)


def test_chaotic_starts_from_the_printed_initial_state() -> None:
    c = Chaotic(1, horizon_s=10)
    assert c.amplitudes(0.0) == pytest.approx((-6.0, -5.0, 22.0, -10.0, -12.0, 24.0))
    phases = [25.0, 45.0, 65.0, 10.0, 30.0, 50.0]
    expected = [0.01 * a * math.sin(-ph) for a, ph in zip([-6, -5, 22, -10, -12, 24], phases)]
    assert _row(c, 0.0) == pytest.approx(expected)  # eq. 5.109 at t = 0, phases in radians
    c2 = Chaotic(2, horizon_s=10)
    expected2 = [
        0.01 * a * math.sin(-math.radians(ph)) for a, ph in zip([-6, -5, 22, -10, -12, 24], phases)
    ]
    assert _row(c2, 0.0) == pytest.approx(expected2)


def test_chaotic_matches_an_independent_lorenz_integration() -> None:
    c = Chaotic(1, horizon_s=40)

    def f(_t: float, a: np.ndarray) -> list[float]:
        x, y, z = a
        return [0.15 * 10 * (y - x), 0.15 * (28 * x - x * z - y), 0.15 * (x * y - 8 / 3 * z)]

    ts = [3.3, 12.345, 29.9]
    ref1 = solve_ivp(f, (0, 30), [-6, -5, 22], method="LSODA", t_eval=ts, rtol=1e-11, atol=1e-11)
    ref2 = solve_ivp(f, (0, 30), [-10, -12, 24], method="LSODA", t_eval=ts, rtol=1e-11, atol=1e-11)
    for j, t in enumerate(ts):
        a = c.amplitudes(t)
        assert a[:3] == pytest.approx(ref1.y[:, j], abs=1e-5)
        assert a[3:] == pytest.approx(ref2.y[:, j], abs=1e-5)


def test_chaotic_is_deterministic_bounded_and_the_variants_differ() -> None:
    t = np.linspace(0, 80, 8001)
    a = Chaotic(1, horizon_s=80).sample(t)
    b = Chaotic(1, horizon_s=80).sample(t)
    c2 = Chaotic(2, horizon_s=80).sample(t)
    assert np.array_equal(a, b)
    # Lorenz attractor: |x|, |y| < 30, 0 < z < 55, so |d_i| <= k max|a_i| < 0.55
    assert np.abs(a).max() < 0.55 and np.abs(c2).max() < 0.55
    assert np.abs(a).max() > 0.1  # and not trivially small
    assert np.abs(a - c2).max() > 0.05


def test_turbulence_is_reproducible_for_a_seed_and_differs_across_seeds() -> None:
    t = np.linspace(0, 50, 2001)
    a = Turbulence(seed=7, horizon_s=50).sample(t)
    b = Turbulence(seed=7, horizon_s=50).sample(t)
    c = Turbulence(seed=8, horizon_s=50).sample(t)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 0.1
    assert np.all(a[:, 3:] == 0.0)  # no attitude turbulence by default


def test_turbulence_has_the_requested_spread_and_correlation() -> None:
    sig = (0.3, 0.2, 0.1)
    tu = Turbulence(sigma_p=sig, correlation_s=0.5, seed=11, horizon_s=2000)
    x = tu.sample(np.arange(0.0, 2000.0, 0.05))
    np.testing.assert_allclose(x[:, :3].std(axis=0), sig, rtol=0.1)
    lag = 10  # 0.5 s = one correlation time: autocorrelation e^-1
    r = np.corrcoef(x[:-lag, 0], x[lag:, 0])[0, 1]
    assert r == pytest.approx(math.exp(-1.0), abs=0.06)


def test_sum_adds_and_scaled_scales() -> None:
    parts = (Gust(M), Constant(), Chaotic(1, horizon_s=20))
    total = Sum(parts)
    t = np.linspace(0, 20, 101)
    np.testing.assert_allclose(total.sample(t), sum(p.sample(t) for p in parts), atol=1e-14)
    assert _row(total, 2.0) == pytest.approx(sum(_row(p, 2.0) for p in parts))
    assert _row(Scaled(Constant(), -2.0), 1.0) == pytest.approx(-2.0 * _row(Constant(), 1.0))


def test_make_disturbance_from_specs() -> None:
    g = make_disturbance({"type": "gust"}, M, 80.0)
    assert _row(g, 1.0) == pytest.approx(_row(Gust(M), 1.0))
    s = make_disturbance(
        {"type": "sum", "parts": [{"type": "constant"}, {"type": "linear", "scale": 2.0}]},
        M,
        80.0,
    )
    assert _row(s, 10.0) == pytest.approx(_row(Constant(), 10.0) + 2.0 * _row(Linear(), 10.0))
    c2 = make_disturbance({"type": "chaotic", "variant": 2}, M, 30.0)
    assert _row(c2, 5.0) == pytest.approx(_row(Chaotic(2, horizon_s=30), 5.0))
    tu = {"type": "turbulence", "sigma_p": 0.3}
    a = make_disturbance(tu, M, 10.0, seed=1).sample(np.linspace(0, 10, 50))
    b = make_disturbance(tu, M, 10.0, seed=2).sample(np.linspace(0, 10, 50))
    assert not np.array_equal(a, b)
    two = make_disturbance({"type": "sum", "parts": [tu, tu]}, M, 10.0, seed=1)
    assert isinstance(two, Sum)
    p0, p1 = (p.sample(np.linspace(0, 10, 50)) for p in two.parts)
    assert not np.array_equal(p0, p1)  # each part draws its own turbulence


@pytest.mark.parametrize(
    ("spec", "key", "rule"),
    [
        ({"type": "gust", "strength": 2}, "disturbance.strength", "unknown key"),
        ({"type": "chaotic", "variant": 3}, "disturbance.variant", "must be <= 2"),
        ({"type": "chaotic", "variant": "1"}, "disturbance.variant", "expected an integer"),
        ({"type": "linear", "k": [1, 2]}, "disturbance.k", "expected a list of 6"),
        ({"type": "turbulence", "sigma_p": -0.1}, "disturbance.sigma_p", "must be >= 0"),
        ({"type": "turbulence"}, "disturbance.sigma_p", "required key missing"),
        ({"type": "sum", "parts": [{"type": "wind"}]}, "disturbance.parts[0].type", "one of"),
        ({"type": "constant", "scale": "x"}, "disturbance.scale", "expected a number"),
    ],
)
def test_make_disturbance_errors_name_the_key(spec: dict[str, object], key: str, rule: str) -> None:
    with pytest.raises(SpecError) as info:
        make_disturbance(spec, M, 10.0)
    assert info.value.key == key
    assert rule in info.value.rule


def test_every_disturbance_type_builds_from_a_spec() -> None:
    from offboard.core.disturbances import DISTURBANCE_TYPES, Disturbance

    extra: dict[str, dict[str, object]] = {
        "turbulence": {"sigma_p": [0.1, 0.2, 0.3], "sigma_euler": 0.05, "correlation_s": 0.5,
                       "seed": 3},
        "sum": {"parts": [{"type": "zero"}]},
        "chaotic": {"variant": 1, "k": 0.02, "omega_rad_s": 0.3},
    }
    for kind in DISTURBANCE_TYPES:
        d = make_disturbance({"type": kind, **extra.get(kind, {})}, M, 5.0, seed=0)
        assert isinstance(d, Disturbance)
        assert d.sample([0.0, 1.0, 2.0]).shape == (3, 6)
