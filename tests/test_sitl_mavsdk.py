"""The acceptance flight (issue 5) with the real MAVSDK (``mavsdk`` 4.x, the native binding: no
mavsdk_server, it connects itself with ``udpin://127.0.0.1:PORT``) against ``offboard sitl`` in
its own process at real time: connect, parameters, telemetry at requested rates, arm, take off
to 1 m, offboard attitude set-points holding a hover for 10 s (hover drift <= 5 cm with the
default PX4-style inner loop), land, auto-disarm. Instance 31."""

from __future__ import annotations

import asyncio
import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable

import pytest

from offboard.config.vehicle import load_vehicle
from offboard.core import model

mavsdk = pytest.importorskip("mavsdk.asyncio")  # the native 4.x binding (3.x: gRPC API)

INSTANCE = 31
PORT = 14540 + INSTANCE


def _start_sitl(instance: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "sitl", "--instance", str(instance),
         "--gcs-port", "0", "--no-persist", "--stats", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


async def _until(pred: Callable[[], Awaitable[bool]], timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while True:
        if await pred():
            return True
        if time.monotonic() > t_end:
            return False
        await asyncio.sleep(0.05)


async def _flight() -> dict[str, float]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

    vp = load_vehicle("s500")
    g, m = vp.gravity_m_s2, vp.mass_kg
    out: dict[str, float] = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{PORT}")
        drone = await sdk.first_autopilot(timeout_s=20.0)
        assert drone is not None
        tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)

        async def known() -> bool:
            return await tel.landed_state() != LandedState.UNKNOWN

        assert await _until(known, 5.0)
        assert await tel.flight_mode() == FlightMode.HOLD  # AUTO.LOITER at boot
        assert await tel.landed_state() == LandedState.ON_GROUND
        assert not await tel.armed()

        # the parameter protocol (PX4's bytewise INT32) through MAVSDK's param plugin
        par = ParamAsync(drone)
        assert await par.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
        await par.set_param_int("COM_OBL_RC_ACT", 4)  # Land on offboard loss: no RC here
        assert await par.get_param_int("COM_OBL_RC_ACT") == 4

        # telemetry at the requested rate (the default LOCAL_POSITION_NED is 30 Hz)
        await tel.set_rate_position_velocity_ned(100.0)
        latest: dict[str, object] = {}
        n_pv = 0

        async def follow() -> None:
            nonlocal n_pv
            async for pv in tel.subscribe_position_velocity_ned():
                latest["pv"] = pv
                n_pv += 1

        follower = asyncio.ensure_future(follow())
        await asyncio.sleep(0.5)
        n0, t0 = n_pv, time.monotonic()
        await asyncio.sleep(2.0)
        out["pv_rate_hz"] = (n_pv - n0) / (time.monotonic() - t0)

        await act.set_takeoff_altitude(1.0)
        assert await act.get_takeoff_altitude() == pytest.approx(1.0)
        await act.arm()
        await act.takeoff()
        t_end = time.monotonic() + 15.0
        while time.monotonic() < t_end:
            if await tel.flight_mode() == FlightMode.HOLD and await tel.in_air():
                break
            await asyncio.sleep(0.1)
        await asyncio.sleep(1.5)
        pv = latest["pv"]
        out["takeoff_alt_m"] = -pv.position.down_m  # type: ignore[attr-defined]

        # offboard: attitude + normalised thrust (through the motor curve), a PD position loop
        ref = pv.position  # type: ignore[attr-defined]

        def setpoint() -> Attitude:
            p = latest["pv"]
            pos, vel = p.position, p.velocity  # type: ignore[attr-defined]
            a_n = -1.2 * (pos.north_m - ref.north_m) - 1.8 * vel.north_m_s
            a_e = -1.2 * (pos.east_m - ref.east_m) - 1.8 * vel.east_m_s
            a_up = 2.0 * (pos.down_m - ref.down_m) + 2.5 * vel.down_m_s
            pitch = -math.atan2(a_n, g)
            roll = math.atan2(a_e, g)
            u1 = m * (g + a_up) / (math.cos(roll) * math.cos(pitch))
            thrust = model.thrust_norm_from_force(vp, u1)
            return Attitude(math.degrees(roll), math.degrees(pitch), 0.0, thrust)

        await off.set_attitude(setpoint())
        await off.start()
        assert await tel.flight_mode() == FlightMode.OFFBOARD
        drift = drift_xy = 0.0
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            await off.set_attitude(setpoint())
            p = latest["pv"].position  # type: ignore[attr-defined]
            d = math.dist((p.north_m, p.east_m, p.down_m), (ref.north_m, ref.east_m, ref.down_m))
            drift = max(drift, d)
            drift_xy = max(drift_xy, math.hypot(p.north_m - ref.north_m, p.east_m - ref.east_m))
            await asyncio.sleep(0.02)
        out["hover_drift_m"] = drift
        out["hover_drift_xy_m"] = drift_xy
        assert await tel.flight_mode() == FlightMode.OFFBOARD

        await act.land()

        async def disarmed() -> bool:
            return not await tel.armed()

        await _until(disarmed, 20.0)
        out["disarmed"] = float(not await tel.armed())
        out["landed_on_ground"] = float(await tel.landed_state() == LandedState.ON_GROUND)
        follower.cancel()
    return out


@pytest.mark.sitl
def test_mavsdk_flight_arm_takeoff_offboard_attitude_hover_land_disarm() -> None:
    proc = _start_sitl(INSTANCE)
    try:
        out = asyncio.run(_flight())
    finally:
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=10)
    print(f"MAVSDK flight: {out}")
    assert proc.returncode == 0, stderr
    stats = json.loads(stdout.strip().splitlines()[-1])
    assert stats["counters"]["bad_frames"] == 0
    assert out["pv_rate_hz"] > 60.0  # requested 100 Hz; the default would be 30 Hz
    assert abs(out["takeoff_alt_m"] - 1.0) < 0.1
    assert out["hover_drift_m"] <= 0.05
    assert out["disarmed"] == 1.0 and out["landed_on_ground"] == 1.0
