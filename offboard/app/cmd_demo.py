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
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app import args as checks

REPO = Path(__file__).resolve().parents[2]
DEMO_CONFIG = REPO / "mission_configs" / "flight" / "demo.yaml"
# the default with --profile px4-sih: the same pipeline, led over PX4's attitude lag
PX4SIH_CONFIG = REPO / "mission_configs" / "flight" / "demo-px4sih.yaml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        default=None,
        help="run config of the service (default: mission_configs/flight/demo.yaml; with "
        "--profile px4-sih: demo-px4sih.yaml)",
    )
    p.add_argument(
        "--out",
        type=checks.out_dir(),
        default="out/demo",
        help="directory for the log, truth and plots",
    )
    p.add_argument("--no-plot", action="store_true", help="skip the figures")
    p.add_argument("--no-gust", action="store_true", help="fly in still air")
    p.add_argument(
        "--inner",
        choices=("smc", "px4"),
        default="smc",
        help="the vehicle's attitude loop: the thesis SMC (default) or PX4's cascade",
    )
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument(
        "--profile",
        choices=("default", "px4-sih"),
        default="default",
        help="the simulated vehicle's realism profile (px4-sih: PX4 SIH's airframe, IMU and "
        "EKF-like estimate, PX4's factory attitude cascade; the gust from 0.5 m)",
    )
    p.add_argument(
        "--seed", type=checks.seed(), default=0, help="the simulated vehicle's noise seed"
    )
    p.add_argument(
        "--vehicle-priority",
        type=checks.integer(ge=0, le=99),
        default=None,
        metavar="N",
        help="SCHED_FIFO priority 1..99 of the simulated vehicle (it stands for the Pixhawk's own"
        " CPU: on a loaded machine it must not starve; 0: normal scheduling; default: 10 above"
        " the service's loop when its config raises it)",
    )
    p.add_argument(
        "--vehicles",
        type=checks.count(1, 4),
        default=1,
        metavar="N",
        help="fly N (2-4) vehicles uav1..uavN at once (instances 7.., Zenoh tcp/127.0.0.1:7457..)"
        " with ONE ground station recording all of them to OUT/fleet.mcap and plotting it; "
        "to fit two cores the fleet's services take PX4's position estimate (no virtual "
        "Kinect, no vision pipeline); each flies a 0.2 m circle around its own pad; "
        "--config does not apply (default OUT: out/demo-fleet)",
    )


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


def _load_trace(path: Path) -> dict[str, np.ndarray]:
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return {
        "t": np.array([r["t"] for r in rows]),
        "p": np.array([r["p_L"] for r in rows]),
        "armed": np.array([r["armed"] for r in rows]),
    }


def figures(log: Path, trace: dict[str, np.ndarray], from_s: float = 5.0) -> dict[str, Any]:
    """Tracking of the scored segment: the vehicle's TRUE position (interpolated at each tick's
    PX4 time) against the reference; the estimate against the truth."""
    from offboard.io.flightlog import read_flight_log
    from offboard.sim.metrics import tracking_figures

    _meta, recs = read_flight_log(log)
    t, ref, est, tp = [], [], [], []
    for r in recs:
        if r["type"] == "tick" and r.get("ctl") and r.get("scored") and "t_px4" in r:
            t.append(r["t"])
            tp.append(r["t_px4"])
            ref.append(r["ref"]["p"])
            est.append(r["state"]["p_L"])
    if not t:
        return {
            "pos_rms_m": None,
            "pos_max_m": None,
            "est_pos_rms_m": None,
            "own_pos_rms_m": None,
            "scored_s": 0.0,
        }
    T = np.asarray(t) - t[0]
    TP = np.asarray(tp)
    truth = np.stack([np.interp(TP, trace["t"], trace["p"][:, i]) for i in range(3)], axis=1)
    err = truth - np.asarray(ref)
    out = tracking_figures(T, err, from_s)
    sel = from_s <= T
    e_est = np.linalg.norm(np.asarray(est)[sel] - truth[sel], axis=1)
    out["est_pos_rms_m"] = float(np.sqrt(np.mean(e_est**2))) if len(e_est) else None
    # the service's own view: its estimate against the reference (what it can correct)
    e_own = np.linalg.norm(np.asarray(est)[sel] - np.asarray(ref)[sel], axis=1)
    out["own_pos_rms_m"] = float(np.sqrt(np.mean(e_own**2))) if len(e_own) else None
    out["scored_s"] = float(T[-1])
    out["_series"] = {"t": T, "truth": truth, "ref": np.asarray(ref), "est": np.asarray(est)}
    return out


