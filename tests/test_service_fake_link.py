"""The flight service end to end through the fake link (the simulated vehicle in-process, no
socket): pre-flight, arming, the flight, landing and every end state, and the pre-flight
settle of the estimate. The same flights over real UDP are in sitl_tests/."""

from __future__ import annotations

import asyncio
import math
import os
import signal
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest

from offboard.app.service.estimator_feed import EstimatorFeed
from offboard.app.service.fake_link import FakeLink, VirtualClock, run_virtual
from offboard.app.service.ground_commands import command_handler
from offboard.app.service.preflight import PreflightError, Waiter, settle_estimate
from offboard.app.service.recorder import Recorder
from offboard.app.service.service import FlightResult, FlightService, Mode
from offboard.app.service.sources import Px4PositionSource
from offboard.config.service import ServiceConfig, load_service_config
from offboard.core.flight_phase import Phase
from offboard.core.types import Vec3
from offboard.io.commands import Command, Verdict
from offboard.io.px4 import MavCmd, Px4Mode
from offboard.sim.vehicle import SimVehicle, VehicleConfig

ROOT = Path(__file__).resolve().parents[1]
HOVER = ROOT / "sitl_tests" / "missions" / "hover.yaml"  # take off, 8 s at 1 m, land
# the ticker never sleeps in wall time: the loop's virtual clock runs as fast as it computes
TICKER_SCALE = 1000.0


def short_hover(tmp: Path) -> Path:
    """The SITL tests' hover with 2 s at 1 m instead of 8 (every test here flies it)."""
    p = tmp / "hover.yaml"
    p.write_text(HOVER.read_text().replace("duration_s: 8.0", "duration_s: 2.0"))
    return p


def config(tmp: Path, mission: Path | None = None) -> ServiceConfig:
    mission = mission or short_hover(tmp)
    p = tmp / "run.yaml"
    p.write_text(
        f"schema: offboard.service/1\nvehicle_id: fake\nmission: {mission}\n"
        f"vehicle: {ROOT / 'mission_configs' / 'vehicles' / 's500.yaml'}\n"
        f"gains: {ROOT / 'mission_configs' / 'gains' / 'thesis.yaml'}\n"
        "link: {url: 'udpin://127.0.0.1:9', mavsdk: off, vision_message: none}\n"
        "camera: {source: px4}\ncontroller: {name: bsmc}\nobserver: {name: ndo}\n"
        "loop: {rate_hz: 100, realtime_priority: 0}\ntelemetry: {enabled: false}\n"
        f"log: {{dir: {tmp}}}\n"
    )
    return load_service_config(p)


def service(
    tmp: Path, vehicle: SimVehicle | None = None, **kw: Any
) -> tuple[FlightService, FakeLink]:
    clock = VirtualClock()
    # virtual time: the vehicle catches up at once after a stall (it flies on its own CPU)
    link = FakeLink(clock=clock, vehicle=vehicle, max_lag_s=math.inf, max_steps=100_000)
    svc = FlightService(
        config(tmp),
        clock=clock,
        time_scale=TICKER_SCALE,
        link=link,
        source_factory=lambda s: Px4PositionSource(s.link),
        log_path=tmp / "flight.jsonl",
        **kw,
    )
    return svc, link


def fly(
    svc: FlightService,
    during: Callable[[FlightService], Awaitable[Any]] | None = None,
    timeout_s: float = 120.0,
) -> FlightResult:
    async def go() -> FlightResult:
        side = asyncio.ensure_future(during(svc)) if during is not None else None
        try:
            return await asyncio.wait_for(svc.run(), timeout_s)
        finally:
            if side is not None:
                side.cancel()

    assert isinstance(svc.clock, VirtualClock)
    return run_virtual(go, svc.clock)


def names(res: FlightResult) -> list[str]:
    return [n for _t, n, _d in res.events]


async def until(cond: Callable[[], bool], timeout_s: float = 60.0) -> None:
    t_end = asyncio.get_running_loop().time() + timeout_s
    while not cond():
        assert asyncio.get_running_loop().time() < t_end, "timed out"
        await asyncio.sleep(0.01)


def hovering(svc: FlightService, after_s: float = 1.0) -> bool:
    r = svc.runner
    return svc.mode == Mode.FLYING and r is not None and r.phase.name == "hover" and (
        r.t_phase > after_s
    )


# --- a whole flight ---------------------------------------------------------------------------


def test_a_hover_mission_takes_off_flies_lands_and_disarms(tmp_path: Path) -> None:
    svc, link = service(tmp_path)
    res = fly(svc)
    assert res.ok and res.mission_completed and res.landed, res.reason
    assert res.reason == "mission completed" and res.took_control
    ev = names(res)
    for a, b in (("preflight", "armed"), ("armed", "flying"), ("flying", "disarmed")):
        assert ev.index(a) < ev.index(b)
    v = link.vehicle
    assert not v.armed and v.true_state.p_L[2] < 0.05
    assert svc.phase == Phase.DONE and res.setpoints_sent == link.setpoints_sent > 500


