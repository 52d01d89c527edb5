"""``offboard plot FILE [--out DIR]``: thesis-style PNG figures from a ground-station recording
(``.mcap``) or a flight log (``.jsonl``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from offboard.app import args as checks


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="recording (.mcap, from offboard ground --record) or flight log")
    out = "output folder (default: FILE's stem + _plots)"
    p.add_argument("--out", type=checks.out_dir(), metavar="DIR", help=out)
    p.add_argument("--vehicle", default="all", help="one vehicle id, or 'all' (default)")


def run(args: argparse.Namespace) -> int:
    from offboard.app.ground.plots import write_figures
    from offboard.app.ground.recorder import RecordingError
    from offboard.io.flightlog import FlightLogError

    src = Path(args.file)
    out = Path(args.out) if args.out else src.with_name(src.stem + "_plots")
    try:
        paths = write_figures(src, out, args.vehicle)
    except (RecordingError, FlightLogError, ValueError) as exc:
        print(f"offboard plot: {exc}", file=sys.stderr)
        return 1
    for p in paths:
        print(p)
    print(f"wrote {len(paths)} figures to {out}", file=sys.stderr)
    return 0 if paths else 1