def _plot(out_dir: Path, fig: dict[str, Any]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = fig.get("_series")
    if s is None:
        return []
    paths = []
    f, ax = plt.subplots(figsize=(5, 5))
    ax.plot(s["ref"][:, 0], s["ref"][:, 1], "k--", label="reference (eq. 3.83)")
    ax.plot(s["truth"][:, 0], s["truth"][:, 1], label="vehicle (truth)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.legend()
    ax.set_title("offboard demo: chapter-3 circle under the gust")
    p = out_dir / "demo_xy.png"
    f.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(f)
    paths.append(p)
    f, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, a in enumerate("xyz"):
        axs[i].plot(s["t"], s["truth"][:, i] - s["ref"][:, i], label="truth - ref")
        axs[i].plot(s["t"], s["est"][:, i] - s["truth"][:, i], label="estimate - truth", lw=0.8)
        axs[i].set_ylabel(f"e_{a} (m)")
    axs[0].legend(loc="upper right")
    axs[-1].set_xlabel("t in the circle (s)")
    p = out_dir / "demo_errors.png"
    f.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(f)
    paths.append(p)
    return paths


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
    simulated vehicle's SCHED_FIFO priority (0: normal scheduling; None: 10 above the service's
    loop when the config raises it). The vehicle stands for the Pixhawk and the Kinect, which
    have CPUs of their own: a browser on the dashboard or a build beside the demo must not starve
    the physics or the camera the service is tested on. Its renderer runs 5 below the service's
    loop (above the service's vision worker), so a frame render never delays a control tick.
    ``profile``: the vehicle's realism profile (``px4-sih`` flies PX4's factory cascade at
    250 Hz whatever ``inner``)."""
    import dataclasses

    from offboard import children
    from offboard.app.cmd_run import open_telemetry, source_factory
    from offboard.app.service.service import FlightService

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
    inner_rate = 500.0 if inner == "smc" else 250.0
    instance = cfg.link.target_system - 1
    cmd = [
        sys.executable,
        "-m",
        "offboard.app.service.sim_vehicle",
        "--instance",
        str(instance),
        "--trace",
        str(trace_path),
        "--camera-port",
        str(cam_port),
        f"--start={start_xy[0]:g},{start_xy[1]:g}",
        "--inner",
        inner,
        "--inner-rate",
        str(inner_rate),
        "--profile",
        profile,
        "--seed",
        str(seed),
    ]
    if gust:
        cmd.append("--gust")
    if vehicle_priority is None:
        vehicle_priority = min(cfg.realtime_priority + 10, 99) if cfg.realtime_priority else 0
    if vehicle_priority:
        cmd.append(f"--realtime-priority={vehicle_priority}")
        if cam_port:
            cmd.append(f"--camera-priority={max(cfg.realtime_priority - 5, 1)}")
    note(
        f"offboard demo: vehicle (instance {instance}, profile {profile}, "
        f"inner {inner} {inner_rate:g} Hz, "
        f"{'gust' if gust else 'still air'}), "
        + (f"Kinect on port {cam_port}" if cam_port else f"sensing {cfg.camera.source}")
    )
    # dies with this process however it dies (children.popen): no vehicle is left flying
    veh = children.popen(cmd, stdout=subprocess.PIPE, text=True, cwd=REPO)
    ground_station: Ground | None = None
    pub = session = None
    wall0 = time.monotonic()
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
    wall = time.monotonic() - wall0
    trace = _load_trace(trace_path)
    fig = figures(log_path, trace)
    series = fig.pop("_series", None)
    lat = np.asarray(svc.fix_latency) * 1e3 if svc.fix_latency else np.full(1, math.nan)
    sim_s = float(trace["t"][-1]) if len(trace["t"]) else 0.0
    metrics: dict[str, Any] = {
        "scenario": "ch3-circle-gust" if gust else cfg.mission.name,
        "profile": profile,
        "seed": seed,
        "controller": cfg.controller,
        "observer": cfg.observer,
        "rate_hz": cfg.rate_hz,
        "inner_rate_hz": inner_rate,
        "plant_rate_hz": 1000.0,
        "duration_s": sim_s,
        "simulated_s": sim_s,
        "wall_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else None,
        "sensing": "kinect" if cfg.camera.source in ("synthetic", "kinect") else cfg.camera.source,
        "pos_rms_m": fig["pos_rms_m"],
        "pos_max_m": fig["pos_max_m"],
        "est_pos_rms_m": fig["est_pos_rms_m"],
        "own_pos_rms_m": fig["own_pos_rms_m"],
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
        # the whole process while the service ran (all its threads; with the ground counter)
        "service_cpu_percent": 100.0
        * (cpu1.user + cpu1.system - cpu0.user - cpu0.system)
        / max(fly1 - fly0, 1e-9),
        "telemetry_received": dict(ground_station.counts) if ground_station is not None else {},
        "vehicle_stats": veh_stats,
        "log": str(log_path),
    }
    if plot and series is not None:
        metrics["plots"] = [str(p) for p in _plot(out_dir, {"_series": series})]
    return metrics, ground_station


def run(args: argparse.Namespace) -> int:
    if args.vehicles != 1:
        return _run_fleet(args)
    from offboard.config.errors import ConfigError
    from offboard.config.service import load_service_config

    if args.config is None:
        args.config = str(PX4SIH_CONFIG if args.profile == "px4-sih" else DEMO_CONFIG)
    try:
        cfg = load_service_config(args.config)
    except ConfigError as exc:
        print(f"offboard demo: {exc}", file=sys.stderr)
        return 2

    def say(text: str) -> None:
        if not args.json:
            print(text, file=sys.stderr)

    try:
        metrics, ground = demo_flight(
            cfg,
            Path(args.out),
            gust=not args.no_gust,
            inner=args.inner,
            plot=not args.no_plot,
            say=say,
            profile=args.profile,
            seed=args.seed,
            vehicle_priority=args.vehicle_priority,
        )
    except RuntimeError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(metrics))
    else:
        _print_table(metrics, ground)
    return 0 if metrics["landed"] else 1


def _run_fleet(args: argparse.Namespace) -> int:
    from offboard.app.demo_fleet import fly_fleet, print_table

    def say(text: str) -> None:
        if not args.json:
            print(text, file=sys.stderr)

    def stop(*_: object) -> None:
        raise SystemExit(1)  # unwinds fly_fleet: the workers and their vehicles are stopped

    signal.signal(signal.SIGTERM, stop)

    try:
        m = fly_fleet(
            args.vehicles,
            Path(args.out) if args.out != "out/demo" else Path("out/demo-fleet"),
            inner=args.inner,
            gust=not args.no_gust,
            plot=not args.no_plot,
            say=say,
        )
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
