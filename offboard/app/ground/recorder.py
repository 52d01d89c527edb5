"""MCAP recordings of the telemetry (Foxglove opens them).

One channel per vehicle and stream, topic ``/offboard/<vehicle_id>/<stream>``, message
encoding ``json`` with a JSON Schema per stream, so Foxglove's plots and raw-message panels
read every field by name. Each message is ``{"vehicle_id", "seq", "t_send_ns", ...sample}``
(the fields of :func:`offboard.io.telemetry.sample_to_dict`; floats are exact), ``log_time``
is the ground station's receive time and ``publish_time`` the vehicle's offer time (ns).

:func:`read_recording` yields the :class:`~offboard.io.telemetry.Message` objects back, so
re-encoding them gives the very bytes that were received.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from offboard.core.frames import quat_from_euler
from offboard.core.types import Vec3, is_finite3
from offboard.io import telemetry as tm
from offboard.io.telemetry import Message, SetpointSample, StateSample

PROFILE = "offboard"
_NUM = {"type": ["number", "null", "string"]}
_VEC = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_COMMON = {
    "vehicle_id": {"type": "string"},
    "seq": {"type": "integer"},
    "t_send_ns": {"type": "integer"},
    "t": _NUM,
}
_FIELDS: dict[str, dict[str, Any]] = {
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


_XYZ = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "properties": {
                "position": _XYZ,
                "orientation": {
                    "type": "object",
                    "properties": {k: {"type": "number"} for k in "xyzw"},
                },
            },
        },
    },
}
POSE_TOPICS = ("pose", "pose_ref")  # Foxglove's 3D panel draws these (frame "lab", ENU)


def _pose(log_time_ns: int, p: Vec3, q_wxyz: tuple[float, float, float, float]) -> bytes:
    w, x, y, z = q_wxyz
    doc = {
        "timestamp": {"sec": log_time_ns // 1_000_000_000, "nsec": log_time_ns % 1_000_000_000},
        "frame_id": "lab",
        "pose": {
            "position": {"x": p[0], "y": p[1], "z": p[2]},
            "orientation": {"x": x, "y": y, "z": z, "w": w},
        },
    }
    return json.dumps(doc, separators=(",", ":")).encode()


def schema_of(stream: str) -> dict[str, Any]:
    return {
        "title": f"offboard.{stream}/{tm.VERSION}",
        "type": "object",
        "properties": {**_COMMON, **_FIELDS[stream]},
    }


class RecordingError(ValueError):
    """A file that is not an offboard MCAP recording (names the file and the problem)."""


class McapRecorder:
    """Thread-safe MCAP writer; ``write`` is called from the ground station's ingest."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[bytes] = self.path.open("wb")
        self._w = Writer(self._f, compression=CompressionType.ZSTD)
        self._w.start(profile=PROFILE, library="offboard")
        self._w.add_metadata("offboard", {"telemetry_version": str(tm.VERSION)})
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.count = 0

    def _channel(self, vehicle_id: str, stream: str) -> int:
        ch = self._channels.get((vehicle_id, stream))
        if ch is None:
            kind = "pose" if stream in POSE_TOPICS else stream
            sid = self._schemas.get(kind)
            if sid is None:
                pose = kind == "pose"
                sid = self._w.register_schema(
                    name="foxglove.PoseInFrame" if pose else f"offboard.{stream}",
                    encoding="jsonschema",
                    data=json.dumps(_POSE_SCHEMA if pose else schema_of(stream)).encode(),
                )
                self._schemas[kind] = sid
            ch = self._w.register_channel(
                topic=f"/offboard/{vehicle_id}/{stream}",
                message_encoding="json",
                schema_id=sid,
                metadata={"vehicle_id": vehicle_id, "stream": stream},
            )
            self._channels[(vehicle_id, stream)] = ch
        return ch

    def write(self, msg: Message, log_time_ns: int) -> None:
        doc = {"vehicle_id": msg.vehicle_id, "seq": msg.seq, "t_send_ns": msg.t_send_ns}
        doc.update(tm.sample_to_dict(msg.sample))
        data = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()
        with self._lock:
            if self._closed:
                return
            ch = self._channel(msg.vehicle_id, msg.stream)
            self._w.add_message(
                channel_id=ch,
                log_time=int(log_time_ns),
                publish_time=int(msg.t_send_ns) or int(log_time_ns),
                data=data,
                sequence=msg.seq & 0xFFFFFFFF,
            )
            self.count += 1
            smp = msg.sample
            pose: bytes | None = None
            if isinstance(smp, StateSample):
                topic = "pose"
                if is_finite3(smp.state.p_L) and is_finite3(smp.state.euler):
                    pose = _pose(log_time_ns, smp.state.p_L, quat_from_euler(smp.state.euler))
            elif isinstance(smp, SetpointSample):
                topic = "pose_ref"
                if is_finite3(smp.ref.p):
                    pose = _pose(log_time_ns, smp.ref.p, quat_from_euler((0.0, 0.0, smp.ref.yaw)))
            if pose is not None:
                self._w.add_message(
                    channel_id=self._channel(msg.vehicle_id, topic),
                    log_time=int(log_time_ns),
                    publish_time=int(log_time_ns),
                    data=pose,
                    sequence=msg.seq & 0xFFFFFFFF,
                )

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._w.finish()  # type: ignore[no-untyped-call]
            self._f.close()


@dataclass(frozen=True, slots=True)
class Recorded:
    log_time_ns: int
    message: Message


def read_recording(path: str | Path) -> Iterator[Recorded]:
    """The messages of a recording in log-time order; RecordingError on a bad file."""
    p = Path(path)
    try:
        f = p.open("rb")
    except OSError as exc:
        raise RecordingError(f"{p}: cannot open: {exc.strerror}") from exc
    with f:
        try:
            reader = make_reader(f)
            header = reader.get_header()
        except Exception as exc:
            raise RecordingError(f"{p}: not an MCAP file ({exc})") from exc
        if header.profile != PROFILE:
            raise RecordingError(f"{p}: MCAP profile {header.profile!r}, expected {PROFILE!r}")
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                stream = channel.metadata.get("stream", channel.topic.rsplit("/", 1)[-1])
                if stream in POSE_TOPICS:
                    continue  # derived for Foxglove's 3D panel, not telemetry
                doc = json.loads(message.data)
                where = f"{p}:{channel.topic}#{message.sequence}"
                sample = tm.sample_from_dict(stream, doc, where)
                vid = str(doc.get("vehicle_id", channel.metadata.get("vehicle_id", "")))
                msg = Message(vid, stream, int(doc["seq"]), int(doc["t_send_ns"]), sample)  # type: ignore[arg-type]
                yield Recorded(message.log_time, msg)
        except (tm.TelemetryDecodeError, KeyError, ValueError) as exc:
            raise RecordingError(f"{p}: bad message ({exc})") from exc
