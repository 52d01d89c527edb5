"""Ground -> drone commands over real Zenoh sessions on loopback (ports 7520-7539)."""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from offboard.io.commands import (
    Command,
    CommandClient,
    CommandError,
    CommandPathClosed,
    CommandServer,
    Verdict,
    parse_command,
)
from offboard.io.zenoh_link import Session, ZenohAuth, ground_link, open_session, service_link
from tests.waiting import wait_for


@pytest.fixture
def dictionary(tmp_path: Path) -> Path:
    p = tmp_path / "zenoh-users.txt"
    p.write_text("ground-1:correct-horse\n")
    return p


@pytest.fixture
def vehicle(dictionary: Path) -> Iterator[tuple[Session, list[Command], CommandServer]]:
    port = 7521
    session = open_session(
        service_link(
            f"tcp/127.0.0.1:{port}", ZenohAuth(dictionary_file=dictionary, operators=("ground-1",))
        )
    )
    executed: list[Command] = []

    def handler(cmd: Command) -> Verdict:
        executed.append(cmd)
        return Verdict(True, f"executing {cmd.name}")

    server = CommandServer(session, "uav1", handler).start()
    yield session, executed, server
    server.close()
    session.close()


def _ground(port: int, auth: ZenohAuth | None) -> Session:
    return open_session(ground_link(f"tcp/127.0.0.1:{port}", auth))


def test_no_command_path_opens_on_an_unauthenticated_session() -> None:
    with (
        open_session(service_link("tcp/127.0.0.1:7520")) as s,
        pytest.raises(CommandPathClosed, match="authentication"),
    ):
        CommandServer(s, "uav1", lambda c: Verdict(True))


def test_an_unauthenticated_command_is_refused_and_an_authenticated_one_executes(
    vehicle: tuple[Session, list[Command], CommandServer],
) -> None:
    _session, executed, _server = vehicle
    with _ground(7521, None) as anon, _ground(7521, ZenohAuth("ground-1", "wrong")) as wrong:
        for s in (anon, wrong):
            ack = CommandClient(s, "intruder").send("uav1", "land", timeout_s=1.0)
            assert ack is None
        assert executed == []
        assert anon.peers() == [] and wrong.peers() == []  # never even connected
    with _ground(7521, ZenohAuth("ground-1", "correct-horse")) as g:
        assert wait_for(lambda: len(g.peers()) == 1)
        client = CommandClient(g, "ground-1")
        client.prepare("uav1")
        time.sleep(0.3)
        ack = client.send("uav1", "land")
        assert ack is not None and ack.ok and ack.reason == "executing land"
        ack2 = client.send("uav1", "start-mission", "figure8")
        assert ack2 is not None and ack2.ok
    assert [(c.name, c.arg, c.sender, c.vehicle) for c in executed] == [
        ("land", "", "ground-1", "uav1"),
        ("start-mission", "figure8", "ground-1", "uav1"),
    ]


def test_replayed_stale_and_malformed_commands_are_rejected_nacked_and_logged(
    vehicle: tuple[Session, list[Command], CommandServer], caplog: pytest.LogCaptureFixture
) -> None:
    _session, executed, server = vehicle
    caplog.set_level(logging.WARNING, logger="offboard.io.commands")
    with _ground(7521, ZenohAuth("ground-1", "correct-horse")) as g:
        client = CommandClient(g)
        client.prepare("uav1")
        assert wait_for(lambda: len(g.peers()) == 1)
        time.sleep(0.3)
        cmd = Command("hold", vehicle="uav1")
        first = client.send_raw("uav1", "hold", cmd.to_json(), cmd.id, 3.0)
        assert first is not None and first.ok
        again = client.send_raw("uav1", "hold", cmd.to_json(), cmd.id, 3.0)
        assert again is not None and not again.ok and again.reason == "replayed"
        stale = Command("land", t_unix=time.time() - 60.0, vehicle="uav1")
        s_ack = client.send_raw("uav1", "land", stale.to_json(), stale.id, 3.0)
        assert s_ack is not None and not s_ack.ok and s_ack.reason == "stale"
        assert "-60." in s_ack.detail and "window +-5 s" in s_ack.detail
        wrong_key = Command("land", vehicle="uav1")
        wk = client.send_raw("uav1", "hold", wrong_key.to_json(), wrong_key.id, 3.0)
        assert wk is not None and wk.reason == "key-mismatch"
        client.send_raw("uav1", "land", b"{not json", "", 3.0)
        assert wait_for(lambda: [a.reason for a in client.orphans] == ["malformed"])
    assert [c.name for c in executed] == ["hold"]
    assert dict(server.stats.rejected) == {
        "replayed": 1,
        "stale": 1,
        "key-mismatch": 1,
        "malformed": 1,
    }
    text = caplog.text
    assert "command rejected (replayed)" in text and "command rejected (malformed)" in text


