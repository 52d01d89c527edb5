"""Control laws (docs/design/control.md): analytic error response, sign checks, a contract over
every law."""

from __future__ import annotations

import math

import pytest

from offboard.core import model
from offboard.core.controllers import CONTROLLERS, make_controller
from offboard.core.controllers.common import CommandFilter, make_command, position_law
from offboard.core.controllers.lag import InnerLagCompensator, lead_times
from offboard.core.gains import ControllerGains, InnerLagGains, PositionGains
from offboard.core.types import State, TrajectoryPoint, VehicleParams
from offboard.sim.plant import Plant

P = VehicleParams(layout="plus")
G = PositionGains()


def test_ch3_position_error_is_critically_damped_with_table_3_2_gains() -> None:
    # With d known, e1'' + (K1 + K2) e1' + (1 + K1 K2) e1 = 0: double pole at -(K1 - 1).
    d = (0.7, -0.4, 0.9)
    p, v = [0.3, -0.2, 0.5], [0.0, 0.1, -0.05]
    h, steps = 1e-3, 8000
    e0 = [-p[i] for i in range(3)]
    de0 = [-v[i] for i in range(3)]
    for _ in range(steps):
        s = State(tuple(p), tuple(v))  # type: ignore[arg-type]
        u = position_law(G, 9.81, s, TrajectoryPoint(), d)
        a = [u[0] + d[0], u[1] + d[1], u[2] - 9.81 + d[2]]
        for i in range(3):  # semi-implicit Euler is enough at h = 1 ms over 8 s
            v[i] += h * a[i]
            p[i] += h * v[i]
    t = h * steps
    for i in range(3):
        lam = G.k1[i] - 1.0
        e_analytic = (e0[i] + (lam * e0[i] + de0[i]) * t) * math.exp(-lam * t)
        assert math.isclose(-p[i], e_analytic, abs_tol=2e-4)


def test_ch5_form_with_the_same_gains_has_a_slow_pole() -> None:
    # docs/design/control.md: eq. 5.79 with Table 3.2 gains leaves a ~32 s pole in x and y.
    k1, k2 = G.k1[0], G.k2[0]
    slow = ((k1 + k2) - math.sqrt((k1 + k2) ** 2 - 4 * k1 * k2)) / 2
    assert 25.0 < 1.0 / slow < 40.0
    g5 = PositionGains(form="ch5")
    s = State((-0.1, 0.0, 1.0))
    u3 = position_law(G, 9.81, s, TrajectoryPoint(p=(0.0, 0.0, 1.0)), (0.0, 0.0, 0.0))
    u5 = position_law(g5, 9.81, s, TrajectoryPoint(p=(0.0, 0.0, 1.0)), (0.0, 0.0, 0.0))
    assert u5[0] < u3[0]  # the chapter-5 law pushes far less on a pure position error


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_a_position_error_to_plus_x_tilts_toward_plus_x(name: str) -> None:
    ctl = make_controller(name, P, ControllerGains())
    s = State((0.0, 0.0, 1.0))
    cmd = ctl.position(0.01, s, TrajectoryPoint(p=(0.2, 0.0, 1.0)), (0.0, 0.0, 0.0))
    assert cmd.euler_r[1] > 0.0  # positive pitch (FLU, z up)
    assert model.thrust_direction(cmd.euler_r)[0] > 0.0
    cmd = ctl.position(0.01, s, TrajectoryPoint(p=(0.0, 0.2, 1.0)), (0.0, 0.0, 0.0))
    assert cmd.euler_r[0] < 0.0  # +y needs negative roll
    assert model.thrust_direction(cmd.euler_r)[1] > 0.0


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_regulates_the_plant_to_a_set_point(name: str) -> None:
    """Contract: every registered law, in closed loop with the RK4 plant, holds a set point."""
    ctl = make_controller(name, P, ControllerGains())
    plant = Plant(P)
    plant.reset(State((0.3, -0.2, 0.8), euler=(0.05, -0.05, 0.2)), hover=True)
    ref = TrajectoryPoint(p=(0.0, 0.0, 1.0))
    dt = 1.0 / 250.0
    cmd = ctl.position(dt, plant.state, ref, (0.0, 0.0, 0.0))
    for k in range(int(15 / dt)):
        s = plant.state
        if k % 2 == 0:
            cmd = ctl.position(2 * dt, s, ref, (0.0, 0.0, 0.0))
        tau = ctl.attitude(dt, s, cmd, (0.0, 0.0, 0.0))
        f = model.allocate(P, cmd.thrust_n, tau)
        for _ in range(4):
            plant.step(dt / 4, f)
    s = plant.state
    assert math.dist(s.p_L, ref.p) < 0.03
    assert abs(s.euler[2]) < 0.02
    assert all(math.isfinite(v) for v in s.euler_rate)


