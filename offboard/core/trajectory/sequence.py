"""Trajectories one after another (:class:`Sequence`)."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from offboard.core.sampling import as_times
from offboard.core.trajectory.kernel import Trajectory, TrajectorySamples
from offboard.core.types import TrajectoryPoint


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
        """Each segment samples its own times (the vectorised twin of :meth:`at`'s dispatch)."""
        tt = as_times(t)
        n = tt.shape[0]
        starts = np.asarray(self._starts)
        k = np.clip(np.searchsorted(starts, tt, side="right") - 1, 0, len(self.segments) - 1)
        p, v, a = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        yaw, yr, ya = np.empty(n), np.empty(n), np.empty(n)
        for i, seg in enumerate(self.segments):
            mask = k == i
            if not mask.any():
                continue
            part = seg.sample(tt[mask] - starts[i])
            p[mask], v[mask], a[mask] = part.p, part.v, part.a
            yaw[mask], yr[mask], ya[mask] = part.yaw, part.yaw_rate, part.yaw_acc
        return TrajectorySamples(t=tt, p=p, v=v, a=a, yaw=yaw, yaw_rate=yr, yaw_acc=ya)