def test_handlers_run_on_the_asyncio_loop(dictionary: Path) -> None:
    port = 7522
    threads: list[str] = []

    async def main() -> tuple[bool, str]:
        loop = asyncio.get_running_loop()
        done = asyncio.Event()

        async def handler(cmd: Command) -> Verdict:
            threads.append(threading.current_thread().name)
            await asyncio.sleep(0)
            done.set()
            return Verdict(True, "abort accepted")

        link = service_link(
            f"tcp/127.0.0.1:{port}", ZenohAuth(dictionary_file=dictionary, operators=("ground-1",))
        )
        with open_session(link) as s:
            server = CommandServer(s, "uav9", handler, loop=loop).start()
            g = _ground(port, ZenohAuth("ground-1", "correct-horse"))
            client = CommandClient(g)
            client.prepare("uav9")
            await asyncio.sleep(0.4)
            ack = await loop.run_in_executor(None, client.send, "uav9", "abort-mission")
            await asyncio.wait_for(done.wait(), 5.0)
            server.close()
            g.close()
        assert ack is not None
        return ack.ok, ack.reason

    assert asyncio.run(main()) == (True, "abort accepted")
    assert threads == ["MainThread"]


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"name": "land"}, "schema"),
        (
            {
                "schema": "offboard.cmd/2",
                "name": "fly-away",
                "arg": "",
                "id": "a" * 32,
                "vehicle": "uav1",
                "t_unix": 1.0,
            },
            "unknown",
        ),
        (
            {
                "schema": "offboard.cmd/2",
                "name": "start-mission",
                "arg": "",
                "id": "a" * 32,
                "vehicle": "uav1",
                "t_unix": 1.0,
            },
            "mission NAME",
        ),
        (
            {
                "schema": "offboard.cmd/2",
                "name": "land",
                "arg": "now",
                "id": "a" * 32,
                "vehicle": "uav1",
                "t_unix": 1.0,
            },
            "takes no argument",
        ),
        (
            {
                "schema": "offboard.cmd/2",
                "name": "land",
                "arg": "",
                "id": "xyz",
                "vehicle": "uav1",
                "t_unix": 1.0,
            },
            "32 lowercase hex",
        ),
        (
            {
                "schema": "offboard.cmd/2",
                "name": "land",
                "arg": "",
                "id": "a" * 32,
                "vehicle": "uav 1",
                "t_unix": 1.0,
            },
            "'vehicle'",
        ),
    ],
)
def test_malformed_command_documents_name_what_is_wrong(doc: dict[str, object], match: str) -> None:
    with pytest.raises(CommandError, match=match):
        parse_command(json.dumps(doc).encode())


def test_the_old_schema_with_a_sender_and_a_sequence_is_malformed() -> None:
    old = {
        "schema": "offboard.cmd/1",
        "name": "land",
        "arg": "",
        "id": "a" * 32,
        "seq": 1,
        "t_unix": 1.0,
        "sender": "ground",
    }
    with pytest.raises(CommandError, match=r"schema 'offboard\.cmd/1'"):
        parse_command(json.dumps(old).encode())


def test_the_cli_sends_commands_only_with_credentials(tmp_path: Path) -> None:
    import subprocess
    import sys

    (tmp_path / "users.txt").write_text("ground:pw-123\n")
    auth = tmp_path / "ground.yaml"
    auth.write_text("user: ground\npassword: pw-123\n")
    ep = "tcp/127.0.0.1:7525"
    cli = [sys.executable, "-m", "offboard.app.cli", "ground"]
    feeder = subprocess.Popen(
        [
            *cli,
            "feed",
            "--listen",
            ep,
            "--vehicle",
            "uav1",
            "--duration",
            "20",
            "--accept-commands",
            str(tmp_path / "users.txt"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        assert feeder.stderr is not None and b"feeding" in feeder.stderr.readline()
        ok = subprocess.run(
            [
                *cli,
                "send",
                "start-mission",
                "figure8",
                "--vehicle",
                "uav1",
                "--connect",
                ep,
                "--auth",
                str(auth),
            ],
            capture_output=True,
            timeout=60,
        )
        assert ok.returncode == 0, ok.stderr.decode()
        assert "start-mission accepted" in ok.stdout.decode()
        anon = subprocess.run(
            [*cli, "send", "land", "--vehicle", "uav1", "--connect", ep, "--timeout", "1"],
            capture_output=True,
            timeout=60,
        )
        assert anon.returncode == 1 and "no acknowledgement" in anon.stderr.decode()
    finally:
        feeder.terminate()
        feeder.wait(timeout=10)
