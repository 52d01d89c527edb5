"""Client mode through a router running deploy/zenoh/router.json5 (usrpwd + access control),
opened in-process as a Zenoh router on loopback (port 7530)."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from offboard.app.ground.station import GroundStation
from offboard.core.types import State
from offboard.io.commands import Command, CommandClient, CommandServer, Verdict
from offboard.io.telemetry_pub import TelemetryPublisher
from offboard.io.zenoh_link import ZenohAuth, client_link, open_session
from tests.waiting import wait_for

DEPLOY = Path(__file__).resolve().parent.parent / "deploy" / "zenoh"
EP = "tcp/127.0.0.1:7530"


@pytest.fixture
def router(tmp_path: Path) -> Iterator[Any]:
    users = tmp_path / "users.txt"
    users.write_text((DEPLOY / "users.txt.example").read_text())
    cfg = zenoh.Config.from_file(str(DEPLOY / "router.json5"))
    cfg.insert_json5("listen/endpoints", json.dumps([EP]))
    cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    r = zenoh.open(cfg)
    yield r
    r.close()


def test_the_deployed_router_carries_telemetry_and_only_operators_commands(router: Any) -> None:
    executed: list[Command] = []
    vehicle_auth = ZenohAuth("uav1", "change-me-uav1", router_requires_auth=True)
    with (
        open_session(client_link(EP, vehicle_auth)) as veh,
        open_session(client_link(EP, ZenohAuth("ground", "change-me-ground"))) as gnd,
        open_session(client_link(EP, ZenohAuth("uav2", "change-me-uav2"))) as rogue,
    ):
        server = CommandServer(
            veh, "uav1", lambda c: (executed.append(c), Verdict(True, "ok"))[1]
        ).start()
        gs = GroundStation(client_link(EP, ZenohAuth("ground", "change-me-ground"))).start()
        op, bad = CommandClient(gnd, "ground"), CommandClient(rogue, "uav2")
        op.prepare("uav1")
        bad.prepare("uav1")
        time.sleep(0.5)
        with TelemetryPublisher(veh, "uav1") as pub:
            pub.offer_state(0.0, State(p_L=(0.1, 0.2, 1.0)), armed=True, mode="hold")
            pub.event("mode", "-> hold")
            assert wait_for(
                lambda: "uav1" in gs.vehicles and gs.vehicles["uav1"].received["events"] == 1
            )
        ack = op.send("uav1", "hold")
        assert ack is not None and ack.ok
        assert bad.send("uav1", "land", timeout_s=1.0) is None  # denied by access control
        assert [c.sender for c in executed] == ["ground"]
        server.close()
        gs.close()
    with pytest.raises(zenoh.ZError):
        open_session(client_link(EP))  # no credentials: the router refuses the client


def test_a_client_session_counts_as_authenticated_only_when_declared() -> None:
    from offboard.io.zenoh_link import LinkConfig, Session

    def auth_of(link: LinkConfig) -> bool:
        s = Session.__new__(Session)
        s.link = link
        return s.authenticated

    assert not auth_of(client_link(EP, ZenohAuth("uav1", "x")))
    assert auth_of(client_link(EP, ZenohAuth("uav1", "x", router_requires_auth=True)))
    assert not auth_of(client_link(EP))


def test_auth_files_in_deploy_are_read_strictly(tmp_path: Path) -> None:
    ground = ZenohAuth.from_file(DEPLOY / "ground-auth.yaml.example")
    assert ground.user == "ground" and ground.password == "change-me-ground"
    (tmp_path / "zenoh-users.txt").write_text("ground:x\n")
    veh = tmp_path / "vehicle.yaml"
    veh.write_text((DEPLOY / "vehicle-auth.yaml.example").read_text())
    v = ZenohAuth.from_file(veh)
    assert v.dictionary_file == (tmp_path / "zenoh-users.txt").resolve()
    bad = tmp_path / "bad.yaml"
    bad.write_text("user: a\npasword: b\n")
    from offboard.io.zenoh_link import LinkConfigError

    with pytest.raises(LinkConfigError, match="unknown key"):
        ZenohAuth.from_file(bad)