def test_infeasible_vertical_demand_is_flagged_and_clamped() -> None:
    ctl = make_controller("smc", P, ControllerGains())
    s = State((0.0, 0.0, 2.0), v_L=(0.0, 0.0, 3.0))
    cmd = ctl.position(0.01, s, TrajectoryPoint(p=(0.0, 0.0, 0.0)), (0.0, 0.0, 0.0))
    assert not cmd.feasible
    assert cmd.u_zd > 0.0 and cmd.thrust_n > 0.0


def test_tilt_is_saturated() -> None:
    ctl = make_controller("bsmc", P, ControllerGains())
    cmd = ctl.position(0.01, State((0.0, 0.0, 1.0)), TrajectoryPoint(p=(50.0, 0.0, 1.0)),
                       (0.0, 0.0, 0.0))
    assert abs(cmd.euler_r[1]) <= G.max_tilt_rad + 1e-12
    assert not cmd.feasible


def test_command_filter_tracks_a_step_critically_damped() -> None:
    f = CommandFilter(40.0)
    f.step(0.001, 0.0, 0.0)
    vals = [f.step(0.001, 0.1, -0.1) for _ in range(500)]
    phis = [v[0][0] for v in vals]
    assert max(phis) <= 0.1 + 1e-12  # no overshoot
    assert math.isclose(phis[-1], 0.1, abs_tol=1e-6)
    # the rate output is the derivative of the angle output
    (p1, d1, _), _ = vals[100]
    (p2, _, _), _ = vals[101]
    assert math.isclose((p2 - p1) / 0.001, d1, rel_tol=0.05)


@pytest.mark.parametrize("ff", [0.0, 0.25])
def test_ff_acc_weighs_only_the_command_filters_second_derivative(ff: float) -> None:
    # eq. 3.74 (ff_acc = 1) against a weighed-down Theta_r'': level and at rest, the roll
    # torques differ by exactly I_xx (1 - ff) phi_r'' (the psi-inverse is I at zero attitude)
    from dataclasses import replace

    from offboard.core.gains import AttitudeGains
    from offboard.core.types import AttitudeCommand

    base = ControllerGains()
    full = make_controller("bsmc", P, base)
    weighed = make_controller(
        "bsmc", P, replace(base, attitude=replace(AttitudeGains(), ff_acc=ff))
    )
    ref_filter = CommandFilter(base.attitude.filter_rad_s)
    st = State(p_L=(0.0, 0.0, 1.0))
    taus = []
    for phi_r in (0.0, 0.05, 0.12):
        cmd = AttitudeCommand((phi_r, 0.0, 0.0), 13.0, 9.81)
        (_, _, ddph), _ = ref_filter.step(0.002, phi_r, 0.0)
        t_full = full.attitude(0.002, st, cmd, (0.0, 0.0, 0.0))
        t_w = weighed.attitude(0.002, st, cmd, (0.0, 0.0, 0.0))
        taus.append((t_full, t_w, ddph))
    for t_full, t_w, ddph in taus[1:]:
        assert abs(ddph) > 1.0  # the filter did see a step
        assert t_full[0] - t_w[0] == pytest.approx(P.inertia_kg_m2[0] * (1.0 - ff) * ddph)
        assert t_full[1:] == pytest.approx(t_w[1:], abs=1e-12)


# --- the inner loop's lag (controllers.lag) -------------------------------------------------------

LAG = InnerLagGains(delay_s=0.07, tau_s=0.07, observer_s=1.0 / 15.0, filter_rad_s=30.0)


