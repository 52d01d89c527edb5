"""Mission YAML -> :class:`offboard.core.mission.Mission`, strictly (errors name file, key, rule).

::

    schema: offboard.mission/1
    name: ch3-circle
    takeoff: {altitude_m: 1.0, duration_s: 4.0}   # or false: the first segment takes off
    landing: {duration_s: 4.0}
    transfer_speed_m_s: 0.25          # optional
    yaw: 0.0                          # rad, optional
    tolerances: {tracking_m: 0.5, end_m: 0.15, settle_timeout_s: 5.0}   # defaults per segment
    segments:
      - name: circle
        trajectory: {type: ch3_circle}  # any offboard.core.trajectory spec
        offset_m: [0, 0, 0]             # optional: the trajectory moved by this (lab frame)
        duration_s: 40                  # required when the trajectory lasts forever
        tolerance_m: 0.3                # optional overrides of the defaults above
        scored: true
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from offboard.config.errors import ConfigError
from offboard.config.schema import config_errors, read_yaml
from offboard.core.mission import Mission, Segment, Shifted
from offboard.core.spec import (
    SpecError,
    as_mapping,
    check_keys,
    get_bool,
    get_float,
    get_list,
    get_mapping,
    get_str,
    get_vec3,
    join,
)
from offboard.core.trajectory import Trajectory, make_trajectory

SCHEMA = "offboard.mission/1"

__all__ = ["SCHEMA", "ConfigError", "load_mission", "mission_from_mapping"]


_KEYS = (
    "schema",
    "name",
    "takeoff",
    "landing",
    "transfer_speed_m_s",
    "yaw",
    "tolerances",
    "segments",
    "description",
)
_SEGMENT_KEYS = (
    "name",
    "trajectory",
    "duration_s",
    "tolerance_m",
    "end_tolerance_m",
    "settle_timeout_s",
    "scored",
    "offset_m",
)


def _takeoff(m: Mapping[str, object], path: str) -> tuple[float | None, float]:
    """(altitude, duration) of the take-off; no altitude when ``takeoff: false``."""
    if m.get("takeoff") is False:  # the first segment takes off by itself (ch5 path)
        return None, 4.0
    to = get_mapping(m, "takeoff", path, default={})
    where = join(path, "takeoff")
    check_keys(to, ("altitude_m", "duration_s"), where)
    alt = get_float(to, "altitude_m", where, default=1.0, gt=0.1, max=2.4)
    return alt, get_float(to, "duration_s", where, default=4.0, gt=0.5)


def _segment(
    item: object, w: str, i: int, tracking: float, end: float, settle: float
) -> Segment:
    """Segment ``i`` at ``w``; the tolerances not given are the mission's defaults."""
    s = as_mapping(item, w)
    check_keys(s, _SEGMENT_KEYS, w, required=("trajectory",))
    traj: Trajectory = make_trajectory(get_mapping(s, "trajectory", w), join(w, "trajectory"))
    if "offset_m" in s:
        traj = Shifted(traj, get_vec3(s, "offset_m", w))
    dur: float | None = get_float(s, "duration_s", w, default=float("nan"), gt=0.0)
    if dur != dur:  # absent
        if traj.duration_s == float("inf"):
            raise SpecError(join(w, "duration_s"), "required: the trajectory lasts forever")
        dur = None
    try:
        return Segment(
            name=get_str(s, "name", w, default=f"segment {i}"),
            trajectory=traj,
            duration_s=dur,
            tolerance_m=get_float(s, "tolerance_m", w, default=tracking, gt=0.0),
            end_tolerance_m=get_float(s, "end_tolerance_m", w, default=end, gt=0.0),
            settle_timeout_s=get_float(s, "settle_timeout_s", w, default=settle, min=0.0),
            scored=get_bool(s, "scored", w, default=True),
        )
    except SpecError:
        raise
    except ValueError as exc:
        raise SpecError(w, str(exc)) from None


def mission_from_mapping(m: Mapping[str, object], path: str = "") -> Mission:
    """Build a Mission from a parsed mapping; raises SpecError naming the dotted key."""
    check_keys(m, _KEYS, path, required=("schema", "name", "segments"))
    schema = get_str(m, "schema", path)
    if schema != SCHEMA:
        raise SpecError(join(path, "schema"), f"expected {SCHEMA!r}, got {schema!r}")
    name = get_str(m, "name", path)
    alt, to_s = _takeoff(m, path)
    la = get_mapping(m, "landing", path, default={})
    check_keys(la, ("duration_s",), join(path, "landing"))
    la_s = get_float(la, "duration_s", join(path, "landing"), default=4.0, gt=0.5)
    tol = get_mapping(m, "tolerances", path, default={})
    tp = join(path, "tolerances")
    check_keys(tol, ("tracking_m", "end_m", "settle_timeout_s"), tp)
    tracking = get_float(tol, "tracking_m", tp, default=0.5, gt=0.0)
    end = get_float(tol, "end_m", tp, default=0.15, gt=0.0)
    settle = get_float(tol, "settle_timeout_s", tp, default=5.0, min=0.0)
    raw = get_list(m, "segments", path, min_len=1)
    sp = join(path, "segments")
    segs = [
        _segment(item, join(sp, i), i, tracking, end, settle) for i, item in enumerate(raw)
    ]
    return Mission(
        name=name,
        segments=tuple(segs),
        takeoff_altitude_m=alt,
        takeoff_s=to_s,
        landing_s=la_s,
        transfer_speed_m_s=get_float(m, "transfer_speed_m_s", path, default=0.25, gt=0.0),
        yaw=get_float(m, "yaw", path, default=0.0),
        takeoff_tolerance_m=tracking,
        end_tolerance_m=end,
        settle_timeout_s=settle,
    )


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; ConfigError names the file, the key and the rule."""
    m = read_yaml(path)
    with config_errors(path):
        return mission_from_mapping(m)
    raise AssertionError("unreachable")  # pragma: no cover
