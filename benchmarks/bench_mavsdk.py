"""MAVSDK in the flight service (issue 6, ``link.mavsdk``): what it costs and how fast the kill is.

Short flights of the service against the simulated vehicle process (real UDP on loopback,
instance 57, real time): take off, hover half a second, then the ground station's ``kill``
(``FlightService.kill``), with ``link.mavsdk: on`` and ``off``, ``N`` flights each. Per backend
(medians): the service process's CPU (all its threads, MAVSDK's included) as % of one core
over the flight, loop jitter p99 and overruns, and the kill latency from the request to PX4's
heartbeat reporting disarmed (the motors are off from the vehicle's handling of the command;
the heartbeat is how the companion learns it). The load average is reported beside: the
figures are for the machine as it was.
"""

from __future__ import annotations

import asyncio
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

CMD = "python -m benchmarks mavsdk"
INSTANCE = 57
N = 4


def flight(tmp: Path, mode: str) -> dict[str, float]:
    from offboard.app.service.service import FlightService
    from offboard.config.service import load_service_config
    from sitl_tests.harness import fly, make_service, run_config, vehicle

    cfg = run_config(tmp, "hover", INSTANCE)
    cfg.path.write_text(
        cfg.path.read_text().replace(
            "vision_message: none}", f"vision_message: none, mavsdk: '{mode}'}}"
        )
    )
    cfg = load_service_config(cfg.path)
    out: dict[str, float] = {}

    async def kill_in_hover(svc: FlightService) -> None:
        while not (  # noqa: ASYNC110 (polling the service)
            svc.runner is not None and svc.runner.phase.name == "hover" and svc.runner.t_phase > 0.5
        ):
            await asyncio.sleep(0.01)
        t0 = time.monotonic()
        task = asyncio.ensure_future(svc.kill("benchmark"))
        while svc.armed():  # noqa: ASYNC110
            await asyncio.sleep(0.001)
        out["kill_to_disarmed_ms"] = (time.monotonic() - t0) * 1e3
        ok, _how = await task
        out["kill_ok"] = float(ok)

    with vehicle(INSTANCE, tmp):
        svc = make_service(cfg, tmp)
        c0, w0 = time.process_time(), time.monotonic()
        res = fly(svc, during=kill_in_hover)
        out["cpu_pct"] = 100.0 * (time.process_time() - c0) / (time.monotonic() - w0)
    out["jitter_p99_ms"] = res.jitter_p99_ms
    out["overruns"] = float(res.overruns)
    return out


def run() -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    load = os.getloadavg()[0]
    runs: dict[str, list[dict[str, float]]] = {"on": [], "off": []}
    for i in range(N):  # interleaved, so a change of load hits both alike
        for mode in runs:
            with tempfile.TemporaryDirectory() as d:
                runs[mode].append(flight(Path(d), mode))
            print(f"   mavsdk {mode} run {i}: {runs[mode][-1]}", flush=True)
    for mode, rs in runs.items():
        via = "mavsdk" if mode == "on" else "pymavlink"

        def med(key: str, rs: list[dict[str, float]] = rs) -> float:
            return statistics.median(r[key] for r in rs)

        rows += [
            {
                "name": f"service CPU, actions via {via} (median of {N}, load {load:.1f})",
                "value": med("cpu_pct"),
                "unit": "% of a core",
                "command": CMD,
            },
            {
                "name": f"kill -> PX4 reports disarmed, via {via} (median of {N})",
                "value": med("kill_to_disarmed_ms"),
                "unit": "ms",
                "command": CMD,
            },
            {
                "name": f"loop jitter p99, actions via {via} (median of {N})",
                "value": med("jitter_p99_ms"),
                "unit": "ms",
                "budget": "<= 1 ms",
                "command": CMD,
            },
            {
                "name": f"overruns, actions via {via} (median of {N})",
                "value": med("overruns"),
                "unit": "ticks",
                "command": CMD,
            },
        ]
    return rows
