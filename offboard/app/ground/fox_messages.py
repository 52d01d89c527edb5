"""The Foxglove messages of the telemetry, shared by the MCAP recording (``recorder``) and the live
Foxglove WebSocket server (``foxglove_live``), so one layout opens both.

Per vehicle, topics ``/offboard/<vehicle_id>/<name>``, all JSON with a JSON Schema:

- ``state``, ``setpoint``, ``observer``, ``health``, ``events``: the telemetry streams as sent
  (``{"vehicle_id", "seq", "t_send_ns", ...sample}``, schema ``offboard.<stream>``): plots of
  attitude (``state.euler``), thrust (``setpoint.thrust_n``), disturbance (``observer.d_p``);
- ``pose``, ``pose_ref``: ``foxglove.PoseInFrame`` of the estimate and the reference (frame
  ``lab``, x forward, y left, z up);
- ``error``: ``offboard.error``, the position error p - p_ref (m) at each state, its norm;
- ``scene``: ``foxglove.SceneUpdate`` at :attr:`FoxBuilder.scene_every` states: the vehicle (a
  box and a heading arrow), the reference path flown so far, the geofence box;
- ``log``: ``foxglove.Log`` of the events (the Log panel).
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from offboard.core.frames import quat_from_euler
from offboard.core.types import Vec3, is_finite3
from offboard.io import telemetry as tm
from offboard.io.telemetry import Event, Message, SetpointSample, StateSample

_NUM = {"type": ["number", "null", "string"]}
_VEC = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_COMMON = {
    "vehicle_id": {"type": "string"},
    "seq": {"type": "integer"},
    "t_send_ns": {"type": "integer"},
    "t": _NUM,
}
STREAM_FIELDS: dict[str, dict[str, Any]] = {
    "state": {
        "p_L": _VEC,
        "v_L": _VEC,
        "euler": _VEC,
        "euler_rate": _VEC,
        "armed": {"type": "boolean"},
        "mode": {"type": "string"},
    },
    "setpoint": {
        "ref_p": _VEC,
        "ref_v": _VEC,
        "ref_a": _VEC,
        "ref_yaw": _NUM,
        "ref_yaw_rate": _NUM,
        "ref_yaw_acc": _NUM,
        "euler_r": _VEC,
        "thrust_n": _NUM,
        "u_zd": _NUM,
        "thrust_norm": _NUM,
        "feasible": {"type": "boolean"},
    },
    "observer": {"d_p": _VEC, "d_euler": _VEC, "d_p_true": _VEC, "d_euler_true": _VEC},
    "health": {
        "loop_rate_hz": _NUM,
        "jitter_p99_s": _NUM,
        "jitter_max_s": _NUM,
        "overruns": {"type": "integer"},
        "link_age_s": _NUM,
        "vision_age_s": _NUM,
        "armed": {"type": "boolean"},
        "mode": {"type": "string"},
        "estimate_ok": {"type": "boolean"},
        "telemetry_dropped": {"type": "integer"},
        "extra": {"type": "object"},
    },
    "events": {
        "name": {"type": "string"},
        "detail": {"type": "string"},
        "level": {"type": "string"},
    },
}

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_XYZ = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _XYZ, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "type": "object",
    "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
}
ERROR_SCHEMA = {
    "title": "offboard.error",
    "type": "object",
    "properties": {"vehicle_id": {"type": "string"}, "t": _NUM, "e_p": _VEC, "norm": _NUM},
}
_PRIM = {"pose": _POSE, "color": _COLOR}
SCENE_SCHEMA = {
    "title": "foxglove.SceneUpdate",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": {"type": "object"}},
        "entities": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": _TIME,
                    "frame_locked": {"type": "boolean"},
                    "cubes": {"type": "array", "items": {"type": "object", "properties": {
                        **_PRIM, "size": _XYZ}}},
                    "arrows": {"type": "array", "items": {"type": "object", "properties": {
                        **_PRIM, "shaft_length": {"type": "number"},
                        "shaft_diameter": {"type": "number"},
                        "head_length": {"type": "number"},
                        "head_diameter": {"type": "number"}}}},
                    "lines": {"type": "array", "items": {"type": "object", "properties": {
                        **_PRIM, "type": {"type": "integer"}, "thickness": {"type": "number"},
                        "scale_invariant": {"type": "boolean"},
                        "points": {"type": "array", "items": _XYZ}}}},
                },
            },
        },
    },
}
LOG_SCHEMA = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer"},  # 1 debug, 2 info, 3 warning, 4 error, 5 fatal
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LINE_STRIP, LINE_LIST = 0, 2
DERIVED = ("pose", "pose_ref", "error", "scene", "log")  # not telemetry: read_recording skips


@dataclass(frozen=True, slots=True)
class FoxSchema:
    name: str
    data: bytes  # JSON Schema (encoding "jsonschema")


def _schema(doc: dict[str, Any]) -> FoxSchema:
    return FoxSchema(str(doc["title"]), json.dumps(doc).encode())


def stream_schema(stream: str) -> dict[str, Any]:
    return {
        "title": f"offboard.{stream}/{tm.VERSION}",
        "type": "object",
        "properties": {**_COMMON, **STREAM_FIELDS[stream]},
    }


SCHEMAS: dict[str, FoxSchema] = {
    **{s: FoxSchema(f"offboard.{s}", json.dumps(stream_schema(s)).encode()) for s in STREAM_FIELDS},
    "pose": _schema(POSE_SCHEMA),
    "pose_ref": _schema(POSE_SCHEMA),
    "error": _schema(ERROR_SCHEMA),
    "scene": _schema(SCENE_SCHEMA),
    "log": _schema(LOG_SCHEMA),
}


@dataclass(frozen=True, slots=True)
class FoxMessage:
    vehicle_id: str
    name: str  # stream or derived topic name
    data: bytes
    sequence: int
    publish_time_ns: int

    @property
    def topic(self) -> str:
        return f"/offboard/{self.vehicle_id}/{self.name}"

    @property
    def schema(self) -> FoxSchema:
        return SCHEMAS[self.name]


def _dumps(doc: Any) -> bytes:
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _xyz(p: Vec3) -> dict[str, float]:
    return {"x": p[0], "y": p[1], "z": p[2]}


def _quat(q_wxyz: tuple[float, float, float, float]) -> dict[str, float]:
    w, x, y, z = q_wxyz
    return {"x": x, "y": y, "z": z, "w": w}


def pose_doc(log_time_ns: int, p: Vec3, q_wxyz: tuple[float, float, float, float]) -> bytes:
    return _dumps(
        {
            "timestamp": _stamp(log_time_ns),
            "frame_id": "lab",
            "pose": {"position": _xyz(p), "orientation": _quat(q_wxyz)},
        }
    )


def fence_lines(lo: Vec3, hi: Vec3) -> list[dict[str, float]]:
    """The 12 edges of the box [lo, hi] as point pairs (a LINE_LIST)."""
    c = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    pts = []
    for i in range(8):
        for j in range(i + 1, 8):
            if sum(a != b for a, b in zip(c[i], c[j], strict=True)) == 1:
                pts += [_xyz(c[i]), _xyz(c[j])]
    return pts


_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


@dataclass
class _Track:
    setpoint: SetpointSample | None = None
    path: deque[Vec3] = field(default_factory=lambda: deque(maxlen=600))
    states: int = 0


class FoxBuilder:
    """Telemetry message -> its Foxglove messages (the raw stream and the derived topics).
    Keeps, per vehicle, the latest setpoint and the reference path; not thread-safe (callers
    hold their own lock)."""

    def __init__(
        self,
        fence: tuple[Vec3, Vec3] = ((-1.0, -1.0, -0.2), (1.0, 1.0, 2.5)),
        scene_every: int = 10,
        path_step_m: float = 0.01,
    ) -> None:
        self.fence = fence
        self.scene_every = scene_every
        self.path_step_m = path_step_m
        self._tracks: dict[str, _Track] = {}

    def messages(self, msg: Message, log_time_ns: int) -> list[FoxMessage]:
        vid, seq = msg.vehicle_id, msg.seq & 0xFFFFFFFF
        tr = self._tracks.get(vid)
        if tr is None:
            tr = self._tracks[vid] = _Track()
        doc = {"vehicle_id": vid, "seq": msg.seq, "t_send_ns": msg.t_send_ns}
        doc.update(tm.sample_to_dict(msg.sample))
        out = [FoxMessage(vid, msg.stream, _dumps(doc), seq, int(msg.t_send_ns) or log_time_ns)]

        def add(name: str, data: bytes) -> None:
            out.append(FoxMessage(vid, name, data, seq, log_time_ns))

        smp = msg.sample
        if isinstance(smp, StateSample):
            st = smp.state
            if is_finite3(st.p_L) and is_finite3(st.euler):
                add("pose", pose_doc(log_time_ns, st.p_L, quat_from_euler(st.euler)))
                e = self._error(smp, tr.setpoint)
                if e is not None:
                    n = (e[0] ** 2 + e[1] ** 2 + e[2] ** 2) ** 0.5
                    add("error", _dumps({"vehicle_id": vid, "t": smp.t, "e_p": list(e),
                                         "norm": n}))
                tr.states += 1
                if tr.states % self.scene_every == 1 or self.scene_every == 1:
                    add("scene", self._scene(vid, log_time_ns, st.p_L, st.euler, tr))
        elif isinstance(smp, SetpointSample):
            tr.setpoint = smp
            if is_finite3(smp.ref.p):
                add("pose_ref", pose_doc(log_time_ns, smp.ref.p,
                                         quat_from_euler((0.0, 0.0, smp.ref.yaw))))
                last = tr.path[-1] if tr.path else None
                if last is None or sum((a - b) ** 2 for a, b in zip(last, smp.ref.p,
                                                                      strict=True)) > (
                    self.path_step_m**2
                ):
                    tr.path.append(smp.ref.p)
        elif isinstance(smp, Event):
            add("log", _dumps({
                "timestamp": _stamp(log_time_ns),
                "level": LOG_LEVELS.get(smp.level, 2),
                "message": f"{smp.name}: {smp.detail}" if smp.detail else smp.name,
                "name": vid,
                "file": "",
                "line": 0,
            }))
        return out

    @staticmethod
    def _error(smp: StateSample, sp: SetpointSample | None) -> Vec3 | None:
        """p - p_ref with the latest reference carried along its velocity to the state's time."""
        if sp is None or not is_finite3(sp.ref.p):
            return None
        p, ref = smp.state.p_L, sp.ref
        dt = smp.t - sp.t
        if not abs(dt) < 0.2:
            dt = 0.0
        v = ref.v if is_finite3(ref.v) else (0.0, 0.0, 0.0)
        return (p[0] - ref.p[0] - v[0] * dt, p[1] - ref.p[1] - v[1] * dt,
                p[2] - ref.p[2] - v[2] * dt)

    def _scene(self, vid: str, ns: int, p: Vec3, euler: Vec3, tr: _Track) -> bytes:
        pose = {"position": _xyz(p), "orientation": _quat(quat_from_euler(euler))}
        life = {"sec": 0, "nsec": 0}  # until replaced
        ent = [
            {
                "timestamp": _stamp(ns), "frame_id": "lab", "id": f"{vid}/vehicle",
                "lifetime": life, "frame_locked": False,
                "cubes": [{"pose": pose, "size": {"x": 0.45, "y": 0.45, "z": 0.08},
                           "color": {"r": 0.1, "g": 0.45, "b": 0.9, "a": 0.9}}],
                "arrows": [{"pose": pose, "shaft_length": 0.3, "shaft_diameter": 0.02,
                            "head_length": 0.08, "head_diameter": 0.05,
                            "color": {"r": 1.0, "g": 0.6, "b": 0.0, "a": 1.0}}],
                "lines": [],
            },
            {
                "timestamp": _stamp(ns), "frame_id": "lab", "id": f"{vid}/reference",
                "lifetime": life, "frame_locked": False, "cubes": [], "arrows": [],
                "lines": [{"type": LINE_STRIP, "pose": _IDENTITY, "thickness": 0.015,
                           "scale_invariant": False, "points": [_xyz(q) for q in tr.path],
                           "color": {"r": 0.2, "g": 0.8, "b": 0.3, "a": 1.0}}],
            },
            {
                "timestamp": _stamp(ns), "frame_id": "lab", "id": "fence",
                "lifetime": life, "frame_locked": False, "cubes": [], "arrows": [],
                "lines": [{"type": LINE_LIST, "pose": _IDENTITY, "thickness": 0.01,
                           "scale_invariant": False, "points": fence_lines(*self.fence),
                           "color": {"r": 0.9, "g": 0.2, "b": 0.2, "a": 0.8}}],
            },
        ]
        return _dumps({"deletions": [], "entities": ent})
