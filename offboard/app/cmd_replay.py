"""``offboard replay LOG``: re-run the controller of a flight log on its recorded inputs.

Every control tick of a service log carries the estimate the controller used, the reference,
the period and the output. Replay rebuilds the same :class:`ControlCore` from the log's header
(vehicle, controller, observer, gains, safety limits) -- or other ones (``--controller``,
``--observer``, ``--gains``) for tuning after a flight -- and steps it through the ticks. With
the logged setup the outputs are identical bit for bit (floats are logged with ``repr``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.app.service.control import ControlCore, ref_from_record, state_from_record
from offboard.core.gains import Gains
from offboard.core.safety import SafetyLimits
from offboard.core.types import MotorCurve, VehicleParams
from offboard.io.flightlog import FlightLogError, read_flight_log


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="flight log (.jsonl) written by offboard run / demo")
    p.add_argument("--controller", help="replay with another position law")
    p.add_argument("--observer", help="replay with another observer")
    p.add_argument("--gains", help="replay with another gains file")
    p.add_argument("--json", action="store_true")


@dataclass
class ReplayResult:
    ticks: int
    identical: int
    max_abs_diff: float
    first_mismatch_t: float | None


def vehicle_from_meta(d: dict[str, Any]) -> VehicleParams:
    d = dict(d)
    d["motor"] = MotorCurve(**d["motor"])
    d["inertia_kg_m2"] = tuple(d["inertia_kg_m2"])
    return VehicleParams(**d)


def limits_from_meta(d: dict[str, Any]) -> SafetyLimits:
    d = dict(d)
    d["geofence_min_L"] = tuple(d["geofence_min_L"])
    d["geofence_max_L"] = tuple(d["geofence_max_L"])
    return SafetyLimits(**d)


def _outputs(out: Any) -> list[float]:
    c = out.limited.cmd
    return [*c.euler_r, c.thrust_n, c.u_zd, out.thrust_norm, *out.d_hat_p]


def _logged(rec: dict[str, Any]) -> list[float]:
    c = rec["cmd"]

    def f(x: Any) -> float:
        return math.nan if x is None else float(x)

    return [
        f(v) for v in (*c["euler_r"], c["thrust_n"], c["u_zd"], rec["thrust_norm"], *rec["d_hat_p"])
    ]


def replay(
    meta: dict[str, Any],
    records: Iterator[dict[str, Any]],
    controller: str | None = None,
    observer: str | None = None,
    gains: Gains | None = None,
    on_tick: Any = None,
) -> ReplayResult:
    from offboard.config.gains import gains_from_mapping

    params = vehicle_from_meta(meta["vehicle"])
    g = gains if gains is not None else gains_from_mapping(meta["gains"], "gains", file=False)
    core = ControlCore(
        params,
        controller or meta["controller"],
        observer or meta["observer"],
        g,
        limits_from_meta(meta["safety"]),
    )
    n = same = 0
    worst = 0.0
    first: float | None = None
    for rec in records:
        kind = rec["type"]
        if kind == "event" and rec.get("name") == "core-reset":
            core.reset(rec.get("thrust_n"))
        elif kind == "tick" and rec.get("ctl"):
            out = core.step(
                rec["t"],
                rec["dt"],
                state_from_record(rec["state"]),
                ref_from_record(rec["ref"]),
                bool(rec.get("gap", False)),
            )
            a, b = _outputs(out), _logged(rec)
            n += 1
            eq = all((x == y) or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))
            if eq:
                same += 1
            else:
                if first is None:
                    first = rec["t"]
                worst = max(
                    worst,
                    max(abs(x - y) for x, y in zip(a, b) if not (math.isnan(x) or math.isnan(y))),
                )
            if on_tick is not None:
                on_tick(rec, out)
    return ReplayResult(n, same, worst, first)


def run(args: argparse.Namespace) -> int:
    try:
        meta, records = read_flight_log(args.log)
        if meta.get("source") != "service":
            print(
                f"offboard replay: {args.log}: not a service log (source {meta.get('source')!r})",
                file=sys.stderr,
            )
            return 2
        gains = None
        if args.gains:
            from offboard.config.errors import ConfigError
            from offboard.config.gains import load_gains

            try:
                gains = load_gains(args.gains)
            except ConfigError as exc:
                print(f"offboard replay: {exc}", file=sys.stderr)
                return 2
        res = replay(meta, records, args.controller, args.observer, gains)
    except FlightLogError as exc:
        print(f"offboard replay: {exc}", file=sys.stderr)
        return 2
    same_setup = not (args.controller or args.observer or args.gains)
    out = {
        "log": str(Path(args.log)),
        "ticks": res.ticks,
        "identical": res.identical,
        "max_abs_diff": res.max_abs_diff,
        "first_mismatch_t": res.first_mismatch_t,
        "bit_for_bit": res.identical == res.ticks,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>17}: {v}")
    if same_setup and res.identical != res.ticks:
        return 1
    return 0
