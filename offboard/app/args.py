"""Command-line options checked like config keys: typed ``argparse`` ``type=`` factories.

Every numeric option of every ``offboard`` subcommand takes its type from here, so a bad value
is refused while the command line is parsed, before anything starts, with one line and exit
status 2::

    offboard sim: --rate: must be a finite number > 0 and <= 100000 Hz, got 'inf'

No value falls back silently to a scenario's or a config's (``--rate 0`` is an error, not "the
scenario's rate"). Each factory returns a :class:`Check`, which also states its rule, so the
tests can walk a parser and drive every option with NaN, infinities, zero, negatives and huge
values. Output paths are checked the same way: the folder a file goes to must exist (or be
creatable) and be writable.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any, NoReturn

from offboard.config.scenario import MAX_RATE_HZ

__all__ = [
    "MAX_DURATION_S",
    "MAX_RATE_HZ",
    "Check",
    "OptionError",
    "Parser",
    "count",
    "duration_s",
    "fraction",
    "integer",
    "out_dir",
    "out_file",
    "port",
    "rate_hz",
    "real",
    "seed",
]

MAX_DURATION_S = 3600.0  # one hour of simulated or live flight: far beyond any battery
MAX_COUNT = 1_000_000  # trials, samples, seeds, ... that one command line may ask for


class OptionError(ValueError):
    """An option that breaks a rule only visible after parsing (it depends on another value or
    on a file): ``str(exc)`` is ``--opt: rule``; ``offboard`` prints it after the command's
    name and exits 2."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``PROG: --opt: rule``, exit 2."""

    def error(self, message: str) -> NoReturn:
        msg = message.removeprefix("argument ")
        self.exit(2, f"{self.prog}: {msg} (see {self.prog} --help)\n")


def _fmt(v: float) -> str:
    return f"{v:g}"


class Check:
    """A number type for ``argparse``: parses, then checks the bounds (all optional).

    ``kind``: ``float`` (finite only) or ``int``. ``gt``/``ge``/``le``: the bounds. ``unit``:
    shown in the rule."""

    def __init__(
        self,
        kind: type = float,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
        unit: str = "",
    ) -> None:
        self.kind = kind
        self.gt, self.ge, self.le = gt, ge, le
        self.unit = unit
        self.__name__ = "integer" if kind is int else "number"  # argparse names the type so
        parts = []
        if gt is not None:
            parts.append(f"> {_fmt(gt)}")
        if ge is not None:
            parts.append(f">= {_fmt(ge)}")
        if le is not None:
            parts.append(f"<= {_fmt(le)}")
        what = "an integer" if kind is int else "a finite number"
        self.rule = " ".join([what, " and ".join(parts), unit]).strip().replace("  ", " ")

    def accepts(self, v: float) -> bool:
        if self.kind is float and not math.isfinite(v):
            return False
        if self.gt is not None and not v > self.gt:
            return False
        if self.ge is not None and not v >= self.ge:
            return False
        return not (self.le is not None and not v <= self.le)

    def __call__(self, text: str) -> Any:
        try:
            v: float = int(text, 10) if self.kind is int else float(text)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"must be {self.rule}, got {text!r}") from None
        if not self.accepts(v):
            raise argparse.ArgumentTypeError(f"must be {self.rule}, got {text!r}")
        return v

    def __repr__(self) -> str:
        return f"Check({self.rule})"


def real(
    *, gt: float | None = None, ge: float | None = None, le: float | None = None, unit: str = ""
) -> Check:
    """A finite float within the bounds."""
    return Check(float, gt=gt, ge=ge, le=le, unit=unit)


def integer(*, ge: float | None = None, le: float | None = None, unit: str = "") -> Check:
    return Check(int, ge=ge, le=le, unit=unit)


MIN_RATE_HZ = 1.0  # slower is no control loop and no camera


def rate_hz(max_hz: float = MAX_RATE_HZ, min_hz: float = MIN_RATE_HZ) -> Check:
    """A loop or frame rate (0 is no rate: a scenario's own rate is what an unset option means)."""
    return real(ge=min_hz, le=max_hz, unit="Hz")


