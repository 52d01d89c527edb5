"""The ``offboard`` command: a thin argparse front over typed functions.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their subcommand runs, so a missing optional
dependency of one command never breaks another.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Any

from offboard.app.args import OptionError, Parser
from offboard.config.errors import ConfigError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("offboard.app.cmd_sim", "closed-loop simulation of a scenario"),
    "tables": ("offboard.app.cmd_tables", "regenerate the thesis' observer Tables 5.1-5.4"),
    "demo": ("offboard.app.cmd_demo", "fly the simulated vehicle with the full service"),
    "run": ("offboard.app.cmd_run", "the flight service (on the companion computer)"),
    "replay": ("offboard.app.cmd_replay", "re-run a controller on a recorded flight log"),
    "sitl": ("offboard.app.cmd_sitl", "simulated PX4 vehicle speaking MAVLink over UDP"),
    "calibrate": ("offboard.app.cmd_calibrate", "camera-to-lab extrinsic calibration"),
    "ground": ("offboard.app.cmd_ground", "ground station: live view, recording, commands"),
    "plot": ("offboard.app.cmd_plot", "thesis-style figures from a recording"),
    "identify": ("offboard.app.cmd_identify", "identify inertia, motor curve, flight params"),
    "tune": ("offboard.app.cmd_tune", "search controller and observer gains"),
    "sweep": ("offboard.app.cmd_sweep", "Monte Carlo robustness sweep of a gain set"),
    "compare": ("offboard.app.cmd_compare", "our flight log beside PX4's ULog of the same flight"),
    "mocap": ("offboard.app.cmd_mocap", "motion-capture bridge: replay fixes on Zenoh"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="offboard", description="Observer-based offboard flight for PX4 quadrotors."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def subcommand_parser(name: str, module: Any = None) -> Parser:
    """The parser of ``offboard NAME``: one-line errors (``PROG: --opt: rule``, exit 2), which
    a subcommand's own subparsers inherit."""
    module_name, help_text = COMMANDS[name]
    if module is None:
        module = importlib.import_module(module_name)
    sub = Parser(prog=f"offboard {name}", description=help_text)
    module.add_arguments(sub)
    return sub


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not args_list or args_list[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if args_list else 2
    name = args_list[0]
    if name not in COMMANDS:
        parser.error(f"unknown command {name!r} (choose from {', '.join(COMMANDS)})")
    module_name = COMMANDS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            print(f"offboard {name}: not available in this build", file=sys.stderr)
            return 2
        raise
    try:
        args = subcommand_parser(name, module).parse_args(args_list[1:])
    except SystemExit as exc:  # --help (0) or a bad option (2, its one line already printed)
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return int(module.run(args))
    except (ConfigError, OptionError) as exc:
        # a bad scenario, gains or config named on the command line, by any subcommand: the
        # error names the file and the field; a traceback would add nothing
        print(f"offboard {name}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"offboard {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
