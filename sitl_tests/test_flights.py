"""End-to-end flights: the flight service against the simulated PX4 vehicle over real UDP on
loopback (instances 40-59), or against a real PX4 SITL when OFFBOARD_PX4_SITL_URL is set."""

from __future__ import annotations

import asyncio
import dataclasses
import os
import signal
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from offboard.app.cmd_replay import replay
from offboard.app.service.service import FlightResult, FlightService, Mode
from offboard.config.mission import load_mission
from offboard.io.flightlog import read_flight_log
from sitl_tests.harness import (
    REAL_PX4,
    ROOT,
    fly,
    make_service,
    names,
    run_config,
    start_run,
    vehicle,
)

pytestmark = pytest.mark.sitl
needs_sim = pytest.mark.skipif(REAL_PX4 is not None, reason="needs the simulated vehicle's truth")


def tracking(log: Path, phase: str, from_s: float = 0.0) -> tuple[float, float]:
    """(rms, max) of |estimate - reference| over the ticks of ``phase`` (after ``from_s``)."""
    _meta, recs = read_flight_log(log)
    t0 = None
    errs = []
    for r in recs:
        if r["type"] == "tick" and r.get("ctl") and r.get("phase") == phase:
            t0 = r["t"] if t0 is None else t0
            if r["t"] - t0 >= from_s:
                errs.append(np.subtract(r["state"]["p_L"], r["ref"]["p"]))
    e = np.linalg.norm(np.asarray(errs), axis=1)
    return float(np.sqrt(np.mean(e**2))), float(np.max(e))


def test_takeoff_hover_land_and_the_log_replays_bit_for_bit(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 40)
    with vehicle(40, tmp_path) as h:
        res = fly(make_service(cfg, tmp_path))
    if h is not None:
        end = h.final()
        assert abs(end["p_L"][2]) < 0.05 and not end["armed"]
        assert max(s["p_L"][2] for s in h.trace()) == pytest.approx(1.0, abs=0.1)
    assert res.ok and res.mission_completed and res.landed, res.reason
    ev = names(res)
    assert ev.index("armed") < ev.index("flying") < ev.index("disarmed")
    rms, mx = tracking(tmp_path / "hover.jsonl", "hover")
    assert mx < 0.1 and rms < 0.05
    meta, recs = read_flight_log(tmp_path / "hover.jsonl")
    rep = replay(meta, recs)
    assert rep.ticks > 1000 and rep.identical == rep.ticks


@needs_sim
def test_chapter3_circle_under_the_gust(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "ch3-circle", 41)
    # the thesis' cascade: its attitude SMC (500 Hz) as the vehicle's inner loop. With PX4's
    # own attitude cascade the same flight tracks to 0.13 m RMS / 0.20 m max (README).
    with vehicle(41, tmp_path, gust=True, inner="smc", inner_rate_hz=500.0) as h:
        res = fly(make_service(cfg, tmp_path))
    assert h is not None
    truth = h.trace()
    assert res.ok and res.mission_completed, res.reason
    rms, mx = tracking(tmp_path / "ch3-circle.jsonl", "circle", from_s=5.0)
    assert mx < 0.2 and rms < 0.08  # the thesis' real flight: within 0.2 m
    assert not truth[-1]["armed"] and abs(truth[-1]["p_L"][2]) < 0.05


def test_chapter5_path(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "ch5-path", 42)
    with vehicle(42, tmp_path):
        res = fly(make_service(cfg, tmp_path))
    assert res.ok and res.mission_completed, res.reason
    rms, mx = tracking(tmp_path / "ch5-path.jsonl", "ch5", from_s=5.0)
    assert mx < 0.08 and rms < 0.04


def into_hover(svc: FlightService, state: dict[str, float], t: float) -> float | None:
    """Seconds since the service first flew the hover phase (``t0`` kept in ``state``), at
    time ``t``; None outside it."""
    runner = svc.runner
    if runner is None or svc.mode != Mode.FLYING or runner.phase.name != "hover":
        return None
    return t - state.setdefault("t0", t)


