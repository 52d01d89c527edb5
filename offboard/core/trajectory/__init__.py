"""Reference trajectories: t -> position, velocity, acceleration (lab frame L, z up) and yaw with
its rate and acceleration. All derivatives are analytic.

Conventions shared by every trajectory:

* Each is defined from its own t = 0; for t < 0 it gives its start point at rest.
* Beyond ``duration_s`` it holds its final point with zero velocity and acceleration
  (periodic ones keep going while cycles remain; ``duration_s = inf`` for endless ones).
* ``at(t)`` works on plain floats (it runs at the control rate); ``sample(t)`` is the vectorised
  twin for plots and metrics. Both evaluate the trajectory's one formula
  (:mod:`offboard.core.trajectory.kernel`).

The thesis references: the chapter-3 circle (eq. 3.83, :class:`Ch3Circle`) and the chapter-5
piecewise cubic path (section 5.8, :class:`Ch5Path`, with the continuity offsets of
docs/design/control.md).
"""

from __future__ import annotations

from offboard.core.trajectory.build import TRAJECTORY_TYPES, make_trajectory
from offboard.core.trajectory.elementary import (
    Circle,
    Hover,
    Landing,
    Line,
    MinJerk,
    Takeoff,
    Waypoints,
)
from offboard.core.trajectory.kernel import Trajectory, TrajectorySamples
from offboard.core.trajectory.sequence import Sequence
from offboard.core.trajectory.thesis import Ch3Circle, Ch5Path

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
