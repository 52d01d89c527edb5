"""Live Foxglove: three fed vehicles -> the ground station (real Zenoh) -> the foxglove-sdk
WebSocket server -> a real WebSocket client speaking the Foxglove WebSocket protocol (advertise,
subscribe, binary message-data frames), decoded and checked against the advertised schemas."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from offboard.app.ground.foxglove_live import serve_station
from offboard.app.ground.recorder import McapRecorder
from offboard.app.ground.station import GroundStation
from offboard.io.telemetry import Event, Message
from offboard.io.zenoh_link import ground_link

ROOT = Path(__file__).resolve().parent.parent
websockets = pytest.importorskip("websockets")
# foxglove-sdk 0.30 serves the protocol under "foxglove.sdk.v1" (the same framing as the older
# "foxglove.websocket.v1"); a client offers both, as the Foxglove app does
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class FoxClient:
    """A minimal client of the Foxglove WebSocket protocol: subscribes to every advertised
    channel, decodes message-data frames (opcode 1, u32 subscription, u64 log time, payload)."""

    def __init__(self) -> None:
        self.channels: dict[int, dict[str, Any]] = {}
        self.subs: dict[int, int] = {}  # subscription id -> channel id
        self.received: list[tuple[float, str, int, Any]] = []  # (rx time, topic, log_ns, doc)
        self.server_info: dict[str, Any] | None = None
        self.subprotocol: str | None = None

    async def run(self, url: str, until: Any, timeout_s: float) -> None:
        # no keepalive pings: a loaded machine must not read as a dead peer
        async with websockets.connect(
            url, subprotocols=SUBPROTOCOLS, max_size=None, ping_interval=None
        ) as ws:
            assert ws.subprotocol in SUBPROTOCOLS
            self.subprotocol = ws.subprotocol
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline and not until(self):
                try:
                    frame = await asyncio.wait_for(ws.recv(), 1.0)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    await self._control(ws, json.loads(frame))
                else:
                    self._data(frame)

    async def _control(self, ws: Any, msg: dict[str, Any]) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            new = []
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch
                sid = len(self.subs) + 1
                self.subs[sid] = ch["id"]
                new.append({"id": sid, "channelId": ch["id"]})
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def _data(self, frame: bytes) -> None:
        assert frame[0] == MESSAGE_DATA, frame[:1]
        sid, log_ns = struct.unpack_from("<IQ", frame, 1)
        ch = self.channels[self.subs[sid]]
        doc = json.loads(frame[13:])
        self.received.append((time.monotonic(), ch["topic"], log_ns, doc))

    def topic(self, t: str) -> list[Any]:
        return [d for _rx, top, _ns, d in self.received if top == t]


def test_three_vehicles_stream_to_a_foxglove_client_at_the_state_rate(tmp_path: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    ep = f"tcp/127.0.0.1:{free_port()}"
    feeder = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "ground", "feed", "--vehicles", "3",
         "--listen", ep, "--duration", "60"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )
    station = GroundStation(ground_link(ep), "all", tmp_path / "rec.mcap")
    at_station: dict[str, list[int]] = {v: [] for v in ("uav1", "uav2", "uav3")}

    def note(m: Message) -> None:
        if m.stream == "state" and m.vehicle_id in at_station:
            at_station[m.vehicle_id].append(m.t_send_ns)

    station.add_listener(note)
    live = serve_station(station, 0)
    assert live is not None
    station.start()
    client = FoxClient()
    ids = ("uav1", "uav2", "uav3")
    window_s = 4.0
    t_all: list[float] = []

    def done(c: FoxClient) -> bool:
        if not t_all:
            if all(c.topic(f"/offboard/{v}/state") for v in ids):
                t_all.append(time.monotonic())
                # one event through the station, as the service would send one mid-flight
                station.ingest_message(
                    Message("uav2", "events", 1, time.time_ns(),
                            Event(1.0, "mocap-drop", "old fix dropped", "warning"))
                )
            return False
        return time.monotonic() - t_all[0] > window_s + 1.5

    try:
        asyncio.run(client.run(live.url, done, timeout_s=60.0))
    finally:
        station.close()
        live.close()
        feeder.terminate()
        feeder.wait(timeout=10)
    assert t_all, "the client never saw all three vehicles"
    assert client.server_info is not None
    # the state rate per vehicle: the states the client received that the vehicle sent in a
    # window of its clock (a burst of late frames cannot count twice, a lost one is missing)
    rates, upstream = {}, {}
    for v in ids:
        sent = sorted(d["t_send_ns"] for _rx, top, _ns, d in client.received
                      if top == f"/offboard/{v}/state")
        a = sent[0] + 0.5e9  # after the subscription settled
        n = sum(1 for t in sent if a <= t < a + window_s * 1e9)
        m = sum(1 for t in at_station[v] if a <= t < a + window_s * 1e9)
        rates[v], upstream[v] = n / window_s, m / window_s
        assert n >= 0.99 * m, (v, n, m)  # the Foxglove path loses nothing the station got
    print("state rates at the Foxglove client (Hz):", rates, "at the station:", upstream)
    assert all(r >= 90.0 for r in rates.values()), (rates, "at the station:", upstream)

    # every topic of a vehicle: decoded and valid against its advertised JSON Schema
    by_topic = {ch["topic"]: ch for ch in client.channels.values()}
    for name in ("state", "setpoint", "observer", "pose", "pose_ref", "error", "scene"):
        ch = by_topic[f"/offboard/uav1/{name}"]
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        docs = client.topic(ch["topic"])
        assert docs, name
        jsonschema.validate(docs[-1], json.loads(ch["schema"]))
    scene = client.topic("/offboard/uav1/scene")[-1]
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {"uav1/vehicle", "uav1/reference", "fence"}
    assert len(ents["fence"]["lines"][0]["points"]) == 24  # 12 edges
    assert len(ents["uav1/reference"]["lines"][0]["points"]) > 10
    p = client.topic("/offboard/uav1/state")[-1]["p_L"]
    pos = ents["uav1/vehicle"]["cubes"][0]["pose"]["position"]
    assert max(abs(pos[k] - p[i]) for i, k in enumerate("xyz")) < 0.5
    err = client.topic("/offboard/uav3/error")[-1]
    assert abs(err["norm"] - sum(e * e for e in err["e_p"]) ** 0.5) < 1e-9
    logs = client.topic("/offboard/uav2/log")
    assert logs and logs[-1]["level"] == 3 and "mocap-drop" in logs[-1]["message"]

    # the recording holds the same topics and schemas: one layout opens both
    from mcap.reader import make_reader

    with (tmp_path / "rec.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    rec = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for topic, ch in by_topic.items():
        if topic in rec:
            assert rec[topic].name == ch["schemaName"]
            assert json.loads(rec[topic].data) == json.loads(ch["schema"])
    names = ("state", "setpoint", "observer", "pose", "pose_ref", "error", "scene")
    assert {f"/offboard/uav1/{n}" for n in names} <= set(rec)


def test_the_live_server_and_the_recorder_build_the_same_bytes(tmp_path: Path) -> None:
    from offboard.app.ground.fox_messages import FoxBuilder
    from offboard.core.types import AttitudeCommand, State, TrajectoryPoint
    from offboard.io.telemetry import SetpointSample, StateSample

    msgs = [
        Message(
            "v",
            "setpoint",
            1,
            5,
            SetpointSample(
                0.0, TrajectoryPoint(p=(0.1, 0.2, 1.0)), AttitudeCommand((0.0, 0.0, 0.0), 13.0, 9.8)
            ),
        ),
        Message("v", "state", 1, 6, StateSample(0.01, State(p_L=(0.0, 0.1, 0.9)))),
    ]
    a, b = FoxBuilder(), FoxBuilder()
    out_a = [fm for m in msgs for fm in a.messages(m, 1000)]
    out_b = [fm for m in msgs for fm in b.messages(m, 1000)]
    assert out_a == out_b
    assert [fm.name for fm in out_a] == ["setpoint", "pose_ref", "state", "pose", "error", "scene"]
    e = json.loads(next(fm.data for fm in out_a if fm.name == "error"))
    assert e["e_p"] == pytest.approx([-0.1, -0.1, -0.1])
    rec = McapRecorder(tmp_path / "r.mcap", FoxBuilder())
    for m in msgs:
        rec.write(m, 1000)
    rec.close()
    from mcap.reader import make_reader

    with (tmp_path / "r.mcap").open("rb") as f:
        got = {(c.topic, m.data) for _s, c, m in make_reader(f).iter_messages()}
    assert got == {(fm.topic, fm.data) for fm in out_a}


def test_offboard_ground_foxglove_serves_what_it_hears() -> None:
    """The command line: ``offboard ground --foxglove PORT`` next to ``offboard ground feed``."""
    ep, port = f"tcp/127.0.0.1:{free_port()}", free_port()
    feeder = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "ground", "feed", "--vehicles", "2",
         "--listen", ep, "--duration", "60"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )
    ground = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "ground", "--connect", ep, "--foxglove",
         str(port), "--no-view", "--duration", "60"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )
    client = FoxClient()
    try:
        assert ground.stderr is not None
        lines = [ground.stderr.readline()]
        while lines[-1] and "ws://" not in lines[-1] and len(lines) < 20:
            lines.append(ground.stderr.readline())
        assert f"ws://127.0.0.1:{port}" in lines[-1], lines

        def done(c: FoxClient) -> bool:
            return all(len(c.topic(f"/offboard/uav{i}/state")) > 20 for i in (1, 2))

        asyncio.run(client.run(f"ws://127.0.0.1:{port}", done, timeout_s=60.0))
        assert done(client), {t: len(client.topic(t)) for t in {r[1] for r in client.received}}
        ground.send_signal(signal.SIGINT)
        assert ground.wait(timeout=20) == 0
    finally:
        for p in (ground, feeder):
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
