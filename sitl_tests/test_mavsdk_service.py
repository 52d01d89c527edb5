"""The service with MAVSDK (``link.mavsdk``) and the ground station's ``kill``, against the
simulated vehicle over real UDP on loopback (instances 51-53). The vehicle traces every command
and parameter request with its sender, so the tests see who asked: MAVSDK speaks as component
192 of the companion, the pymavlink link as 191.

- ``mavsdk: on``: arming, PX4's landing (after a land request) and the pre-flight parameter
  reads go through MAVSDK; the pymavlink link sends none of them;
- ``mavsdk: off``: the same flight, all of it from the pymavlink link, nothing from MAVSDK;
- ``kill`` over Zenoh: refused without credentials (never arrives), with them acknowledged
  once the motors are off: a forced disarm (param2 21196) mid-hover, and the vehicle falls.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from offboard.app.service.service import FlightResult, FlightService
from offboard.config.service import ServiceConfig, load_service_config
from offboard.io.flightlog import read_flight_log
from offboard.io.mavsdk_client import MAVSDK_COMPONENT_ID, mavsdk_import_error
from sitl_tests.harness import (
    REAL_PX4,
    ROOT,
    SPEED,
    fly,
    make_service,
    run_config,
    start_run,
    vehicle,
)

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(REAL_PX4 is not None, reason="needs the simulated vehicle's request trace"),
]
needs_mavsdk = pytest.mark.skipif(mavsdk_import_error() is not None, reason="no mavsdk 4.x")
MAVSDK = [1, MAVSDK_COMPONENT_ID]
PYMAVLINK = [1, 191]
ARM_DISARM, NAV_LAND, SET_MESSAGE_INTERVAL = 400, 21, 511
PARAMS = {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "EKF2_EV_CTRL", "COM_DISARM_LAND"}


def with_mavsdk(cfg: ServiceConfig, mode: str) -> ServiceConfig:
    text = cfg.path.read_text().replace(
        "vision_message: none}", f"vision_message: none, mavsdk: '{mode}'}}"
    )
    cfg.path.write_text(text)
    return load_service_config(cfg.path)


def land_mid_hover(svc: FlightService) -> Any:
    async def go(svc: FlightService) -> None:
        while not (  # noqa: ASYNC110 (polling the service)
            svc.runner is not None and svc.runner.phase.name == "hover" and svc.runner.t_phase > 0.5
        ):
            await asyncio.sleep(0.02)
        svc.request_land("test: land now")

    return go


def fly_and_land(tmp: Path, instance: int, mode: str) -> tuple[FlightResult, list[dict[str, Any]]]:
    cfg = with_mavsdk(run_config(tmp, "hover", instance), mode)
    assert cfg.link.mavsdk == mode
    with vehicle(instance, tmp) as h:
        svc = make_service(cfg, tmp)
        res = fly(svc, during=land_mid_hover(svc))
    assert h is not None
    end = h.final()
    assert res.ok and res.landed and not res.mission_completed, res.reason
    assert not end["armed"] and abs(end["p_L"][2]) < 0.05
    return res, h.requests()


def detail(res: FlightResult, name: str) -> list[str]:
    return [d for _t, n, d in res.events if n == name]


def px4_status(tmp: Path) -> list[dict[str, Any]]:
    """The flight log's PX4 status records (the service's ``status`` task)."""
    _meta, recs = read_flight_log(tmp / "hover.jsonl")
    return [r for r in recs if r["type"] == "px4"]


@needs_mavsdk
def test_the_service_arms_lands_and_reads_parameters_through_mavsdk(tmp_path: Path) -> None:
    res, reqs = fly_and_land(tmp_path, 51, "on")
    cmds = [
        (r["what"], r["detail"][0], r["detail"][2])
        for r in reqs
        if r["req"] == "command" and r["src"] == MAVSDK
    ]
    assert (ARM_DISARM, 1.0, 0) in cmds  # arm, accepted
    assert any(c[0] == NAV_LAND and c[2] == 0 for c in cmds)  # PX4 lands on MAVSDK's request
    reads = {r["what"] for r in reqs if r["req"] == "param-read" and r["src"] == MAVSDK}
    assert reads == PARAMS
    # the pymavlink link sent no action and read no parameter; it set its stream rates, and
    # MAVSDK's own rate requests for those streams never reached the vehicle
    mine = [r for r in reqs if r["src"] == PYMAVLINK]
    assert not [r for r in mine if r["req"] != "command" or r["what"] in (ARM_DISARM, NAV_LAND)]
    assert {int(r["detail"][0]) for r in mine if r["what"] == SET_MESSAGE_INTERVAL} == {
        31,
        105,
        32,
        245,
    }
    assert not [r for r in reqs if r["src"] == MAVSDK and r["what"] == SET_MESSAGE_INTERVAL]
    # and the events say so
    assert any("actions and parameters through MAVSDK" in d for d in detail(res, "mavsdk"))
    assert detail(res, "px4-params")[0].endswith("(read through mavsdk)")
    assert detail(res, "armed")[0].endswith("(armed through mavsdk)")
    assert detail(res, "px4-land") == ["NAV_LAND accepted: PX4 lands (through mavsdk)"]
    assert all(d.endswith("(mavsdk)") for d in detail(res, "px4-status"))
    # states that last seconds (the 2 Hz poll cannot miss them): in the air, then PX4 landing
    assert "OFFBOARD, armed, IN_AIR (mavsdk)" in detail(res, "px4-status")
    assert "LAND, armed, LANDING (mavsdk)" in detail(res, "px4-status")
    st = px4_status(tmp_path)
    assert st and all(r["via"] == "mavsdk" for r in st)
    assert 14.0 < st[-1]["battery_v"] < 17.0  # 4S (None = NaN until the first report)


def test_the_same_flight_with_mavsdk_off_is_all_pymavlink(tmp_path: Path) -> None:
    res, reqs = fly_and_land(tmp_path, 52, "off")
    assert not [r for r in reqs if r["src"] == MAVSDK]  # MAVSDK never spoke
    cmds = [
        (r["what"], r["detail"][0], r["detail"][2])
        for r in reqs
        if r["req"] == "command" and r["src"] == PYMAVLINK
    ]
    assert (ARM_DISARM, 1.0, 0) in cmds and any(c[0] == NAV_LAND for c in cmds)
    reads = {r["what"] for r in reqs if r["req"] == "param-read" and r["src"] == PYMAVLINK}
    assert reads == PARAMS
    assert detail(res, "mavsdk") == ["off (link.mavsdk: off): pymavlink for actions and parameters"]
    assert detail(res, "px4-params")[0].endswith("(read through pymavlink)")
    assert detail(res, "armed")[0].endswith("(armed through pymavlink)")
    assert detail(res, "px4-land") == ["NAV_LAND accepted: PX4 lands (through pymavlink)"]
    assert "AUTO_LAND, armed, LANDING (pymavlink)" in detail(res, "px4-status")
    st = px4_status(tmp_path)  # the link's own SYS_STATUS: the battery without MAVSDK too
    assert st and all(r["via"] == "pymavlink" for r in st)
    assert 14.0 < st[-1]["battery_v"] < 17.0  # 4S (None = NaN until the first report)


@pytest.mark.skipif(os.environ.get("OFFBOARD_SKIP_ZENOH") == "1", reason="zenoh disabled")
def test_a_ground_station_kill_stops_the_motors_only_with_credentials(tmp_path: Path) -> None:
    from sitl_tests.ground import _wait_hover, command_config

    instance = 53
    mission = tmp_path / "long-hover.yaml"  # the kill ends it: a long hover costs nothing
    mission.write_text(
        "schema: offboard.mission/1\nname: long-hover\ntakeoff: {altitude_m: 1.0, "
        "duration_s: 3.0}\nlanding: {duration_s: 3.0}\ntolerances: {tracking_m: 0.3}\n"
        "segments:\n  - name: hover\n    trajectory: {type: hover, p: [0.0, 0.0, 1.0], "
        "duration_s: 30.0}\n"
    )
    cfg_path, gcred, endpoint = command_config(tmp_path, mission, instance)
    log = tmp_path / "kill.jsonl"
    vid = f"sitl-{instance}"
    send = [
        sys.executable,
        "-m",
        "offboard.app.cli",
        "ground",
        "send",
        "kill",
        "--yes",
        "--vehicle",
        vid,
        "--connect",
        endpoint,
    ]
    with vehicle(instance, tmp_path) as h:
        proc = start_run(cfg_path, log, speed=SPEED)
        try:
            _wait_hover(log, 60.0)
            anon = subprocess.run(
                [*send, "--timeout", "1"], capture_output=True, text=True, cwd=ROOT, timeout=60
            )
            refused_log = log.read_text()
            authed = subprocess.run(
                [*send, "--auth", str(gcred), "--timeout", "5"],
                capture_output=True,
                text=True,
                cwd=ROOT,
                timeout=60,
            )
            out, err = proc.communicate(timeout=60)
            time.sleep(1.5)  # the service is done at once; the vehicle is still falling
        finally:
            if proc.poll() is None:
                proc.kill()
    assert h is not None
    # 1. without credentials the command never arrives: no acknowledgement, nothing happens
    assert anon.returncode == 1 and "no acknowledgement" in anon.stderr
    assert "kill-request" not in refused_log
    # 2. with them: acknowledged once the motors are off
    assert authed.returncode == 0, authed.stderr
    via = "mavsdk" if mavsdk_import_error() is None else "pymavlink"
    assert authed.stdout.strip() == f"{vid}: kill accepted motors stopped (through {via})"
    res = json.loads(out.strip().splitlines()[-1])
    assert proc.returncode == 1, err  # landed (disarmed) after an abort
    assert res["landed"] and not res["ok"] and res["reason"] == "killed"
    # the vehicle: a forced disarm from the companion, in the air, then it fell
    src = MAVSDK if via == "mavsdk" else PYMAVLINK
    kills = [
        r for r in h.requests() if r["what"] == ARM_DISARM and r["detail"][:2] == [0.0, 21196.0]
    ]
    assert [(r["src"], r["detail"][2]) for r in kills] == [(src, 0)]
    t_kill = kills[0]["t"]
    truth = h.trace()
    at_kill = [s for s in truth if s["t"] <= t_kill][-1]
    after = [s for s in truth if s["t"] > t_kill]
    assert at_kill["armed"] and at_kill["p_L"][2] > 0.8
    assert not any(s["armed"] for s in after)
    assert min(s["v_L"][2] for s in after) < -3.0  # falling, motors off
    assert abs(after[-1]["p_L"][2]) < 0.05
    # no setpoint after the kill
    assert max(s["t_sp"] for s in truth) <= t_kill
    _meta, recs = read_flight_log(log)
    evs = [(r["name"], r["detail"]) for r in recs if r["type"] == "event"]
    assert ("killed", f"motors stopped (forced disarm through {via})") in evs
    assert any(n == "kill-request" and "kill from ground" in d for n, d in evs)
