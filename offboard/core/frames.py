"""Frames and rotations (docs/design/frames.md).

Lab L: ENU, z up (the thesis' inertial frame). Body B: FLU. PX4: local NED, body FRD.
This module is the ONLY place where L/B and NED/FRD meet:

    x_ned = y_L,  y_ned = x_L,  z_ned = -z_L,  psi_ned = pi/2 - psi_L.

Quaternions are scalar first ``(w, x, y, z)``. Euler angles are ZYX ``(phi, theta, psi)``.
"""

from __future__ import annotations

import math

from offboard.core.types import Vec3, Vec4

Mat3 = tuple[Vec3, Vec3, Vec3]


def wrap_pi(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# --- rotations ---------------------------------------------------------------------------------


def rotation_from_euler(euler: Vec3) -> Mat3:
    """R(Theta) of eq. (3.1)-(3.2): maps body vectors to the lab frame, ZYX convention."""
    ph, th, ps = euler
    cph, sph = math.cos(ph), math.sin(ph)
    cth, sth = math.cos(th), math.sin(th)
    cps, sps = math.cos(ps), math.sin(ps)
    return (
        (cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps),
        (cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps),
        (-sth, sph * cth, cph * cth),
    )


def euler_from_rotation(R: Mat3) -> Vec3:
    """Inverse of :func:`rotation_from_euler` (pitch in [-pi/2, pi/2])."""
    sth = max(-1.0, min(1.0, -R[2][0]))
    return (math.atan2(R[2][1], R[2][2]), math.asin(sth), math.atan2(R[1][0], R[0][0]))


def quat_from_rotation(R: Mat3) -> Vec4:
    """Scalar-first unit quaternion of a rotation matrix (Shepperd's method), w >= 0."""
    tr = R[0][0] + R[1][1] + R[2][2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (R[2][1] - R[1][2]) / s, (R[0][2] - R[2][0]) / s, (R[1][0] - R[0][1]) / s)
    elif R[0][0] > R[1][1] and R[0][0] > R[2][2]:
        s = math.sqrt(1.0 + R[0][0] - R[1][1] - R[2][2]) * 2.0
        q = ((R[2][1] - R[1][2]) / s, 0.25 * s, (R[0][1] + R[1][0]) / s, (R[0][2] + R[2][0]) / s)
    elif R[1][1] > R[2][2]:
        s = math.sqrt(1.0 + R[1][1] - R[0][0] - R[2][2]) * 2.0
        q = ((R[0][2] - R[2][0]) / s, (R[0][1] + R[1][0]) / s, 0.25 * s, (R[1][2] + R[2][1]) / s)
    else:
        s = math.sqrt(1.0 + R[2][2] - R[0][0] - R[1][1]) * 2.0
        q = ((R[1][0] - R[0][1]) / s, (R[0][2] + R[2][0]) / s, (R[1][2] + R[2][1]) / s, 0.25 * s)
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    sgn = 1.0 if q[0] >= 0.0 else -1.0
    return (sgn * q[0] / n, sgn * q[1] / n, sgn * q[2] / n, sgn * q[3] / n)


def rotation_from_quat(q: Vec4) -> Mat3:
    """Rotation matrix of a scalar-first quaternion (normalised here)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"quaternion {q} has no direction")
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_from_euler(euler: Vec3) -> Vec4:
    return quat_from_rotation(rotation_from_euler(euler))


def euler_from_quat(q: Vec4) -> Vec3:
    return euler_from_rotation(rotation_from_quat(q))


def matmul(A: Mat3, B: Mat3) -> Mat3:
    (a0, a1, a2), (b0, b1, b2) = A, B  # unrolled: the simulated vehicle calls this per message
    return (
        (
            a0[0] * b0[0] + a0[1] * b1[0] + a0[2] * b2[0],
            a0[0] * b0[1] + a0[1] * b1[1] + a0[2] * b2[1],
            a0[0] * b0[2] + a0[1] * b1[2] + a0[2] * b2[2],
        ),
        (
            a1[0] * b0[0] + a1[1] * b1[0] + a1[2] * b2[0],
            a1[0] * b0[1] + a1[1] * b1[1] + a1[2] * b2[1],
            a1[0] * b0[2] + a1[1] * b1[2] + a1[2] * b2[2],
        ),
        (
            a2[0] * b0[0] + a2[1] * b1[0] + a2[2] * b2[0],
            a2[0] * b0[1] + a2[1] * b1[1] + a2[2] * b2[1],
            a2[0] * b0[2] + a2[1] * b1[2] + a2[2] * b2[2],
        ),
    )


def transpose(A: Mat3) -> Mat3:
    return ((A[0][0], A[1][0], A[2][0]), (A[0][1], A[1][1], A[2][1]), (A[0][2], A[1][2], A[2][2]))


def apply(A: Mat3, v: Vec3) -> Vec3:
    return (
        A[0][0] * v[0] + A[0][1] * v[1] + A[0][2] * v[2],
        A[1][0] * v[0] + A[1][1] * v[1] + A[1][2] * v[2],
        A[2][0] * v[0] + A[2][1] * v[1] + A[2][2] * v[2],
    )


# --- lab (ENU/FLU) <-> PX4 (NED/FRD) -------------------------------------------------------------

# Position/velocity permutation L -> NED: (x, y, z)_L -> (y, x, -z); a symmetric involution.
P_NED_L: Mat3 = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
# Body FLU -> FRD: (x, y, z) -> (x, -y, -z).
P_FRD_FLU: Mat3 = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))


def lab_to_ned(v_L: Vec3) -> Vec3:
    """A position or velocity in the lab frame (ENU) expressed in local NED."""
    return (v_L[1], v_L[0], -v_L[2])


def ned_to_lab(v_ned: Vec3) -> Vec3:
    """A position or velocity in local NED expressed in the lab frame (ENU)."""
    return (v_ned[1], v_ned[0], -v_ned[2])


def flu_to_frd(v_b: Vec3) -> Vec3:
    """A body vector (rates, specific force) from FLU to FRD."""
    return (v_b[0], -v_b[1], -v_b[2])


def frd_to_flu(v_frd: Vec3) -> Vec3:
    return (v_frd[0], -v_frd[1], -v_frd[2])


def yaw_lab_to_ned(psi_L: float) -> float:
    return wrap_pi(math.pi / 2.0 - psi_L)


def yaw_ned_to_lab(psi_ned: float) -> float:
    return wrap_pi(math.pi / 2.0 - psi_ned)


def rot_lab_to_ned(R_L_B: Mat3) -> Mat3:
    """R_NED_FRD = P_NED_L R_L_B P_FLU_FRD (both permutations are symmetric involutions)."""
    return matmul(matmul(P_NED_L, R_L_B), P_FRD_FLU)


def quat_lab_to_ned(q_L_B: Vec4) -> Vec4:
    """Attitude quaternion (L <- B, FLU) to PX4's q_ned_frd."""
    return quat_from_rotation(rot_lab_to_ned(rotation_from_quat(q_L_B)))


def quat_ned_to_lab(q_ned_frd: Vec4) -> Vec4:
    """PX4's q_ned_frd to the lab attitude quaternion (L <- B, FLU)."""
    return quat_from_rotation(rot_lab_to_ned(rotation_from_quat(q_ned_frd)))


def euler_lab_to_ned(euler_L: Vec3) -> Vec3:
    """(roll, pitch, yaw) in L/FLU to PX4's (roll, pitch, yaw) in NED/FRD."""
    return euler_from_rotation(rot_lab_to_ned(rotation_from_euler(euler_L)))


def euler_ned_to_lab(euler_ned: Vec3) -> Vec3:
    return euler_from_rotation(rot_lab_to_ned(rotation_from_euler(euler_ned)))


# --- camera (OpenCV optical: x right, y down, z forward) -----------------------------------------


def transform_point(R: Mat3, t: Vec3, p: Vec3) -> Vec3:
    """R p + t: a point from a frame to its parent, given the pose (R, t) of the frame."""
    q = apply(R, p)
    return (q[0] + t[0], q[1] + t[1], q[2] + t[2])


def invert_pose(R: Mat3, t: Vec3) -> tuple[Mat3, Vec3]:
    """Inverse of the pose (R, t): returns (R^T, -R^T t)."""
    Rt = transpose(R)
    mt = apply(Rt, t)
    return Rt, (-mt[0], -mt[1], -mt[2])
