"""Telemetry schema v1: round trips, versioning, keys, encodings, decimation, the queue."""

from __future__ import annotations

import json
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core.types import AttitudeCommand, DisturbanceEstimate, State, TrajectoryPoint
from offboard.io import telemetry as tm
from offboard.io.telemetry import (
    Event,
    HealthSample,
    ObserverSample,
    SetpointSample,
    StateSample,
    TelemetryDecodeError,
    TelemetryVersionError,
)
from offboard.io.telemetry_pub import StreamRates, TelemetryPublisher, _Decimator

fin = st.floats(allow_nan=False, allow_infinity=False, width=64)
v3 = st.tuples(fin, fin, fin)


def samples() -> list[tm.Sample]:
    s = State((1.0, -2.0, 0.5), (0.1, 0.2, -0.3), (0.01, -0.02, 1.5), (0.0, 0.1, -0.1))
    ref = TrajectoryPoint((1.0, 2.0, 3.0), (0.1, 0.0, 0.0), (0.0, 0.2, 0.0), 0.3, 0.01, 0.0)
    cmd = AttitudeCommand((0.05, -0.04, 0.3), 13.5, 9.9, feasible=False)
    return [
        StateSample(12.5, s, armed=True, mode="offboard"),
        SetpointSample(12.5, ref, cmd, thrust_norm=0.51),
        ObserverSample(12.5, DisturbanceEstimate((0.1, 0.2, 0.3), (0.0, 0.01, 0.0))),
        ObserverSample(
            12.5,
            DisturbanceEstimate((0.1, 0.2, 0.3), (0.0, 0.01, 0.0)),
            DisturbanceEstimate((0.11, 0.19, 0.31), (0.0, 0.0, 0.0)),
        ),
        HealthSample(
            12.5,
            100.0,
            2e-4,
            9e-4,
            3,
            0.01,
            math.nan,
            True,
            "hold",
            True,
            7,
            {"cpu": 0.4, "note": "ok"},
        ),
        Event(12.5, "mode", "offboard -> hold", "warning"),
    ]


@pytest.mark.parametrize("sample", samples(), ids=lambda s: type(s).__name__)
def test_every_sample_round_trips_through_its_wire_format(sample: tm.Sample) -> None:
    payload = tm.encode(sample, seq=41, t_send_ns=1_700_000_000_123_456_789)
    stream = tm.STREAM_OF[type(sample)]
    msg = tm.decode(payload, "uav1", stream)
    assert msg.stream == stream
    assert msg.seq == 41
    assert msg.t_send_ns == 1_700_000_000_123_456_789
    if isinstance(sample, HealthSample):  # NaN != NaN: compare the dict forms
        assert tm.sample_to_dict(msg.sample) == tm.sample_to_dict(sample)
    else:
        assert msg.sample == sample


@pytest.mark.parametrize("sample", samples(), ids=lambda s: type(s).__name__)
def test_every_sample_round_trips_through_its_dict_form(sample: tm.Sample) -> None:
    stream = tm.STREAM_OF[type(sample)]
    d = json.loads(json.dumps(tm.sample_to_dict(sample)))
    back = tm.sample_from_dict(stream, d)
    assert tm.sample_to_dict(back) == tm.sample_to_dict(sample)
    assert tm.encode(back, 3, 9) == tm.encode(sample, 3, 9)


@settings(max_examples=60, deadline=None)
@given(t=fin, p=v3, v=v3, e=v3, r=v3, armed=st.booleans(), mode=st.text(max_size=20))
def test_state_binary_round_trip_is_exact(t, p, v, e, r, armed, mode) -> None:  # type: ignore[no-untyped-def]
    s = StateSample(t, State(p, v, e, r), armed, mode)
    back = tm.decode(tm.encode(s), "v", "state").sample
    assert isinstance(back, StateSample)
    assert back.state == s.state and back.t == s.t and back.armed == armed
    assert mode.startswith(back.mode) and len(back.mode.encode()) <= 15


def test_binary_payloads_are_compact_and_declare_their_encoding() -> None:
    st_, sp, ob = samples()[:3]
    assert len(tm.encode(st_)) == tm.HEADER.size + 112
    assert len(tm.encode(sp)) == tm.HEADER.size + 145
    assert len(tm.encode(ob)) == tm.HEADER.size + 96
    assert tm.encoding("state") == "application/octet-stream;offboard.state/1"
    assert tm.encoding("events") == "application/json;offboard.events/1"


def test_a_newer_major_version_is_refused_with_a_clear_error() -> None:
    payload = bytearray(tm.encode(samples()[0]))
    payload[2] = 2  # version byte
    with pytest.raises(TelemetryVersionError, match="version 2"):
        tm.decode(bytes(payload), "uav1", "state")
    doc = json.loads(tm.encode(samples()[-1]))
    doc["schema"] = "offboard.events/2"
    with pytest.raises(TelemetryVersionError, match="version 2"):
        tm.decode(json.dumps(doc).encode(), "uav1", "events")


