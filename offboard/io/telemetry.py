"""Telemetry schema and codec, version 1.

Key space (``vehicle_id`` matches ``[A-Za-z0-9_-]{1,32}``)::

    offboard/<vehicle_id>/state      StateSample     binary  100 Hz default
    offboard/<vehicle_id>/setpoint   SetpointSample  binary   50 Hz
    offboard/<vehicle_id>/observer   ObserverSample  binary   50 Hz
    offboard/<vehicle_id>/health     HealthSample    JSON      2 Hz
    offboard/<vehicle_id>/events     Event           JSON    every event
    offboard/<vehicle_id>/cmd/<name>/<sender> Command (ground -> drone, offboard.io.commands)
    offboard/<vehicle_id>/ack        Ack (drone -> ground, see offboard.io.commands)

Zenoh encodings declared on every put: ``application/octet-stream;offboard.<stream>/1`` for
the binary streams, ``application/json;offboard.<stream>/1`` for the JSON ones.

Binary layout (little endian). A 24-byte header, then the stream's body:

    header  "<2sBBIqd": magic b"OB", version u8 (=1), kind u8 (1 state, 2 setpoint,
            3 observer), seq u32 (per stream, wraps), t_send_ns i64 (time.time_ns() when the
            sample was offered: end-to-end latency on one machine), t f64 (vehicle clock, s)
    state    "<12d?15s": p_L, v_L, euler (phi, theta, psi), euler_rate, armed, mode (UTF-8)
    setpoint "<12d6d?": ref p, v, a, yaw, yaw_rate, yaw_acc; cmd euler_r, thrust_n, u_zd,
            thrust_norm; cmd.feasible
    observer "<12d": d_p (m/s^2, L), d_euler (rad/s^2), then the true values (NaN if unknown)

JSON streams carry ``{"schema": "offboard.<stream>/1", "seq", "t_send_ns", "t", ...fields}``.

Versioning: the major version is the header byte / the ``/N`` of the schema. A decoder accepts
its own major version and rejects others with :class:`TelemetryVersionError`. Within a major
version, fields are only ever appended: a longer binary body or extra JSON keys are ignored, so
an old ground station reads a newer vehicle. A shorter body is an error.

Everything here is pure (no sockets): the publisher is :mod:`offboard.io.telemetry_pub`.
"""

from __future__ import annotations

import json
import math
import re

from offboard.core.types import (
    ZERO3,
    AttitudeCommand,
    DisturbanceEstimate,
    State,
    TrajectoryPoint,
)
from offboard.io.telemetry_dict import _int, sample_from_dict, sample_to_dict
from offboard.io.telemetry_samples import (
    _BODY,
    _KIND,
    _KIND_OF,
    _VEHICLE_RE,
    BINARY_STREAMS,
    HEADER,
    JSON_STREAMS,
    MAGIC,
    NAN3,
    ROOT,
    STREAM_OF,
    STREAMS,
    VERSION,
    Event,
    HealthSample,
    Message,
    ObserverSample,
    Sample,
    SetpointSample,
    StateSample,
    Stream,
    TelemetryDecodeError,
    TelemetryVersionError,
)

__all__ = [
    "BINARY_STREAMS",
    "HEADER",
    "JSON_STREAMS",
    "MAGIC",
    "NAN3",
    "ROOT",
    "STREAMS",
    "STREAM_OF",
    "VERSION",
    "Event",
    "HealthSample",
    "Message",
    "ObserverSample",
    "Sample",
    "SetpointSample",
    "StateSample",
    "Stream",
    "TelemetryDecodeError",
    "TelemetryVersionError",
    "check_vehicle_id",
    "decode",
    "encode",
    "encoding",
    "key",
    "parse_key",
    "sample_from_dict",
    "sample_to_dict",
    "zero_state_sample",
]

# --------------------------------------------------------------------------- keys


def check_vehicle_id(vehicle_id: str) -> str:
    if not isinstance(vehicle_id, str) or not _VEHICLE_RE.match(vehicle_id):
        raise ValueError(
            f"vehicle id {vehicle_id!r}: must be 1-32 characters of letters, digits, '_' or '-'"
        )
    return vehicle_id


def key(vehicle_id: str, stream: str) -> str:
    """``offboard/<vehicle_id>/<stream>``."""
    return f"{ROOT}/{check_vehicle_id(vehicle_id)}/{stream}"


def parse_key(key_expr: str) -> tuple[str, str]:
    """(vehicle_id, rest) of ``offboard/<vehicle_id>/<rest>``; ValueError otherwise."""
    parts = key_expr.split("/", 2)
    if len(parts) != 3 or parts[0] != ROOT or not _VEHICLE_RE.match(parts[1]) or not parts[2]:
        raise ValueError(f"key {key_expr!r}: not of the form {ROOT}/<vehicle_id>/<stream>")
    return parts[1], parts[2]


def encoding(stream: str) -> str:
    """The Zenoh encoding (with schema) declared for ``stream``."""
    base = "application/octet-stream" if stream in BINARY_STREAMS else "application/json"
    return f"{base};offboard.{stream}/{VERSION}"


# --------------------------------------------------------------------------- codec


def _mode_bytes(mode: str) -> bytes:
    b = mode.encode("utf-8")[:15]
    while b:  # do not cut a multi-byte character in half
        try:
            b.decode("utf-8")
            break
        except UnicodeDecodeError:
            b = b[:-1]
    return b


