"""Reference trajectories: t -> position, velocity, acceleration (lab frame L, z up) and yaw with
its rate and acceleration. All derivatives are analytic.

Conventions shared by every trajectory:

* Each is defined from its own t = 0; for t < 0 it gives its start point at rest.
* Beyond ``duration_s`` it holds its final point with zero velocity and acceleration
  (periodic ones keep going while cycles remain; ``duration_s = inf`` for endless ones).
* ``at(t)`` works on plain floats (it runs at the control rate); ``sample(t)`` is the vectorised
  twin for plots and metrics and gives the same values.

The thesis references: the chapter-3 circle (eq. 3.83, :class:`Ch3Circle`) and the chapter-5
piecewise cubic path (section 5.8, :class:`Ch5Path`, with the continuity offsets of
docs/design/control.md).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from offboard.core.spec import (
    SpecError,
    as_mapping,
    check_keys,
    get_bool,
    get_float,
    get_list,
    get_str,
    get_vec3,
    join,
    to_floats,
)
from offboard.core.types import TrajectoryPoint, Vec3

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "TRAJECTORY_TYPES",
    "Ch3Circle",
    "Ch5Path",
    "Circle",
    "Hover",
    "Landing",
    "Line",
    "MinJerk",
    "Sequence",
    "Takeoff",
    "Trajectory",
    "TrajectorySamples",
    "Waypoints",
    "make_trajectory",
]


@dataclass(frozen=True)
class TrajectorySamples:
    """A trajectory sampled at times ``t`` (N,): p, v, a (N, 3) in L; yaw, its rate and
    acceleration (N,)."""

    t: FloatArray
    p: FloatArray
    v: FloatArray
    a: FloatArray
    yaw: FloatArray
    yaw_rate: FloatArray
    yaw_acc: FloatArray


@runtime_checkable
class Trajectory(Protocol):
    @property
    def duration_s(self) -> float: ...

    def at(self, t: float) -> TrajectoryPoint: ...

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples: ...


# --- helpers --------------------------------------------------------------------------------------


def _times(t: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"sample: expected a 1-D array of times, got shape {arr.shape}")
    return arr


def _min_jerk(tau: float) -> tuple[float, float, float]:
    """Quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its first two derivatives, tau clamped
    to [0, 1] (zero velocity and acceleration at both ends)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    u = 1.0 - tau
    return (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * u * u,
        60.0 * tau * u * (1.0 - 2.0 * tau),
    )