def dropout(svc: FlightService, start_s: float, length_s: float) -> None:
    """Camera fixes stop for ``length_s`` from ``start_s`` after the hover phase begins."""
    inner = svc.on_fix
    state: dict[str, float] = {}

    def on_fix(t: float, p: Any, t_rx: float | None = None) -> None:
        dt = into_hover(svc, state, t)
        if dt is not None and start_s <= dt < start_s + length_s:
            return
        inner(t, p, t_rx)

    svc.on_fix = on_fix  # type: ignore[method-assign,assignment]


def test_a_half_second_vision_dropout_is_ridden_through(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 43)
    with vehicle(43, tmp_path):
        svc = make_service(cfg, tmp_path)
        dropout(svc, 3.0, 0.5)
        res = fly(svc)
    assert res.ok and res.mission_completed, res.reason
    ev = names(res)
    assert "safety-hold" in ev and "safety-resume" in ev and "safety-land" not in ev


def test_a_three_second_vision_dropout_lands(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 44)
    with vehicle(44, tmp_path) as h:
        svc = make_service(cfg, tmp_path)
        dropout(svc, 3.0, 3.0)
        res = fly(svc)
    if h is not None:
        assert abs(h.final()["p_L"][2]) < 0.05 and not h.final()["armed"]
    assert res.landed and not res.mission_completed and not res.ok
    ev = names(res)
    assert ev.index("safety-hold") < ev.index("safety-land") < ev.index("disarmed")
    assert "vision stale" in res.reason


def slow_ticks(
    start_s: float, sleep_s: float, once: bool
) -> Callable[[FlightService], Awaitable[None]]:
    """From ``start_s`` into the hover phase, the service's event loop is blocked for
    ``sleep_s`` (once, or again at every pass of the loop, so every tick starts late): what a
    scheduler stall or a loop too slow for its rate does to the service. The vehicle, in its
    own process, flies on."""

    async def stall(svc: FlightService) -> None:
        state: dict[str, float] = {}
        while True:
            since = into_hover(svc, state, svc.clock())
            if since is None or since < start_s:
                await asyncio.sleep(0.005)
                continue
            time.sleep(sleep_s)  # noqa: ASYNC251 (blocking the loop is the point)
            if once:
                return
            await asyncio.sleep(0)

    return stall


def hover_with_slow_ticks(
    tmp: Path, instance: int, sleep_s: float, once: bool
) -> tuple[FlightResult, dict[str, Any]]:
    """The hover mission with :func:`slow_ticks` from 2 s in; the result and the vehicle's
    last truth sample."""
    cfg = run_config(tmp, "hover", instance)
    with vehicle(instance, tmp) as h:
        svc = make_service(cfg, tmp)
        res = fly(svc, during=slow_ticks(2.0, sleep_s, once))
    assert h is not None
    return res, h.final()


@needs_sim
def test_one_130_ms_stall_is_flown_through(tmp_path: Path) -> None:
    # the size of the stalls the 2-core machine gives every process now and then
    res, _ = hover_with_slow_ticks(tmp_path, 51, 0.13, once=True)
    assert res.ok and res.mission_completed, res.reason
    # 11 or 12 ticks missed, by where the stall falls between two deadlines (tests/test_service)
    assert res.overruns >= 11 and "safety-land" not in names(res)


@needs_sim
def test_one_400_ms_stall_lands(tmp_path: Path) -> None:
    res, final = hover_with_slow_ticks(tmp_path, 52, 0.4, once=True)
    assert res.landed and not res.mission_completed and not res.ok
    assert "the loop stalled" in res.reason and "max_stall_s 0.25 s" in res.reason, res.reason
    assert not final["armed"] and abs(final["p_L"][2]) < 0.05


