"""``offboard identify pendulum|geometry|motor|flight``: vehicle parameters from measurements.

Each subcommand prints what it found (``--json`` for one JSON object) and, with ``--write PATH``,
writes the vehicle file ``--vehicle`` (default ``s500``) updated with the identified numbers and
their provenance (``--write`` alone... is not allowed: name the output, which may be the input).

    offboard identify pendulum mission_configs/bench/s500_pendulum.yaml
    offboard identify geometry mission_configs/bench/s500_geometry.yaml
    offboard identify motor DATA.csv --plot out/motor
    offboard identify flight LOG.jsonl
    offboard identify flight FLIGHT.ulg.xz --write out/sih.yaml --inertia   # PX4 ULog of SIH
    offboard identify synth-bench OUT.csv --noise 0.02     # test data on eq. 2.37-2.38
"""

from __future__ import annotations

import argparse
import math
import sys

from offboard.app import args as checks
from offboard.app.cmd_identify.bench_inertia import geometry, pendulum
from offboard.app.cmd_identify.bench_motor import motor, read_bench_csv, synth_bench
from offboard.app.cmd_identify.flight_log import flight
from offboard.app.cmd_identify.from_ulog import run_ulog
from offboard.config.errors import ConfigError
from offboard.core.ident import flight as fl
from offboard.core.ident import motor as mo
from offboard.io.flightlog import FlightLogError
from offboard.io.ulog import is_ulog_path

__all__ = ["add_arguments", "read_bench_csv", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="what", metavar="WHAT", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--vehicle",
            default="s500",
            help="vehicle file to start from (name or path; default s500)",
        )
        sp.add_argument(
            "--write",
            metavar="PATH",
            help="write the updated vehicle file to PATH (may be the input)",
        )
        sp.add_argument("--json", action="store_true", help="one JSON object on stdout")

    sp = sub.add_parser("pendulum", help="trifilar pendulum periods -> inertia (eq. 2.34)")
    sp.add_argument("input", help="pendulum YAML (see mission_configs/bench/s500_pendulum.yaml)")
    common(sp)
    sp = sub.add_parser("geometry", help="cylinders and rods -> inertia (eq. 2.35-2.36)")
    sp.add_argument("input", help="geometry YAML (see mission_configs/bench/s500_geometry.yaml)")
    sp.add_argument(
        "--arms", type=checks.count(1, 64), help="override n_arms (the thesis prints 1)"
    )
    common(sp)
    sp = sub.add_parser("motor", help="dynamometer CSV -> PWM(f), f(tau), b, c (eq. 2.37-2.38)")
    sp.add_argument("input", help="RCbenchmark 1580 CSV export")
    sp.add_argument(
        "--plot", type=checks.out_dir(), metavar="DIR", help="write motor_fit.png to DIR"
    )
    sp.add_argument(
        "--pwm-max",
        type=checks.real(gt=0.0, le=100_000.0, unit="us"),
        default=2000.0,
        help="ESC maximum: rows at or above are saturated (us)",
    )
    sp.add_argument("--strict", action="store_true", help="any bad row is an error")
    sp.add_argument(
        "--unweighted", action="store_true", help="absolute (not relative) force errors in the fits"
    )
    common(sp)
    sp = sub.add_parser("flight", help="flight log -> mass or thrust scale, hover, inertia")
    sp.add_argument(
        "input", help="flight log (JSONL, offboard.flightlog/1) or PX4 ULog (.ulg, .ulg.xz)"
    )
    sp.add_argument(
        "--rates",
        choices=("auto", "groundtruth", "gyro"),
        default="auto",
        help="ULog only: angular rates from SIH's ground truth (auto: if logged) or the gyro",
    )
    sp.add_argument(
        "--source",
        choices=("auto", "actuators", "cmd"),
        default="auto",
        help="where the applied thrust comes from (auto: actuators if logged)",
    )
    sp.add_argument(
        "--method",
        choices=("imu", "velocity"),
        default="imu",
        help="specific force (IMU records) or state-velocity increments",
    )
    sp.add_argument(
        "--keep-bias",
        action="store_true",
        help="do not remove the accelerometer bias measured at rest before take-off",
    )
    sp.add_argument(
        "--attribute",
        choices=("mass", "thrust-scale"),
        default="mass",
        help="with --write: the thrust error is a mass error or a curve scale",
    )
    sp.add_argument(
        "--inertia", action="store_true", help="with --write: also write the identified inertias"
    )
    sp.add_argument(
        "--t0",
        type=checks.real(ge=-1e9, le=1e9, unit="s"),
        default=-math.inf,
        help="start of the span used (s)",
    )
    sp.add_argument(
        "--t1",
        type=checks.real(ge=-1e9, le=1e9, unit="s"),
        default=math.inf,
        help="end of the span used (s)",
    )
    sp.add_argument(
        "--z-min",
        type=checks.real(ge=-100.0, le=100.0, unit="m"),
        default=0.15,
        help="airborne above this height (m)",
    )
    sp.add_argument(
        "--u-min",
        type=checks.fraction(),
        default=0.1,
        help="ULog only: airborne needs the mean motor command above this (0..1)",
    )
    sp.add_argument(
        "--window",
        type=checks.real(gt=0.0, le=60.0, unit="s"),
        default=0.1,
        help="rate-increment window (s)",
    )
    sp.add_argument(
        "--blocks", type=checks.count(2, 10_000), default=10, help="batch-means blocks for the CIs"
    )
    common(sp)
    sp = sub.add_parser("synth-bench", help="write a dynamometer CSV sampled on eq. 2.37-2.38")
    sp.add_argument("output", type=checks.out_file(), help="CSV path")
    sp.add_argument(
        "--noise",
        type=checks.real(ge=0.0, le=1.0),
        default=0.02,
        help="relative noise (0.02 = 2 %%)",
    )
    sp.add_argument("--seed", type=checks.seed(), default=0)
    sp.add_argument(
        "--repeat", type=checks.count(1, 10_000), default=5, help="samples per PWM step"
    )


def _check_flight_options(args: argparse.Namespace) -> None:
    """Numeric options of ``flight``: finite and in range, else a one-line error (exit 2)."""
    if not (math.isfinite(args.window) and args.window > 0.0):
        raise ValueError(f"--window must be a finite number > 0 s, got {args.window!r}")
    if args.blocks < 2:
        raise ValueError(f"--blocks must be at least 2, got {args.blocks}")
    if not (math.isfinite(args.u_min) and 0.0 <= args.u_min < 1.0):
        raise ValueError(f"--u-min must be in [0, 1), got {args.u_min!r}")
    if not math.isfinite(args.z_min):
        raise ValueError(f"--z-min must be finite, got {args.z_min!r}")
    for name in ("t0", "t1"):
        if math.isnan(getattr(args, name)):
            raise ValueError(f"--{name} must be a number, got nan")
    if not args.t0 < args.t1:
        raise ValueError(f"--t0 ({args.t0:g}) must be before --t1 ({args.t1:g})")


def run(args: argparse.Namespace) -> int:
    handlers = {
        "pendulum": pendulum,
        "geometry": geometry,
        "motor": motor,
        "flight": flight,
        "synth-bench": synth_bench,
    }
    try:
        if args.what == "flight":
            _check_flight_options(args)
            if is_ulog_path(args.input):
                return run_ulog(args)
        return handlers[args.what](args)
    except (
        ConfigError,
        mo.BenchDataError,
        fl.FlightDataError,
        FlightLogError,
        ValueError,
        OSError,
    ) as exc:
        print(f"offboard identify {args.what}: {exc}", file=sys.stderr)
        return 2