def _min_jerk_v(tau: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    tau = np.clip(tau, 0.0, 1.0)
    t2 = tau * tau
    u = 1.0 - tau
    return (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * u * u,
        60.0 * tau * u * (1.0 - 2.0 * tau),
    )


def _point_of(p: Vec3, yaw: float) -> TrajectoryPoint:
    return TrajectoryPoint(p=p, yaw=yaw)


def _const_samples(t: FloatArray, p: Vec3, yaw: float) -> TrajectorySamples:
    n = t.shape[0]
    zeros3 = np.zeros((n, 3))
    return TrajectorySamples(
        t=t,
        p=np.tile(np.asarray(p, dtype=np.float64), (n, 1)),
        v=zeros3,
        a=zeros3.copy(),
        yaw=np.full(n, float(yaw)),
        yaw_rate=np.zeros(n),
        yaw_acc=np.zeros(n),
    )


def _check_vec3(v: Vec3, name: str) -> Vec3:
    out = tuple(float(x) for x in v)
    if len(out) != 3 or not all(math.isfinite(x) for x in out):
        raise ValueError(f"{name}: expected 3 finite numbers, got {v!r}")
    return (out[0], out[1], out[2])


def _check_duration(d: float, name: str, allow_inf: bool = False) -> None:
    if not (d > 0.0) or math.isnan(d) or (math.isinf(d) and not allow_inf):
        kind = "> 0" if allow_inf else "finite and > 0"
        raise ValueError(f"{name}: must be {kind}, got {d}")


# --- elementary trajectories --------------------------------------------------------------------


@dataclass(frozen=True)
class Hover:
    """Hold ``p`` (L, m) at ``yaw`` (rad)."""

    p: Vec3
    yaw: float = 0.0
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", _check_vec3(self.p, "Hover.p"))
        _check_duration(self.duration_s, "Hover.duration_s", allow_inf=True)

    def at(self, t: float) -> TrajectoryPoint:
        return TrajectoryPoint(p=self.p, yaw=self.yaw)

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        return _const_samples(_times(t), self.p, self.yaw)


@dataclass(frozen=True)
class MinJerk:
    """Minimum-jerk (quintic) move from ``p0`` to ``p1`` in ``duration_s``, yaw from ``yaw0`` to
    ``yaw1`` on the same profile; zero velocity and acceleration at both ends; holds p1 after."""

    p0: Vec3
    p1: Vec3
    duration_s: float
    yaw0: float = 0.0
    yaw1: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "p0", _check_vec3(self.p0, "MinJerk.p0"))
        object.__setattr__(self, "p1", _check_vec3(self.p1, "MinJerk.p1"))
        _check_duration(self.duration_s, "MinJerk.duration_s")

    def at(self, t: float) -> TrajectoryPoint:
        T = self.duration_s
        s, ds, dds = _min_jerk(t / T)
        ds /= T
        dds /= T * T
        p0, p1 = self.p0, self.p1
        dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        dyaw = self.yaw1 - self.yaw0
        return TrajectoryPoint(
            p=(p0[0] + dx * s, p0[1] + dy * s, p0[2] + dz * s),
            v=(dx * ds, dy * ds, dz * ds),
            a=(dx * dds, dy * dds, dz * dds),
            yaw=self.yaw0 + dyaw * s,
            yaw_rate=dyaw * ds,
            yaw_acc=dyaw * dds,
        )

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = _times(t)
        T = self.duration_s
        s, ds, dds = _min_jerk_v(tt / T)
        ds = ds / T
        dds = dds / (T * T)
        p0 = np.asarray(self.p0)
        d = np.asarray(self.p1) - p0
        dyaw = self.yaw1 - self.yaw0
        return TrajectorySamples(
            t=tt,
            p=p0 + s[:, None] * d,
            v=ds[:, None] * d,
            a=dds[:, None] * d,
            yaw=self.yaw0 + dyaw * s,
            yaw_rate=dyaw * ds,
            yaw_acc=dyaw * dds,
        )


@dataclass(frozen=True)
class Takeoff:
    """Vertical minimum-jerk climb from ``p0`` (usually on the floor, z = 0) to the absolute
    height ``altitude_m`` above the floor at the same x, y."""

    p0: Vec3
    altitude_m: float
    duration_s: float
    yaw: float = 0.0
    _move: MinJerk = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p0 = _check_vec3(self.p0, "Takeoff.p0")
        if not (math.isfinite(self.altitude_m) and self.altitude_m > p0[2]):
            raise ValueError(
                f"Takeoff.altitude_m: must be above the start height {p0[2]:g}, "
                f"got {self.altitude_m}"
            )
        _set_vertical(self, p0, self.altitude_m)

    def at(self, t: float) -> TrajectoryPoint:
        return self._move.at(t)

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        return self._move.sample(t)


def _set_vertical(obj: Takeoff | Landing, p0: Vec3, z1: float) -> None:
    """The frozen dataclass's checked start and its vertical minimum-jerk move to height z1."""
    object.__setattr__(obj, "p0", p0)
    move = MinJerk(p0, (p0[0], p0[1], z1), obj.duration_s, obj.yaw, obj.yaw)
    object.__setattr__(obj, "_move", move)


@dataclass(frozen=True)
class Landing:
    """Vertical minimum-jerk descent from ``p0`` to the floor (z = 0) at the same x, y."""

    p0: Vec3
    duration_s: float
    yaw: float = 0.0
    _move: MinJerk = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p0 = _check_vec3(self.p0, "Landing.p0")
        if not p0[2] > 0.0:
            raise ValueError(f"Landing.p0: must start above the floor (z > 0), got z = {p0[2]}")
        _set_vertical(self, p0, 0.0)

    def at(self, t: float) -> TrajectoryPoint:
        return self._move.at(t)

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        return self._move.sample(t)