def test_a_vehicle_found_armed_is_refused_without_taking_it(tmp_path: Path) -> None:
    v = SimVehicle(VehicleConfig())
    v.command(MavCmd.COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))
    assert v.armed
    svc, link = service(tmp_path, vehicle=v)
    res = fly(svc)
    assert res.reason == "pre-flight: PX4 is already armed; refusing to take over"
    assert not res.took_control and not res.ok and link.setpoints_sent == 0
    assert svc.phase == Phase.DONE


# --- ends in the air --------------------------------------------------------------------------


def test_a_land_request_in_hover_lands_through_px4_and_exits_disarmed(tmp_path: Path) -> None:
    async def land(svc: FlightService) -> None:
        await until(lambda: hovering(svc))
        svc.request_land("ground station: land")

    svc, link = service(tmp_path)
    res = fly(svc, during=land)
    assert res.landed and not res.mission_completed and res.ok, res.reason
    ev = names(res)
    assert ev.index("land-request") < ev.index("landing") < ev.index("px4-land")
    assert ev[-1] == "disarmed" or "disarmed" in ev
    assert not link.vehicle.armed and link.vehicle.true_state.p_L[2] < 0.05


def test_a_kill_in_hover_stops_the_stream_and_the_motors(tmp_path: Path) -> None:
    seen: dict[str, Any] = {}

    async def kill(svc: FlightService) -> None:
        await until(lambda: hovering(svc))
        seen["kill"] = await svc.kill("test: kill")
        seen["sent"] = link.setpoints_sent
        seen["again"] = await svc.kill("test: kill again")  # latched: the same answer

    svc, link = service(tmp_path)
    res = fly(svc, during=kill)
    assert seen["kill"] == (True, "motors stopped (through pymavlink)")
    assert seen["again"] == seen["kill"]
    assert res.setpoints_sent == seen["sent"]  # not one setpoint after the kill
    assert res.reason == "killed" and not res.ok and res.landed
    assert svc.phase == Phase.DONE and not link.vehicle.armed


def test_px4_leaving_offboard_stops_the_stream_and_px4_lands(tmp_path: Path) -> None:
    seen: dict[str, int] = {}

    async def take_over(svc: FlightService) -> None:
        await until(lambda: hovering(svc))
        pos = Px4Mode.POSCTL
        link.vehicle.command(MavCmd.DO_SET_MODE, (1, pos.main, pos.sub, 0, 0, 0, 0))
        await until(lambda: svc.mode == Mode.PX4_LANDING)
        seen["sent"] = link.setpoints_sent

    svc, link = service(tmp_path)
    res = fly(svc, during=take_over)
    assert res.reason == "PX4 took over (POSCTL)" and res.landed, res.reason
    ev = names(res)
    assert ev.index("px4-mode") < ev.index("px4-land") < ev.index("disarmed")
    assert res.setpoints_sent == seen["sent"]


def test_a_lost_link_latches_land(tmp_path: Path) -> None:
    async def unplug(svc: FlightService) -> None:
        await until(lambda: hovering(svc))
        link.lose("read error")
        await asyncio.sleep(1.0)
        svc.done.set()  # the vehicle is out of reach: end the flight here

    svc, link = service(tmp_path)
    res = fly(svc, during=unplug)
    assert svc.land_requested == "PX4 link lost: read error"
    assert res.reason == "PX4 link lost: read error" and not res.ok
    assert "link-lost" in names(res)


def stall_in_hover(stall_s: float) -> Callable[[FlightService], Awaitable[None]]:
    """1 s into the hover the process stops for ``stall_s`` (the clock jumps, the vehicle
    flies on)."""

    async def stall(svc: FlightService) -> None:
        await until(lambda: hovering(svc, 1.0))
        assert isinstance(svc.clock, VirtualClock)
        svc.clock.t += stall_s

    return stall


def test_one_140_ms_stall_is_flown_through(tmp_path: Path) -> None:
    svc, _link = service(tmp_path)
    res = fly(svc, during=stall_in_hover(0.14))  # at least 130 ms past a deadline
    assert res.ok and res.mission_completed, res.reason
    assert res.overruns >= 12 and "safety-land" not in names(res)


def test_one_400_ms_stall_lands(tmp_path: Path) -> None:
    svc, link = service(tmp_path)
    res = fly(svc, during=stall_in_hover(0.4))
    assert res.landed and not res.mission_completed and not res.ok
    assert "the loop stalled" in res.reason and "max_stall_s 0.25 s" in res.reason, res.reason
    assert not link.vehicle.armed and abs(link.vehicle.true_state.p_L[2]) < 0.05


# --- the ground's commands (run by the operator task) --------------------------------------