@needs_sim
def test_a_loop_too_slow_for_its_rate_lands(tmp_path: Path) -> None:
    # every tick takes 25 ms at 100 Hz: tick after tick starts late
    res, final = hover_with_slow_ticks(tmp_path, 53, 0.025, once=False)
    assert res.landed and not res.mission_completed and not res.ok
    assert "late ticks in 100" in res.reason and "stalled" not in res.reason, res.reason
    # the guard saw the sick loop at once (above 5 late ticks), in the hover, not 6 s later
    # when the slow phase ended: a late tick still yields to the event loop. Before, it read
    # "99 late ticks", and no message or fix was read while the ticks were slow
    late = int(res.reason.split(" late ticks")[0].rsplit(" ", 1)[-1])
    assert late < 30, res.reason
    assert not any(d.startswith("hover done") for _, name, d in res.events if name == "mission")
    assert not final["armed"] and abs(final["p_L"][2]) < 0.05


@needs_sim
def test_killing_the_control_task_stops_the_stream_and_px4_fails_over(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 45)
    seen: dict[str, float] = {}
    with vehicle(45, tmp_path) as h:

        async def kill(svc: FlightService) -> None:
            while not (  # noqa: ASYNC110 (polling the service)
                svc.runner is not None
                and svc.runner.phase.name == "hover"
                and svc.runner.t_phase > 2.0
            ):
                await asyncio.sleep(0.01)
            (task,) = [t for t in asyncio.all_tasks() if t.get_name() == "control"]
            task.cancel()
            await asyncio.sleep(0)
            seen["sent_at_kill"] = svc.link.setpoints_sent
            seen["t_kill"] = svc.clock()

        svc = make_service(cfg, tmp_path)
        res = fly(svc, during=kill)
    assert h is not None
    truth = h.trace()
    loss_t = 1.0  # COM_OF_LOSS_T, PX4's default and the simulated vehicle's
    # not one setpoint left the companion after the control task died
    assert res.setpoints_sent == seen["sent_at_kill"]
    # the vehicle's side, in simulated time: the last setpoint it took, then OFFBOARD lost
    t_sp = max(s["t_sp"] for s in truth)
    t_lost = min(s["t"] for s in truth if s["t"] > t_sp and s["mode"] != "OFFBOARD")
    # PX4: "about 1-2 s later"; PX4's failsafe fires within COM_OF_LOSS_T + 0.5 s
    assert loss_t <= t_lost - t_sp <= loss_t + 0.5, f"failsafe {t_lost - t_sp:.3f} s after"
    assert "px4-mode" in names(res) and res.landed and not res.ok
    assert not truth[-1]["armed"] and abs(truth[-1]["p_L"][2]) < 0.05


def test_a_geofence_breach_lands(tmp_path: Path) -> None:
    mission = tmp_path / "breach.yaml"
    mission.write_text(
        "schema: offboard.mission/1\nname: breach\ntolerances: {tracking_m: 0.5}\nsegments:\n"
        "  - name: out\n    trajectory: {type: min_jerk, p0: [0, 0, 1], p1: [1.6, 0, 1], "
        "duration_s: 6}\n"
    )
    # refused at load (outside the fence): flown here as a vehicle driven out would fly it
    cfg = dataclasses.replace(run_config(tmp_path, "hover", 46), mission=load_mission(mission))
    with vehicle(46, tmp_path) as h:
        res = fly(make_service(cfg, tmp_path))
    if h is not None:
        assert max(s["p_L"][0] for s in h.trace()) < 1.3 and not h.final()["armed"]
    assert res.landed and not res.mission_completed
    assert res.reason.startswith("geofence: x =") and "> 1.000 m" in res.reason
    assert "safety-land" in names(res)


