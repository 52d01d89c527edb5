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
