"""``offboard sitl``: the simulated PX4 vehicle (issue 5) speaking MAVLink 2 over UDP like PX4
SITL: sends to 14540 + instance (offboard API) and to 14550 (ground station), boots disarmed in
AUTO.LOITER. Exits cleanly on SIGINT/SIGTERM and prints its figures (JSON) with ``--stats``."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import Any

from offboard.app import args as checks


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"{what}: expected {n} comma-separated numbers") from None
    if len(vals) != n:
        raise ValueError(f"{what}: expected {n} numbers, got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what}: expected {n} finite numbers, got {text!r}")
    return vals


MAX_INSTANCE = 65535 - 18570  # the highest port an instance binds is 18570 + N


def add_arguments(p: argparse.ArgumentParser) -> None:
    _add_vehicle(p)
    _add_link(p)
    _add_faults(p)
    _add_sensors(p)
    p.add_argument("--stats", action="store_true", help="print run figures (JSON) on exit")


def _add_vehicle(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default="s500", help="vehicle file or name (default s500)")
    p.add_argument("--scenario", default=None, help="scenario whose disturbances to apply")
    p.add_argument("--inner", choices=("px4", "smc"), default="px4", help="inner attitude loop")
    p.add_argument(
        "--profile",
        choices=("default", "px4-sih"),
        default="default",
        help="realism profile: px4-sih flies PX4 SIH's airframe (1.0 kg, drag), its IMU noise, an"
        " EKF2-like drifting local position and PX4's factory attitude cascade",
    )
    rate = checks.rate_hz()
    p.add_argument("--inner-rate", type=rate, default=250.0, help="inner loop rate (Hz)")
    p.add_argument(
        "--gains", default=None, help="gains YAML for --inner smc (name or path; default thesis)"
    )
    p.add_argument("--plant-rate", type=rate, default=1000.0, help="plant RK4 rate (Hz)")
    speed = checks.real(gt=0.0, le=1000.0)
    p.add_argument("--speed", type=speed, default=1.0, help="simulated seconds per wall second")


def _add_link(p: argparse.ArgumentParser) -> None:
    instance = checks.integer(ge=0, le=MAX_INSTANCE)
    p.add_argument("--instance", type=instance, default=0, help="PX4 instance N: ports offset by N")
    base = checks.port(allow_zero=False)
    p.add_argument("--mavlink-port", type=base, default=14540, help="offboard API base port")
    p.add_argument(
        "--gcs-port", type=checks.port(), default=14550, help="ground-station port (0: off)"
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind and send to (loopback)")
    duration = checks.real(gt=0.0, le=1e7, unit="s")
    p.add_argument("--duration", type=duration, help="stop after S simulated seconds")
    p.add_argument("--seed", type=checks.seed(), default=0)
    p.add_argument(
        "--state-dir",
        type=checks.out_dir(),
        help="per-instance parameter storage (default out/sitl/<instance>)",
    )
    p.add_argument("--no-persist", action="store_true", help="do not store parameter changes")
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE",
        help="set a parameter at boot (repeatable)",
    )


def _add_faults(p: argparse.ArgumentParser) -> None:
    efficiency = "fault: per-motor efficiency (1 = healthy)"
    p.add_argument("--motor-efficiency", metavar="E1,E2,E3,E4", help=efficiency)
    p.add_argument("--accel-bias", default=None, metavar="X,Y,Z", help="fault: accel bias m/s^2")
    p.add_argument("--gyro-bias", default=None, metavar="X,Y,Z", help="fault: gyro bias rad/s")
    delay = checks.real(ge=0.0, le=10_000.0, unit="ms")
    p.add_argument("--link-delay-ms", type=delay, default=0.0, help="fault: one-way link delay")
    p.add_argument(
        "--link-loss", type=checks.fraction(), default=0.0, help="fault: datagram loss 0..1"
    )


def _add_sensors(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", action="store_true", help="render and serve the virtual Kinect")
    camera_rate = checks.rate_hz(1000.0)
    p.add_argument("--camera-rate", type=camera_rate, default=30.0, help="camera frame rate (Hz)")
    frames = "frame transport port (0: any)"
    p.add_argument("--camera-port", type=checks.port(), default=0, help=frames)
    p.add_argument(
        "--takeoff",
        type=checks.real(gt=0.0, le=100.0, unit="m"),
        metavar="ALT_M",
        help="take off to ALT_M at boot and hold (demos, benchmarks)",
    )
    truth = "send the true pose here (UDP; mocap replay)"
    p.add_argument("--truth-port", type=checks.port(), default=0, help=truth)


def build(args: argparse.Namespace) -> tuple[object, object]:
    from offboard.sim.vehicle import Faults, VehicleConfig
    from offboard.sim.vehicle.mavlink import EndpointConfig

    try:
        from offboard.config.vehicle import load_vehicle

        vp = load_vehicle(args.vehicle)
    except ImportError:
        from offboard.core.types import VehicleParams

        vp = VehicleParams(layout="x")
    disturbance = None
    if args.scenario:
        from offboard.config.scenario import load_scenario

        sc = load_scenario(args.scenario)
        disturbance = sc.build_disturbance(args.seed)
    overrides: dict[str, float] = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"offboard sitl: --param {item!r}: expected NAME=VALUE")
        try:
            overrides[name.strip()] = float(value)
        except ValueError:
            raise SystemExit(f"offboard sitl: --param {item!r}: value is not a number") from None
    faults = Faults(link_delay_s=args.link_delay_ms * 1e-3, link_loss=args.link_loss)
    if args.motor_efficiency:
        eff = _floats(args.motor_efficiency, 4, "--motor-efficiency")
        faults = replace(faults, motor_efficiency=(eff[0], eff[1], eff[2], eff[3]))
    if args.accel_bias:
        ab = _floats(args.accel_bias, 3, "--accel-bias")
        faults = replace(faults, accel_bias_m_s2=(ab[0], ab[1], ab[2]))
    if args.gyro_bias:
        gb = _floats(args.gyro_bias, 3, "--gyro-bias")
        faults = replace(faults, gyro_bias_rad_s=(gb[0], gb[1], gb[2]))
    param_file = None
    if not args.no_persist:
        state_dir = Path(args.state_dir or Path("out") / "sitl" / str(args.instance))
        param_file = Path(state_dir) / "params.json"
    smc_gains = None
    if args.gains:
        from offboard.config.gains import load_gains

        smc_gains = load_gains(args.gains)
    cfg = VehicleConfig(
        params=vp,
        inner=args.inner,
        gains=smc_gains,
        inner_rate_hz=args.inner_rate,
        plant_rate_hz=args.plant_rate,
        seed=args.seed,
        disturbance=disturbance,
        faults=faults,
        param_file=param_file,
        param_overrides=overrides,
    )
    from offboard.sim.vehicle.profiles import apply_profile

    cfg = apply_profile(cfg, args.profile)
    ep = EndpointConfig(
        instance=args.instance,
        mavlink_port=args.mavlink_port,
        gcs_port=args.gcs_port,
        host=args.host,
    )
    return cfg, ep


def _check(args: argparse.Namespace) -> int | None:
    """The rules between options: None, or the exit status of the one-line error."""
    if args.plant_rate < args.inner_rate:
        return checks.fail(
            "offboard sitl",
            "--plant-rate",
            f"must be >= the inner rate ({args.inner_rate:g} Hz), got {args.plant_rate:g}",
        )
    if args.mavlink_port + args.instance > 65535:
        return checks.fail(
            "offboard sitl",
            "--instance",
            f"--mavlink-port {args.mavlink_port} + instance {args.instance} is past port 65535",
        )
    return None


def _sensors(args: argparse.Namespace) -> Any:
    """The virtual Kinect (--camera) and the true-pose sender (--truth-port), chained;
    ValueError or ImportError with the option's one-line message."""
    camera: Any = None
    if args.camera:
        try:
            from offboard.sim.vehicle.camera import VehicleCamera

            camera = VehicleCamera(args.camera_rate, args.camera_port, args.seed)
        except ImportError as exc:
            raise ImportError(f"--camera needs the vision package ({exc})") from None
    if args.truth_port:
        from offboard.sim.vehicle.truth import TruthSender

        try:
            camera = TruthSender(args.truth_port, inner=camera)
        except ValueError as exc:
            raise ValueError(f"--truth-port: {exc}") from None
    return camera


