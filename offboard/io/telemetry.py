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
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from offboard.core.types import (
    ZERO3,
    AttitudeCommand,
    DisturbanceEstimate,
    State,
    TrajectoryPoint,
    Vec3,
)

VERSION = 1
MAGIC = b"OB"
ROOT = "offboard"

Stream = Literal["state", "setpoint", "observer", "health", "events"]
STREAMS: tuple[Stream, ...] = ("state", "setpoint", "observer", "health", "events")
BINARY_STREAMS: tuple[Stream, ...] = ("state", "setpoint", "observer")
JSON_STREAMS: tuple[Stream, ...] = ("health", "events")

_KIND: dict[Stream, int] = {"state": 1, "setpoint": 2, "observer": 3}
_KIND_OF: dict[int, Stream] = {v: k for k, v in _KIND.items()}
HEADER = struct.Struct("<2sBBIqd")
_BODY: dict[Stream, struct.Struct] = {
    "state": struct.Struct("<12d?15s"),
    "setpoint": struct.Struct("<18d?"),
    "observer": struct.Struct("<12d"),
}
NAN3: Vec3 = (math.nan, math.nan, math.nan)
_VEHICLE_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")


class TelemetryDecodeError(ValueError):
    """A payload that is not a valid telemetry message (the text says what and where)."""


class TelemetryVersionError(TelemetryDecodeError):
    """A payload of a major schema version this decoder does not read."""


# --------------------------------------------------------------------------- samples


@dataclass(frozen=True, slots=True)
class StateSample:
    """The estimate the controller used at vehicle time ``t`` (s), with arming and mode."""

    t: float
    state: State
    armed: bool = False
    mode: str = ""


@dataclass(frozen=True, slots=True)
class SetpointSample:
    """The reference and the position law's output at ``t``; ``thrust_norm`` in [0, 1]."""

    t: float
    ref: TrajectoryPoint
    cmd: AttitudeCommand
    thrust_norm: float = math.nan


@dataclass(frozen=True, slots=True)
class ObserverSample:
    """Disturbance estimates at ``t`` (DESIGN 3.6); ``truth`` is known only in simulation."""

    t: float
    estimate: DisturbanceEstimate
    truth: DisturbanceEstimate | None = None


