"""The dict forms of telemetry samples (:mod:`offboard.io.telemetry`): the JSON streams, the MCAP
recorder and the web dashboard read and write them."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from offboard.core.types import (
    AttitudeCommand,
    DisturbanceEstimate,
    State,
    TrajectoryPoint,
    Vec3,
)
from offboard.io.telemetry_samples import (
    NAN3,
    Event,
    HealthSample,
    ObserverSample,
    Sample,
    SetpointSample,
    StateSample,
    TelemetryDecodeError,
)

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

    def num(k: str) -> float:
        return _unf(g(k), w(k))

    def vec(k: str) -> Vec3:
        return _unv(g(k), w(k))

    def flag(k: str) -> bool:
        return _bool(g(k), w(k))

    def text(k: str) -> str:
        return _str(g(k), w(k))

    def count(k: str) -> int:
        return _int(g(k), w(k))

    t = num("t")
    if stream == "state":
        st = State(vec("p_L"), vec("v_L"), vec("euler"), vec("euler_rate"))
        return StateSample(t, st, flag("armed"), text("mode"))
    if stream == "setpoint":
        ref = TrajectoryPoint(
            vec("ref_p"), vec("ref_v"), vec("ref_a"),
            num("ref_yaw"), num("ref_yaw_rate"), num("ref_yaw_acc"),
        )
        cmd = AttitudeCommand(vec("euler_r"), num("thrust_n"), num("u_zd"), flag("feasible"))
        return SetpointSample(t, ref, cmd, num("thrust_norm"))
    if stream == "observer":
        est = DisturbanceEstimate(vec("d_p"), vec("d_euler"))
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
            num("loop_rate_hz"),
            num("jitter_p99_s"),
            num("jitter_max_s"),
            count("overruns"),
            num("link_age_s"),
            num("vision_age_s"),
            flag("armed"),
            text("mode"),
            flag("estimate_ok"),
            count("telemetry_dropped"),
            dict(extra),
        )
    if stream == "events":
        level = text("level")
        if level not in ("debug", "info", "warning", "error"):
            raise TelemetryDecodeError(f"{w('level')}: unknown level {level!r}")
        return Event(t, text("name"), text("detail"), level)  # type: ignore[arg-type]
    raise TelemetryDecodeError(f"{where}: unknown stream {stream!r}")
