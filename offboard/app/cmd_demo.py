"""``offboard demo``: the whole product on one machine, on loopback.

1. the simulated PX4 vehicle in its own process (``offboard.app.service.sim_vehicle``): the S500
   under the chapter-3 gust (section 3.8, from the end of its take-off), the thesis' attitude
   SMC as its inner loop, the virtual Kinect rendering what the camera sees at 30 Hz;
2. the flight service (the very code of ``offboard run``): Kinect frames -> colour-blob
   detection -> IMU-aided Kalman filter -> NDO + backstepping/SMC at 100 Hz -> attitude and
   thrust setpoints over MAVLink, camera fixes forwarded to PX4 as ODOMETRY;
3. a ground station on Zenoh counting what the vehicle publishes, and printing its events.

It flies take-off, the chapter-3 circle (eq. 3.83) and landing, then prints the tracking table
(true position from the vehicle against the reference, t >= 5 s of the circle) and writes plots.
``--json`` prints the same object as ``offboard sim --json`` plus ``landed``,
``loop_jitter_p99_ms``, ``overruns`` and the camera-to-setpoint latency.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app import args as checks
from offboard.app.demo_figures import figures, load_trace, plot_flight
from offboard.app.service.sched import Priorities, scheduling_kept

REPO = Path(__file__).resolve().parents[2]
DEMO_CONFIG = REPO / "mission_configs" / "flight" / "demo.yaml"


# the command's options: (flags, add_argument's keywords)
_OPTIONS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("--config", {"default": str(DEMO_CONFIG), "help": "run config of the service"}),
    (
        "--out",
        {
            "type": checks.out_dir(),
            "default": "out/demo",
            "help": "directory for the log, truth and plots",
        },
    ),
    ("--no-plot", {"action": "store_true", "help": "skip the figures"}),
    ("--no-gust", {"action": "store_true", "help": "fly in still air"}),
    (
        "--inner",
        {
            "choices": ("smc", "px4"),
            "default": "smc",
            "help": "the vehicle's attitude loop: the thesis SMC (default) or PX4's cascade",
        },
    ),
    ("--json", {"action": "store_true", "help": "print the figures as one JSON object"}),
    (
        "--profile",
        {
            "choices": ("default", "px4-sih"),
            "default": "default",
            "help": "the simulated vehicle's realism profile (px4-sih: PX4 SIH's airframe, IMU "
            "and EKF-like estimate, PX4's factory attitude cascade; the gust from 0.5 m)",
        },
    ),
    ("--seed", {"type": checks.seed(), "default": 0, "help": "the simulated vehicle's noise seed"}),
    (
        "--vehicle-priority",
        {
            "type": checks.integer(ge=0, le=99),
            "default": None,
            "metavar": "N",
            "help": "SCHED_FIFO priority 1..99 of the simulated vehicle (it stands for the "
            "Pixhawk's own CPU: on a loaded machine it must not starve; 0: normal scheduling; "
            "default: 10 above the service's loop when its config raises it)",
        },
    ),
    (
        "--vehicles",
        {
            "type": checks.count(1, 4),
            "default": 1,
            "metavar": "N",
            "help": "fly N (2-4) vehicles uav1..uavN at once (instances 7.., Zenoh "
            "tcp/127.0.0.1:7457..) with ONE ground station recording all of them to "
            "OUT/fleet.mcap and plotting it; to fit two cores the fleet's services take PX4's "
            "position estimate (no virtual Kinect, no vision pipeline); each flies a 0.2 m "
            "circle around its own pad; --config does not apply (default OUT: out/demo-fleet)",
        },
    ),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    for flag, kw in _OPTIONS:
        p.add_argument(flag, **kw)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Ground:
    """A ground station on Zenoh: counts samples per stream, keeps the events."""

    def __init__(self, endpoint: str, vehicle_id: str) -> None:
        from offboard.io.zenoh_link import ground_link, open_session

        self.counts: Counter[str] = Counter()
        self.events: list[str] = []
        self.errors = 0
        self._lock = threading.Lock()
        self.session = open_session(ground_link(endpoint))
        self.session.subscribe(f"offboard/{vehicle_id}/**", self._on)

    def _on(self, key: str, payload: bytes, _enc: str) -> None:
        from offboard.io import telemetry as tm

        stream = key.rsplit("/", 1)[-1]
        try:
            msg = tm.decode(payload, stream=stream)
        except Exception:
            with self._lock:
                self.errors += 1
            return
        with self._lock:
            self.counts[stream] += 1
            if stream == "events":
                s = msg.sample
                self.events.append(f"{getattr(s, 'name', '')}: {getattr(s, 'detail', '')}")

    def close(self) -> None:
        self.session.close()


def _stop_vehicle(veh: subprocess.Popen[str]) -> dict[str, Any]:
    """SIGTERM the simulated vehicle, wait for it, and return the run statistics it prints last
    (real-time factor, lag events, internal errors; empty if it printed none)."""
    if veh.poll() is None:
        veh.send_signal(signal.SIGTERM)
    try:
        out, _err = veh.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        veh.kill()
        out, _err = veh.communicate()
    for line in reversed((out or "").splitlines()):
        if line.startswith("stats: "):
            try:
                stats: dict[str, Any] = json.loads(line[len("stats: ") :])
            except ValueError:
                break
            stats.pop("counters", None)
            return stats
    return {}


def demo_flight(
    cfg: Any,
    out_dir: Path,
    gust: bool = True,
    inner: str = "smc",
    plot: bool = True,
    say: Any = None,
    start_xy: tuple[float, float] = (0.0, 0.0),
    ground: bool = True,
    vehicle_priority: int | None = None,
    profile: str = "default",
    seed: int = 0,
) -> tuple[dict[str, Any], Ground | None]:
    """Fly ``cfg`` against a simulated vehicle process with its virtual Kinect; return the
    figures (the ``offboard sim`` JSON object plus the service's own) and the ground station.

    ``start_xy``: the vehicle's pad in the lab (m). The virtual Kinect renders only when the
    service reads it (``camera.source: synthetic``). ``ground=False``: no ground station here
    (``offboard demo --vehicles N`` runs one for the whole fleet). ``vehicle_priority``: the
    simulated vehicle's SCHED_FIFO priority (0: normal scheduling; None: the table of
    :class:`offboard.app.service.sched.Priorities`, above the service's loop when the config
    raises it, its renderer below the loop). The vehicle stands for the Pixhawk and the Kinect,
    which have CPUs of their own: a browser on the dashboard or a build beside the demo must not
    starve the physics or the camera the service is tested on. ``profile``: the vehicle's
    realism profile (``px4-sih`` flies PX4's factory cascade at 250 Hz whatever ``inner``)."""
    import dataclasses

    from offboard import children

    def note(text: str) -> None:
        if say is not None:
            say(text)

    out_dir.mkdir(parents=True, exist_ok=True)
    cam_port = _free_port() if cfg.camera.source == "synthetic" else 0
    cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, frame_port=cam_port))
    trace_path = out_dir / "truth.jsonl"
    log_path = out_dir / "flight.jsonl"
    if profile == "px4-sih":
        inner = "px4"
    veh = VehicleArgs(cfg.link.target_system - 1, cam_port, start_xy, inner, profile, seed, gust)
    note(
        f"offboard demo: vehicle (instance {veh.instance}, profile {profile}, "
        f"inner {inner} {veh.inner_rate:g} Hz, "
        f"{'gust' if gust else 'still air'}), "
        + (f"Kinect on port {cam_port}" if cam_port else f"sensing {cfg.camera.source}")
    )
    cmd = veh.command(trace_path, cfg.realtime_priority, vehicle_priority)
    # dies with this process however it dies (children.popen): no vehicle is left flying
    proc = children.popen(cmd, stdout=subprocess.PIPE, text=True, cwd=REPO)
    wall0 = time.monotonic()
    flown = _fly(cfg, proc, log_path, ground, note)
    wall = time.monotonic() - wall0
    trace = load_trace(trace_path)
    fig = figures(log_path, trace)
    series = fig.pop("_series", None)
    metrics: dict[str, Any] = {
        "scenario": "ch3-circle-gust" if gust else cfg.mission.name,
        "profile": profile,
        "seed": seed,
        "inner_rate_hz": veh.inner_rate,
        **_metrics(cfg, flown, trace, fig, wall),
        "log": str(log_path),
    }
    if plot and series is not None:
        metrics["plots"] = [str(p) for p in plot_flight(out_dir, {"_series": series})]
    return metrics, flown.ground