@dataclass(frozen=True, slots=True)
class HealthSample:
    """Loop and link health. Ages in s (NaN: never received); ``telemetry_dropped`` is filled
    in by the publisher (samples it dropped from its queue since start)."""

    t: float
    loop_rate_hz: float = math.nan
    jitter_p99_s: float = math.nan
    jitter_max_s: float = math.nan
    overruns: int = 0
    link_age_s: float = math.nan
    vision_age_s: float = math.nan
    armed: bool = False
    mode: str = ""
    estimate_ok: bool = False
    telemetry_dropped: int = 0
    extra: Mapping[str, float | int | str | bool] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened: a mode change, a failsafe, a command, a warning."""

    t: float
    name: str
    detail: str = ""
    level: Literal["debug", "info", "warning", "error"] = "info"


Sample = StateSample | SetpointSample | ObserverSample | HealthSample | Event

STREAM_OF: dict[type, Stream] = {
    StateSample: "state",
    SetpointSample: "setpoint",
    ObserverSample: "observer",
    HealthSample: "health",
    Event: "events",
}


@dataclass(frozen=True, slots=True)
class Message:
    """A decoded telemetry message: which vehicle and stream, its sequence number, the wall
    clock at which it was offered (ns) and the sample."""

    vehicle_id: str
    stream: Stream
    seq: int
    t_send_ns: int
    sample: Sample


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


# --------------------------------------------------------------------------- dict forms
# Used by JSON streams, the MCAP recorder and the web dashboard. Floats are written by repr,
# so a dict round trip is exact; non-finite floats become null / "inf" / "-inf".


def _f(x: float) -> float | str | None:
    if math.isfinite(x):
        return x
    return None if math.isnan(x) else ("inf" if x > 0 else "-inf")


def _unf(x: Any, where: str) -> float:
    if x is None:
        return math.nan
    if x == "inf":
        return math.inf
    if x == "-inf":
        return -math.inf
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise TelemetryDecodeError(f"{where}: expected a number, got {x!r}")
    return float(x)


def _v(v: Vec3) -> list[float | str | None]:
    return [_f(v[0]), _f(v[1]), _f(v[2])]


def _unv(x: Any, where: str) -> Vec3:
    if not isinstance(x, list | tuple) or len(x) != 3:
        raise TelemetryDecodeError(f"{where}: expected a list of 3 numbers, got {x!r}")
    return (_unf(x[0], where), _unf(x[1], where), _unf(x[2], where))


def sample_to_dict(sample: Sample) -> dict[str, Any]:
    """The sample as a JSON-ready dict (flat, named fields; exact floats)."""
    if isinstance(sample, StateSample):
        s = sample.state
        return {
            "t": _f(sample.t),
            "p_L": _v(s.p_L),
            "v_L": _v(s.v_L),
            "euler": _v(s.euler),
            "euler_rate": _v(s.euler_rate),
            "armed": sample.armed,
            "mode": sample.mode,
        }
    if isinstance(sample, SetpointSample):
        r, c = sample.ref, sample.cmd
        return {
            "t": _f(sample.t),
            "ref_p": _v(r.p),
            "ref_v": _v(r.v),
            "ref_a": _v(r.a),
            "ref_yaw": _f(r.yaw),
            "ref_yaw_rate": _f(r.yaw_rate),
            "ref_yaw_acc": _f(r.yaw_acc),
            "euler_r": _v(c.euler_r),
            "thrust_n": _f(c.thrust_n),
            "u_zd": _f(c.u_zd),
            "thrust_norm": _f(sample.thrust_norm),
            "feasible": c.feasible,
        }
    if isinstance(sample, ObserverSample):
        tr = sample.truth
        return {
            "t": _f(sample.t),
            "d_p": _v(sample.estimate.d_p),
            "d_euler": _v(sample.estimate.d_euler),
            "d_p_true": _v(tr.d_p if tr else NAN3),
            "d_euler_true": _v(tr.d_euler if tr else NAN3),
        }
    if isinstance(sample, HealthSample):
        return {
            "t": _f(sample.t),
            "loop_rate_hz": _f(sample.loop_rate_hz),
            "jitter_p99_s": _f(sample.jitter_p99_s),
            "jitter_max_s": _f(sample.jitter_max_s),
            "overruns": int(sample.overruns),
            "link_age_s": _f(sample.link_age_s),
            "vision_age_s": _f(sample.vision_age_s),
            "armed": sample.armed,
            "mode": sample.mode,
            "estimate_ok": sample.estimate_ok,
            "telemetry_dropped": int(sample.telemetry_dropped),
            "extra": {k: (_f(v) if isinstance(v, float) else v) for k, v in sample.extra.items()},
        }
    if isinstance(sample, Event):
        return {
            "t": _f(sample.t),
            "name": sample.name,
            "detail": sample.detail,
            "level": sample.level,
        }
    raise TypeError(f"not a telemetry sample: {type(sample).__name__}")


def _get(d: Mapping[str, Any], k: str, where: str) -> Any:
    try:
        return d[k]
    except KeyError:
        raise TelemetryDecodeError(f"{where}: missing field {k!r}") from None


def _bool(x: Any, where: str) -> bool:
    if not isinstance(x, bool):
        raise TelemetryDecodeError(f"{where}: expected true/false, got {x!r}")
    return x


def _str(x: Any, where: str) -> str:
    if not isinstance(x, str):
        raise TelemetryDecodeError(f"{where}: expected a string, got {x!r}")
    return x


def _int(x: Any, where: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise TelemetryDecodeError(f"{where}: expected an integer, got {x!r}")
    return x


def sample_from_dict(stream: str, d: Mapping[str, Any], where: str = "telemetry") -> Sample:
    """Inverse of :func:`sample_to_dict`; raises TelemetryDecodeError naming the field."""
    if not isinstance(d, Mapping):
        raise TelemetryDecodeError(f"{where}: expected an object, got {type(d).__name__}")

    def g(k: str) -> Any:
        return _get(d, k, where)

    def w(k: str) -> str:
        return f"{where}.{k}"

    t = _unf(g("t"), w("t"))
    if stream == "state":
        st = State(
            _unv(g("p_L"), w("p_L")),
            _unv(g("v_L"), w("v_L")),
            _unv(g("euler"), w("euler")),
            _unv(g("euler_rate"), w("euler_rate")),
        )
        return StateSample(t, st, _bool(g("armed"), w("armed")), _str(g("mode"), w("mode")))
    if stream == "setpoint":
        ref = TrajectoryPoint(
            _unv(g("ref_p"), w("ref_p")),
            _unv(g("ref_v"), w("ref_v")),
            _unv(g("ref_a"), w("ref_a")),
            _unf(g("ref_yaw"), w("ref_yaw")),
            _unf(g("ref_yaw_rate"), w("ref_yaw_rate")),
            _unf(g("ref_yaw_acc"), w("ref_yaw_acc")),
        )
        cmd = AttitudeCommand(
            _unv(g("euler_r"), w("euler_r")),
            _unf(g("thrust_n"), w("thrust_n")),
            _unf(g("u_zd"), w("u_zd")),
            _bool(g("feasible"), w("feasible")),
        )
        return SetpointSample(t, ref, cmd, _unf(g("thrust_norm"), w("thrust_norm")))
    if stream == "observer":
        est = DisturbanceEstimate(_unv(g("d_p"), w("d_p")), _unv(g("d_euler"), w("d_euler")))
        tp = _unv(d.get("d_p_true", [None] * 3), w("d_p_true"))
        te = _unv(d.get("d_euler_true", [None] * 3), w("d_euler_true"))
        known = not all(math.isnan(x) for x in (*tp, *te))
        return ObserverSample(t, est, DisturbanceEstimate(tp, te) if known else None)
    if stream == "health":
        extra = d.get("extra", {})
        if not isinstance(extra, Mapping):
            raise TelemetryDecodeError(f"{w('extra')}: expected an object")
        return HealthSample(
            t,
            _unf(g("loop_rate_hz"), w("loop_rate_hz")),
            _unf(g("jitter_p99_s"), w("jitter_p99_s")),
            _unf(g("jitter_max_s"), w("jitter_max_s")),
            _int(g("overruns"), w("overruns")),
            _unf(g("link_age_s"), w("link_age_s")),
            _unf(g("vision_age_s"), w("vision_age_s")),
            _bool(g("armed"), w("armed")),
            _str(g("mode"), w("mode")),
            _bool(g("estimate_ok"), w("estimate_ok")),
            _int(g("telemetry_dropped"), w("telemetry_dropped")),
            dict(extra),
        )
    if stream == "events":
        level = _str(g("level"), w("level"))
        if level not in ("debug", "info", "warning", "error"):
            raise TelemetryDecodeError(f"{w('level')}: unknown level {level!r}")
        return Event(t, _str(g("name"), w("name")), _str(g("detail"), w("detail")), level)  # type: ignore[arg-type]
    raise TelemetryDecodeError(f"{where}: unknown stream {stream!r}")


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
