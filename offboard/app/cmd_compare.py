"""``offboard compare FLIGHT.flightlog.jsonl[.xz] FLIGHT.ulg[.xz]``: our log beside PX4's.

Aligns the clocks (``t_px4`` of our ticks), measures the delay from our attitude setpoint to
PX4's ``vehicle_attitude_setpoint`` and our estimate's RMS against EKF2 (and SIH's ground truth
when logged), and writes a figure (``--plot DIR``: compare.png) and an MCAP with both sides
(``--mcap PATH``, the ground station's schemas). ``--json``: one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from offboard.app import args as checks
from offboard.core.ident.align import AlignError
from offboard.io.flightlog import FlightLogError
from offboard.io.ulog import UlogError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("flight_log", help="our flight log (offboard.flightlog/1, .jsonl or .jsonl.xz)")
    p.add_argument("ulog", help="PX4's ULog of the same flight (.ulg or .ulg.xz)")
    p.add_argument("--plot", type=checks.out_dir(), metavar="DIR",
                   help="write compare.png to DIR")
    p.add_argument("--mcap", type=checks.out_file(), metavar="PATH",
                   help="write both sides to one MCAP for Foxglove")
    p.add_argument("--max-delay", type=checks.real(gt=0.0, le=5.0, unit="s"), default=0.5,
                   help="largest setpoint delay searched, either sign (s; default 0.5)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _text(r: dict[str, Any]) -> list[str]:
    c, d = r["clock"], r["setpoint_to_px4_setpoint"]
    e = r["estimate_vs_ekf2"]
    lines = [
        f"clock: t_px4 = {c['offset_s']:.3f} s + {c['rate']:.5f} t (spread "
        f"{1e3 * c['spread_s']:.1f} ms over {c['ticks']} ticks)",
        f"our setpoint -> PX4 vehicle_attitude_setpoint: delay {1e3 * d['delay_s']:.0f} ms "
        f"(roll/pitch RMS {d['rms_rad']:.4f} rad, {d['rms_at_zero_rad']:.4f} at 0)",
        f"PX4 setpoint -> PX4 attitude: delay {1e3 * r['px4_setpoint_to_attitude']['delay_s']:.0f}"
        f" ms",
        f"our estimate vs EKF2: RMS {e['rms_m']:.4f} m (x y z "
        + " ".join(f"{v:.4f}" for v in e["rms_xyz_m"]) + ")",
    ]
    if "estimate_vs_truth" in r:
        lines.append(f"our estimate vs SIH truth: RMS {r['estimate_vs_truth']['rms_m']:.4f} m; "
                     f"EKF2 vs truth {r['ekf2_vs_truth']['rms_m']:.4f} m")
    tl = r["timeline"]
    lines.append("timeline (PX4 clock, s):")
    for side, key, f in (("ours", "ours", "mode"), ("PX4", "px4", "mode"),
                         ("PX4", "px4_failsafe", "state")):
        lines.append(f"  {side:<5}" + "; ".join(f"{x['t']:.2f} {x[f]}" for x in tl[key]))
    return lines


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.max_delay) and 0.0 < args.max_delay <= 5.0):
        print(f"offboard compare: --max-delay must be in (0, 5] s, got {args.max_delay!r}",
              file=sys.stderr)
        return 2
    from offboard.app.compare import data, outputs

    try:
        ours, px4 = data.load(Path(args.flight_log), Path(args.ulog))
        report = data.measure(ours, px4, args.max_delay)
    except (FlightLogError, UlogError, AlignError, OSError) as exc:
        print(f"offboard compare: {exc}", file=sys.stderr)
        return 2
    report["inputs"] = {"flight_log": args.flight_log, "ulog": args.ulog}
    if args.plot:
        report["plot"] = str(outputs.figure(ours, px4, report, Path(args.plot) / "compare.png"))
    if args.mcap:
        report["mcap"] = str(outputs.mcap(ours, px4, Path(args.mcap)))
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print("\n".join(_text(report)))
        for k in ("plot", "mcap"):
            if k in report:
                print(f"wrote {report[k]}")
    return 0
