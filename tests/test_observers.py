"""Observers behind the one interface (docs/design/control.md): NDO decay rate, STO finite-time
convergence."""

from __future__ import annotations

import math

import pytest

from offboard.core.gains import NDOGains, ObserverGains, STOGains
from offboard.core.observers import OBSERVERS, make_observer
from offboard.core.observers.common import known_accel
from offboard.core.types import AppliedInput, Measurement, State, VehicleParams

P = VehicleParams(layout="plus")


def _constant_disturbance_run(
    name: str, subsystem: str, d: tuple[float, float, float], dt: float, steps: int,
    gains: ObserverGains,
) -> list[tuple[float, ...]]:
    """Feed an observer the exact motion of a subsystem with a constant input and disturbance."""
    obs = make_observer(name, P, gains, subsystem)  # type: ignore[arg-type]
    obs.reset(gains.d0)
    rate = [0.0, 0.0, 0.0]
    thrust = P.hover_thrust_n
    out = []
    for k in range(steps):
        if subsystem == "position":
            s = State((0.0, 0.0, 1.0), tuple(rate), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # type: ignore[arg-type]
        else:
            s = State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), tuple(rate))  # type: ignore[arg-type]
        applied = AppliedInput(thrust)
        out.append(obs.update(dt, Measurement(k * dt, s), applied))
        # exact Euler motion of the subsystem: rate' = known acceleration + d
        known = known_accel(P, subsystem, s, applied)  # type: ignore[arg-type]
        for i in range(3):
            rate[i] += (known[i] + d[i]) * dt
    return out


@pytest.mark.parametrize("subsystem", ["position", "attitude"])
def test_ndo_error_decays_like_one_minus_l_dt_to_the_k(subsystem: str) -> None:
    g = ObserverGains(ndo=NDOGains(l_p=15.0, l_theta=20.0), d0=0.45)
    L = 15.0 if subsystem == "position" else 20.0
    d = (0.3, -0.2, 0.1)
    dt = 0.001
    est = _constant_disturbance_run("ndo", subsystem, d, dt, 400, g)
    for k in (1, 10, 100, 399):
        for i in range(3):
            expected = (0.45 - d[i]) * (1.0 - L * dt) ** k
            assert math.isclose(est[k][i] - d[i], expected, rel_tol=1e-8, abs_tol=1e-13)


def test_sto_converges_in_finite_time_and_stays() -> None:
    g = ObserverGains(sto=STOGains(lambda_p=15.0, alpha_p=15.0), d0=0.45)
    d = (0.3, -0.2, 0.1)
    est = _constant_disturbance_run("sto", "position", d, 0.001, 4000, g)
    errs = [max(abs(e[i] - d[i]) for i in range(3)) for e in est]
    first_exact = next(k for k, e in enumerate(errs) if e < 1e-12)
    assert first_exact < 3000  # finite time, well inside the run
    assert max(errs[first_exact:]) < 1e-12  # and exact from then on (implicit discretisation)
    # the NDO with the same gain is only asymptotic: still visibly off at that instant
    ndo = _constant_disturbance_run("ndo", "position", d, 0.001, first_exact + 1,
                                    ObserverGains(d0=0.45))
    assert max(abs(ndo[first_exact][i] - d[i]) for i in range(3)) > 1e-9


def test_sto_does_not_chatter_at_100_hz() -> None:
    # explicit Euler chatters at these gains below 1 kHz (docs/design/control.md); ours settles
    g = ObserverGains(sto=STOGains(lambda_theta=20.0, alpha_theta=15.0), d0=0.45)
    d = (0.5, -0.5, 0.2)
    est = _constant_disturbance_run("sto", "attitude", d, 0.01, 600, g)
    tail = [max(abs(e[i] - d[i]) for i in range(3)) for e in est[300:]]
    assert max(tail) < 1e-9


@pytest.mark.parametrize("name", sorted(set(OBSERVERS) - {"kdo"}))
@pytest.mark.parametrize("subsystem", ["position", "attitude"])
def test_every_observer_starts_at_d0_and_stays_finite(name: str, subsystem: str) -> None:
    g = ObserverGains(d0=0.45)
    est = _constant_disturbance_run(name, subsystem, (1.0, -1.0, 0.5), 0.001, 50, g)
    first = est[0]
    if name != "none":
        assert first == (0.45, 0.45, 0.45)
    assert all(math.isfinite(v) for e in est for v in e)


def test_estimates_are_saturated() -> None:
    g = ObserverGains(d0=0.0, saturation_m_s2=2.0)
    est = _constant_disturbance_run("ndo", "position", (50.0, 0.0, 0.0), 0.001, 3000, g)
    assert max(e[0] for e in est) == 2.0


def test_unknown_observer_name_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"unknown observer 'foo'.*ndo"):
        make_observer("foo", P, ObserverGains(), "position")