def test_a_malformed_config_is_named_and_nothing_starts(tmp_path: Path) -> None:
    bad = tmp_path / "run.yaml"
    bad.write_text(
        f"schema: offboard.service/1\nmission: {ROOT / 'mission_configs/missions/hover.yaml'}\n"
        "link: {url: 'udpin://127.0.0.1:14587'}\nsafety: {max_tilt_deg: 75}\n"
    )
    with vehicle(47, tmp_path) as h:
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "offboard.app.cli",
                "run",
                "--config",
                str(bad),
                "--no-telemetry",
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=60,
        )
    if h is not None:
        assert all(not s["armed"] and s["mode"] != "OFFBOARD" for s in h.trace())
    assert r.returncode == 2
    assert f"{bad}: safety.max_tilt_deg: must be <= 60" in r.stderr


def test_sigterm_mid_flight_lands_then_exits(tmp_path: Path) -> None:
    cfg = run_config(tmp_path, "hover", 48)
    with vehicle(48, tmp_path) as h:
        proc = start_run(cfg.path, tmp_path / "sigterm.jsonl", "--no-telemetry")
        try:
            log = tmp_path / "sigterm.jsonl"
            t_end = time.monotonic() + 60.0
            while time.monotonic() < t_end:  # wait until it hovers
                if log.exists() and "start hover" in log.read_text():
                    break
                time.sleep(0.05)
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=90)
        finally:
            if proc.poll() is None:
                proc.kill()
    if h is not None:
        assert abs(h.final()["p_L"][2]) < 0.05 and not h.final()["armed"]
        assert max(s["p_L"][2] for s in h.trace()) > 0.8
    assert proc.returncode == 0, err
    assert '"landed": true' in out and '"mission_completed": false' in out
    _meta, recs = read_flight_log(tmp_path / "sigterm.jsonl")
    evs = [r["name"] for r in recs if r["type"] == "event"]
    assert "land-request" in evs and evs[-1] == "disarmed"


@pytest.mark.skipif(os.environ.get("OFFBOARD_SKIP_ZENOH") == "1", reason="zenoh disabled")
def test_ground_station_land_command_only_with_credentials(tmp_path: Path) -> None:
    from sitl_tests.ground import command_flight

    landed_by_cmd, refused = command_flight(tmp_path, 49)
    assert refused  # without credentials the command never arrives: the mission goes on
    assert landed_by_cmd  # with them the vehicle lands mid-mission


@needs_sim
def test_a_mavsdk_ground_station_watches_the_service_fly(tmp_path: Path) -> None:
    """MAVSDK (the real client library) on the vehicle's ground-station link sees the flight the
    service flies on its own link: OFFBOARD while armed and in the air, then landed, disarmed."""
    sdk_mod = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

    gcs_port = 14650 + 50
    cfg = run_config(tmp_path, "hover", 50)
    seen: dict[str, Any] = {"modes": set(), "in_air": False}

    async def watch(svc: FlightService) -> None:
        conf = sdk_mod.Configuration.create_with_component_type(
            sdk_mod.ComponentType.GROUND_STATION
        )
        async with sdk_mod.Mavsdk(conf) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
            drone = await sdk.first_autopilot(timeout_s=20.0)
            assert drone is not None
            tel = TelemetryAsync(drone)
            while True:
                seen["modes"].add(await tel.flight_mode())
                seen["in_air"] = seen["in_air"] or await tel.in_air()
                seen["armed"] = await tel.armed()
                seen["landed"] = await tel.landed_state()
                await asyncio.sleep(0.1)

    async def main(svc: FlightService) -> Any:
        watcher = asyncio.ensure_future(watch(svc))
        try:
            res = await asyncio.wait_for(svc.run(), 240.0)
            await asyncio.sleep(1.5)  # the ground station catches up with the end
            return res
        finally:
            watcher.cancel()

    with vehicle(50, tmp_path, gcs_port=gcs_port):
        svc = make_service(cfg, tmp_path)
        res = asyncio.run(main(svc))
    assert res.ok and res.mission_completed, res.reason
    assert FlightMode.OFFBOARD in seen["modes"] and seen["in_air"]
    assert seen["armed"] is False and seen["landed"] == LandedState.ON_GROUND