@dataclass(frozen=True, slots=True)
class VehicleArgs:
    """The simulated vehicle process of one demo flight."""

    instance: int
    cam_port: int
    start_xy: tuple[float, float]
    inner: str
    profile: str
    seed: int
    gust: bool

    @property
    def inner_rate(self) -> float:
        return 500.0 if self.inner == "smc" else 250.0

    def command(self, trace: Path, loop_priority: int, priority: int | None) -> list[str]:
        """Its command line; ``priority`` None: the vehicle's and its renderer's from the
        loop's (:class:`Priorities`), else the vehicle's as given (0: normal scheduling)."""
        plan = Priorities(loop_priority)
        cmd = [
            sys.executable,
            "-m",
            "offboard.app.service.sim_vehicle",
            *("--instance", str(self.instance), "--trace", str(trace)),
            *("--camera-port", str(self.cam_port)),
            f"--start={self.start_xy[0]:g},{self.start_xy[1]:g}",
            *("--inner", self.inner, "--inner-rate", str(self.inner_rate)),
            *("--profile", self.profile, "--seed", str(self.seed)),
        ]
        if self.gust:
            cmd.append("--gust")
        vehicle = plan.vehicle if priority is None else priority
        if vehicle:
            cmd.append(f"--realtime-priority={vehicle}")
            if self.cam_port:
                cmd.append(f"--camera-priority={plan.camera or 1}")
        return cmd