@dataclass(frozen=True)
class Waypoints:
    """Minimum-jerk legs of ``segment_s`` each through ``points`` (stopping at every point)."""

    points: tuple[Vec3, ...]
    segment_s: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        pts = tuple(_check_vec3(p, f"Waypoints.points[{i}]") for i, p in enumerate(self.points))
        if len(pts) < 2:
            raise ValueError(f"Waypoints.points: need at least 2 points, got {len(pts)}")
        _check_duration(self.segment_s, "Waypoints.segment_s")
        object.__setattr__(self, "points", pts)

    @property
    def duration_s(self) -> float:
        return (len(self.points) - 1) * self.segment_s

    def at(self, t: float) -> TrajectoryPoint:
        T = self.segment_s
        n_legs = len(self.points) - 1
        if t <= 0.0:
            return _point_of(self.points[0], self.yaw)
        k = min(int(t / T), n_legs - 1)
        s, ds, dds = _min_jerk((t - k * T) / T)
        ds /= T
        dds /= T * T
        p0, p1 = self.points[k], self.points[k + 1]
        dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        return TrajectoryPoint(
            p=(p0[0] + dx * s, p0[1] + dy * s, p0[2] + dz * s),
            v=(dx * ds, dy * ds, dz * ds),
            a=(dx * dds, dy * dds, dz * dds),
            yaw=self.yaw,
        )

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = _times(t)
        T = self.segment_s
        n_legs = len(self.points) - 1
        pts = np.asarray(self.points)
        k = np.clip(np.floor(np.maximum(tt, 0.0) / T).astype(np.int64), 0, n_legs - 1)
        s, ds, dds = _min_jerk_v((tt - k * T) / T)
        d = pts[k + 1] - pts[k]
        n = tt.shape[0]
        return TrajectorySamples(
            t=tt,
            p=pts[k] + s[:, None] * d,
            v=(ds / T)[:, None] * d,
            a=(dds / (T * T))[:, None] * d,
            yaw=np.full(n, self.yaw),
            yaw_rate=np.zeros(n),
            yaw_acc=np.zeros(n),
        )


@dataclass(frozen=True)
class Line:
    """Back and forth between ``p0`` and ``p1`` (horizontal when they share z): each leg is a
    minimum-jerk move of ``period_s / 2``; ``cycles`` round trips (a multiple of 0.5, or inf).
    Ends at p0 after whole cycles, at p1 after a half."""

    p0: Vec3
    p1: Vec3
    period_s: float
    cycles: float = 1.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "p0", _check_vec3(self.p0, "Line.p0"))
        object.__setattr__(self, "p1", _check_vec3(self.p1, "Line.p1"))
        _check_duration(self.period_s, "Line.period_s")
        c = self.cycles
        if not (c > 0.0) or (math.isfinite(c) and abs(2.0 * c - round(2.0 * c)) > 1e-9):
            raise ValueError(f"Line.cycles: must be a positive multiple of 0.5 or inf, got {c}")

    @property
    def duration_s(self) -> float:
        return self.cycles * self.period_s

    @property
    def _n_legs(self) -> float:
        return math.inf if math.isinf(self.cycles) else round(2.0 * self.cycles)

    def at(self, t: float) -> TrajectoryPoint:
        if t <= 0.0:
            return _point_of(self.p0, self.yaw)
        T = 0.5 * self.period_s
        k = int(t / T)
        if k >= self._n_legs:
            k = int(self._n_legs) - 1
        s, ds, dds = _min_jerk((t - k * T) / T)
        ds /= T
        dds /= T * T
        a, b = (self.p0, self.p1) if k % 2 == 0 else (self.p1, self.p0)
        dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        return TrajectoryPoint(
            p=(a[0] + dx * s, a[1] + dy * s, a[2] + dz * s),
            v=(dx * ds, dy * ds, dz * ds),
            a=(dx * dds, dy * dds, dz * dds),
            yaw=self.yaw,
        )

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = _times(t)
        T = 0.5 * self.period_s
        k = np.floor(np.maximum(tt, 0.0) / T)
        if math.isfinite(self._n_legs):
            k = np.minimum(k, self._n_legs - 1)
        s, ds, dds = _min_jerk_v((tt - k * T) / T)
        sign = np.where(k % 2 == 0, 1.0, -1.0)
        p0 = np.asarray(self.p0)
        d = np.asarray(self.p1) - p0
        start = np.where((k % 2 == 0)[:, None], p0, p0 + d)
        n = tt.shape[0]
        return TrajectorySamples(
            t=tt,
            p=start + (sign * s)[:, None] * d,
            v=(sign * ds / T)[:, None] * d,
            a=(sign * dds / (T * T))[:, None] * d,
            yaw=np.full(n, self.yaw),
            yaw_rate=np.zeros(n),
            yaw_acc=np.zeros(n),
        )


