"""The SITL test facade: a simulated vehicle (``offboard.sim.vehicle``) on loopback, a run config
pointing at it, and the flight service in this process, with acceptance radii and timeouts
(STYLE: PX4's mavsdk_tests). Instances 40-59 belong to these tests (ports 14580/14540 + N).

Set ``OFFBOARD_PX4_SITL_URL`` (e.g. ``udpin://0.0.0.0:14540``) to fly the same tests against a
real PX4 SITL instead of the simulated vehicle.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from offboard.app.service.service import FlightResult, FlightService
from offboard.app.service.sources import Px4PositionSource
from offboard.config.service import ServiceConfig, load_service_config

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "mission_configs" / "missions"
REAL_PX4 = os.environ.get("OFFBOARD_PX4_SITL_URL")
SPEED = float(os.environ.get("OFFBOARD_SITL_SPEED", "2.0"))


def run_config(tmp: Path, mission: str | Path, instance: int, **safety: Any) -> ServiceConfig:
    """A run config for instance N on loopback, camera = PX4's position (fast), no telemetry."""
    mission_path = Path(mission) if Path(mission).is_absolute() else MISSIONS / f"{mission}.yaml"
    port = 14540 + instance
    url = REAL_PX4 or f"udpin://127.0.0.1:{port}"
    text = f"""schema: offboard.service/1
vehicle_id: sitl-{instance}
vehicle: {ROOT / 'mission_configs' / 'vehicles' / 's500.yaml'}
gains: {ROOT / 'mission_configs' / 'gains' / 'thesis.yaml'}
link: {{url: "{url}", target_system: {1 if REAL_PX4 else 1 + instance}, vision_message: none}}
camera: {{source: px4}}
controller: {{name: bsmc}}
observer: {{name: ndo}}
loop: {{rate_hz: 100}}
mission: {mission_path}
telemetry: {{enabled: false}}
log: {{dir: {tmp}}}
"""
    if safety:
        text += "safety: {" + ", ".join(f"{k}: {v}" for k, v in safety.items()) + "}\n"
    p = tmp / f"run-{instance}.yaml"
    p.write_text(text)
    return load_service_config(p)


@contextmanager
def vehicle(instance: int, speed: float = SPEED, **cfg: Any) -> Iterator[Any]:
    """A simulated vehicle paced at ``speed`` x real time (nothing when flying real PX4)."""
    if REAL_PX4:
        yield None
        return
    from offboard.io.mavlink_vehicle import EndpointConfig
    from offboard.sim.vehicle.runner import start_vehicle
    from offboard.sim.vehicle.vehicle import VehicleConfig

    vc = VehicleConfig(**cfg)
    h = start_vehicle(vc, EndpointConfig(instance=instance, gcs_port=0), speed=speed)
    try:
        yield h
    finally:
        h.stop()


def make_service(cfg: ServiceConfig, tmp: Path, speed: float = SPEED, **kw: Any) -> FlightService:
    return FlightService(
        cfg,
        source_factory=lambda svc: Px4PositionSource(svc.link),
        time_scale=1.0 if REAL_PX4 else speed,
        log_path=tmp / f"{cfg.mission.name}.jsonl",
        **kw,
    )


def fly(svc: FlightService, during: Callable[[FlightService], Any] | None = None,
        timeout_s: float = 240.0) -> FlightResult:
    """Run the service to the end (``during`` runs alongside as a coroutine on the same loop)."""

    async def go() -> FlightResult:
        if during is None:
            return await asyncio.wait_for(svc.run(), timeout_s)
        task = asyncio.ensure_future(svc.run())
        side = asyncio.ensure_future(during(svc))
        try:
            return await asyncio.wait_for(task, timeout_s)
        finally:
            side.cancel()

    return asyncio.run(go())


def names(res: FlightResult) -> list[str]:
    return [n for _t, n, _d in res.events]


def truth_z(h: Any) -> float:
    return float(h.vehicle.true_state.p_L[2]) if h is not None else math.nan


def replace_safety(cfg: ServiceConfig, **kw: Any) -> ServiceConfig:
    return dataclasses.replace(cfg, safety=dataclasses.replace(cfg.safety, **kw))
