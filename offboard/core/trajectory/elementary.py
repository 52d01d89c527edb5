"""Elementary trajectories: hover, minimum-jerk moves (take-off, landing, waypoints), a line
back and forth and a horizontal circle. Each writes its formula once (``_eval``, see
:mod:`offboard.core.trajectory.kernel`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from offboard.core.trajectory.kernel import (
    Analytic,
    Kin,
    Num,
    along,
    check_duration,
    check_vec3,
    min_jerk,
    set_vec3s,
)
from offboard.core.types import Vec3


@dataclass(frozen=True)
class Hover(Analytic):
    """Hold ``p`` (L, m) at ``yaw`` (rad)."""

    p: Vec3
    yaw: float = 0.0
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        set_vec3s(self, "p")
        check_duration(self.duration_s, "Hover.duration_s", allow_inf=True)

    def _eval(self, o: Any, t: Num) -> Kin:
        zero = (0.0, 0.0, 0.0)
        return self.p, zero, zero, self.yaw, 0.0, 0.0


@dataclass(frozen=True)
class MinJerk(Analytic):
    """Minimum-jerk (quintic) move from ``p0`` to ``p1`` in ``duration_s``, yaw from ``yaw0`` to
    ``yaw1`` on the same profile; zero velocity and acceleration at both ends; holds p1 after."""

    p0: Vec3
    p1: Vec3
    duration_s: float
    yaw0: float = 0.0
    yaw1: float = 0.0

    def __post_init__(self) -> None:
        set_vec3s(self, "p0", "p1")
        check_duration(self.duration_s, "MinJerk.duration_s")

    def _eval(self, o: Any, t: Num) -> Kin:
        T = self.duration_s
        s, ds, dds = min_jerk(o, t / T)
        ds = ds / T
        dds = dds / (T * T)
        p0, p1 = self.p0, self.p1
        p, v, a = along(p0, (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]), s, ds, dds)
        dyaw = self.yaw1 - self.yaw0
        return p, v, a, self.yaw0 + dyaw * s, dyaw * ds, dyaw * dds


@dataclass(frozen=True)
class _Vertical(Analytic):
    """A vertical minimum-jerk move from ``p0`` at the same x, y (take-off and landing)."""

    _move: MinJerk = field(init=False, repr=False, compare=False)

    def _start(self, p0: Vec3) -> Vec3:
        """The checked start point, stored in the frozen dataclass."""
        checked = check_vec3(p0, f"{type(self).__name__}.p0")
        object.__setattr__(self, "p0", checked)
        return checked

    def _set_move(self, p0: Vec3, z1: float, duration_s: float, yaw: float) -> None:
        object.__setattr__(self, "_move", MinJerk(p0, (p0[0], p0[1], z1), duration_s, yaw, yaw))

    def _eval(self, o: Any, t: Num) -> Kin:
        return self._move._eval(o, t)


@dataclass(frozen=True)
class Takeoff(_Vertical):
    """Vertical minimum-jerk climb from ``p0`` (usually on the floor, z = 0) to the absolute
    height ``altitude_m`` above the floor at the same x, y."""

    p0: Vec3
    altitude_m: float
    duration_s: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        p0 = self._start(self.p0)
        if not (math.isfinite(self.altitude_m) and self.altitude_m > p0[2]):
            raise ValueError(
                f"Takeoff.altitude_m: must be above the start height {p0[2]:g}, "
                f"got {self.altitude_m}"
            )
        self._set_move(p0, self.altitude_m, self.duration_s, self.yaw)


@dataclass(frozen=True)
class Landing(_Vertical):
    """Vertical minimum-jerk descent from ``p0`` to the floor (z = 0) at the same x, y."""

    p0: Vec3
    duration_s: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        p0 = self._start(self.p0)
        if not p0[2] > 0.0:
            raise ValueError(f"Landing.p0: must start above the floor (z > 0), got z = {p0[2]}")
        self._set_move(p0, 0.0, self.duration_s, self.yaw)


@dataclass(frozen=True)
class Waypoints(Analytic):
    """Minimum-jerk legs of ``segment_s`` each through ``points`` (stopping at every point)."""

    points: tuple[Vec3, ...]
    segment_s: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        pts = tuple(check_vec3(p, f"Waypoints.points[{i}]") for i, p in enumerate(self.points))
        if len(pts) < 2:
            raise ValueError(f"Waypoints.points: need at least 2 points, got {len(pts)}")
        check_duration(self.segment_s, "Waypoints.segment_s")
        object.__setattr__(self, "points", pts)

    @property
    def duration_s(self) -> float:
        return (len(self.points) - 1) * self.segment_s

    def _eval(self, o: Any, t: Num) -> Kin:
        T = self.segment_s
        k = o.leg(t / T, len(self.points) - 1)
        s, ds, dds = min_jerk(o, (t - k * T) / T)
        a, b = o.rows3(self.points, k), o.rows3(self.points, k + 1)
        d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
        p, v, acc = along(a, d, s, ds / T, dds / (T * T))
        return p, v, acc, self.yaw, 0.0, 0.0


@dataclass(frozen=True)
class Line(Analytic):
    """Back and forth between ``p0`` and ``p1`` (horizontal when they share z): each leg is a
    minimum-jerk move of ``period_s / 2``; ``cycles`` round trips (a multiple of 0.5, or inf).
    Ends at p0 after whole cycles, at p1 after a half."""

    p0: Vec3
    p1: Vec3
    period_s: float  # one round trip p0 -> p1 -> p0
    cycles: float = 1.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        set_vec3s(self, "p0", "p1")
        check_duration(self.period_s, "Line.period_s")
        c = self.cycles
        if not (c > 0.0) or (math.isfinite(c) and abs(2.0 * c - round(2.0 * c)) > 1e-9):
            raise ValueError(f"Line.cycles: must be a positive multiple of 0.5 or inf, got {c}")

    @property
    def duration_s(self) -> float:
        return self.cycles * self.period_s

    @property
    def _n_legs(self) -> float:
        return math.inf if math.isinf(self.cycles) else round(2.0 * self.cycles)

    def _eval(self, o: Any, t: Num) -> Kin:
        T = 0.5 * self.period_s
        k = o.leg(t / T, self._n_legs)
        s, ds, dds = min_jerk(o, (t - k * T) / T)
        outward = k % 2 == 0  # even legs run p0 -> p1, odd ones back
        sign = o.where(outward, 1.0, -1.0)
        p0, p1 = self.p0, self.p1
        d = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
        start = tuple(o.where(outward, p0[i], p0[i] + d[i]) for i in range(3))
        p, v, a = along(start, d, sign * s, sign * ds / T, sign * dds / (T * T))
        return p, v, a, self.yaw, 0.0, 0.0


@dataclass(frozen=True)
class Circle(Analytic):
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
        set_vec3s(self, "center")
        if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ValueError(f"Circle.radius_m: must be > 0, got {self.radius_m}")
        check_duration(self.period_s, "Circle.period_s")
        check_duration(self.cycles, "Circle.cycles", allow_inf=True)
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0.0):
            raise ValueError(f"Circle.ramp_s: must be >= 0, got {self.ramp_s}")
        if math.isfinite(self.cycles) and self.ramp_s > self.cycles * self.period_s:
            raise ValueError(
                f"Circle.ramp_s: must be <= cycles * period_s = {self.cycles * self.period_s:g}"
            )

    @property
    def duration_s(self) -> float:
        return self.cycles * self.period_s + self.ramp_s

    def _progress(self, o: Any, t: Num) -> tuple[Num, Num, Num]:
        """Effective time g(t) and its derivatives: g' = 1 when cruising, g(end) = cycles T.

        The spin-up has g' = s(t/R), g = R (2.5 tau^4 - 3 tau^5 + tau^6); the spin-down is its
        mirror image."""
        D, R = self.duration_s, self.ramp_s
        g_end = self.cycles * self.period_s
        tc = o.clip(t, 0.0, D)
        g, dg, ddg = tc - 0.5 * R, 1.0, 0.0
        if R > 0.0:
            up = tc < R
            tau = tc / R
            s, ds, _ = min_jerk(o, tau)
            g = o.where(up, R * tau**4 * (2.5 - 3.0 * tau + tau * tau), g)
            dg, ddg = o.where(up, s, dg), o.where(up, ds / R, ddg)
            if math.isfinite(D):
                down = tc > D - R
                tau = (D - tc) / R
                s, ds, _ = min_jerk(o, tau)
                g = o.where(down, g_end - R * tau**4 * (2.5 - 3.0 * tau + tau * tau), g)
                dg, ddg = o.where(down, s, dg), o.where(down, -ds / R, ddg)
        rest = (t <= 0.0) | (t >= D)
        g = o.where(t <= 0.0, 0.0, g)
        if math.isfinite(D):
            g = o.where(t >= D, g_end, g)
        return g, o.where(rest, 0.0, dg), o.where(rest, 0.0, ddg)

    def _eval(self, o: Any, t: Num) -> Kin:
        g, dg, ddg = self._progress(o, t)
        w = 2.0 * math.pi / self.period_s * (-1.0 if self.clockwise else 1.0)
        th = self.phase_rad + w * g
        dth = w * dg
        ddth = w * ddg
        r = self.radius_m
        c, s = o.cos(th), o.sin(th)
        cx, cy, cz = self.center
        return (
            (cx + r * c, cy + r * s, cz),
            (-r * s * dth, r * c * dth, 0.0),
            (-r * s * ddth - r * c * (dth * dth), r * c * ddth - r * s * (dth * dth), 0.0),
            self.yaw,
            0.0,
            0.0,
        )