@dataclass(slots=True)
class _Flown:
    """What one service run against the vehicle process left."""

    res: Any
    svc: Any
    ground: Ground | None
    cpu_percent: float
    vehicle_stats: dict[str, Any]


def _fly(cfg: Any, veh: subprocess.Popen[str], log_path: Path, ground: bool, note: Any) -> _Flown:
    """Run the flight service (the very code of ``offboard run``) against ``veh`` once it says
    ready, with telemetry and a ground station when the config publishes; stop the vehicle."""
    from offboard.app.cmd_run import open_telemetry, source_factory
    from offboard.app.service.service import FlightService

    ground_station: Ground | None = None
    pub = session = None
    try:
        assert veh.stdout is not None
        if veh.stdout.readline().strip() != "ready":
            raise RuntimeError("offboard demo: the simulated vehicle did not start")
        if cfg.telemetry.enabled:
            session, pub = open_telemetry(cfg)
            if ground:
                ground_station = Ground(cfg.telemetry.endpoint, cfg.vehicle_id)
        svc = FlightService(
            cfg,
            source_factory=source_factory(cfg),
            log_path=log_path,
            telemetry=pub,
            preflight_timeout_s=30.0,
            restart_marker=False,  # the simulated vehicle is new every time: never a restart
        )
        note(
            f"offboard demo: flying {cfg.mission.name} ({cfg.controller} + {cfg.observer}, "
            f"{cfg.rate_hz:g} Hz) ..."
        )
        cpu0, fly0 = os.times(), time.monotonic()
        with scheduling_kept():  # called in-process too (a fleet worker, a benchmark)
            res = asyncio.run(svc.run())
        cpu1, fly1 = os.times(), time.monotonic()
    finally:
        if pub is not None:
            pub.close()
        veh_stats = _stop_vehicle(veh)
        if ground_station is not None:
            time.sleep(0.3)
            ground_station.close()
        if session is not None:
            session.close()
    # the whole process while the service ran (all its threads; with the ground counter)
    cpu = 100.0 * (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / max(fly1 - fly0, 1e-9)
    return _Flown(res, svc, ground_station, cpu, veh_stats)


def _metrics(
    cfg: Any, flown: _Flown, trace: dict[str, np.ndarray], fig: dict[str, Any], wall: float
) -> dict[str, Any]:
    """The ``offboard sim`` JSON object's figures of one demo flight, plus the service's own."""
    res, svc = flown.res, flown.svc
    lat = np.asarray(svc.fix_latency) * 1e3 if svc.fix_latency else np.full(1, math.nan)
    sim_s = float(trace["t"][-1]) if len(trace["t"]) else 0.0
    gs = flown.ground
    return {
        "controller": cfg.controller,
        "observer": cfg.observer,
        "rate_hz": cfg.rate_hz,
        "plant_rate_hz": 1000.0,
        "duration_s": sim_s,
        "simulated_s": sim_s,
        "wall_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else None,
        "sensing": "kinect" if cfg.camera.source in ("synthetic", "kinect") else cfg.camera.source,
        **{k: fig[k] for k in ("pos_rms_m", "pos_max_m", "est_pos_rms_m", "own_pos_rms_m")},
        "diverged": False,
        "landed": bool(res.landed and len(trace["armed"]) and not trace["armed"][-1]),
        "mission_completed": res.mission_completed,
        "reason": res.reason,
        "loop_jitter_p99_ms": res.jitter_p99_ms,
        "loop_jitter_max_ms": res.jitter_max_ms,
        "overruns": res.overruns,
        "ticks": res.ticks,
        "camera_to_setpoint_p99_ms": float(np.percentile(lat, 99)),
        "camera_to_setpoint_p50_ms": float(np.percentile(lat, 50)),
        "camera_fixes": len(svc.fix_latency),
        "service_cpu_percent": flown.cpu_percent,
        "telemetry_received": dict(gs.counts) if gs is not None else {},
        "vehicle_stats": flown.vehicle_stats,
    }


def run(args: argparse.Namespace) -> int:
    if args.vehicles != 1:
        return _run_fleet(args)
    from offboard.config.errors import ConfigError
    from offboard.config.service import load_service_config

    try:
        cfg = load_service_config(args.config)
    except ConfigError as exc:
        print(f"offboard demo: {exc}", file=sys.stderr)
        return 2

    opts = {"profile": args.profile, "seed": args.seed, "vehicle_priority": args.vehicle_priority}
    try:
        metrics, ground = demo_flight(cfg, Path(args.out), **_common(args), **opts)
    except RuntimeError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(metrics))
    else:
        _print_table(metrics, ground)
    return 0 if metrics["landed"] else 1