def _chain_residual(lag: InnerLagGains, w: float = 4.0, dt: float = 0.01) -> float:
    """Amplitude of a - d when a unit sinusoid d at w rad/s goes through the observer
    (L_p / (s + L_p)), the compensator and PX4's attitude loop (dead time, then a first
    order): what the feed-forward fails to cancel."""
    comp = InnerLagCompensator(lag)
    l_p, dead, tau = 15.0, 0.07, 0.07
    d_hat = 0.0
    fifo = [0.0] * round(dead / dt)
    a = 0.0
    worst = 0.0
    for k in range(int(20.0 / dt)):
        t = k * dt
        d = math.sin(w * t)
        d_hat += (1.0 - math.exp(-l_p * dt)) * (d - d_hat)
        fifo.append(comp.step(dt, (d_hat, 0.0, 0.0))[0])
        a += (1.0 - math.exp(-dt / tau)) * (fifo.pop(0) - a)
        if t > 10.0:
            worst = max(worst, abs(a - d))
    return worst


def test_inner_lag_is_off_by_default_and_the_law_is_the_thesis_one() -> None:
    assert not InnerLagCompensator(InnerLagGains()).enabled
    ctl = make_controller("bsmc", P, ControllerGains())
    s = State((0.1, -0.2, 0.9), (0.05, 0.0, -0.1))
    ref = TrajectoryPoint((0.0, 0.0, 1.0))
    for k in range(20):
        d = (math.sin(0.4 * k), math.cos(0.4 * k), 0.3)
        got = ctl.position(0.01, s, ref, d)
        want = make_command(G, P, s, ref, d, thrust_measured=True)
        assert got == want


def test_inner_lag_prediction_cancels_what_the_lag_lets_through() -> None:
    # the thesis gust's 4 rad/s: uncompensated, 70-80 % of it gets through the chain
    assert _chain_residual(InnerLagGains()) > 0.6
    assert _chain_residual(LAG) < 0.3


def test_inner_lag_leaves_the_vertical_alone_and_recovers_from_nan() -> None:
    comp = InnerLagCompensator(LAG)
    assert lead_times(LAG) == pytest.approx((0.2067, 0.07 * 0.07 + 0.14 / 15.0), abs=1e-4)
    for k in range(50):
        out = comp.step(0.01, (math.sin(0.1 * k), 0.0, 0.2 * k))
        assert out[2] == 0.2 * k
    comp.step(0.01, (math.nan, 0.0, 0.0))
    assert all(math.isfinite(c) for c in comp.step(0.01, (0.5, 0.5, 0.0)))
    comp.reset()
    assert comp.step(0.01, (0.5, -0.5, 1.0)) == (0.5, -0.5, 1.0)  # at rest after a reset


def test_the_px4sih_gains_lead_over_the_calibrated_inner_loop() -> None:
    from offboard.config.gains import load_gains

    g = load_gains("px4sih").controller
    assert g.inner_lag.delay_s > 0.0 and g.inner_lag.tau_s > 0.0
    assert g.inner_lag.observer_s == pytest.approx(1.0 / load_gains("px4sih").observer.ndo.l_p,
                                                   rel=1e-3)
    assert load_gains("thesis").controller.inner_lag == InnerLagGains()


def test_a_held_estimate_feeds_forward_only_its_slow_part() -> None:
    comp = InnerLagCompensator(LAG)
    dt = 0.01
    for k in range(1000):  # 10 s of a gust like the thesis': mean 1.5, 2.5 at 4 rad/s
        d = 1.5 + 2.5 * math.sin(4.0 * k * dt)
        comp.step(dt, (d, d, 0.3))
    comp.hold()
    held = comp.step(dt, (4.0, -1.0, 0.3))  # the observer held a peak across a gap
    assert held[0] == pytest.approx(1.5, abs=0.5) and held[1] == pytest.approx(1.5, abs=0.5)
    assert held[2] == 0.3
    # the next tick is not held: the estimate and its (restarted) lead again
    assert comp.step(dt, (4.0, -1.0, 0.3))[:2] == (4.0, -1.0)
