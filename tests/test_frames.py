"""Lab (ENU/FLU) <-> PX4 (NED/FRD) conversions, pinned both ways (docs/design/frames.md)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core import frames

coord = st.floats(-100, 100)
angle = st.floats(-1.4, 1.4)
yaw = st.floats(-3.1, 3.1)


def test_nose_north_is_yaw_zero_in_ned() -> None:
    assert math.isclose(frames.yaw_lab_to_ned(math.pi / 2), 0.0, abs_tol=1e-12)
    assert math.isclose(frames.yaw_ned_to_lab(0.0), math.pi / 2, abs_tol=1e-12)
    # East in the lab is psi_L = 0 and psi_ned = pi/2
    assert math.isclose(frames.yaw_lab_to_ned(0.0), math.pi / 2, abs_tol=1e-12)
    e = frames.euler_lab_to_ned((0.0, 0.0, math.pi / 2))
    assert np.allclose(e, (0.0, 0.0, 0.0), atol=1e-12)


def test_positions_map_as_the_design_says() -> None:
    assert frames.lab_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert frames.ned_to_lab((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)


def test_positive_lab_roll_is_positive_ned_roll() -> None:
    # Right wing down in both conventions: FLU roll +phi about forward x is left-side up, i.e.
    # right side down; FRD roll about the same forward axis with y to the right keeps the sign.
    e = frames.euler_lab_to_ned((0.1, 0.0, math.pi / 2))
    assert math.isclose(e[0], 0.1, abs_tol=1e-12)
    # nose-down pitch is positive in FLU (z up) and negative in FRD (z down)
    e = frames.euler_lab_to_ned((0.0, 0.1, math.pi / 2))
    assert math.isclose(e[1], -0.1, abs_tol=1e-12)


@settings(max_examples=80, deadline=None)
@given(coord, coord, coord)
def test_vector_round_trips(x: float, y: float, z: float) -> None:
    assert frames.ned_to_lab(frames.lab_to_ned((x, y, z))) == (x, y, z)
    assert frames.frd_to_flu(frames.flu_to_frd((x, y, z))) == (x, y, z)


@settings(max_examples=80, deadline=None)
@given(angle, angle, yaw)
def test_attitude_round_trips(ph: float, th: float, ps: float) -> None:
    e = (ph, th, ps)
    q = frames.quat_from_euler(e)
    assert math.isclose(sum(c * c for c in q), 1.0, abs_tol=1e-12)
    assert np.allclose(frames.euler_from_quat(q), e, atol=1e-9)
    back = frames.euler_ned_to_lab(frames.euler_lab_to_ned(e))
    assert np.allclose(back, e, atol=1e-9)
    q_ned = frames.quat_lab_to_ned(q)
    assert np.allclose(frames.quat_ned_to_lab(q_ned), q, atol=1e-9)
    # the NED yaw follows the yaw rule psi_ned = pi/2 - psi_L when level
    if abs(ph) < 1e-9 and abs(th) < 1e-9:
        assert math.isclose(
            frames.wrap_pi(frames.euler_lab_to_ned(e)[2] - frames.yaw_lab_to_ned(ps)), 0.0,
            abs_tol=1e-9,
        )


@settings(max_examples=60, deadline=None)
@given(angle, angle, yaw, coord, coord, coord)
def test_rotating_a_vector_commutes_with_the_frame_change(
    ph: float, th: float, ps: float, x: float, y: float, z: float
) -> None:
    # R_ned_frd (v_frd) == P (R_L_B v_flu)
    R_L = frames.rotation_from_euler((ph, th, ps))
    R_N = frames.rot_lab_to_ned(R_L)
    v_flu = (x, y, z)
    lhs = frames.apply(R_N, frames.flu_to_frd(v_flu))
    rhs = frames.lab_to_ned(frames.apply(R_L, v_flu))
    assert np.allclose(lhs, rhs, atol=1e-9)


def test_pose_inverse() -> None:
    R = frames.rotation_from_euler((0.3, -0.2, 1.0))
    t = (1.0, -2.0, 0.5)
    Ri, ti = frames.invert_pose(R, t)
    p = (0.4, 0.5, 0.6)
    assert np.allclose(frames.transform_point(Ri, ti, frames.transform_point(R, t, p)), p)