def test_appended_fields_of_the_same_version_are_ignored() -> None:
    s = samples()[0]
    longer = tm.encode(s) + struct.pack("<dd", 1.0, 2.0)
    assert tm.decode(longer, "uav1", "state").sample == s
    doc = json.loads(tm.encode(samples()[-1]))
    doc["new_field"] = [1, 2, 3]
    assert tm.decode(json.dumps(doc).encode(), "uav1", "events").sample == samples()[-1]


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (tm.encode(samples()[0])[:-10], "body is"),
        (b"OB\x01", "truncated header"),
        (b"\xff\xfe garbage", "neither binary telemetry nor JSON"),
        (b'{"schema": "something/1"}', "bad 'schema'"),
        (b'{"schema": "offboard.events/1", "t": 1.0, "name": "x", "detail": ""}', "level"),
        (
            b'{"schema": "offboard.events/1", "t": "soon", "name": "x", "detail": "", '
            b'"level": "info"}',
            "expected a number",
        ),
        (b"[1, 2]", "not an object"),
    ],
)
def test_malformed_payloads_raise_decode_errors_naming_the_key(payload: bytes, match: str) -> None:
    with pytest.raises(TelemetryDecodeError, match=match) as info:
        tm.decode(payload, "uav1", "events" if payload.startswith(b"{") else "state")
    assert "offboard/uav1/" in str(info.value)


def test_a_payload_on_the_wrong_key_is_refused() -> None:
    with pytest.raises(TelemetryDecodeError, match="is a 'state' message"):
        tm.decode(tm.encode(samples()[0]), "uav1", "setpoint")


def test_keys_and_vehicle_ids() -> None:
    assert tm.key("uav-1", "state") == "offboard/uav-1/state"
    assert tm.parse_key("offboard/uav_2/cmd/land") == ("uav_2", "cmd/land")
    for bad in ("", "a/b", "with space", "x" * 33, "*"):
        with pytest.raises(ValueError, match="vehicle id"):
            tm.key(bad, "state")
    with pytest.raises(ValueError, match="not of the form"):
        tm.parse_key("other/uav1/state")


def test_mode_is_cut_at_15_bytes_without_splitting_a_character() -> None:
    s = StateSample(0.0, State(), mode="ééééééééé")  # 18 bytes in UTF-8
    back = tm.decode(tm.encode(s), "v", "state").sample
    assert isinstance(back, StateSample)
    assert back.mode == "ééééééé"


def test_decimator_keeps_the_configured_rate_under_jitter() -> None:
    dec = _Decimator(1.0 / 50.0)
    jitter = [0.0, 0.0004, -0.0003, 0.0008, -0.0002]
    kept = sum(dec.keep(k * 0.01 + jitter[k % 5]) for k in range(1000))
    assert kept == 500
    every = _Decimator(1.0 / 100.0)
    assert sum(every.keep(k * 0.01 + jitter[k % 5]) for k in range(1000)) == 1000
    off = _Decimator(math.inf)
    assert not any(off.keep(k * 0.01) for k in range(10))


def test_rates_are_validated() -> None:
    with pytest.raises(ValueError, match="health_hz"):
        StreamRates(health_hz=-1.0)


class _NoSession:
    """The queue is exercised without a worker: nothing is sent."""


def test_a_full_queue_drops_the_oldest_and_counts_it() -> None:
    pub = TelemetryPublisher(_NoSession(), "uav1", StreamRates(state_hz=1000), queue_size=10)  # type: ignore[arg-type]
    for k in range(25):
        assert pub.offer_state(k * 0.001, State(p_L=(float(k), 0.0, 0.0)))
    stats = pub.stats()
    assert stats.dropped_total == 15
    assert stats.streams["state"].dropped == 15
    assert stats.queue_len == 10
    kept = [item.sample.state.p_L[0] for item in pub._q]  # type: ignore[union-attr]
    assert kept == [float(k) for k in range(15, 25)]  # the newest survive


def test_events_are_never_rate_limited_and_rates_decimate_other_streams() -> None:
    pub = TelemetryPublisher(_NoSession(), "uav1", StreamRates(health_hz=1.0), queue_size=100)  # type: ignore[arg-type]
    for k in range(20):
        pub.offer_health(HealthSample(k * 0.1))
        pub.event("tick", str(k), t=k * 0.1)
    s = pub.stats().streams
    assert s["events"].offered == 20 and s["events"].decimated == 0
    assert s["health"].offered == 20 and s["health"].decimated == 18
