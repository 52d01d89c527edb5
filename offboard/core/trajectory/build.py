"""Trajectories from a spec (parsed YAML): one builder per ``type``, with its allowed keys."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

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
from offboard.core.trajectory.elementary import (
    Circle,
    Hover,
    Landing,
    Line,
    MinJerk,
    Takeoff,
    Waypoints,
)
from offboard.core.trajectory.kernel import Trajectory
from offboard.core.trajectory.sequence import Sequence
from offboard.core.trajectory.thesis import Ch3Circle, Ch5Path
from offboard.core.types import Vec3

Spec = Mapping[str, object]
DUR = "duration_s"


def _p0(m: Spec, key: str, where: str, previous: Vec3 | None) -> Vec3:
    if key not in m and previous is not None:
        return previous
    return get_vec3(m, key, where)


def _yaw(m: Spec, where: str, key: str = "yaw") -> float:
    return get_float(m, key, where, default=0.0)


def _hover(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
    return Hover(
        _p0(m, "p", where, previous),
        _yaw(m, where),
        get_float(m, DUR, where, default=math.inf, gt=0.0, allow_inf=True),
    )


def _min_jerk(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
    return MinJerk(
        _p0(m, "p0", where, previous),
        get_vec3(m, "p1", where),
        get_float(m, DUR, where, gt=0.0),
        _yaw(m, where, "yaw0"),
        _yaw(m, where, "yaw1"),
    )


def _takeoff(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
    p0 = _p0(m, "p0", where, previous)
    alt = get_float(m, "altitude_m", where, gt=p0[2])
    return Takeoff(p0, alt, get_float(m, DUR, where, gt=0.0), _yaw(m, where))


def _landing(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
    p0 = _p0(m, "p0", where, previous)
    if not p0[2] > 0.0:
        raise SpecError(join(where, "p0"), f"must start above the floor, got z = {p0[2]:g}")
    return Landing(p0, get_float(m, DUR, where, gt=0.0), _yaw(m, where))


def _line(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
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


def _circle(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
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


def _waypoints(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
    raw = get_list(m, "points", where, min_len=2)
    pts: list[Vec3] = []
    for i, item in enumerate(raw):
        xyz = to_floats(item, join(join(where, "points"), i), 3)
        pts.append((xyz[0], xyz[1], xyz[2]))
    return Waypoints(tuple(pts), get_float(m, "segment_s", where, gt=0.0), _yaw(m, where))


def _sequence(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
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


Builder = Callable[[Spec, str, "Vec3 | None"], Trajectory]

#: type -> (the keys it takes besides ``type``, its builder)
_KINDS: dict[str, tuple[tuple[str, ...], Builder]] = {
    "hover": (("p", "yaw", DUR), _hover),
    "min_jerk": (("p0", "p1", DUR, "yaw0", "yaw1"), _min_jerk),
    "takeoff": (("p0", "altitude_m", DUR, "yaw"), _takeoff),
    "landing": (("p0", DUR, "yaw"), _landing),
    "line": (("p0", "p1", "period_s", "cycles", "yaw"), _line),
    "circle": (
        ("center", "radius_m", "period_s", "yaw", "clockwise", "phase_rad", "cycles", "ramp_s"),
        _circle,
    ),
    "ch3_circle": ((), lambda m, where, previous: Ch3Circle()),
    "ch5_path": ((), lambda m, where, previous: Ch5Path()),
    "waypoints": (("points", "segment_s", "yaw"), _waypoints),
    "sequence": (("segments",), _sequence),
}
TRAJECTORY_TYPES: tuple[str, ...] = tuple(_KINDS)


def _build(m: Spec, where: str, previous: Vec3 | None) -> Trajectory:
    kind = get_str(m, "type", where, choices=TRAJECTORY_TYPES)
    keys, builder = _KINDS[kind]
    check_keys(m, ("type", *keys), where)
    try:
        return builder(m, where, previous)
    except SpecError:
        raise
    except ValueError as exc:  # a constructor's cross-field check
        raise SpecError(where, str(exc)) from None


def make_trajectory(spec: Mapping[str, Any], where: str = "trajectory") -> Trajectory:
    """Build a trajectory from a parsed-YAML mapping such as
    ``{type: circle, center: [0, 0, 1], radius_m: 0.5, period_s: 20}`` or
    ``{type: sequence, segments: [...]}``. Inside a sequence, a segment's start point
    (``p0``, or ``p`` for hover) may be omitted: it is the previous segment's end.

    Raises :class:`offboard.core.spec.SpecError` (a ``ValueError``) naming the dotted key
    (``where`` is the prefix) and the rule.
    """
    return _build(as_mapping(spec, where), where, None)
