"""The SITL test facade: a simulated vehicle (``offboard.sim.vehicle``) on loopback, a run config
pointing at it, and the flight service in this process, with acceptance radii and timeouts
(STYLE: PX4's mavsdk_tests). Instances 40-59 belong to these tests (ports 14580/14540 + N).

Set ``OFFBOARD_PX4_SITL_URL`` (e.g. ``udpin://0.0.0.0:14540``) to fly the same tests against a
real PX4 SITL instead of the simulated vehicle.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from offboard import children
from offboard.app.service.sched import Priorities
from offboard.app.service.service import FlightResult, FlightService
from offboard.app.service.sources import Px4PositionSource
from offboard.config.service import ServiceConfig, load_service_config

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MISSIONS = ROOT / "mission_configs" / "missions"
REAL_PX4 = os.environ.get("OFFBOARD_PX4_SITL_URL")
SPEED = float(os.environ.get("OFFBOARD_SITL_SPEED", "1.0"))  # real time: honest timing
# the simulated vehicle's realism profile for every test (px4-sih: PX4 SIH's airframe, IMU,
# EKF-like drifting estimate and factory attitude cascade)
PROFILE = os.environ.get("OFFBOARD_SITL_PROFILE", "default")
# the service's loop priority in every run config, and the simulated vehicle's above it: the
# vehicle stands for the Pixhawk, which has a CPU of its own (a busy machine starving the
# physics would test the machine, not the service)
PRIORITIES = Priorities(50)


def run_config(tmp: Path, mission: str | Path, instance: int, **safety: Any) -> ServiceConfig:
    """A run config for instance N on loopback, camera = PX4's position (fast), no telemetry."""
    if Path(mission).is_absolute():
        mission_path = Path(mission)
    elif (HERE / "missions" / f"{mission}.yaml").exists():
        mission_path = HERE / "missions" / f"{mission}.yaml"  # the tests' shorter versions
    else:
        mission_path = MISSIONS / f"{mission}.yaml"
    port = 14540 + instance
    url = REAL_PX4 or f"udpin://127.0.0.1:{port}"
    text = f"""schema: offboard.service/1
vehicle_id: sitl-{instance}
vehicle: {ROOT / "mission_configs" / "vehicles" / "s500.yaml"}
gains: {ROOT / "mission_configs" / "gains" / "thesis.yaml"}
link: {{url: "{url}", target_system: {1 if REAL_PX4 else 1 + instance}, vision_message: none}}
camera: {{source: px4}}
controller: {{name: bsmc}}
observer: {{name: ndo}}
loop: {{rate_hz: 100, realtime_priority: {PRIORITIES.loop}}}
mission: {mission_path}
telemetry: {{enabled: false}}
log: {{dir: {tmp}}}
"""
    text += "safety: {" + ", ".join(f"{k}: {v}" for k, v in safety.items()) + "}\n"
    p = tmp / f"run-{instance}.yaml"
    p.write_text(text)
    return load_service_config(p)


class Vehicle:
    """A simulated vehicle process (``offboard.app.service.sim_vehicle``) and its truth trace."""

    def __init__(
        self,
        instance: int,
        speed: float,
        trace: Path,
        gust: bool,
        camera_port: int,
        inner: str = "px4",
        inner_rate_hz: float = 250.0,
        gcs_port: int = 0,
        profile: str = PROFILE,
        extra: tuple[str, ...] = (),
        truth_port: int = 0,
        realtime_priority: int = 0,
    ) -> None:
        cmd = [
            sys.executable,
            "-m",
            "offboard.app.service.sim_vehicle",
            "--instance",
            str(instance),
            "--speed",
            str(speed),
            "--trace",
            str(trace),
        ]
        if gust:
            cmd.append("--gust")
        cmd += ["--inner", inner, "--inner-rate", str(inner_rate_hz), "--gcs-port", str(gcs_port)]
        cmd += ["--profile", profile, "--log-requests"]
        if camera_port:
            cmd += ["--camera-port", str(camera_port)]
        if truth_port:
            cmd += ["--truth-port", str(truth_port)]  # the true pose for a mocap replay
        if realtime_priority:
            cmd += ["--realtime-priority", str(realtime_priority)]
        cmd += list(extra)
        self.trace_path = trace
        self.proc = children.popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if line.strip() != "ready":
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise RuntimeError(f"vehicle instance {instance} did not start: {line!r} {err}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def _records(self) -> list[dict[str, Any]]:
        out = []
        for line in self.trace_path.read_text().splitlines():
            with contextlib.suppress(json.JSONDecodeError):  # a last line cut by a kill
                out.append(json.loads(line))
        return out

    def trace(self) -> list[dict[str, Any]]:
        """Truth samples (simulated time); read after :meth:`stop`."""
        return [r for r in self._records() if "p_L" in r]

    def requests(self) -> list[dict[str, Any]]:
        """Commands and parameter requests the vehicle received, with their sender
        (``src`` = [system, component]); read after :meth:`stop`."""
        return [r for r in self._records() if "req" in r]

    def final(self) -> dict[str, Any]:
        return self.trace()[-1]


@contextmanager
def vehicle(
    instance: int,
    tmp: Path,
    speed: float = SPEED,
    gust: bool = False,
    camera_port: int = 0,
    inner: str = "px4",
    inner_rate_hz: float = 250.0,
    gcs_port: int = 0,
    profile: str = PROFILE,
    extra: tuple[str, ...] = (),
    truth_port: int = 0,
    realtime_priority: int = PRIORITIES.vehicle,
) -> Iterator[Vehicle | None]:
    """A simulated vehicle paced at ``speed`` x real time (None when flying real PX4);
    ``profile``: its realism profile (default: ``OFFBOARD_SITL_PROFILE`` or "default");
    ``extra``: more ``sim_vehicle`` arguments (``--param``, ``--start``)."""
    if REAL_PX4:
        yield None
        return
    v = Vehicle(
        instance,
        speed,
        tmp / f"truth-{instance}.jsonl",
        gust,
        camera_port,
        inner,
        inner_rate_hz,
        gcs_port,
        profile,
        extra,
        truth_port,
        realtime_priority,
    )
    try:
        yield v
    finally:
        v.stop()


def make_service(cfg: ServiceConfig, tmp: Path, speed: float = SPEED, **kw: Any) -> FlightService:
    return FlightService(
        cfg,
        source_factory=lambda svc: Px4PositionSource(svc.link),
        time_scale=1.0 if REAL_PX4 else speed,
        log_path=tmp / f"{cfg.mission.name}.jsonl",
        **kw,
    )


def fly(
    svc: FlightService,
    during: Callable[[FlightService], Any] | None = None,
    timeout_s: float = 240.0,
) -> FlightResult:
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


def start_run(
    cfg_path: Path, log: Path, *extra: str, speed: float | None = None
) -> subprocess.Popen[str]:
    """``offboard run --config CFG --json --log LOG --time-scale S`` (+ ``extra``) as a process
    with piped text output; ``speed`` defaults to real time against a real PX4, else SPEED."""
    scale = speed if speed is not None else (1.0 if REAL_PX4 else SPEED)
    cmd = [sys.executable, "-m", "offboard.app.cli", "run", "--config", str(cfg_path), "--json"]
    cmd += ["--log", str(log), "--time-scale", str(scale), *extra]
    return children.popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )


def names(res: FlightResult) -> list[str]:
    return [n for _t, n, _d in res.events]


def replace_safety(cfg: ServiceConfig, **kw: Any) -> ServiceConfig:
    return dataclasses.replace(cfg, safety=dataclasses.replace(cfg.safety, **kw))
