"""``offboard run --config FILE``: the flight service on the companion computer.

The config is validated before anything starts (a bad file prints ``FILE: KEY: RULE`` and exits
2). Exit codes: 0 landed (mission completed or landed on request), 1 landed after an abort or a
failsafe, 2 bad config (also a mission outside the fence), 3 pre-flight failed (nothing armed by
this process: also a vehicle found armed, a restart after an unfinished flight), 4 still armed at
exit. See docs/operations/safety.md.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as _dt
import json
import logging
import sys
from pathlib import Path
from typing import Any

from offboard.app import args as checks
from offboard.app.service.service import FlightResult, FlightService
from offboard.app.service.sources import Px4PositionSource, VisionBridge
from offboard.config.errors import ConfigError
from offboard.config.service import ServiceConfig, load_service_config


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="run config (mission_configs/flight/*.yaml)")
    p.add_argument("--mission", help="override the config's mission file")
    p.add_argument("--link", help="override link.url (e.g. udpin://127.0.0.1:14540)")
    p.add_argument(
        "--frame-port", type=checks.port(allow_zero=False), help="override camera.frame_port"
    )
    p.add_argument(
        "--log", type=checks.out_file(), help="flight log path (default: LOG_DIR/<UTC time>.jsonl)"
    )
    p.add_argument(
        "--log-dir",
        type=checks.out_dir(),
        help="override log.dir (the systemd unit: /var/lib/offboard/flights)",
    )
    p.add_argument("--no-telemetry", action="store_true", help="do not open a Zenoh session")
    p.add_argument("--json", action="store_true", help="print the flight result as JSON")
    timeout, scale = checks.real(gt=0.0, le=3600.0, unit="s"), checks.real(gt=0.0, le=100.0)
    p.add_argument("--preflight-timeout", type=timeout, default=15.0, help="s (default 15)")
    p.add_argument("--time-scale", type=scale, default=1.0,
                   help="simulated vehicles only: the vehicle runs this many times real time")
    p.add_argument("-v", "--verbose", action="store_true")


def load(args: argparse.Namespace) -> ServiceConfig:
    import dataclasses

    from offboard.config.links import LinkError, parse_url
    from offboard.config.mission import load_mission
    from offboard.core.mission import mission_fence_error

    cfg = load_service_config(args.config)
    if args.mission:
        cfg = dataclasses.replace(
            cfg, mission=load_mission(args.mission), mission_path=Path(args.mission)
        )
        out = mission_fence_error(cfg.mission, cfg.safety)
        if out is not None:
            raise ConfigError(args.mission, "", out)
    if args.link:
        try:
            parse_url(args.link)
        except LinkError as exc:
            raise ConfigError("--link", "", str(exc)) from None
        cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, url=args.link))
    if args.log_dir:
        cfg = dataclasses.replace(cfg, log_dir=Path(args.log_dir))
    if args.frame_port:
        cfg = dataclasses.replace(
            cfg, camera=dataclasses.replace(cfg.camera, frame_port=args.frame_port)
        )
    return cfg


def source_factory(cfg: ServiceConfig) -> Any:
    """The position-fix source named by ``camera.source``."""
    src = cfg.camera.source
    if src == "none":
        return None
    if src == "px4":
        return lambda svc: Px4PositionSource(svc.link)
    if src == "zenoh":
        from offboard.io.mocap import mocap_source

        return lambda svc: mocap_source(cfg.camera, svc)

    def make(svc: FlightService) -> Any:
        from vision.camera import load_extrinsic, load_rig
        from vision.detect import MarkerTracker

        if src == "kinect":
            from vision.live import LiveKinect

            frames_src: Any = LiveKinect()
        else:
            from vision.transport import FrameClient

            frames_src = FrameClient(cfg.camera.frame_port)
        ext = load_extrinsic(cfg.camera.calibration) if cfg.camera.calibration else load_extrinsic()
        tracker = MarkerTracker(load_rig(), ext.T_LC)

        def predict(t: float) -> Any:
            if not svc.feed.ready:
                return None
            return svc.feed.estimator.estimate(t)[0]

        return VisionBridge(
            frames_src,
            tracker,
            clock=svc.clock,
            latency_s=cfg.camera.latency_s,
            predict=predict,
            rt_priority=max(cfg.realtime_priority - 10, 0),  # below the control loop
        )

    return make


def open_telemetry(cfg: ServiceConfig) -> tuple[Any, Any]:
    """(session, publisher) or (None, None) when telemetry is off."""
    if not cfg.telemetry.enabled:
        return None, None
    from offboard.io.telemetry_pub import StreamRates, TelemetryPublisher
    from offboard.io.zenoh_link import ZenohAuth, open_session, service_link

    auth = ZenohAuth.from_file(cfg.commands.credentials) if cfg.commands.credentials else None
    session = open_session(service_link(cfg.telemetry.endpoint, auth=auth))
    pub = TelemetryPublisher(session, cfg.vehicle_id, StreamRates(state_hz=cfg.telemetry.rate_hz))
    # SCHED_FIFO below the loop's (and the vision worker's) when the loop runs real-time
    pub.start(priority=max(cfg.realtime_priority - 20, 1) if cfg.realtime_priority > 0 else 0)
    return session, pub


async def fly(cfg: ServiceConfig, args: argparse.Namespace) -> FlightResult:
    session, pub = (None, None) if args.no_telemetry else open_telemetry(cfg)
    log_path = (
        Path(args.log)
        if args.log
        else cfg.log_dir / (_dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ") + ".jsonl")
    )
    svc = FlightService(
        cfg,
        source_factory=source_factory(cfg),
        log_path=log_path,
        telemetry=pub,
        preflight_timeout_s=args.preflight_timeout,
        handle_signals=True,
    )
    server = None
    try:
        if session is not None and cfg.commands.enabled:
            from offboard.app.service.ground_commands import command_handler
            from offboard.io.commands import CommandServer

            # land, abort-mission (= land), hold, start-mission NAME (NAME.yaml next to the
            # config's mission file), kill: see offboard/app/service/ground_commands.py
            on_command = command_handler(svc, cfg.mission_path.parent)
            server = CommandServer(
                session,
                cfg.vehicle_id,
                on_command,
                loop=asyncio.get_running_loop(),
                on_event=pub.event if pub is not None else None,
            )
            server.start()
        return await svc.run()
    finally:
        if server is not None:
            server.close()
        if pub is not None:
            pub.close()
        if session is not None:
            session.close()


def _frame_server_missing(cfg: ServiceConfig) -> str:
    """``camera.source: synthetic`` reads frames from a frame server (``offboard sitl --camera``):
    ask it once before any link opens; the reason it cannot serve, or ''."""
    if cfg.camera.source != "synthetic":
        return ""
    from vision.transport import FrameClient, TransportError

    try:
        FrameClient(cfg.camera.frame_port).close()
    except TransportError as exc:
        return f"{exc} (camera.source synthetic needs offboard sitl --camera running)"
    return ""


def exit_code(res: FlightResult) -> int:
    refused = res.reason.startswith(("pre-flight", "OFFBOARD", "arming"))
    if refused and not res.took_control:  # never armed it (also: found it armed, a restart)
        return 3
    if not res.landed:
        return 4
    if refused:
        return 3
    return 0 if res.ok else 1


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(message)s",
    )
    try:
        cfg = load(args)
    except ConfigError as exc:
        print(f"offboard run: {exc}", file=sys.stderr)
        return 2
    missing = _frame_server_missing(cfg)
    if missing:
        return checks.fail("offboard run", "camera.frame_port", missing)
    res = asyncio.run(fly(cfg, args))
    summary = {
        "ok": res.ok,
        "reason": res.reason,
        "landed": res.landed,
        "mission_completed": res.mission_completed,
        "ticks": res.ticks,
        "overruns": res.overruns,
        "loop_jitter_p99_ms": res.jitter_p99_ms,
        "setpoints_sent": res.setpoints_sent,
        "log": str(res.log_path),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"{k:>18}: {v}")
    return exit_code(res)