def test_ground_commands_hold_then_land_and_are_refused_on_the_ground(tmp_path: Path) -> None:
    seen: dict[str, Verdict] = {}
    missions = ROOT / "mission_configs" / "missions"

    async def ground(svc: FlightService) -> None:
        on_command = command_handler(svc, missions)
        seen["early"] = await on_command(Command("hold", sender="op"))
        await until(lambda: hovering(svc))
        seen["hold"] = await on_command(Command("hold", sender="op"))
        assert svc.operator.hold is not None
        seen["bad"] = await on_command(Command("start-mission", "../x", sender="op"))
        seen["land"] = await on_command(Command("land", sender="op"))
        seen["late"] = await on_command(Command("hold", sender="op"))

    svc, _link = service(tmp_path)
    res = fly(svc, during=ground)
    assert seen["early"] == Verdict(False, "hold refused: on the ground (pre-flight, not armed)")
    assert seen["hold"].ok and seen["hold"].reason.startswith("holding at (")
    assert not seen["bad"].ok and "a plain name, no path" in seen["bad"].reason
    assert seen["land"] == Verdict(True, "landing")
    assert seen["late"] == Verdict(False, "hold refused: landing (ground station: land)")
    assert res.landed and res.ok and not res.mission_completed, res.reason
    assert "operator-hold" in names(res)


# --- signals ----------------------------------------------------------------------------------


def test_sigterm_in_flight_lands_then_exits(tmp_path: Path) -> None:
    async def term(svc: FlightService) -> None:
        await until(lambda: hovering(svc))
        os.kill(os.getpid(), signal.SIGTERM)

    svc, link = service(tmp_path, handle_signals=True)
    res = fly(svc, during=term)
    assert svc.land_requested == "SIGTERM: landing before exit"
    assert res.landed and res.ok and not res.mission_completed, res.reason
    assert not link.vehicle.armed


def test_a_second_signal_in_the_air_leaves_the_landing_to_px4(tmp_path: Path) -> None:
    async def twice(svc: FlightService) -> None:
        await until(lambda: hovering(svc))
        os.kill(os.getpid(), signal.SIGINT)
        await until(lambda: svc.mode == Mode.LANDING or svc.mode == Mode.PX4_LANDING)
        os.kill(os.getpid(), signal.SIGINT)

    svc, _link = service(tmp_path, handle_signals=True)
    res = fly(svc, during=twice)
    ev = [d for _t, n, d in res.events if n == "exit"]
    assert any(d.startswith("SIGINT") for d in ev), ev
    assert svc.phase in (Phase.PX4_LANDING, Phase.DONE)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_before_arming_exits_at_once(tmp_path: Path, sig: int) -> None:
    async def early(svc: FlightService) -> None:
        await until(lambda: svc.link.connected)
        os.kill(os.getpid(), sig)

    svc, link = service(tmp_path, handle_signals=True)
    res = fly(svc, during=early, timeout_s=30.0)
    name = signal.Signals(sig).name
    assert ("exit", f"{name} in waiting") in [(n, d) for _t, n, d in res.events]
    assert not res.took_control and link.setpoints_sent == 0 and svc.phase == Phase.DONE


# --- the pre-flight settle of the estimate (the real estimator on the fake link) --------------


def _settle(tmp: Path, fix_at: Callable[[float], Vec3 | None], timeout_s: float) -> Any:
    """Pre-flight's settle with camera fixes at 50 Hz from ``fix_at(t)`` (a position, or None:
    no fix then), t from the first fix."""
    cfg = config(tmp)
    clock = VirtualClock()
    link = FakeLink(clock=clock)
    feed = EstimatorFeed(cfg, link, clock, Recorder(clock))
    wait = Waiter(clock, lambda: False, lambda: False)

    async def go() -> tuple[Vec3, float]:
        await link.open()
        t0 = clock()

        async def feed_fixes() -> None:
            while True:
                t = clock()
                p = fix_at(t - t0)
                if p is not None:
                    feed.on_fix(t, p, t)
                await asyncio.sleep(0.02)

        task = asyncio.ensure_future(feed_fixes())
        try:
            await asyncio.sleep(0.1)
            return await settle_estimate(feed, wait, timeout_s)
        finally:
            task.cancel()
            link.close()

    return run_virtual(go, clock)


def test_preflight_waits_through_a_gap_in_the_fixes_then_starts_where_the_vehicle_is(
    tmp_path: Path,
) -> None:
    # no fix from 0.15 s to 1.1 s: the estimate is stale when the check first looks (0.6 s);
    # the check waits for the fixes to come back
    here = (0.1, 0.2, 0.0)
    p, waited = _settle(tmp_path, lambda t: None if 0.15 <= t < 1.1 else here, 3.0)
    assert math.dist(p, here) < 0.01
    assert 0.1 < waited < 3.0


def test_preflight_refuses_a_stale_or_moving_estimate_after_waiting(tmp_path: Path) -> None:
    with pytest.raises(PreflightError) as info:
        _settle(tmp_path, lambda t: (0.0, 0.0, 0.0) if t < 0.15 else None, 1.0)
    assert str(info.value) == (
        "pre-flight: estimate not converged (speed 0.00 m/s, stale True) (waited 1 s)"
    )
    moving = r"speed (0\.9|1\.0)\d m/s, stale False\) \(waited 1 s"
    with pytest.raises(PreflightError, match=moving):
        _settle(tmp_path, lambda t: (1.0 * t, 0.0, 0.0), 1.0)  # carried at 1 m/s
