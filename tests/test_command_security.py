"""Command security over real Zenoh sessions with the shipped example credentials
(deploy/zenoh/users.txt.example: the operator ``ground``, the vehicles ``uav1..3``), as an
outside probe found it against ``offboard ground feed --accept-commands users.txt.example
--vehicles 2``:

1. a vehicle's login sent a command for another vehicle in the operator's name with a sequence
   one hour ahead: it executed, and the operator's ``land`` / ``kill`` were refused ``replayed``;
2. the operator's ``land`` for uav1, republished on uav2's key, executed on uav2;
3. ``kill`` on the ``land`` key and malformed JSON were dropped without a NACK;
4. a vehicle's login published telemetry under another vehicle's key: the ground showed it.

The attacks are raw puts (what a probe sends), so the tests read the same before and after the
change. Ports 7540-7549 (each test in its own network namespace under /work/bin/isolated).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh

from offboard.app.ground.station import GroundStation
from offboard.core.types import State
from offboard.io.commands import Command, CommandClient, CommandServer, Verdict
from offboard.io.telemetry_pub import TelemetryPublisher
from offboard.io.zenoh_link import (
    Session,
    ZenohAuth,
    client_link,
    ground_link,
    open_session,
    service_link,
)
from tests.waiting import wait_for

DEPLOY = Path(__file__).resolve().parent.parent / "deploy" / "zenoh"
USERS = DEPLOY / "users.txt.example"
GROUND = ZenohAuth("ground", "change-me-ground")
UAV2 = ZenohAuth("uav2", "change-me-uav2")


@dataclass
class Feed:
    """A vehicle session serving uav1 and uav2 (as ``offboard ground feed --vehicles 2``)."""

    session: Session
    executed: dict[str, list[str]] = field(default_factory=lambda: {"uav1": [], "uav2": []})
    events: list[tuple[str, str]] = field(default_factory=list)
    raw: list[tuple[str, bytes]] = field(default_factory=list)  # what reached uav1's cmd keys
    servers: list[CommandServer] = field(default_factory=list)


@pytest.fixture
def feed() -> Iterator[Feed]:
    session = open_session(service_link("tcp/127.0.0.1:7541", ZenohAuth(dictionary_file=USERS)))
    f = Feed(session)
    for vid in ("uav1", "uav2"):

        def handler(cmd: Command, vid: str = vid) -> Verdict:
            f.executed[vid].append(cmd.name)
            return Verdict(True, f"simulated {cmd.name}")

        def on_event(name: str, detail: str, _level: str = "info") -> None:
            f.events.append((name, detail))

        f.servers.append(CommandServer(session, vid, handler, on_event=on_event).start())
    session.subscribe("offboard/uav1/cmd/**", lambda k, p, _e: f.raw.append((k, p)))
    yield f
    for s in f.servers:
        s.close()
    session.close()


def _peer(auth: ZenohAuth | None) -> Session:
    s = open_session(ground_link("tcp/127.0.0.1:7541", auth))
    assert wait_for(lambda: len(s.peers()) == 1), "never connected"
    return s


class Acks:
    """Every ack a vehicle publishes, raw."""

    def __init__(self, session: Session, vid: str) -> None:
        self.docs: list[dict[str, Any]] = []
        session.subscribe(f"offboard/{vid}/ack", lambda _k, p, _e: self.docs.append(json.loads(p)))


def _lockout_payload() -> bytes:
    """The probe's hold for uav1 in the operator's name, its sequence one hour ahead."""
    now = time.time()
    return json.dumps(
        {
            "schema": "offboard.cmd/1",
            "name": "hold",
            "arg": "",
            "id": uuid.uuid4().hex,
            "seq": time.time_ns() + 3600 * 10**9,
            "t_unix": now,
            "sender": "ground",
            "vehicle": "uav1",
        }
    ).encode()


def _lockout_attempt(rogue: Session) -> None:
    for key in ("offboard/uav1/cmd/hold", "offboard/uav1/cmd/hold/ground"):
        rogue.put(key, _lockout_payload(), "application/json;offboard.cmd/1")


def test_a_vehicle_login_cannot_command_nor_lock_the_operator_out(feed: Feed) -> None:
    with _peer(GROUND) as gnd, _peer(UAV2) as rogue:
        op = CommandClient(gnd)
        op.prepare("uav1")
        time.sleep(0.5)  # the ack subscription reaches the vehicle
        _lockout_attempt(rogue)
        land = op.send("uav1", "land", timeout_s=5.0)
        kill = op.send("uav1", "kill", timeout_s=5.0)
    assert land is not None and land.ok, land
    assert kill is not None and kill.ok, kill
    assert feed.executed["uav1"] == ["land", "kill"]  # the probe's hold never arrived
    assert all("/cmd/hold" not in k for k, _p in feed.raw)  # Zenoh dropped it, not the app


def test_no_stamp_however_far_ahead_locks_the_operator_out(feed: Feed) -> None:
    with _peer(GROUND) as gnd:
        op = CommandClient(gnd)
        op.prepare("uav1")
        time.sleep(0.5)
        ahead = Command("hold", t_unix=time.time() + 3600.0, vehicle="uav1")
        nack = op.send_raw("uav1", "hold", ahead.to_json(), ahead.id, 5.0)
        assert nack is not None and not nack.ok and nack.reason == "stale"
        assert re.match(r"sender's clock \+(3599|3600)\.\d{3} s .*\(window \+-5 s\)", nack.detail)
        land = op.send("uav1", "land", timeout_s=5.0)
        assert land is not None and land.ok
        assert abs(op.clock_offset_s) < 1.0 and op.round_trip_s > 0.0  # same machine
    assert feed.executed["uav1"] == ["land"]
    assert ("command-rejected", f"stale: {nack.detail}") in feed.events


def test_a_command_for_one_vehicle_is_refused_by_another(feed: Feed) -> None:
    with _peer(GROUND) as gnd:
        op = CommandClient(gnd)
        op.prepare("uav1")
        acks2 = Acks(gnd, "uav2")
        time.sleep(0.5)
        land = op.send("uav1", "land", timeout_s=5.0)
        assert land is not None and land.ok
        key, payload = next((k, p) for k, p in feed.raw if "/cmd/land" in k)
        gnd.put(key.replace("/uav1/", "/uav2/"), payload, "application/json")
        assert wait_for(lambda: len(acks2.docs) == 1), "uav2 did not answer the republished land"
    assert feed.executed == {"uav1": ["land"], "uav2": []}
    assert acks2.docs[0]["ok"] is False and acks2.docs[0]["reason"] == "wrong-vehicle"


def test_a_key_payload_mismatch_and_malformed_json_are_nacked_and_logged(feed: Feed) -> None:
    with _peer(GROUND) as gnd:
        op = CommandClient(gnd)
        op.prepare("uav1")
        acks = Acks(gnd, "uav1")
        time.sleep(0.5)
        hold = op.send("uav1", "hold", timeout_s=5.0)
        assert hold is not None and hold.ok
        key, payload = next((k, p) for k, p in feed.raw if "/cmd/hold" in k)
        land_key = key.replace("/cmd/hold", "/cmd/land")
        kill = {**json.loads(payload), "name": "kill", "id": uuid.uuid4().hex}
        gnd.put(land_key, json.dumps(kill).encode(), "application/json")
        gnd.put(land_key, b"{not json", "application/json")
        assert wait_for(lambda: len(acks.docs) == 3), acks.docs
    assert feed.executed["uav1"] == ["hold"]
    nacks = acks.docs[1:]
    assert [(a["id"], a["ok"]) for a in nacks] == [(kill["id"], False), ("", False)]
    assert [a["reason"] for a in nacks] == ["key-mismatch", "malformed"]
    rejected = [d for n, d in feed.events if n == "command-rejected"]
    assert len(rejected) == 2
    assert rejected[0].startswith("key-mismatch: key says 'land', payload says 'kill'")
    assert rejected[1].startswith("malformed: command: bad JSON")


def test_the_cli_operator_lands_and_kills_after_a_lockout_attempt(tmp_path: Path) -> None:
    ep = "tcp/127.0.0.1:7543"
    cli = [sys.executable, "-m", "offboard.app.cli", "ground"]
    feeder = subprocess.Popen(
        [*cli, "feed", "--listen", ep, "--vehicles", "2", "--duration", "60",
         "--accept-commands", str(USERS)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        assert feeder.stderr is not None and b"feeding" in feeder.stderr.readline()
        with open_session(ground_link(ep, UAV2)) as rogue:
            assert wait_for(lambda: len(rogue.peers()) == 1)
            time.sleep(0.5)
            _lockout_attempt(rogue)
            time.sleep(0.5)
        auth = str(DEPLOY / "ground-auth.yaml.example")
        opts = ["--vehicle", "uav1", "--connect", ep, "--auth", auth]
        land = subprocess.run([*cli, "send", "land", *opts], capture_output=True, timeout=60)
        assert land.returncode == 0, land.stdout.decode() + land.stderr.decode()
        assert "uav1: land accepted" in land.stdout.decode()
        kill = subprocess.run(
            [*cli, "send", "kill", "--yes", *opts], capture_output=True, timeout=60
        )
        assert kill.returncode == 0 and "uav1: kill accepted" in kill.stdout.decode()
    finally:
        feeder.terminate()
        feeder.wait(timeout=10)


@pytest.fixture
def router(tmp_path: Path) -> Iterator[str]:
    ep = "tcp/127.0.0.1:7545"
    cfg = zenoh.Config.from_file(str(DEPLOY / "router.json5"))
    cfg.insert_json5("listen/endpoints", json.dumps([ep]))
    cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(USERS)))
    r = zenoh.open(cfg)
    yield ep
    r.close()


def test_telemetry_under_another_vehicles_key_is_not_shown(router: str) -> None:
    uav1 = ZenohAuth("uav1", "change-me-uav1", router_requires_auth=True)
    with (
        open_session(client_link(router, uav1)) as veh,
        open_session(client_link(router, UAV2)) as rogue,
        GroundStation(client_link(router, GROUND)) as gs,
    ):
        time.sleep(0.5)  # the station's subscriptions reach the router
        with TelemetryPublisher(rogue, "uav1") as fake, TelemetryPublisher(veh, "uav1") as pub:
            fake.offer_state(0.0, State(p_L=(9.0, 9.0, 9.0)), armed=True, mode="fake")
            fake.event("mode", "-> fake")
            assert wait_for(lambda: fake.stats().streams["events"].sent == 1)
            pub.offer_state(0.0, State(p_L=(0.1, 0.2, 1.0)), armed=True, mode="hold")
            pub.event("mode", "-> hold")
            assert wait_for(
                lambda: "uav1" in gs.vehicles and gs.vehicles["uav1"].received["events"] >= 1
            )
            time.sleep(0.5)  # anything else in flight arrives
        v = gs.vehicles["uav1"]
        assert [e.detail for _t, e in v.events] == ["-> hold"]
        assert v.received["state"] == 1 and v.state is not None
        assert v.state.state.p_L == (0.1, 0.2, 1.0)


def test_the_router_carries_the_rules_a_vehicle_session_builds() -> None:
    from offboard.io.zenoh_acl import access_control, read_users

    cfg = zenoh.Config.from_file(str(DEPLOY / "router.json5"))
    shipped = json.loads(cfg.get_json("access_control"))

    def as_zenoh_reads(acl: dict[str, Any] | None) -> Any:
        c = zenoh.Config()
        c.insert_json5("access_control", json.dumps(acl))
        return json.loads(c.get_json("access_control"))

    assert as_zenoh_reads(access_control(read_users(USERS), ("ground",))) == shipped
    assert as_zenoh_reads(ZenohAuth(dictionary_file=USERS).acl()) == shipped


def test_a_subscriber_on_another_vehicles_commands_gets_nothing(router: str) -> None:
    """Who may subscribe to what: uav2 reads only its own commands, and no acks."""
    got: list[str] = []
    uav1 = ZenohAuth("uav1", "change-me-uav1", router_requires_auth=True)
    with (
        open_session(client_link(router, uav1)) as veh,
        open_session(client_link(router, UAV2)) as rogue,
        open_session(client_link(router, GROUND)) as gnd,
    ):
        rogue.subscribe("offboard/uav1/**", lambda k, _p, _e: got.append(k))
        done = threading.Event()
        server = CommandServer(veh, "uav1", lambda c: (done.set(), Verdict(True))[1]).start()
        time.sleep(0.5)
        ack = CommandClient(gnd).send("uav1", "hold", timeout_s=5.0)
        assert ack is not None and ack.ok and done.is_set()
        time.sleep(0.3)
        server.close()
    assert got == []


def test_a_peer_that_connects_out_opens_no_command_path() -> None:
    """Only those who connect to a session authenticate to it: a peer holding the dictionary
    that connects to others would take commands from peers nobody checked."""
    from offboard.io.zenoh_link import LinkConfig

    def auth_of(link: LinkConfig) -> bool:
        s = Session.__new__(Session)
        s.link = link
        return s.authenticated

    dic = ZenohAuth(dictionary_file=USERS)
    assert auth_of(service_link("tcp/127.0.0.1:7549", dic))
    assert not auth_of(ground_link("tcp/127.0.0.1:7549", dic))
    both = LinkConfig(listen=("tcp/127.0.0.1:7549",), connect=("tcp/127.0.0.1:7548",), auth=dic)
    assert not auth_of(both)


def test_on_a_vehicle_session_another_vehicles_login_reads_nothing_and_injects_nothing(
    feed: Feed,
) -> None:
    """Who may subscribe to what, peer mode: ``uav2``'s login on the session serving uav1 sees
    none of uav1's telemetry, commands or acks, and its puts under uav1's keys go nowhere; the
    operator sees the telemetry."""
    rogue_got: list[str] = []
    ground_got: list[bytes] = []
    with _peer(GROUND) as gnd, _peer(UAV2) as rogue:
        rogue.subscribe("offboard/uav1/**", lambda k, _p, _e: rogue_got.append(k), True)
        gnd.subscribe("offboard/uav1/events", lambda _k, p, _e: ground_got.append(p))
        time.sleep(0.5)
        with TelemetryPublisher(rogue, "uav1") as fake:
            fake.event("mode", "-> fake")
            assert wait_for(lambda: fake.stats().streams["events"].sent == 1)
        with TelemetryPublisher(feed.session, "uav1") as pub:
            pub.event("mode", "-> hold")
            assert wait_for(lambda: len(ground_got) == 1)
        op = CommandClient(gnd)
        op.prepare("uav1")
        time.sleep(0.3)
        ack = op.send("uav1", "hold", timeout_s=5.0)
        assert ack is not None and ack.ok
        time.sleep(0.3)
    assert rogue_got == []
    assert len(ground_got) == 1 and b"-> hold" in ground_got[0]


def test_a_vehicle_whose_clock_disagrees_says_by_how_much_and_the_ground_measures_it() -> None:
    dic = ZenohAuth(dictionary_file=USERS)
    executed: list[str] = []
    with open_session(service_link("tcp/127.0.0.1:7547", dic)) as veh:
        server = CommandServer(
            veh,
            "uav1",
            lambda c: (executed.append(c.name), Verdict(True))[1],
            wall=lambda: time.time() + 30.0,  # the vehicle's clock runs 30 s ahead
        ).start()
        with open_session(ground_link("tcp/127.0.0.1:7547", GROUND)) as g:
            assert wait_for(lambda: len(g.peers()) == 1)
            op = CommandClient(g)
            op.prepare("uav1")
            time.sleep(0.5)
            nack = op.send("uav1", "land", timeout_s=5.0)
            offset = op.clock_offset_s
            landed = op.send("uav1", "land", timeout_s=5.0, adjust_clock=True)
        server.close()
    assert nack is not None and not nack.ok and nack.reason == "stale"
    assert re.match(r"sender's clock -(29\.9|30\.0)\d* s from the vehicle's", nack.detail)
    assert 29.0 < offset < 31.0
    assert landed is not None and landed.ok  # re-sent on the vehicle's clock
    assert executed == ["land"]