def _take_off(runner: Any, alt_m: float) -> None:
    from offboard.io.px4 import MavCmd

    v = runner.vehicle
    v.params.set("MIS_TAKEOFF_ALT", alt_m, persist=False)
    v.command(MavCmd.NAV_TAKEOFF, (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan))
    v.command(MavCmd.COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def _banner(args: argparse.Namespace, runner: Any, camera: Any) -> str:
    ports = runner.ports
    port = getattr(camera.inner if args.truth_port else camera, "port", None)
    extra = f", camera frames on port {port}" if port is not None else ""
    if args.truth_port:
        extra += f", true pose to UDP port {args.truth_port}"
    return (
        f"offboard sitl: instance {args.instance}, system id {runner.endpoint.system_id}, "
        f"offboard link {args.host}:{ports['offboard']} -> {args.mavlink_port + args.instance}"
        + (f", GCS link {ports['gcs']} -> {args.gcs_port}" if "gcs" in ports else "")
        + f", speed {args.speed:g}x, inner {runner.vehicle.cfg.inner}, profile {args.profile}"
        + extra
    )


def run(args: argparse.Namespace) -> int:
    from offboard.sim.vehicle.runner import SitlRunner

    bad = _check(args)
    if bad is not None:
        return bad
    try:
        cfg, ep = build(args)  # ValueError, OSError: a bad vehicle/scenario file, fault list
        camera = _sensors(args)
    except (ValueError, OSError, ImportError) as exc:
        print(f"offboard sitl: {exc}", file=sys.stderr)
        return 2
    try:
        runner = SitlRunner(cfg, ep, args.speed, camera)  # type: ignore[arg-type]
    except (OSError, ValueError) as exc:  # the ports taken (1); an unknown --param, ... (2)
        bind = isinstance(exc, OSError)
        print(f"offboard sitl: {'cannot bind the MAVLink ports: ' if bind else ''}{exc}",
              file=sys.stderr)
        if camera is not None:
            camera.close()
        return 1 if bind else 2
    if args.takeoff is not None:
        _take_off(runner, args.takeoff)
    stop = threading.Event()

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    print(_banner(args, runner, camera), file=sys.stderr, flush=True)
    try:
        stats = runner.run(stop, args.duration)
    finally:
        runner.close()
    if args.stats:
        print(stats.as_json(), flush=True)
    return 0
