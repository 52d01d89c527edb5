"""Reference trajectories: analytic derivatives, vectorised twin, thesis golden values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core.spec import SpecError
from offboard.core.trajectory import (
    Ch3Circle,
    Ch5Path,
    Circle,
    Hover,
    Landing,
    Line,
    MinJerk,
    Sequence,
    Takeoff,
    Trajectory,
    Waypoints,
    make_trajectory,
)

# (trajectory, breakpoints where the acceleration may jump, time span to test)
CASES: dict[str, tuple[Trajectory, list[float], float]] = {
    "hover": (Hover((0.1, -0.2, 1.0), yaw=0.3), [], 10.0),
    "min_jerk": (MinJerk((0.0, 0.0, 1.0), (1.0, -0.5, 1.5), 4.0, 0.0, 1.2), [0.0, 4.0], 6.0),
    "takeoff": (Takeoff((0.2, 0.1, 0.0), 1.0, 3.0, yaw=0.5), [0.0, 3.0], 5.0),
    "landing": (Landing((0.2, 0.1, 1.0), 3.0), [0.0, 3.0], 5.0),
    "line": (Line((-0.5, 0.0, 1.0), (0.5, 0.2, 1.0), 6.0, 1.5), [0, 3, 6, 9], 12.0),
    "circle": (Circle((0.0, 0.0, 1.0), 0.5, 10.0, yaw=0.2, phase_rad=0.4), [0.0], 25.0),
    "circle_cw_ramp": (
        Circle((0.1, 0.0, 1.0), 0.6, 8.0, clockwise=True, cycles=2, ramp_s=3.0),
        [0.0, 3.0, 16.0, 19.0],
        22.0,
    ),
    "ch3_circle": (Ch3Circle(), [0.0], 80.0),
    "ch5_path": (Ch5Path(), [0, 10, 20, 30, 40, 50, 60], 80.0),
    "waypoints": (
        Waypoints(((0.0, 0.0, 1.0), (0.5, 0.5, 1.0), (0.5, -0.5, 1.5)), 2.5, yaw=0.1),
        [0.0, 2.5, 5.0],
        7.0,
    ),
    "sequence": (
        Sequence(
            (
                Takeoff((0.0, 0.0, 0.0), 1.0, 3.0),
                MinJerk((0.0, 0.0, 1.0), (0.5, 0.0, 1.0), 2.0, 0.0, 0.8),
                Circle((0.0, 0.0, 1.0), 0.5, 10.0, yaw=0.8, cycles=1, ramp_s=2.0),
                Landing((0.5, 0.0, 1.0), 3.0, yaw=0.8),
            )
        ),
        [0.0, 3.0, 5.0, 7.0, 15.0, 17.0, 20.0],
        24.0,
    ),
}


def _times_away_from(breaks: list[float], span: float, margin: float) -> np.ndarray:
    t = np.linspace(0.013, span, 397)
    keep = np.ones_like(t, dtype=bool)
    for b in breaks:
        keep &= np.abs(t - b) > margin
    out: np.ndarray = t[keep]
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_velocity_and_acceleration_match_finite_differences(name: str) -> None:
    traj, breaks, span = CASES[name]
    h1, h2 = 1e-5, 1e-3
    for t in _times_away_from(breaks, span, 3 * h2):
        mid = traj.at(t)
        lo1, hi1 = traj.at(t - h1), traj.at(t + h1)
        lo2, hi2 = traj.at(t - h2), traj.at(t + h2)
        p, plo1, phi1 = np.array(mid.p), np.array(lo1.p), np.array(hi1.p)
        plo2, phi2 = np.array(lo2.p), np.array(hi2.p)
        np.testing.assert_allclose(mid.v, (phi1 - plo1) / (2 * h1), atol=1e-8, err_msg=f"v t={t}")
        np.testing.assert_allclose(
            mid.a, (phi2 - 2 * p + plo2) / h2**2, atol=2e-6, err_msg=f"a t={t}"
        )
        assert mid.yaw_rate == pytest.approx((hi1.yaw - lo1.yaw) / (2 * h1), abs=1e-8)
        assert mid.yaw_acc == pytest.approx(
            (hi2.yaw - 2 * mid.yaw + lo2.yaw) / h2**2, abs=2e-6
        )


@pytest.mark.parametrize("name", list(CASES))
def test_sample_equals_at(name: str) -> None:
    traj, _, span = CASES[name]
    t = np.concatenate([[-1.0, 0.0], np.linspace(-0.5, span + 5.0, 501), [10.0, 20.0, 60.0]])
    s = traj.sample(t)
    assert s.p.shape == (t.size, 3) and s.yaw.shape == (t.size,)
    for i, ti in enumerate(t):
        pt = traj.at(float(ti))
        np.testing.assert_allclose(s.p[i], pt.p, atol=1e-12, err_msg=f"t={ti}")
        np.testing.assert_allclose(s.v[i], pt.v, atol=1e-12, err_msg=f"t={ti}")
        np.testing.assert_allclose(s.a[i], pt.a, atol=1e-12, err_msg=f"t={ti}")
        assert (s.yaw[i], s.yaw_rate[i], s.yaw_acc[i]) == pytest.approx(
            (pt.yaw, pt.yaw_rate, pt.yaw_acc), abs=1e-12
        )


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(list(CASES)), st.lists(st.floats(-5.0, 90.0), min_size=1, max_size=8))
def test_at_and_sample_evaluate_one_formula(name: str, times: list[float]) -> None:
    """at(t) (plain floats) and sample(t) (numpy) evaluate each trajectory's one formula: they
    agree to the rounding of sin, cos and ** between libm and numpy, at any times."""
    traj = CASES[name][0]
    s = traj.sample(times)
    for i, ti in enumerate(times):
        pt = traj.at(ti)
        got = np.array([*pt.p, *pt.v, *pt.a, pt.yaw, pt.yaw_rate, pt.yaw_acc])
        row = np.concatenate([s.p[i], s.v[i], s.a[i], [s.yaw[i], s.yaw_rate[i], s.yaw_acc[i]]])
        np.testing.assert_allclose(got, row, rtol=1e-14, atol=1e-15, err_msg=f"t={ti}")
        assert all(type(v) is float for v in (*pt.p, *pt.v, *pt.a, pt.yaw, pt.yaw_rate))


@pytest.mark.parametrize("name", [n for n in CASES if math.isfinite(CASES[n][0].duration_s)])
def test_beyond_duration_holds_final_point_at_rest(name: str) -> None:
    traj = CASES[name][0]
    end = traj.at(traj.duration_s)
    for dt in (0.5, 100.0):
        later = traj.at(traj.duration_s + dt)
        assert later.p == pytest.approx(end.p, abs=1e-12)
        assert later.v == (0.0, 0.0, 0.0) and later.a == (0.0, 0.0, 0.0)
        assert later.yaw_rate == 0.0


def test_ch3_circle_golden_values_eq_3_83() -> None:
    w = 2 * math.pi / 40  # 0.15708 rad/s
    c = Ch3Circle()
    p0 = c.at(0.0)
    assert p0.p == pytest.approx((0.0, 0.5, 1.0), abs=1e-15)
    assert p0.v == pytest.approx((0.5 * w, 0.0, 0.0))  # 0.0785398 m/s along +x
    assert p0.v[0] == pytest.approx(0.07853981633974483)
    assert p0.yaw == 0.0
    p10 = c.at(10.0)  # a quarter turn: sin(pi/2) = 1, cos = 0
    assert p10.p == pytest.approx((0.5, 0.0, 1.0), abs=1e-15)
    assert p10.v == pytest.approx((0.0, -0.0785398163, 0.0), abs=1e-10)
    assert p10.a == pytest.approx((-0.0123370055, 0.0, 0.0), abs=1e-10)  # -0.5 w^2
    p20 = c.at(20.0)
    assert p20.p == pytest.approx((0.0, -0.5, 1.0), abs=1e-15)
    assert c.at(40.0).p == pytest.approx((0.0, 0.5, 1.0), abs=1e-15)


def test_ch5_path_golden_values_and_offsets() -> None:
    c = Ch5Path()
    assert c.at(0.0).p == (0.0, 0.0, 0.0)
    assert c.at(5.0).p == pytest.approx((0.1, 0.1, 0.1))  # 6e-3 25 - 4e-4 125 = 0.1
    assert c.at(10.0).p == pytest.approx((0.2, 0.2, 0.2))
    assert c.at(25.0).p == pytest.approx((0.25, 0.2, 0.2))  # 0.2 + 3e-3 25 - 2e-4 125
    assert c.at(30.0).p == pytest.approx((0.3, 0.2, 0.2))
    assert c.at(35.0).p == pytest.approx((0.3, 0.25, 0.2))
    assert c.at(45.0).p == pytest.approx((0.3, 0.3, 0.2))
    assert c.at(55.0).p == pytest.approx((0.25, 0.25, 0.2))
    assert c.at(70.0).p == pytest.approx((0.2, 0.2, 0.2))
    assert c.duration_s == 60.0


@pytest.mark.parametrize("tb", [10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
def test_ch5_path_is_continuous_at_every_breakpoint(tb: float) -> None:
    c = Ch5Path()
    eps = 1e-9
    left, right, at = c.at(tb - eps), c.at(tb + eps), c.at(tb)
    assert left.p == pytest.approx(right.p, abs=1e-8)
    assert at.p == pytest.approx(right.p, abs=1e-8)
    assert left.v == pytest.approx(right.v, abs=1e-8)
    assert at.v == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)  # every cubic starts and ends at rest


def test_circle_ramp_starts_and_ends_at_rest_and_covers_whole_turns() -> None:
    c = Circle((0.0, 0.0, 1.0), 0.5, 8.0, cycles=2, ramp_s=3.0)
    assert c.duration_s == 19.0
    assert c.at(0.0).v == (0.0, 0.0, 0.0)
    assert c.at(c.duration_s).v == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert c.at(c.duration_s).p == pytest.approx((0.5, 0.0, 1.0), abs=1e-12)
    cruise = c.at(8.0)
    assert math.hypot(*cruise.v[:2]) == pytest.approx(0.5 * 2 * math.pi / 8.0)
    s = c.sample(np.linspace(0, 19, 1001))
    assert np.allclose(np.hypot(s.p[:, 0], s.p[:, 1]), 0.5)


def test_counter_clockwise_circle_turns_left() -> None:
    c = Circle((0.0, 0.0, 1.0), 0.5, 10.0)
    assert c.at(0.0).p == pytest.approx((0.5, 0.0, 1.0))
    assert c.at(2.5).p == pytest.approx((0.0, 0.5, 1.0), abs=1e-12)
    cw = Circle((0.0, 0.0, 1.0), 0.5, 10.0, clockwise=True)
    assert cw.at(2.5).p == pytest.approx((0.0, -0.5, 1.0), abs=1e-12)


def test_line_goes_back_and_forth() -> None:
    line = Line((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), 4.0, cycles=1.0)
    assert line.at(2.0).p == pytest.approx((1.0, 0.0, 1.0))
    assert line.at(1.0).v[0] > 0 and line.at(3.0).v[0] < 0
    assert line.at(4.0).p == pytest.approx((0.0, 0.0, 1.0))
    assert Line((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), 4.0, cycles=0.5).at(9.0).p == (1.0, 0.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(
    p0=st.tuples(*[st.floats(-2, 2)] * 3),
    p1=st.tuples(*[st.floats(-2, 2)] * 3),
    T=st.floats(0.1, 30.0),
)
def test_min_jerk_boundary_conditions(
    p0: tuple[float, float, float], p1: tuple[float, float, float], T: float
) -> None:
    mj = MinJerk(p0, p1, T)
    start, mid, end = mj.at(0.0), mj.at(0.5 * T), mj.at(T)
    assert start.p == pytest.approx(p0, abs=1e-12) and start.v == (0.0, 0.0, 0.0)
    assert end.p == pytest.approx(p1, abs=1e-9) and end.v == (0.0, 0.0, 0.0)
    assert end.a == (0.0, 0.0, 0.0) and start.a == (0.0, 0.0, 0.0)
    # the peak speed of the quintic is 15/8 |p1 - p0| / T, at mid-course
    assert math.hypot(*mid.v) == pytest.approx(1.875 * math.dist(p0, p1) / T, abs=1e-9)


def test_make_trajectory_builds_a_sequence_with_implicit_start_points() -> None:
    traj = make_trajectory(
        {
            "type": "sequence",
            "segments": [
                {"type": "takeoff", "p0": [0, 0, 0], "altitude_m": 1.0, "duration_s": 3},
                {"type": "hover", "duration_s": 2},
                {"type": "min_jerk", "p1": [0.5, 0.5, 1.0], "duration_s": 4},
                {"type": "landing", "duration_s": 3},
            ],
        }
    )
    assert traj.duration_s == 12.0
    assert traj.at(4.0).p == pytest.approx((0.0, 0.0, 1.0))
    assert traj.at(12.0).p == pytest.approx((0.5, 0.5, 0.0))
    spec = {"type": "circle", "center": [0, 0, 1], "radius_m": 0.5, "period_s": 20}
    circle = make_trajectory(spec)
    assert isinstance(circle, Circle) and circle.radius_m == 0.5


@pytest.mark.parametrize(
    ("spec", "key", "rule"),
    [
        ({"type": "circle", "center": [0, 0, 1], "radius_m": -0.5, "period_s": 20},
         "trajectory.radius_m", "must be > 0"),
        ({"type": "circle", "center": [0, 0, 1], "radius_m": 0.5, "period_s": 20, "radius": 1},
         "trajectory.radius", "unknown key"),
        ({"type": "circle", "center": [0, 0], "radius_m": 0.5, "period_s": 20},
         "trajectory.center", "expected a list of 3 numbers"),
        ({"type": "circle", "center": [0, 0, 1], "period_s": 20},
         "trajectory.radius_m", "required key missing"),
        ({"type": "spiral"}, "trajectory.type", "expected one of"),
        ({"type": "hover", "p": [0, 0, "one"]}, "trajectory.p[2]", "expected a number"),
        ({"type": "sequence", "segments": [{"type": "hover", "p": [0, 0, 1]},
                                           {"type": "hover", "p": [0, 0, 1]}]},
         "trajectory.segments[0]", "only the last segment may last forever"),
        ({"type": "sequence", "segments": [{"type": "hover", "p": [0, 0, 1], "duration_s": 1},
                                           {"type": "hover", "p": [1, 0, 1]}]},
         "trajectory.segments[1]", "apart"),
        ({"type": "takeoff", "p0": [0, 0, 0], "altitude_m": 0.0, "duration_s": 2},
         "trajectory.altitude_m", "must be >"),
    ],
)
def test_make_trajectory_errors_name_the_key_and_rule(
    spec: dict[str, object], key: str, rule: str
) -> None:
    with pytest.raises(SpecError) as info:
        make_trajectory(spec, "trajectory")
    assert info.value.key == key
    assert rule in info.value.rule
    assert isinstance(info.value, ValueError)


SPECS: dict[str, dict[str, object]] = {
    "hover": {"type": "hover", "p": [0, 0, 1], "yaw": 0.1, "duration_s": 2},
    "min_jerk": {"type": "min_jerk", "p0": [0, 0, 1], "p1": [1, 0, 1], "duration_s": 3,
                 "yaw0": 0.0, "yaw1": 0.5},
    "takeoff": {"type": "takeoff", "p0": [0, 0, 0], "altitude_m": 1.2, "duration_s": 3},
    "landing": {"type": "landing", "p0": [0, 0, 1], "duration_s": 3},
    "line": {"type": "line", "p0": [-0.5, 0, 1], "p1": [0.5, 0, 1], "period_s": 8, "cycles": 2},
    "circle": {"type": "circle", "center": [0, 0, 1], "radius_m": 0.5, "period_s": 10,
               "clockwise": True, "phase_rad": 1.0, "cycles": 1, "ramp_s": 2, "yaw": 0.0},
    "ch3_circle": {"type": "ch3_circle"},
    "ch5_path": {"type": "ch5_path"},
    "waypoints": {"type": "waypoints", "points": [[0, 0, 1], [1, 0, 1], [1, 1, 1]],
                  "segment_s": 2},
    "sequence": {"type": "sequence", "segments": [{"type": "hover", "p": [0, 0, 1],
                                                   "duration_s": 1}]},
}


def test_every_trajectory_type_has_a_spec_example() -> None:
    from offboard.core.trajectory import TRAJECTORY_TYPES

    assert set(SPECS) == set(TRAJECTORY_TYPES)


@pytest.mark.parametrize("name", list(SPECS))
def test_every_trajectory_type_builds_from_its_spec(name: str) -> None:
    traj = make_trajectory(SPECS[name])
    assert isinstance(traj, Trajectory)
    pt = traj.at(1.0)
    assert all(math.isfinite(x) for x in (*pt.p, *pt.v, *pt.a, pt.yaw))
