"""The ground station on real Zenoh sessions (ports 7540-7559): many vehicles, recording and
replay, plots, the terminal view, the dashboard's HTTP feed and the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import urllib.request
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import pytest

from offboard.app.ground.feeder import SimulatedFlight, feed
from offboard.app.ground.plots import write_figures
from offboard.app.ground.recorder import RecordingError, read_recording
from offboard.app.ground.replay import replay, republish
from offboard.app.ground.station import GroundStation
from offboard.app.ground.view import frame, render
from offboard.app.ground.web import Dashboard
from offboard.io.telemetry_pub import TelemetryPublisher
from offboard.io.zenoh_link import Session, ground_link, open_session, service_link
from tests.waiting import wait_for


class Fleet:
    """Simulated vehicles, each with its own publisher, on one or more listening sessions."""

    def __init__(self, ports: list[int], ids_per_port: list[list[str]]) -> None:
        self.sessions = [open_session(service_link(f"tcp/127.0.0.1:{p}")) for p in ports]
        self.pubs = [
            TelemetryPublisher(s, vid).start()
            for s, ids in zip(self.sessions, ids_per_port)
            for vid in ids
        ]
        self.stop = threading.Event()
        self.threads: list[threading.Thread] = []

    def fly(self, duration_s: float) -> None:
        self.threads = [
            threading.Thread(
                target=feed,
                args=(p, duration_s, 100.0, SimulatedFlight(phase=i), self.stop),
                daemon=True,
            )
            for i, p in enumerate(self.pubs)
        ]
        for t in self.threads:
            t.start()

    def join(self) -> None:
        for t in self.threads:
            t.join(timeout=30)

    def close(self) -> None:
        self.stop.set()
        self.join()
        for p in self.pubs:
            p.close()
        for s in self.sessions:
            s.close()


@pytest.fixture
def fleet() -> Iterator[Fleet]:
    f = Fleet([7541, 7542], [["uav1", "uav2"], ["uav3"]])
    yield f
    f.close()


def test_one_ground_station_shows_several_live_vehicles(fleet: Fleet) -> None:
    eps = ["tcp/127.0.0.1:7541", "tcp/127.0.0.1:7542"]
    with (
        GroundStation(ground_link(eps), "all") as gs,
        GroundStation(ground_link(eps), "uav2") as only2,
    ):
        assert wait_for(lambda: gs.session is not None and len(gs.session.peers()) == 2)
        time.sleep(0.3)
        fleet.fly(1.5)
        assert wait_for(
            lambda: all(
                v in gs.vehicles and gs.vehicles[v].received["state"] > 50
                for v in ("uav1", "uav2", "uav3")
            )
        )
        snap = gs.snapshot()
        assert sorted(snap["vehicles"]) == ["uav1", "uav2", "uav3"]
        for d in snap["vehicles"].values():
            assert d["state"]["mode"] == "offboard" and d["state"]["armed"] is True
            assert d["setpoint"] is not None and d["observer"] is not None
            assert len(d["error"]) == 3
        fleet.join()
        assert wait_for(lambda: gs.vehicles["uav3"].health is not None)
        assert sorted(only2.snapshot()["vehicles"]) == ["uav2"]
        json.dumps(gs.snapshot(), allow_nan=False)  # the web feed is strict JSON
        lines = render(gs.snapshot())
        text = "\n".join(lines)
        for v in ("[uav1]", "[uav2]", "[uav3]"):
            assert v in text
        assert "jitter p99" in text and "d_hat" in text
        assert frame(lines).startswith("\x1b[H")  # redrawn in place


def _raw_collector(session: Session) -> dict[str, list[bytes]]:
    got: dict[str, list[bytes]] = defaultdict(list)
    session.subscribe("offboard/**", lambda k, p, e: got[k].append(p))
    return got


def test_recording_then_replay_reproduces_the_stream(fleet: Fleet, tmp_path: Path) -> None:
    rec = tmp_path / "flight.mcap"
    with open_session(ground_link("tcp/127.0.0.1:7541")) as raw_s:
        live = _raw_collector(raw_s)
        gs = GroundStation(ground_link("tcp/127.0.0.1:7541"), "all", rec).start()
        assert wait_for(lambda: len(fleet.sessions[0].peers()) == 2)
        time.sleep(0.3)
        fleet.fly(1.0)
        fleet.join()
        time.sleep(0.5)
        gs.close()
    n_rec = sum(1 for _ in read_recording(rec))
    assert n_rec == sum(len(v) for v in live.values()) > 300

    with (
        open_session(service_link("tcp/127.0.0.1:7543")) as pub_s,
        open_session(ground_link("tcp/127.0.0.1:7543")) as sub_s,
    ):
        replayed = _raw_collector(sub_s)
        assert wait_for(lambda: len(pub_s.peers()) == 1)
        time.sleep(0.3)
        again = GroundStation(None)
        n = replay(rec, again, (republish(pub_s),), speed=0.0)
        assert n == n_rec
        assert wait_for(lambda: sum(len(v) for v in replayed.values()) == n)
    assert dict(replayed) == dict(live)  # same keys, same payloads, same order per key
    assert sorted(again.snapshot()["vehicles"]) == ["uav1", "uav2"]


def test_plots_are_made_from_a_recording(fleet: Fleet, tmp_path: Path) -> None:
    rec = tmp_path / "r.mcap"
    gs = GroundStation(ground_link("tcp/127.0.0.1:7542"), "all", rec).start()
    assert wait_for(lambda: len(fleet.sessions[1].peers()) == 1)
    time.sleep(0.3)
    fleet.fly(1.2)
    fleet.join()
    time.sleep(0.3)
    gs.close()
    out = tmp_path / "plots"
    paths = write_figures(rec, out)
    names = sorted(p.name for p in paths)
    assert names == sorted(
        f"uav3-{s}.png"
        for s in ("track3d", "position", "errors", "attitude", "disturbance", "health")
    )
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


def test_a_file_that_is_not_a_recording_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not mcap at all")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        list(read_recording(bad))


def test_the_dashboard_serves_its_page_and_snapshots_locally(fleet: Fleet) -> None:
    with GroundStation(ground_link("tcp/127.0.0.1:7541")) as gs:
        dash = Dashboard(gs.snapshot, port=0).start()
        try:
            assert wait_for(lambda: len(fleet.sessions[0].peers()) == 1)
            time.sleep(0.3)
            fleet.fly(0.5)
            fleet.join()
            page = urllib.request.urlopen(dash.url, timeout=5).read().decode()
            assert "offboard ground station" in page
            assert "http://" not in page and "https://" not in page  # no external resources
            snap = json.loads(urllib.request.urlopen(dash.url + "api/snapshot", timeout=5).read())
            assert sorted(snap["vehicles"]) == ["uav1", "uav2"]
            with urllib.request.urlopen(dash.url + "api/stream", timeout=5) as r:
                assert r.headers["Content-Type"] == "text/event-stream"
                first = r.readline().decode()
                assert first.startswith("data: {")
                assert "uav1" in first
        finally:
            dash.close()


def test_the_cli_records_live_vehicles_and_plots_the_recording(
    fleet: Fleet, tmp_path: Path
) -> None:
    rec = tmp_path / "cli.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [
        sys.executable,
        "-m",
        "offboard.app.cli",
        "ground",
        "--connect",
        "tcp/127.0.0.1:7541",
        "--connect",
        "tcp/127.0.0.1:7542",
        "--vehicle",
        "all",
        "--record",
        str(rec),
        "--duration",
        "3",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        assert wait_for(lambda: len(fleet.sessions[0].peers()) == 1, 10.0)
        time.sleep(0.3)
        fleet.fly(1.5)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.decode()
    text = out.decode()
    assert "[uav1]" in text and "[uav3]" in text  # plain (non-terminal) view
    assert "recorded" in err.decode()
    vehicles = {r.message.vehicle_id for r in read_recording(rec)}
    assert vehicles == {"uav1", "uav2", "uav3"}
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "offboard.app.cli",
            "plot",
            str(rec),
            "--out",
            str(tmp_path / "p"),
            "--vehicle",
            "uav2",
        ],
        capture_output=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr.decode()
    assert len(list((tmp_path / "p").glob("uav2-*.png"))) == 6
    assert len(list((tmp_path / "p").glob("*.png"))) == 6


def test_recordings_are_standard_mcap_with_json_schemas_foxglove_reads(
    fleet: Fleet, tmp_path: Path
) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from mcap.reader import make_reader

    rec = tmp_path / "f.mcap"
    gs = GroundStation(ground_link("tcp/127.0.0.1:7542"), "all", rec).start()
    assert wait_for(lambda: len(fleet.sessions[1].peers()) == 1)
    time.sleep(0.3)
    fleet.fly(0.6)
    fleet.join()
    time.sleep(0.3)
    gs.close()
    with rec.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = sorted(c.topic for c in summary.channels.values())
        assert topics == [
            f"/offboard/uav3/{s}"
            for s in (
                "error", "events", "health", "log", "observer", "pose", "pose_ref", "scene",
                "setpoint", "state",
            )
        ]
        pose_schemas = [s for s in summary.schemas.values() if s.name == "foxglove.PoseInFrame"]
        assert len(pose_schemas) == 1  # Foxglove's 3D panel draws the track and the reference
        n = 0
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            n += 1
        assert n == summary.statistics.message_count > 100