def duration_s(max_s: float = MAX_DURATION_S) -> Check:
    return real(gt=0.0, le=max_s, unit="s")


def fraction() -> Check:
    return real(ge=0.0, le=1.0)


def count(lo: int = 1, hi: int = MAX_COUNT) -> Check:
    return integer(ge=lo, le=hi)


def seed() -> Check:
    """A random seed (NumPy takes 0 .. 2^32 - 1)."""
    return integer(ge=0, le=2**32 - 1)


def port(allow_zero: bool = True) -> Check:
    """A TCP/UDP port; 0 means "any free port" or "off", as the option's help says."""
    return integer(ge=0 if allow_zero else 1, le=65535)


def _writable_folder(folder: Path, text: str) -> None:
    """``folder`` exists as a writable directory, or can be made in a writable one."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: {probe} is not writable")


class _OutPath:
    """An output path option: a file (``folder=False``) or a folder to write into."""

    def __init__(self, folder: bool) -> None:
        self.folder = folder
        self.__name__ = "output folder" if folder else "output file"
        self.rule = "a writable folder (made if missing)" if folder else (
            "a file path in a writable folder"
        )

    def __call__(self, text: str) -> str:
        if not text:
            raise argparse.ArgumentTypeError(
                f"must be a {'folder' if self.folder else 'file'} path, got ''"
            )
        p = Path(text)
        if self.folder and p.exists() and not p.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is not a folder")
        if not self.folder and p.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
        _writable_folder(p if self.folder else (p.parent if str(p.parent) else Path(".")), text)
        return text


def out_file() -> _OutPath:
    """A file to write: its folder exists (or can be made) and is writable."""
    return _OutPath(folder=False)


def out_dir() -> _OutPath:
    """A folder to write into: it exists as a writable folder, or can be made."""
    return _OutPath(folder=True)


def add_sim_overrides(p: argparse.ArgumentParser, duration_help: str) -> None:
    """``--rate``, ``--inner-rate``, ``--duration``: what a search or a sweep flies instead of
    the scenario's (checked against it by :func:`sim_overrides`)."""
    p.add_argument("--rate", type=rate_hz(), help="outer loop rate, Hz (default: scenario's)")
    p.add_argument("--inner-rate", type=rate_hz(), help="inner loop rate, Hz")
    p.add_argument("--duration", type=duration_s(), help=duration_help)


MAX_SIM_STEPS = 1_000_000  # plant steps of one simulation: its arrays stay in memory (~0.4 GB)


def sim_overrides(
    rate: float | None,
    inner_rate: float | None,
    duration: float | None,
    scenario: Any,
) -> str | None:
    """The rule broken by ``--rate/--inner-rate/--duration`` over ``scenario`` (as
    ``--opt: rule``), or None. The scenario file's own rules, applied to the values that fly:
    the inner loop at least as fast as the outer, and a run that fits in memory."""
    outer = scenario.rate_hz if rate is None else rate
    inner = scenario.inner_rate_hz if inner_rate is None else inner_rate
    if inner < outer:
        if inner_rate is not None:
            return f"--inner-rate: must be >= the outer rate ({outer:g} Hz), got {inner:g}"
        return f"--rate: must be <= the inner rate ({inner:g} Hz), got {outer:g}"
    plant = max(float(scenario.plant_rate_hz), inner, 1000.0)
    dur = scenario.duration_s if duration is None else duration
    if dur * plant > MAX_SIM_STEPS:
        opt = "--duration" if duration is not None else "--inner-rate"
        return (
            f"{opt}: {dur:g} s at a {plant:g} Hz plant is {dur * plant:.3g} steps, more than "
            f"{MAX_SIM_STEPS:.0e} (shorten the run or lower the rates)"
        )
    return None


def fail(prog: str, option: str, rule: str) -> int:
    """Report a bad option found after parsing (one that depends on another value); exit 2."""
    print(f"{prog}: {option}: {rule}", file=sys.stderr)
    return 2
