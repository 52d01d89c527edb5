"""The telemetry samples (schema version 1, :mod:`offboard.io.telemetry`), the stream names and
the binary layout's structs."""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from offboard.core.types import (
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
