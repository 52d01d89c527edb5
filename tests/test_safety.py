"""offboard.core.safety: verdicts and fallback setpoints, worked by hand."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.core.safety import (
    Action,
    SafetyInputs,
    SafetyLimits,
    SafetySupervisor,
    hold_reference,
    inside_geofence,
    landing_reference,
    limit_command,
    staleness_action,
)
from offboard.core.types import AttitudeCommand, State

LIM = SafetyLimits()
M, G = 1.354, 9.81


def inputs(
    t: float = 0.0, p: tuple[float, float, float] = (0.0, 0.0, 1.0), **kw: object
) -> SafetyInputs:
    return SafetyInputs(t=t, state=State(p_L=p), estimate_age_s=kw.pop("age", 0.0), **kw)  # type: ignore[arg-type]


def test_geofence_is_the_lab_box_with_inclusive_walls() -> None:
    assert inside_geofence((1.0, -1.0, 2.5), LIM)
    assert not inside_geofence((1.001, 0.0, 1.0), LIM)
    assert not inside_geofence((0.0, 0.0, 2.51), LIM)


def test_staleness_holds_then_lands() -> None:
    assert staleness_action(0.1, LIM) == Action.OK
    assert staleness_action(0.3, LIM) == Action.HOLD
    assert staleness_action(1.99, LIM) == Action.HOLD
    assert staleness_action(2.0, LIM) == Action.LAND
    assert staleness_action(math.inf, LIM) == Action.LAND
    assert staleness_action(math.nan, LIM) == Action.LAND


def test_a_short_dropout_holds_and_resumes_a_long_one_lands_and_latches() -> None:
    sup = SafetySupervisor(LIM)
    assert sup.assess(inputs(0.0)).action == Action.OK
    assert sup.assess(inputs(0.5, age=0.5)).action == Action.HOLD
    assert sup.assess(inputs(0.6, age=0.0)).action == Action.OK
    assert [e.name for e in sup.take_events()] == ["hold", "resume"]
    assert sup.assess(inputs(3.0, age=2.5)).action == Action.LAND
    # vision back: LAND stays latched
    assert sup.assess(inputs(3.1, age=0.0)).action == Action.LAND
    ev = sup.take_events()
    assert [e.name for e in ev] == ["land"] and "vision stale" in ev[0].reason


def test_geofence_breach_lands_with_the_axis_named() -> None:
    sup = SafetySupervisor(LIM)
    v = sup.assess(inputs(1.0, p=(0.0, 1.2, 1.0)))
    assert v.action == Action.LAND
    assert "y = 1.200 m > 1.000 m" in sup.take_events()[0].reason


def test_geofence_is_ignored_on_the_ground() -> None:
    sup = SafetySupervisor(LIM)
    assert sup.assess(inputs(1.0, p=(0.0, 0.0, -0.2), in_flight=False)).action == Action.OK


def test_nan_estimate_lands() -> None:
    sup = SafetySupervisor(LIM)
    assert sup.assess(inputs(0.0, p=(math.nan, 0.0, 1.0))).action == Action.LAND


def test_ground_commands_land_and_kill() -> None:
    sup = SafetySupervisor(LIM)
    v = sup.assess(inputs(0.0, land_requested=True, land_reason="circle: tracking error"))
    assert v.action == Action.LAND
    assert sup.assess(inputs(0.1, kill_requested=True)).action == Action.KILL
    ev = sup.take_events()
    assert [e.name for e in ev] == ["land", "kill"]
    # the reason says who asked (a mission abort is not the ground station)
    assert ev[0].reason == "land requested: circle: tracking error"


def test_u_zd_nonpositive_for_too_long_lands() -> None:
    sup = SafetySupervisor(LIM)
    assert sup.assess(inputs(0.0, u_zd=-0.1)).action == Action.OK
    assert sup.assess(inputs(0.4, u_zd=-0.1)).action == Action.OK
    assert sup.assess(inputs(0.5, u_zd=-0.1)).action == Action.LAND


def test_u_zd_recovering_restarts_its_clock() -> None:
    sup = SafetySupervisor(LIM)
    sup.assess(inputs(0.0, u_zd=-0.1))
    sup.assess(inputs(0.4, u_zd=1.0))
    assert sup.assess(inputs(0.8, u_zd=-0.1)).action == Action.OK


def test_frequent_late_ticks_land() -> None:
    sup = SafetySupervisor(LIM)
    assert sup.assess(inputs(0.0, late_ticks_recent=5, overruns_recent=5)).action == Action.OK
    v = sup.assess(inputs(0.0, late_ticks_recent=6, overruns_recent=6))
    assert v.action == Action.LAND
    assert "6 late ticks in 100 (6 deadlines missed)" in v.reasons


def test_one_short_stall_flies_on_and_one_long_stall_lands() -> None:
    # a 130 ms scheduler stall: one late tick that missed 13 deadlines (the fleet demo saw
    # these on two cores); the loop is not sick, the flight goes on
    sup = SafetySupervisor(LIM)
    v = sup.assess(inputs(0.0, late_ticks_recent=1, overruns_recent=13, longest_stall_s=0.13))
    assert v.action == Action.OK
    # PX4 flew a stale setpoint for longer than max_stall_s: land
    v = sup.assess(inputs(0.02, late_ticks_recent=1, overruns_recent=30, longest_stall_s=0.30))
    assert v.action == Action.LAND
    assert any("stalled 300 ms" in r for r in v.reasons)
    with pytest.raises(ValueError, match="max_stall_s"):
        SafetyLimits(max_stall_s=0.0)


def test_tilt_is_clamped_per_axis_and_combined() -> None:
    t = LIM.max_tilt_rad
    lc = limit_command(AttitudeCommand((1.0, 0.0, 0.3), 13.0, 9.0), LIM, M, G, 0.0)
    assert lc.tilt_limited and lc.cmd.euler_r == (t, 0.0, 0.3) and not lc.cmd.feasible
    lc = limit_command(AttitudeCommand((0.5, 0.5, 0.0), 13.0, 9.0), LIM, M, G, 0.0)
    tilt = math.acos(math.cos(lc.cmd.euler_r[0]) * math.cos(lc.cmd.euler_r[1]))
    assert tilt == pytest.approx(t, abs=0.02) and lc.tilt_limited


def test_thrust_is_clamped_and_small_commands_pass_unchanged() -> None:
    lc = limit_command(AttitudeCommand((0.1, -0.1, 0.0), 40.0, 9.0), LIM, M, G, 0.0)
    assert lc.cmd.thrust_n == LIM.thrust_max_n and lc.thrust_limited
    cmd = AttitudeCommand((0.1, -0.1, 0.2), 13.0, 9.6)
    lc = limit_command(cmd, LIM, M, G, 0.0)
    assert lc.cmd == cmd and not (lc.tilt_limited or lc.thrust_limited or lc.infeasible)


def test_nonfinite_command_becomes_level_hover_at_the_held_yaw() -> None:
    lc = limit_command(AttitudeCommand((math.nan, 0.0, 0.0), 13.0, 9.0), LIM, M, G, 0.7)
    assert lc.replaced_nonfinite
    assert lc.cmd.euler_r == (0.0, 0.0, 0.7) and lc.cmd.thrust_n == pytest.approx(M * G)


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-math.pi, math.pi), st.floats(-50, 80))
def test_limited_commands_always_respect_the_limits(
    ph: float, th: float, ps: float, u1: float
) -> None:
    lc = limit_command(AttitudeCommand((ph, th, ps), u1, 1.0), LIM, M, G, 0.0)
    c = lc.cmd
    assert abs(c.euler_r[0]) <= LIM.max_tilt_rad + 1e-12
    assert abs(c.euler_r[1]) <= LIM.max_tilt_rad + 1e-12
    assert math.cos(c.euler_r[0]) * math.cos(c.euler_r[1]) >= math.cos(LIM.max_tilt_rad) - 1e-9
    assert LIM.thrust_min_n <= c.thrust_n <= LIM.thrust_max_n


def test_hold_reference_is_pulled_inside_the_fence() -> None:
    ref = hold_reference((1.5, 0.2, 3.0), 0.4, LIM)
    assert ref.p == (1.0, 0.2, 2.5) and ref.v == (0.0, 0.0, 0.0) and ref.yaw == 0.4


def test_landing_reference_descends_at_the_landing_speed_then_stops_below_ground() -> None:
    ref = landing_reference((0.1, 0.2, 1.0), 0.0, 10.0, 11.0, LIM)
    assert ref.p == pytest.approx((0.1, 0.2, 0.7)) and ref.v == (0.0, 0.0, -0.3)
    ref = landing_reference((0.1, 0.2, 1.0), 0.0, 10.0, 30.0, LIM)
    assert ref.p == pytest.approx((0.1, 0.2, -0.1)) and ref.v == (0.0, 0.0, 0.0)


def test_limits_reject_nonsense() -> None:
    with pytest.raises(ValueError, match="geofence"):
        SafetyLimits(geofence_min_L=(0.0, 0.0, 0.0), geofence_max_L=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="staleness"):
        SafetyLimits(hold_after_s=2.0, land_after_s=1.0)
