"""The publisher over real Zenoh sessions on loopback (ports 7500-7519)."""

from __future__ import annotations

import json
import threading
import time

import pytest

from offboard.core.types import AttitudeCommand, DisturbanceEstimate, State, TrajectoryPoint
from offboard.io import telemetry as tm
from offboard.io.telemetry import HealthSample, StateSample
from offboard.io.telemetry_pub import StreamRates, TelemetryPublisher
from offboard.io.zenoh_link import (
    LinkConfig,
    LinkConfigError,
    build_config,
    ground_link,
    open_session,
    service_link,
)
from tests.waiting import wait_for


def test_default_links_are_loopback_without_scouting() -> None:
    srv, gnd = service_link(), ground_link()
    assert srv.listen == ("tcp/127.0.0.1:7447",) and gnd.connect == ("tcp/127.0.0.1:7447",)
    cfg = build_config(gnd)

    def get(k: str) -> object:
        return json.loads(cfg.get_json(k))

    assert get("scouting/multicast/enabled") is False
    assert get("scouting/gossip/enabled") is False
    assert get("listen/endpoints") == []
    assert get("connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get("mode") == "peer"
    with pytest.raises(LinkConfigError, match="endpoint"):
        LinkConfig(connect=("127.0.0.1:7447",))
    with pytest.raises(LinkConfigError, match="router"):
        LinkConfig(mode="client")


def _tick(pub: TelemetryPublisher, k: int, rate: float = 100.0) -> None:
    t = k / rate
    pub.offer_state(t, State(p_L=(float(k), 0.0, 1.0)), armed=True, mode="offboard")
    pub.offer_setpoint(
        t, TrajectoryPoint(p=(float(k), 0.0, 1.0)), AttitudeCommand((0.0, 0.0, 0.0), 13.3, 9.81)
    )
    pub.offer_observer(t, DisturbanceEstimate((0.1, 0.0, 0.0)))
    pub.offer_health(HealthSample(t, loop_rate_hz=rate))


def test_three_subscribers_receive_every_state_at_the_configured_rates() -> None:
    port = 7501
    with open_session(service_link(f"tcp/127.0.0.1:{port}")) as srv:
        subs = [open_session(ground_link(f"tcp/127.0.0.1:{port}")) for _ in range(3)]
        got: list[list[tm.Message]] = [[] for _ in subs]
        for s, box in zip(subs, got):
            s.subscribe(
                "offboard/uav1/**",
                lambda k, p, e, box=box: box.append(tm.decode(p, *tm.parse_key(k))),
            )
        assert wait_for(lambda: len(srv.peers()) == 3)
        time.sleep(0.3)  # subscriptions propagate
        pub = TelemetryPublisher(srv, "uav1", StreamRates(100, 50, 25, 2)).start()
        for k in range(200):  # 2 s at the loop's pace
            _tick(pub, k)
            time.sleep(0.01)
        assert wait_for(lambda: all(sum(m.stream == "state" for m in box) == 200 for box in got))
        time.sleep(0.2)
        pub.close()
        for box in got:
            by = {s: [m for m in box if m.stream == s] for s in tm.STREAMS}
            assert [m.seq for m in by["state"]] == list(range(200))  # no loss, in order
            assert len(by["setpoint"]) == 100
            assert len(by["observer"]) == 50
            assert len(by["health"]) == 4
            first = by["state"][0].sample
            assert isinstance(first, StateSample) and first.mode == "offboard"
        st = pub.stats()
        assert st.dropped_total == 0 and st.streams["state"].sent == 200
        for s in subs:
            s.close()


def test_a_stalled_subscriber_never_blocks_the_producer_or_the_worker() -> None:
    """The subscriber's callback blocks Zenoh's receive thread while ~25 MB are offered at a
    control loop's pace: the offers return, the worker puts everything (DROP congestion
    control: it is never held by the stalled reader), and the subscriber gets fresh data once
    it reads again. (The effect on the loop's timing is measured in benchmarks/bench_zenoh.py.)"""
    port = 7502
    release = threading.Event()
    got: list[tuple[str, int]] = []

    def stalled(k: str, p: bytes, _e: str) -> None:
        release.wait(30.0)
        got.append((k, tm.decode(p).seq))

    with (
        open_session(service_link(f"tcp/127.0.0.1:{port}")) as srv,
        open_session(ground_link(f"tcp/127.0.0.1:{port}")) as gnd,
    ):
        gnd.subscribe("offboard/uav1/**", stalled)
        assert wait_for(lambda: len(srv.peers()) == 1)
        time.sleep(0.3)
        pub = TelemetryPublisher(srv, "uav1", StreamRates(state_hz=1000), queue_size=4096).start()
        n = 1500
        bulk = "x" * 16000  # big events fill the socket buffers quickly
        for k in range(n):
            assert pub.offer_state(k * 0.001, State(p_L=(float(k), 0.0, 0.0)))
            pub.event("bulk", bulk, t=k * 0.001)
            time.sleep(0.001)
        assert wait_for(lambda: pub.stats().queue_len == 0)
        stats = pub.stats()
        assert stats.streams["state"].sent == n and stats.streams["events"].sent == n
        assert stats.dropped_total == 0  # the worker was never held up by the stalled reader
        release.set()

        def fresh() -> bool:  # the loop goes on publishing; a fresh state gets through
            k = n + pub.stats().streams["state"].offered
            pub.offer_state(k * 0.001, State())
            time.sleep(0.01)
            return any(key.endswith("/state") and seq > n for key, seq in got)

        assert wait_for(fresh, 10.0)
        pub.close()


def test_json_streams_carry_their_encoding_on_the_wire() -> None:
    port = 7503
    encs: dict[str, str] = {}
    with (
        open_session(service_link(f"tcp/127.0.0.1:{port}")) as srv,
        open_session(ground_link(f"tcp/127.0.0.1:{port}")) as gnd,
    ):
        gnd.subscribe("offboard/uav1/**", lambda k, p, e: encs.setdefault(k, e))
        assert wait_for(lambda: len(srv.peers()) == 1)
        time.sleep(0.3)
        with TelemetryPublisher(srv, "uav1") as pub:
            _tick(pub, 0)
            pub.event("mode", "-> offboard")
            assert wait_for(lambda: len(encs) == 5)
    assert encs["offboard/uav1/state"] == "application/octet-stream;offboard.state/1"
    assert encs["offboard/uav1/events"] == "application/json;offboard.events/1"
    assert encs["offboard/uav1/health"] == "application/json;offboard.health/1"
