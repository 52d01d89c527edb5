"""The thesis references: the chapter-3 circle (eq. 3.83) and the chapter-5 piecewise cubic
path (section 5.8, with the continuity offsets of docs/design/control.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from offboard.core.trajectory.kernel import Analytic, Kin, Num


@dataclass(frozen=True)
class Ch3Circle(Analytic):
    """Eq. 3.83: [x, y, z] = [0.5 sin(2 pi t/40), 0.5 cos(2 pi t/40), 1], yaw 0 (t >= 0)."""

    @property
    def duration_s(self) -> float:
        return math.inf

    def _eval(self, o: Any, t: Num) -> Kin:
        w = 2.0 * math.pi / 40.0
        m = o.where(t >= 0.0, 1.0, 0.0)  # before t = 0: the start point (0, 0.5, 1) at rest
        tc = o.clip(t, 0.0, math.inf)
        s, c = o.sin(w * tc), o.cos(w * tc)
        return (
            (0.5 * s, 0.5 * c, 1.0),  # eq. 3.83
            (0.5 * w * c * m, -0.5 * w * s * m, 0.0),
            (-0.5 * w * w * s * m, -0.5 * w * w * c * m, 0.0),
            0.0,
            0.0,
            0.0,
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
# per axis, per coefficient: the values over the segments
_CH5_COEF = tuple(
    tuple(tuple(seg[axis][j] for seg in _CH5_SEGMENTS) for j in range(3)) for axis in range(3)
)


@dataclass(frozen=True)
class Ch5Path(Analytic):
    """The chapter-5 piecewise cubic path (thesis section 5.8) with the continuity offsets of
    docs/design/control.md: from the origin up to (0.2, 0.2, 0.2), then x to 0.3, y to 0.3, and
    both back to 0.2, holding (0.2, 0.2, 0.2) after 60 s. Position and velocity are
    continuous; the acceleration of the printed cubics jumps at the breakpoints. Yaw 0."""

    @property
    def duration_s(self) -> float:
        return 60.0

    def _eval(self, o: Any, t: Num) -> Kin:
        k = o.piece(_CH5_BREAKS, t)
        tau = t - o.take(_CH5_BREAKS, k)
        before, after = t <= 0.0, t >= 60.0
        rest = before | after
        p, v, a = [], [], []
        for coef in _CH5_COEF:
            off, c2, c3 = (o.take(c, k) for c in coef)
            p.append(o.where(before, 0.0, o.where(after, 0.2, off + c2 * tau**2 + c3 * tau**3)))
            v.append(o.where(rest, 0.0, 2.0 * c2 * tau + 3.0 * c3 * tau**2))
            a.append(o.where(rest, 0.0, 2.0 * c2 + 6.0 * c3 * tau))
        return (p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2]), 0.0, 0.0, 0.0
