"""Flight service (issue 6): loop timing and camera-to-setpoint latency.

1. *loop alone*: the 100 Hz ticker running the real control step (NDO + backstepping/SMC,
   limits, quaternion, motor curve) on a synthetic state for 20 s;
2. *full pipeline*: a hover flight of the service against the simulated vehicle process with
   its virtual Kinect at 30 Hz (frames through the shared-memory transport, blob detection,
   IMU-aided Kalman filter, ODOMETRY forwarding) and Zenoh telemetry at 100 Hz to a ground
   station: loop jitter p99, overruns, camera-frame-to-setpoint latency (frame received by the
   companion -> the setpoint of the first tick that used its fix).

The machine's load average is reported beside: the figures are for the machine as it was.
"""

from __future__ import annotations

import asyncio
import math
import os
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any

from benchmarks.rows import row
from offboard.app.service.control import ControlCore
from offboard.app.service.timing import Ticker
from offboard.core.gains import Gains
from offboard.core.safety import SafetyLimits
from offboard.core.trajectory import Ch3Circle
from offboard.core.types import State, VehicleParams

CMD = "python -m benchmarks service"
_row = partial(row, CMD)
ROOT = Path(__file__).resolve().parents[1]


def loop_alone(seconds: float = 20.0, rate_hz: float = 100.0, fifo: int = 0) -> tuple[Any, float]:
    """The ticker + control step alone; ``fifo`` > 0 runs it under SCHED_FIFO (as the service
    does with ``loop.realtime_priority``) when the OS allows it."""
    old = os.sched_getscheduler(0), os.sched_getparam(0)
    if fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo))
        except OSError:
            fifo = 0
    try:
        return _loop(seconds, rate_hz)
    finally:
        if fifo:
            os.sched_setscheduler(0, old[0], old[1])


def _loop(seconds: float, rate_hz: float) -> tuple[Any, float]:
    core = ControlCore(VehicleParams(), "bsmc", "ndo", Gains(), SafetyLimits())
    core.reset()
    traj = Ch3Circle()
    ticker = Ticker(rate_hz)
    work: list[float] = []

    async def go() -> None:
        n = int(seconds * rate_hz)
        for _ in range(n):
            k, _due = await ticker.wait_next()
            t0 = time.perf_counter()
            t = k / rate_hz
            ref = traj.at(t)
            core.step(t, 1.0 / rate_hz, State(p_L=ref.p, v_L=ref.v), ref)
            work.append(time.perf_counter() - t0)

    asyncio.run(go())
    work.sort()
    return ticker.stats(), work[int(0.99 * (len(work) - 1))]


def pipeline() -> dict[str, Any]:
    import dataclasses

    from offboard.app.cmd_demo import demo_flight
    from offboard.config.mission import load_mission
    from offboard.config.service import load_service_config

    cfg = load_service_config(ROOT / "mission_configs" / "flight" / "demo.yaml")
    cfg = dataclasses.replace(
        cfg, mission=load_mission(ROOT / "mission_configs" / "missions" / "hover.yaml")
    )
    with tempfile.TemporaryDirectory() as tmp:
        metrics, _ground = demo_flight(cfg, Path(tmp), gust=False, inner="px4", plot=False)
    return metrics


def run() -> list[dict[str, Any]]:
    load0 = os.getloadavg()[0]
    st_n, _ = loop_alone(fifo=0)
    st, work_p99 = loop_alone(fifo=50)
    m = pipeline()
    load1 = os.getloadavg()[0]
    ticks = max(int(m["ticks"]), 1)
    tel = m["telemetry_received"]
    rows = [
        _row("loop alone, normal scheduling: jitter p99", st_n.jitter_p99_s * 1e3, "ms", "<= 1 ms"),
        _row("loop alone, SCHED_FIFO 50: jitter p99 (100 Hz)", st.jitter_p99_s * 1e3, "ms",
             "<= 1 ms"),
        _row("loop alone: overruns", 100.0 * st.overrun_fraction, "%", "< 0.1 %"),
        _row("loop alone: control step p99", work_p99 * 1e3, "ms"),
        _row("pipeline (Kinect 30 Hz + telemetry 100 Hz): jitter p99",
             float(m["loop_jitter_p99_ms"]), "ms", "<= 1 ms"),
        _row("pipeline: overruns", 100.0 * int(m["overruns"]) / ticks, "%", "< 0.1 %"),
        _row("pipeline: camera-frame-to-setpoint p99", float(m["camera_to_setpoint_p99_ms"]),
             "ms", "<= 15 ms"),
        _row("pipeline: camera fixes fused", float(m["camera_fixes"]), "fixes"),
        _row("pipeline: telemetry samples at the ground station", float(sum(tel.values())),
             "samples"),
        _row("pipeline: hover flight landed", float(bool(m["landed"])), "bool"),
        _row("load average (1 min) before / after", load0, f"/ {load1:.2f}"),
    ]
    for r in rows:
        if isinstance(r["value"], float) and math.isnan(r["value"]):
            r["value"] = float("nan")
    return rows
