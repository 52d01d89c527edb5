"""The virtual Kinect stamps frames on the host clock at exposure: a simulation that falls
behind the wall clock (a starved vehicle process) makes frames late, never ever older. With
simulation-time stamps the service read each frame of a 10 %-slow simulation as older than the
last, until the safety guard landed a vehicle whose camera was fine."""

from __future__ import annotations

import statistics
import time

import pytest

from offboard.core.clock import ClockMap
from offboard.core.types import State
from offboard.sim.vehicle.camera import VehicleCamera
from vision.transport import FrameClient

pytestmark = pytest.mark.sitl  # real shared memory and a loopback socket: run isolated


def _ages(host_clock: bool) -> list[float]:
    cam = VehicleCamera(rate_hz=30.0, host_clock=time.monotonic if host_clock else None)
    client = FrameClient(cam.port)
    cmap = ClockMap()
    ages: list[float] = []
    try:
        wall0 = time.monotonic()
        t_sim = 0.0
        state = State(p_L=(0.0, 0.0, 1.0))
        while time.monotonic() - wall0 < 4.0:
            t_sim = 0.9 * (time.monotonic() - wall0)  # the simulation runs 10 % slow
            cam.maybe_render(t_sim, state)
            frame = client.read(timeout_s=0.01)
            if frame is not None:
                t_rx = time.monotonic()
                ages.append(t_rx - cmap.to_local(frame.t, t_rx))
    finally:
        client.close()
        cam.close()
    return ages


def test_frames_of_a_slow_simulation_stay_fresh_on_the_host_clock() -> None:
    ages = _ages(host_clock=True)
    assert len(ages) >= 20
    # late by a render and a copy, whatever the simulation's pace: the typical age of the last
    # second is what it was at the start (a median: a machine stall delays a frame or two)
    assert statistics.median(ages[-len(ages) // 4 :]) < 0.1, ages


def test_simulation_time_stamps_age_with_the_lag() -> None:
    ages = _ages(host_clock=False)  # the reason for host stamps: 0.1 s older per second
    assert len(ages) >= 20 and statistics.median(ages[-len(ages) // 4 :]) > 0.25, ages
