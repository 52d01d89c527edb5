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
from typing import Any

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


def _common(sp: argparse.ArgumentParser) -> None:
    """--vehicle, --write, --json: every subcommand that updates a vehicle file."""
    sp.add_argument(
        "--vehicle", default="s500", help="vehicle file to start from (name or path; default s500)"
    )
    sp.add_argument(
        "--write", metavar="PATH", help="write the updated vehicle file to PATH (may be the input)"
    )
    sp.add_argument("--json", action="store_true", help="one JSON object on stdout")


# flight: option, choices (the first is the default), help
_FLIGHT_CHOICES = (
    ("--rates", ("auto", "groundtruth", "gyro"),
     "ULog only: angular rates from SIH's ground truth (auto: if logged) or the gyro"),
    ("--source", ("auto", "actuators", "cmd"),
     "where the applied thrust comes from (auto: actuators if logged)"),
    ("--method", ("imu", "velocity"), "specific force (IMU records) or state-velocity increments"),
)
# flight: option, type, default, help
_FLIGHT_NUMBERS = (
    ("--t0", checks.real(ge=-1e9, le=1e9, unit="s"), -math.inf, "start of the span used (s)"),
    ("--t1", checks.real(ge=-1e9, le=1e9, unit="s"), math.inf, "end of the span used (s)"),
    ("--z-min", checks.real(ge=-100.0, le=100.0, unit="m"), 0.15,
     "airborne above this height (m)"),
    ("--u-min", checks.fraction(), 0.1,
     "ULog only: airborne needs the mean motor command above this (0..1)"),
    ("--window", checks.real(gt=0.0, le=60.0, unit="s"), 0.1, "rate-increment window (s)"),
    ("--blocks", checks.count(2, 10_000), 10, "batch-means blocks for the CIs"),
)


def _add_bench(sub: Any) -> None:
    sp = sub.add_parser("pendulum", help="trifilar pendulum periods -> inertia (eq. 2.34)")
    sp.add_argument("input", help="pendulum YAML (see mission_configs/bench/s500_pendulum.yaml)")
    _common(sp)
    sp = sub.add_parser("geometry", help="cylinders and rods -> inertia (eq. 2.35-2.36)")
    sp.add_argument("input", help="geometry YAML (see mission_configs/bench/s500_geometry.yaml)")
    sp.add_argument(
        "--arms", type=checks.count(1, 64), help="override n_arms (the thesis prints 1)"
    )
    _common(sp)
    sp = sub.add_parser("motor", help="dynamometer CSV -> PWM(f), f(tau), b, c (eq. 2.37-2.38)")
    sp.add_argument("input", help="RCbenchmark 1580 CSV export")
    sp.add_argument(
        "--plot", type=checks.out_dir(), metavar="DIR", help="write motor_fit.png to DIR"
    )
    pwm_max = checks.real(gt=0.0, le=100_000.0, unit="us")
    sp.add_argument(
        "--pwm-max", type=pwm_max, default=2000.0,
        help="ESC maximum: rows at or above are saturated (us)",
    )
    sp.add_argument("--strict", action="store_true", help="any bad row is an error")
    sp.add_argument(
        "--unweighted", action="store_true", help="absolute (not relative) force errors in the fits"
    )
    _common(sp)


def _add_flight(sub: Any) -> None:
    sp = sub.add_parser("flight", help="flight log -> mass or thrust scale, hover, inertia")
    sp.add_argument(
        "input", help="flight log (JSONL, offboard.flightlog/1) or PX4 ULog (.ulg, .ulg.xz)"
    )
    for flag, choices, text in _FLIGHT_CHOICES:
        sp.add_argument(flag, choices=choices, default=choices[0], help=text)
    sp.add_argument(
        "--keep-bias",
        action="store_true",
        help="do not remove the accelerometer bias measured at rest before take-off",
    )
    sp.add_argument(
        "--attribute", choices=("mass", "thrust-scale"), default="mass",
        help="with --write: the thrust error is a mass error or a curve scale",
    )
    sp.add_argument(
        "--inertia", action="store_true", help="with --write: also write the identified inertias"
    )
    for flag, kind, default, text in _FLIGHT_NUMBERS:
        sp.add_argument(flag, type=kind, default=default, help=text)
    _common(sp)


def _add_synth(sub: Any) -> None:
    sp = sub.add_parser("synth-bench", help="write a dynamometer CSV sampled on eq. 2.37-2.38")
    sp.add_argument("output", type=checks.out_file(), help="CSV path")
    noise = checks.real(ge=0.0, le=1.0)
    sp.add_argument("--noise", type=noise, default=0.02, help="relative noise (0.02 = 2 %%)")
    sp.add_argument("--seed", type=checks.seed(), default=0)
    sp.add_argument(
        "--repeat", type=checks.count(1, 10_000), default=5, help="samples per PWM step"
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    _add_bench(sub)
    _add_flight(sub)
    _add_synth(sub)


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
