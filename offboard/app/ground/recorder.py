"""MCAP recordings of the telemetry (Foxglove opens them).

One channel per vehicle and stream, topic ``/offboard/<vehicle_id>/<stream>``, message
encoding ``json`` with a JSON Schema per stream, plus the derived topics of
:mod:`offboard.app.ground.fox_messages` (poses, error, 3-D scene, log: the live Foxglove server
sends the very same messages), so Foxglove's plots and raw-message panels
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

from offboard.app.ground.fox_messages import (
    DERIVED,
    POSE_SCHEMA,
    FoxBuilder,
    FoxMessage,
    pose_doc,
    stream_schema,
)
from offboard.io import telemetry as tm
from offboard.io.telemetry import Message

PROFILE = "offboard"
POSE_TOPICS = ("pose", "pose_ref")  # Foxglove's 3D panel draws these (frame "lab", ENU)
_POSE_SCHEMA = POSE_SCHEMA  # the names `offboard compare` writes its MCAP poses with
_pose = pose_doc


def schema_of(stream: str) -> dict[str, Any]:
    return stream_schema(stream)


class RecordingError(ValueError):
    """A file that is not an offboard MCAP recording (names the file and the problem)."""


class McapRecorder:
    """Thread-safe MCAP writer; ``write`` is called from the ground station's ingest."""

    def __init__(self, path: str | Path, builder: FoxBuilder | None = None) -> None:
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
        self._builder = FoxBuilder() if builder is None else builder
        self.count = 0

    def _channel(self, fm: FoxMessage) -> int:
        ch = self._channels.get((fm.vehicle_id, fm.name))
        if ch is None:
            sch = fm.schema
            sid = self._schemas.get(sch.name)
            if sid is None:
                sid = self._w.register_schema(name=sch.name, encoding="jsonschema", data=sch.data)
                self._schemas[sch.name] = sid
            ch = self._w.register_channel(
                topic=fm.topic,
                message_encoding="json",
                schema_id=sid,
                metadata={"vehicle_id": fm.vehicle_id, "stream": fm.name},
            )
            self._channels[(fm.vehicle_id, fm.name)] = ch
        return ch

    def write(self, msg: Message, log_time_ns: int) -> None:
        with self._lock:
            if self._closed:
                return
            for fm in self._builder.messages(msg, int(log_time_ns)):
                self._w.add_message(
                    channel_id=self._channel(fm),
                    log_time=int(log_time_ns),
                    publish_time=fm.publish_time_ns,
                    data=fm.data,
                    sequence=fm.sequence,
                )
            self.count += 1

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
                if stream in DERIVED:
                    continue  # derived for Foxglove's panels, not telemetry
                doc = json.loads(message.data)
                where = f"{p}:{channel.topic}#{message.sequence}"
                sample = tm.sample_from_dict(stream, doc, where)
                vid = str(doc.get("vehicle_id", channel.metadata.get("vehicle_id", "")))
                msg = Message(vid, stream, int(doc["seq"]), int(doc["t_send_ns"]), sample)  # type: ignore[arg-type]
                yield Recorded(message.log_time, msg)
        except (tm.TelemetryDecodeError, KeyError, ValueError) as exc:
            raise RecordingError(f"{p}: bad message ({exc})") from exc