def encode(sample: Sample, seq: int = 0, t_send_ns: int = 0) -> bytes:
    """The wire payload of ``sample`` (binary or JSON according to its stream)."""
    stream = STREAM_OF.get(type(sample))
    if stream is None:
        raise TypeError(f"not a telemetry sample: {type(sample).__name__}")
    seq &= 0xFFFFFFFF
    if stream in JSON_STREAMS:
        doc = {"schema": f"offboard.{stream}/{VERSION}", "seq": seq, "t_send_ns": int(t_send_ns)}
        doc.update(sample_to_dict(sample))
        return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
    head = HEADER.pack(MAGIC, VERSION, _KIND[stream], seq, int(t_send_ns), sample.t)
    if isinstance(sample, StateSample):
        s = sample.state
        body = _BODY["state"].pack(
            *s.p_L, *s.v_L, *s.euler, *s.euler_rate, sample.armed, _mode_bytes(sample.mode)
        )
    elif isinstance(sample, SetpointSample):
        r, c = sample.ref, sample.cmd
        body = _BODY["setpoint"].pack(
            *r.p,
            *r.v,
            *r.a,
            r.yaw,
            r.yaw_rate,
            r.yaw_acc,
            *c.euler_r,
            c.thrust_n,
            c.u_zd,
            sample.thrust_norm,
            c.feasible,
        )
    else:
        assert isinstance(sample, ObserverSample)
        tr = sample.truth
        body = _BODY["observer"].pack(
            *sample.estimate.d_p,
            *sample.estimate.d_euler,
            *(tr.d_p if tr else NAN3),
            *(tr.d_euler if tr else NAN3),
        )
    return head + body


def decode(payload: bytes, vehicle_id: str = "", stream: str | None = None) -> Message:
    """Decode a payload. ``stream`` (from the key) is checked against the payload's own kind."""
    where = f"offboard/{vehicle_id or '?'}/{stream or '?'}"
    if payload[:2] == MAGIC:
        if len(payload) < HEADER.size:
            raise TelemetryDecodeError(f"{where}: truncated header ({len(payload)} bytes)")
        _magic, version, kind, seq, t_send_ns, t = HEADER.unpack_from(payload)
        if version != VERSION:
            raise TelemetryVersionError(
                f"{where}: schema version {version}, this decoder reads version {VERSION}"
            )
        got = _KIND_OF.get(kind)
        if got is None:
            raise TelemetryDecodeError(f"{where}: unknown binary kind {kind}")
        if stream is not None and stream != got:
            raise TelemetryDecodeError(f"{where}: payload is a {got!r} message")
        body = _BODY[got]
        if len(payload) < HEADER.size + body.size:
            raise TelemetryDecodeError(
                f"{where}: {got} body is {len(payload) - HEADER.size} bytes, needs {body.size}"
            )
        f = body.unpack_from(payload, HEADER.size)
        sample: Sample
        if got == "state":
            st = State(f[0:3], f[3:6], f[6:9], f[9:12])
            mode = f[13].rstrip(b"\x00").decode("utf-8", errors="replace")
            sample = StateSample(t, st, bool(f[12]), mode)
        elif got == "setpoint":
            ref = TrajectoryPoint(f[0:3], f[3:6], f[6:9], f[9], f[10], f[11])
            cmd = AttitudeCommand(f[12:15], f[15], f[16], bool(f[18]))
            sample = SetpointSample(t, ref, cmd, f[17])
        else:
            tp, te = f[6:9], f[9:12]
            known = not all(math.isnan(x) for x in (*tp, *te))
            truth = DisturbanceEstimate(tp, te) if known else None
            sample = ObserverSample(t, DisturbanceEstimate(f[0:3], f[3:6]), truth)
        return Message(vehicle_id, got, seq, t_send_ns, sample)
    try:
        doc = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TelemetryDecodeError(f"{where}: neither binary telemetry nor JSON ({exc})") from exc
    if not isinstance(doc, dict):
        raise TelemetryDecodeError(f"{where}: JSON payload is not an object")
    schema = doc.get("schema")
    m = re.fullmatch(r"offboard\.([a-z]+)/(\d+)", schema) if isinstance(schema, str) else None
    if m is None:
        raise TelemetryDecodeError(f"{where}: missing or bad 'schema' field: {schema!r}")
    got_s, ver = m.group(1), int(m.group(2))
    if ver != VERSION:
        raise TelemetryVersionError(
            f"{where}: schema version {ver}, this decoder reads version {VERSION}"
        )
    if got_s not in STREAMS:
        raise TelemetryDecodeError(f"{where}: unknown stream {got_s!r}")
    if stream is not None and stream != got_s:
        raise TelemetryDecodeError(f"{where}: payload is a {got_s!r} message")
    seq = _int(doc.get("seq", 0), f"{where}.seq")
    t_send_ns = _int(doc.get("t_send_ns", 0), f"{where}.t_send_ns")
    return Message(vehicle_id, got_s, seq, t_send_ns, sample_from_dict(got_s, doc, where))


def zero_state_sample(t: float = 0.0) -> StateSample:
    """A state sample at rest at the origin (tests, placeholders)."""
    return StateSample(t, State(ZERO3, ZERO3, ZERO3, ZERO3))