def _common(args: argparse.Namespace) -> dict[str, Any]:
    """The options one vehicle and the fleet share, and the progress notes (not with --json)."""

    def say(text: str) -> None:
        if not args.json:
            print(text, file=sys.stderr)

    return {"gust": not args.no_gust, "inner": args.inner, "plot": not args.no_plot, "say": say}


def _run_fleet(args: argparse.Namespace) -> int:
    from offboard.app.demo_fleet import fly_fleet, print_table

    def stop(*_: object) -> None:
        raise SystemExit(1)  # unwinds fly_fleet: the workers and their vehicles are stopped

    signal.signal(signal.SIGTERM, stop)

    try:
        out = Path(args.out) if args.out != "out/demo" else Path("out/demo-fleet")
        m = fly_fleet(args.vehicles, out, **_common(args))
    except (RuntimeError, ValueError) as exc:
        print(str(exc), file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(m))
    else:
        print_table(m)
    ok = m["all_landed"] and m["ground_vehicles"] == sorted(m["vehicles"])
    return 0 if ok else 1


def _print_table(m: dict[str, Any], ground: Ground | None) -> None:
    def fmt(v: Any) -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4f}"

    print(
        f"\noffboard demo: {m['scenario']}  ({m['controller']} + {m['observer']}, "
        f"{m['rate_hz']:g} Hz, sensing {m['sensing']})"
    )
    print(f"{'':14}{'x':>9}{'y':>9}{'z':>9}{'norm':>9}")
    for key in ("pos_rms_m", "pos_max_m"):
        d = m[key] or {}
        print(f"{key:14}" + "".join(f"{fmt(d.get(a)):>9}" for a in ("x", "y", "z", "norm")))
    print(f"{'est_pos_rms_m':14}{fmt(m['est_pos_rms_m']):>9}")
    print(f"landed {m['landed']}  mission completed {m['mission_completed']} ({m['reason']})")
    print(
        f"loop: {m['ticks']} ticks, jitter p99 {m['loop_jitter_p99_ms']:.3f} ms, "
        f"overruns {m['overruns']}; camera->setpoint p99 {m['camera_to_setpoint_p99_ms']:.1f} ms "
        f"over {m['camera_fixes']} fixes"
    )
    if ground is not None:
        print(f"ground station received: {dict(ground.counts)}")
        for e in ground.events[-12:]:
            print(f"  event {e}")
    for p in m.get("plots", []):
        print(f"wrote {p}")