@dataclass(frozen=True)
class Circle:
    """Horizontal circle: p = center + r (cos th, sin th, 0), th = phase_rad +- 2 pi t / period_s
    (counter-clockwise seen from above unless ``clockwise``), for ``cycles`` turns.

    ``ramp_s`` > 0 spins the angular speed up from rest (and down to rest at the end of finite
    cycles) with a minimum-jerk profile, so that velocity starts and ends at zero; the angle
    covered is still ``cycles`` turns and the duration grows by ``ramp_s``.
    """

    center: Vec3
    radius_m: float
    period_s: float
    yaw: float = 0.0
    clockwise: bool = False
    phase_rad: float = 0.0
    cycles: float = math.inf
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _check_vec3(self.center, "Circle.center"))
        if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ValueError(f"Circle.radius_m: must be > 0, got {self.radius_m}")
        _check_duration(self.period_s, "Circle.period_s")
        _check_duration(self.cycles, "Circle.cycles", allow_inf=True)
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0.0):
            raise ValueError(f"Circle.ramp_s: must be >= 0, got {self.ramp_s}")
        if math.isfinite(self.cycles) and self.ramp_s > self.cycles * self.period_s:
            raise ValueError(
                f"Circle.ramp_s: must be <= cycles * period_s = {self.cycles * self.period_s:g}"
            )

    @property
    def duration_s(self) -> float:
        return self.cycles * self.period_s + self.ramp_s

    def _progress(self, t: float) -> tuple[float, float, float]:
        """Effective time g(t) and its derivatives: g' = 1 when cruising, g(end) = cycles T."""
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        D = self.duration_s
        if t >= D:
            return self.cycles * self.period_s, 0.0, 0.0
        R = self.ramp_s
        if R <= 0.0:
            return t, 1.0, 0.0
        if t < R:  # spin-up: g' = s(t/R), g = R (2.5 tau^4 - 3 tau^5 + tau^6)
            tau = t / R
            s, ds, _ = _min_jerk(tau)
            t4 = tau**4
            return R * t4 * (2.5 - 3.0 * tau + tau * tau), s, ds / R
        if t > D - R:  # spin-down, mirror image of the spin-up
            g_end = self.cycles * self.period_s
            u = D - t
            tau = u / R
            s, ds, _ = _min_jerk(tau)
            t4 = tau**4
            return g_end - R * t4 * (2.5 - 3.0 * tau + tau * tau), s, -ds / R
        return t - 0.5 * R, 1.0, 0.0

    def _progress_v(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`_progress`."""
        D = self.duration_s
        R = self.ramp_s
        g_end = self.cycles * self.period_s
        tc = np.clip(t, 0.0, D) if math.isfinite(D) else np.maximum(t, 0.0)
        g = tc - 0.5 * R
        dg = np.ones_like(tc)
        ddg = np.zeros_like(tc)
        if R > 0.0:
            up = tc < R
            tau = tc[up] / R
            s, ds, _ = _min_jerk_v(tau)
            g[up] = R * tau**4 * (2.5 - 3.0 * tau + tau * tau)
            dg[up], ddg[up] = s, ds / R
            if math.isfinite(D):
                down = tc > D - R
                tau = (D - tc[down]) / R
                s, ds, _ = _min_jerk_v(tau)
                g[down] = g_end - R * tau**4 * (2.5 - 3.0 * tau + tau * tau)
                dg[down], ddg[down] = s, -ds / R
        rest = (t <= 0.0) | (t >= D)
        g[t <= 0.0] = 0.0
        if math.isfinite(D):
            g[t >= D] = g_end
        dg[rest] = 0.0
        ddg[rest] = 0.0
        return g, dg, ddg

    def at(self, t: float) -> TrajectoryPoint:
        g, dg, ddg = self._progress(t)
        w = 2.0 * math.pi / self.period_s
        if self.clockwise:
            w = -w
        th = self.phase_rad + w * g
        dth = w * dg
        ddth = w * ddg
        r = self.radius_m
        c, s = math.cos(th), math.sin(th)
        cx, cy, cz = self.center
        return TrajectoryPoint(
            p=(cx + r * c, cy + r * s, cz),
            v=(-r * s * dth, r * c * dth, 0.0),
            a=(-r * s * ddth - r * c * dth * dth, r * c * ddth - r * s * dth * dth, 0.0),
            yaw=self.yaw,
        )

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = _times(t)
        n = tt.shape[0]
        g, dg, ddg = self._progress_v(tt)
        w = 2.0 * math.pi / self.period_s * (-1.0 if self.clockwise else 1.0)
        th = self.phase_rad + w * g
        dth = w * dg
        ddth = w * ddg
        r = self.radius_m
        c, s = np.cos(th), np.sin(th)
        zeros = np.zeros(n)
        cx, cy, cz = self.center
        p = np.stack([cx + r * c, cy + r * s, np.full(n, cz)], 1)
        v = np.stack([-r * s * dth, r * c * dth, zeros], 1)
        a = np.stack([-r * s * ddth - r * c * dth**2, r * c * ddth - r * s * dth**2, zeros], 1)
        return TrajectorySamples(
            t=tt, p=p, v=v, a=a, yaw=np.full(n, self.yaw), yaw_rate=zeros, yaw_acc=zeros.copy()
        )


# --- the thesis references ----------------------------------------------------------------------


@dataclass(frozen=True)
class Ch3Circle:
    """Eq. 3.83: [x, y, z] = [0.5 sin(2 pi t/40), 0.5 cos(2 pi t/40), 1], yaw 0 (t >= 0)."""

    @property
    def duration_s(self) -> float:
        return math.inf

    def at(self, t: float) -> TrajectoryPoint:
        if t < 0.0:  # the start point (0, 0.5, 1) at rest; from t = 0 on it moves
            return TrajectoryPoint(p=(0.0, 0.5, 1.0))
        w = 2.0 * math.pi / 40.0
        s, c = math.sin(w * t), math.cos(w * t)
        return TrajectoryPoint(
            p=(0.5 * s, 0.5 * c, 1.0),  # eq. 3.83
            v=(0.5 * w * c, -0.5 * w * s, 0.0),
            a=(-0.5 * w * w * s, -0.5 * w * w * c, 0.0),
        )

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = _times(t)
        w = 2.0 * math.pi / 40.0
        moving = tt >= 0.0
        tc = np.maximum(tt, 0.0)
        s, c = np.sin(w * tc), np.cos(w * tc)
        n = tt.shape[0]
        zeros = np.zeros(n)
        m = moving.astype(np.float64)
        return TrajectorySamples(
            t=tt,
            p=np.stack([0.5 * s, 0.5 * c, np.ones(n)], 1),
            v=np.stack([0.5 * w * c * m, -0.5 * w * s * m, zeros], 1),
            a=np.stack([-0.5 * w * w * s * m, -0.5 * w * w * c * m, zeros], 1),
            yaw=zeros,
            yaw_rate=zeros.copy(),
            yaw_acc=zeros.copy(),
        )


# Section 5.8: on each interval (t_k, t_k+1], axis value = off + c2 tau^2 + c3 tau^3, tau = t - t_k.
# The printed segments lack their offsets (docs/design/control.md): x = 0.2 + ... on (20, 30],
# y = 0.2 + ... on (30, 40], x = y = 0.3 - ... on (50, 60]. After 60 s it holds (0.2, 0.2, 0.2).
_CH5_BREAKS: tuple[float, ...] = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0)
_RISE_1 = (0.0, 6e-3, -4e-4)  # 0 -> 0.2 in 10 s
_RISE_2 = (3e-3, -2e-4)  # +0.1 in 10 s
_CH5_SEGMENTS: tuple[tuple[tuple[float, float, float], ...], ...] = (
    (_RISE_1, _RISE_1, _RISE_1),  # t < 10
    ((0.2, 0.0, 0.0), (0.2, 0.0, 0.0), (0.2, 0.0, 0.0)),  # (10, 20]
    ((0.2, *_RISE_2), (0.2, 0.0, 0.0), (0.2, 0.0, 0.0)),  # (20, 30]: x 0.2 -> 0.3
    ((0.3, 0.0, 0.0), (0.2, *_RISE_2), (0.2, 0.0, 0.0)),  # (30, 40]: y 0.2 -> 0.3
    ((0.3, 0.0, 0.0), (0.3, 0.0, 0.0), (0.2, 0.0, 0.0)),  # (40, 50]
    ((0.3, -3e-3, 2e-4), (0.3, -3e-3, 2e-4), (0.2, 0.0, 0.0)),  # (50, 60]: x, y 0.3 -> 0.2
)


@dataclass(frozen=True)
class Ch5Path:
    """The chapter-5 piecewise cubic path (thesis section 5.8) with the continuity offsets of
    docs/design/control.md: from the origin up to (0.2, 0.2, 0.2), then x to 0.3, y to 0.3, and
    both back to
    0.2, holding (0.2, 0.2, 0.2) after 60 s. Position and velocity are continuous; the
    acceleration of the printed cubics jumps at the breakpoints. Yaw 0."""

    @property
    def duration_s(self) -> float:
        return 60.0

    def at(self, t: float) -> TrajectoryPoint:
        if t <= 0.0:
            return TrajectoryPoint()
        if t >= 60.0:
            return TrajectoryPoint(p=(0.2, 0.2, 0.2))
        k = min(int(t / 10.0), 5)
        if k > 0 and t == _CH5_BREAKS[k]:
            k -= 1  # intervals are (t_k, t_k+1]
        tau = t - _CH5_BREAKS[k]
        t2 = tau * tau
        t3 = t2 * tau
        (ox, bx, cx), (oy, by, cy), (oz, bz, cz) = _CH5_SEGMENTS[k]
        return TrajectoryPoint(
            p=(ox + bx * t2 + cx * t3, oy + by * t2 + cy * t3, oz + bz * t2 + cz * t3),
            v=(
                2.0 * bx * tau + 3.0 * cx * t2,
                2.0 * by * tau + 3.0 * cy * t2,
                2.0 * bz * tau + 3.0 * cz * t2,
            ),
            a=(2.0 * bx + 6.0 * cx * tau, 2.0 * by + 6.0 * cy * tau, 2.0 * bz + 6.0 * cz * tau),
        )

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = _times(t)
        n = tt.shape[0]
        coef = np.asarray(_CH5_SEGMENTS)  # (6 segments, 3 axes, 3 coefficients)
        breaks = np.asarray(_CH5_BREAKS)
        k = np.clip(np.searchsorted(breaks, tt, side="left") - 1, 0, 5)
        tau = (tt - breaks[k])[:, None]
        c = coef[k]  # (n, 3, 3)
        p = c[:, :, 0] + c[:, :, 1] * tau**2 + c[:, :, 2] * tau**3
        v = 2.0 * c[:, :, 1] * tau + 3.0 * c[:, :, 2] * tau**2
        a = 2.0 * c[:, :, 1] + 6.0 * c[:, :, 2] * tau
        before = tt <= 0.0
        after = tt >= 60.0
        p[before] = 0.0
        p[after] = 0.2
        for arr in (v, a):
            arr[before | after] = 0.0
        zeros = np.zeros(n)
        return TrajectorySamples(
            t=tt, p=p, v=v, a=a, yaw=zeros, yaw_rate=zeros.copy(), yaw_acc=zeros.copy()
        )


# --- composition ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sequence:
    """Trajectories one after another, each in its own local time from 0. Every segment but the
    last needs a finite ``duration_s``; consecutive segments must meet in position (1 mm)."""

    segments: tuple[Trajectory, ...]
    _starts: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs:
            raise ValueError("Sequence.segments: need at least one segment")
        starts = [0.0]
        for i, seg in enumerate(segs[:-1]):
            d = seg.duration_s
            if not math.isfinite(d):
                raise ValueError(
                    f"Sequence.segments[{i}]: only the last segment may last forever"
                )
            end = seg.at(d).p
            nxt = segs[i + 1].at(0.0).p
            gap = math.dist(end, nxt)
            if gap > 1e-3:
                raise ValueError(
                    f"Sequence.segments[{i + 1}]: starts at {nxt} but segment {i} ends at "
                    f"{end} ({gap:.3f} m apart)"
                )
            starts.append(starts[-1] + d)
        object.__setattr__(self, "segments", segs)
        object.__setattr__(self, "_starts", tuple(starts))

    @property
    def duration_s(self) -> float:
        return self._starts[-1] + self.segments[-1].duration_s

    def at(self, t: float) -> TrajectoryPoint:
        k = bisect.bisect_right(self._starts, t) - 1
        if k < 0:
            k = 0
        return self.segments[k].at(t - self._starts[k])

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        tt = _times(t)
        n = tt.shape[0]
        starts = np.asarray(self._starts)
        k = np.clip(np.searchsorted(starts, tt, side="right") - 1, 0, len(self.segments) - 1)
        p = np.empty((n, 3))
        v = np.empty((n, 3))
        a = np.empty((n, 3))
        yaw = np.empty(n)
        yr = np.empty(n)
        ya = np.empty(n)
        for i, seg in enumerate(self.segments):
            mask = k == i
            if not mask.any():
                continue
            part = seg.sample(tt[mask] - starts[i])
            p[mask], v[mask], a[mask] = part.p, part.v, part.a
            yaw[mask], yr[mask], ya[mask] = part.yaw, part.yaw_rate, part.yaw_acc
        return TrajectorySamples(t=tt, p=p, v=v, a=a, yaw=yaw, yaw_rate=yr, yaw_acc=ya)


# --- building from a spec (parsed YAML) -----------------------------------------------------------


def _p0(m: Mapping[str, object], key: str, where: str, previous: Vec3 | None) -> Vec3:
    if key not in m and previous is not None:
        return previous
    return get_vec3(m, key, where)


def _yaw(m: Mapping[str, object], where: str, key: str = "yaw") -> float:
    return get_float(m, key, where, default=0.0)


def _build(m: Mapping[str, object], where: str, previous: Vec3 | None) -> Trajectory:
    kind = get_str(m, "type", where, choices=TRAJECTORY_TYPES)
    allowed: dict[str, tuple[str, ...]] = {
        "hover": ("p", "yaw", "duration_s"),
        "min_jerk": ("p0", "p1", "duration_s", "yaw0", "yaw1"),
        "takeoff": ("p0", "altitude_m", "duration_s", "yaw"),
        "landing": ("p0", "duration_s", "yaw"),
        "line": ("p0", "p1", "period_s", "cycles", "yaw"),
        "circle": (
            "center", "radius_m", "period_s", "yaw", "clockwise", "phase_rad", "cycles", "ramp_s",
        ),
        "ch3_circle": (),
        "ch5_path": (),
        "waypoints": ("points", "segment_s", "yaw"),
        "sequence": ("segments",),
    }
    check_keys(m, ("type", *allowed[kind]), where)
    try:
        return _build_kind(kind, m, where, previous)
    except SpecError:
        raise
    except ValueError as exc:  # a constructor's cross-field check
        raise SpecError(where, str(exc)) from None


def _build_kind(
    kind: str, m: Mapping[str, object], where: str, previous: Vec3 | None
) -> Trajectory:
    dur = "duration_s"
    if kind == "hover":
        return Hover(
            _p0(m, "p", where, previous),
            _yaw(m, where),
            get_float(m, dur, where, default=math.inf, gt=0.0, allow_inf=True),
        )
    if kind == "min_jerk":
        return MinJerk(
            _p0(m, "p0", where, previous),
            get_vec3(m, "p1", where),
            get_float(m, dur, where, gt=0.0),
            _yaw(m, where, "yaw0"),
            _yaw(m, where, "yaw1"),
        )
    if kind == "takeoff":
        p0 = _p0(m, "p0", where, previous)
        alt = get_float(m, "altitude_m", where, gt=p0[2])
        return Takeoff(p0, alt, get_float(m, dur, where, gt=0.0), _yaw(m, where))
    if kind == "landing":
        p0 = _p0(m, "p0", where, previous)
        if not p0[2] > 0.0:
            raise SpecError(join(where, "p0"), f"must start above the floor, got z = {p0[2]:g}")
        return Landing(p0, get_float(m, dur, where, gt=0.0), _yaw(m, where))
    if kind == "line":
        cycles = get_float(m, "cycles", where, default=1.0, gt=0.0, allow_inf=True)
        if math.isfinite(cycles) and abs(2.0 * cycles - round(2.0 * cycles)) > 1e-9:
            raise SpecError(join(where, "cycles"), f"must be a multiple of 0.5, got {cycles:g}")
        return Line(
            _p0(m, "p0", where, previous),
            get_vec3(m, "p1", where),
            get_float(m, "period_s", where, gt=0.0),
            cycles,
            _yaw(m, where),
        )
    if kind == "circle":
        period = get_float(m, "period_s", where, gt=0.0)
        cycles = get_float(m, "cycles", where, default=math.inf, gt=0.0, allow_inf=True)
        ramp = get_float(m, "ramp_s", where, default=0.0, min=0.0)
        if ramp > cycles * period:
            raise SpecError(
                join(where, "ramp_s"), f"must be <= cycles * period_s = {cycles * period:g}"
            )
        return Circle(
            get_vec3(m, "center", where),
            get_float(m, "radius_m", where, gt=0.0),
            period,
            _yaw(m, where),
            get_bool(m, "clockwise", where, default=False),
            get_float(m, "phase_rad", where, default=0.0),
            cycles,
            ramp,
        )
    if kind == "ch3_circle":
        return Ch3Circle()
    if kind == "ch5_path":
        return Ch5Path()
    if kind == "waypoints":
        raw = get_list(m, "points", where, min_len=2)
        pts: list[Vec3] = []
        for i, item in enumerate(raw):
            xyz = to_floats(item, join(join(where, "points"), i), 3)
            pts.append((xyz[0], xyz[1], xyz[2]))
        return Waypoints(tuple(pts), get_float(m, "segment_s", where, gt=0.0), _yaw(m, where))
    # sequence
    raw_segs = get_list(m, "segments", where, min_len=1)
    segs: list[Trajectory] = []
    prev = previous
    for i, item in enumerate(raw_segs):
        seg_where = join(join(where, "segments"), i)
        seg = _build(as_mapping(item, seg_where), seg_where, prev)
        if i < len(raw_segs) - 1 and not math.isfinite(seg.duration_s):
            raise SpecError(seg_where, "only the last segment may last forever (give duration_s)")
        if segs:
            end = segs[-1].at(segs[-1].duration_s).p
            gap = math.dist(end, seg.at(0.0).p)
            if gap > 1e-3:
                raise SpecError(
                    seg_where,
                    f"starts at {seg.at(0.0).p} but the previous segment ends at {end} "
                    f"({gap:.3f} m apart)",
                )
        segs.append(seg)
        prev = seg.at(seg.duration_s).p if math.isfinite(seg.duration_s) else None
    return Sequence(tuple(segs))


TRAJECTORY_TYPES: tuple[str, ...] = (
    "hover",
    "min_jerk",
    "takeoff",
    "landing",
    "line",
    "circle",
    "ch3_circle",
    "ch5_path",
    "waypoints",
    "sequence",
)


def make_trajectory(spec: Mapping[str, Any], where: str = "trajectory") -> Trajectory:
    """Build a trajectory from a parsed-YAML mapping such as
    ``{type: circle, center: [0, 0, 1], radius_m: 0.5, period_s: 20}`` or
    ``{type: sequence, segments: [...]}``. Inside a sequence, a segment's start point
    (``p0``, or ``p`` for hover) may be omitted: it is the previous segment's end.

    Raises :class:`offboard.core.spec.SpecError` (a ``ValueError``) naming the dotted key
    (``where`` is the prefix) and the rule.
    """
    return _build(as_mapping(spec, where), where, None)
