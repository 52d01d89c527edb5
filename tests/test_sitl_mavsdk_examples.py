"""MAVSDK's own examples fly the simulated vehicle unchanged: the same calls (health wait, all
parameters, arm, take-off and land, offboard position / velocity / attitude, mission upload and
start) through the native ``mavsdk`` 4.x API and the classic ``mavsdk_grpc`` one, against
``offboard sitl`` in its default (PX4 SITL, GPS) mode; and against a real PX4 SITL when
OFFBOARD_PX4_SITL_URL names one (``udpin://127.0.0.1:14540``, say). Instances 45-46."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import pytest

from offboard.config.vehicle import load_vehicle
from offboard.core import model
from tests.mavsdk_examples import Drone, GrpcDrone, NativeDrone, fly_the_examples

PX4_URL = os.environ.get("OFFBOARD_PX4_SITL_URL")


@pytest.fixture(params=["sim", "px4"])
def target(request: pytest.FixtureRequest) -> Iterator[tuple[str, float, int]]:
    """(connection URL, hover thrust, instance) of a freshly started vehicle."""
    if request.param == "px4":
        if not PX4_URL:
            pytest.skip("OFFBOARD_PX4_SITL_URL is not set (no real PX4 SITL here)")
        yield PX4_URL, 0.5, 0  # SIH's quadrotor hovers at half thrust
        return
    instance = 45 if "native" in request.node.name else 46
    proc = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "sitl", "--instance", str(instance),
         "--gcs-port", "0", "--no-persist"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    vp = load_vehicle("s500")
    try:
        yield f"udpin://127.0.0.1:{14540 + instance}", model.thrust_norm_from_force(
            vp, vp.hover_thrust_n), instance
    finally:
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err


def _check(out: dict[str, Any]) -> None:
    print(f"MAVSDK examples: {out}")
    h = out["health"]
    assert h.is_global_position_ok and h.is_home_position_ok and h.is_local_position_ok
    assert h.is_armable and h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
    assert out["n_params"] >= 40 and out["has_COM_OF_LOSS_T"]
    assert abs(out["takeoff_d"] + 1.5) < 0.25
    assert out["mode_offboard"] == "OFFBOARD" and out["mode_attitude"] == "OFFBOARD"
    assert 0.5 < out["velocity_east_m"] < 1.5  # 0.5 m/s for 2 s, with the speed-up and stop
    assert -2.2 < out["attitude_d"] < -0.8
    assert out["mode_mission"] == "MISSION"
    n, e = out["mission_end_ne"]
    assert abs(n - 4.0) < 1.5 and abs(e - 3.0) < 1.5, (n, e)


async def _run(make: Any, hover_thrust: float) -> dict[str, Any]:
    drone: Drone = await make()
    out: dict[str, Any] = {}
    try:
        await asyncio.wait_for(fly_the_examples(drone, hover_thrust, out), 240.0)
    finally:
        await drone.close()
    return out


@pytest.mark.sitl
def test_mavsdk_native_examples(target: tuple[str, float, int]) -> None:
    pytest.importorskip("mavsdk.asyncio")
    url, hover, _n = target
    _check(asyncio.run(_run(lambda: NativeDrone.connect(url), hover)))


@pytest.mark.sitl
def test_mavsdk_grpc_examples(target: tuple[str, float, int]) -> None:
    pytest.importorskip("mavsdk_grpc")
    url, hover, n = target
    _check(asyncio.run(_run(lambda: GrpcDrone.connect(url, 50100 + n), hover)))
