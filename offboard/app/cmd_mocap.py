"""``offboard mocap replay SOURCE``: act as a motion-capture bridge, publishing ``offboard.mocap/1``
fixes (:mod:`offboard.io.mocap`) on Zenoh for a service flying on ``camera: {source: zenoh}``.

SOURCE is a recorded trajectory (``.csv`` with a header ``t,x,y,z`` and optionally
``qw,qx,qy,qz``; or ``.jsonl``, one ``offboard.mocap/1`` object a line), replayed at its recorded
pace, or ``sitl:PORT``: the true pose of a simulated vehicle started with ``--truth-port PORT``
(``offboard sitl``). Each fix is stamped with the wall-clock time of its capture (the ``synced``
clock), perturbed by ``--noise-m`` (Gaussian, per axis) and published ``--latency-s`` later.
Exit codes: 0 done (end of file, SIGINT/SIGTERM, or the vehicle silent for ``--idle-exit-s``
after its first pose),
2 bad arguments or a malformed file (``FILE:LINE: what``).
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
import math
import os
import random
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from types import FrameType
from typing import Any

from offboard.app import args as checks
from offboard.io.mocap import FixError, MocapFix, encode_fix, fix_from_mapping

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7450"


class TrajectoryError(ValueError):
    """A malformed trajectory file: ``FILE:LINE: what``."""


def read_trajectory(path: Path) -> list[MocapFix]:
    """A recorded trajectory (CSV or JSONL, see the module docstring), capture times increasing."""
    suffix = path.suffix.lower()
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path}: cannot read: {exc}") from None
    if suffix == ".csv":
        fixes = _read_csv(path, text)
    elif suffix in (".jsonl", ".ndjson"):
        fixes = _read_jsonl(path, text)
    else:
        raise TrajectoryError(f"{path}: expected a .csv or .jsonl trajectory")
    if not fixes:
        raise TrajectoryError(f"{path}: no fixes")
    return fixes


def _read_csv(path: Path, text: str) -> list[MocapFix]:
    rows = csv.reader(text.splitlines())
    header = [h.strip() for h in next(rows, [])]
    for need in ("t", "x", "y", "z"):
        if need not in header:
            raise TrajectoryError(f"{path}:1: the header needs columns t,x,y,z (got {header})")
    has_q = all(c in header for c in ("qw", "qx", "qy", "qz"))
    out: list[MocapFix] = []
    for n, row in enumerate(rows, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise TrajectoryError(f"{path}:{n}: {len(row)} columns, the header has {len(header)}")
        rec = dict(zip(header, row, strict=True))
        try:
            vals = {k: float(v) for k, v in rec.items() if k in ("t", "x", "y", "z", "qw", "qx",
                                                                   "qy", "qz")}
        except ValueError as exc:
            raise TrajectoryError(f"{path}:{n}: {exc}") from None
        d: dict[str, Any] = {
            "schema": "offboard.mocap/1",
            "t": vals["t"],
            "p": [vals["x"], vals["y"], vals["z"]],
        }
        if has_q:
            d["q"] = [vals["qw"], vals["qx"], vals["qy"], vals["qz"]]
        out.append(_checked(path, n, d, out))
    return out


def _read_jsonl(path: Path, text: str) -> list[MocapFix]:
    out: list[MocapFix] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except ValueError as exc:
            raise TrajectoryError(f"{path}:{n}: not JSON: {exc}") from None
        if not isinstance(d, dict):
            raise TrajectoryError(f"{path}:{n}: expected a JSON object")
        out.append(_checked(path, n, d, out))
    return out


def _checked(path: Path, n: int, d: dict[str, Any], before: list[MocapFix]) -> MocapFix:
    try:
        fix = fix_from_mapping(d)
    except FixError as exc:
        raise TrajectoryError(f"{path}:{n}: {exc}") from None
    if before and fix.t <= before[-1].t:
        raise TrajectoryError(f"{path}:{n}: t={fix.t} not after the previous {before[-1].t}")
    return fix


@dataclass
class Noise:
    sigma_m: float
    rng: random.Random

    def apply(self, fix: MocapFix) -> MocapFix:
        if self.sigma_m <= 0.0:
            return fix
        s = self.sigma_m
        p = tuple(c + self.rng.gauss(0.0, s) for c in fix.p_L)
        var = s * s
        return replace(
            fix, p_L=(p[0], p[1], p[2]), cov=(var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var)
        )


def file_fixes(fixes: list[MocapFix], speed: float, stop: threading.Event) -> Iterator[MocapFix]:
    """The recorded fixes at their recorded pace, restamped with the wall clock at capture."""
    wall0, t0 = time.time(), fixes[0].t
    for f in fixes:
        due = wall0 + (f.t - t0) / speed
        while not stop.is_set() and time.time() < due:
            stop.wait(min(due - time.time(), 0.05))
        if stop.is_set():
            return
        yield replace(f, t=time.time())


def sitl_fixes(
    port: int, rate_hz: float, idle_exit_s: float, stop: threading.Event
) -> Iterator[MocapFix]:
    """The simulated vehicle's truth datagrams (offboard.sim.vehicle.truth) as fixes, at most
    ``rate_hz``, stamped with the wall clock on arrival (loopback: microseconds after capture)."""
    from offboard.core.frames import quat_from_euler

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.setblocking(False)
    period = 1.0 / rate_hz
    t_next = -math.inf
    t_heard = time.monotonic()
    seq = 0
    try:
        while not stop.is_set():
            r, _, _ = select.select([sock], [], [], 0.1)
            if not r:
                if seq and time.monotonic() - t_heard > idle_exit_s:
                    return  # the vehicle has stopped (before its first pose: wait)
                continue
            data = sock.recv(65536)
            t_wall = time.time()
            t_heard = time.monotonic()
            try:
                d = json.loads(data)
                p = tuple(float(c) for c in d["p_L"])
                e = tuple(float(c) for c in d["euler"])
                t_sim = float(d["t"])
            except (ValueError, KeyError, TypeError):
                continue
            if t_sim < t_next:
                continue
            t_next = max(t_next + period, t_sim)
            seq += 1
            q = quat_from_euler((e[0], e[1], e[2]))
            yield MocapFix(t_wall, (p[0], p[1], p[2]), q, None, seq, None)
    finally:
        sock.close()


class Delayer:
    """Publishes each payload ``delay_s`` after its capture time (wall clock), from a thread of
    its own so that the delay does not depend on when the next sample arrives."""

    def __init__(self, put: Any, delay_s: float) -> None:
        self.put = put
        self.delay_s = delay_s
        self.published = 0
        self._q: collections.deque[tuple[float, bytes]] = collections.deque()
        self._cv = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._work, name="mocap-delay", daemon=True)
        self._thread.start()

    def push(self, t_capture: float, payload: bytes) -> None:
        with self._cv:
            self._q.append((t_capture + self.delay_s, payload))
            self._cv.notify()

    def drain(self, stop: threading.Event) -> None:
        """Wait until every payload is out (or ``stop``)."""
        while not stop.is_set():
            with self._cv:
                if not self._q:
                    return
            stop.wait(0.01)

    def _work(self) -> None:
        while True:
            with self._cv:
                while not self._q and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                due, payload = self._q[0]
                wait = due - time.time()
                if wait > 0:
                    self._cv.wait(wait)
                    continue
                self._q.popleft()
            self.put(payload)
            self.published += 1

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout=1.0)


# replay: option, type, default, help
_REPLAY_NUMBERS = (
    ("--noise-m", checks.real(ge=0.0, le=1.0, unit="m"), 0.0, "position noise, 1 sigma (m)"),
    ("--latency-s", checks.real(ge=0.0, le=2.0, unit="s"), 0.0, "capture-to-publish delay (s)"),
    ("--rate-hz", checks.rate_hz(max_hz=1000.0), 100.0, "sitl: fixes per second"),
    ("--speed", checks.real(gt=0.0, le=100.0), 1.0, "simulated/recorded s per wall s"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    r = sub.add_parser("replay", help="publish a trajectory or a simulated vehicle's truth")
    r.add_argument("source", metavar="SOURCE", help="FILE.csv, FILE.jsonl or sitl:PORT")
    r.add_argument("--key", default="mocap/s500-1", help="Zenoh key (default mocap/s500-1)")
    r.add_argument("--listen", default=None, metavar="EP", help=f"default {DEFAULT_ENDPOINT}")
    r.add_argument("--connect", default=None, metavar="EP", help="connect instead of listening")
    for flag, kind, default, text in _REPLAY_NUMBERS:
        r.add_argument(flag, type=kind, default=default, help=text)
    r.add_argument("--body", default=None, help="rigid-body name to put in each fix")
    idle = checks.real(gt=0.0, le=3600.0, unit="s")
    r.add_argument("--idle-exit-s", type=idle, default=5.0, help="sitl: exit after this silence")
    r.add_argument("--seed", type=checks.seed(), default=0)
    r.add_argument(
        "--realtime-priority",
        type=checks.integer(ge=0, le=99),
        default=0,
        metavar="N",
        help="SCHED_FIFO priority 1..99 of the bridge (0: normal scheduling)",
    )
    r.add_argument("--json", action="store_true", help="print the figures (JSON) on exit")
    r.add_argument(
        "--log",
        default=None,
        metavar="FILE",
        help="write each fix (JSONL): capture time (wall and monotonic), true and sent position",
    )


def _check(args: argparse.Namespace) -> str | None:
    if args.noise_m < 0 or not math.isfinite(args.noise_m):
        return f"--noise-m {args.noise_m}: expected >= 0"
    if not 0.0 <= args.latency_s <= 1.0:
        return f"--latency-s {args.latency_s}: expected 0..1"
    if not 0.0 < args.rate_hz <= 1000.0:
        return f"--rate-hz {args.rate_hz}: expected 0..1000"
    if not 0.0 < args.speed <= 100.0:
        return f"--speed {args.speed}: expected 0..100"
    if not 0 <= args.realtime_priority <= 99:
        return f"--realtime-priority {args.realtime_priority}: expected 0..99"
    if args.listen and args.connect:
        return "give --listen or --connect, not both"
    return None


def run(args: argparse.Namespace) -> int:
    err = _check(args)
    if err:
        print(f"offboard mocap replay: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    if args.source.startswith("sitl:"):
        try:
            port = int(args.source[5:])
            if not 0 < port < 65536:
                raise ValueError
        except ValueError:
            print(f"offboard mocap replay: {args.source!r}: expected sitl:PORT", file=sys.stderr)
            return 2
        fixes = sitl_fixes(port, args.rate_hz, args.idle_exit_s, stop)
    else:
        try:
            recorded = read_trajectory(Path(args.source))
        except TrajectoryError as exc:
            print(f"offboard mocap replay: {exc}", file=sys.stderr)
            return 2
        fixes = file_fixes(recorded, args.speed, stop)

    from offboard.io.zenoh_link import LinkConfig, LinkConfigError, open_session

    try:
        if args.connect:
            link = LinkConfig(mode="peer", connect=(args.connect,))
        else:
            link = LinkConfig(mode="peer", listen=(args.listen or DEFAULT_ENDPOINT,))
    except LinkConfigError as exc:
        print(f"offboard mocap replay: {exc}", file=sys.stderr)
        return 2

    def on_signal(_sig: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if args.realtime_priority:
        # a bridge whose fixes come late is a bridge whose fixes are dropped as stale
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime_priority))
        except (OSError, AttributeError) as exc:
            print(f"offboard mocap replay: SCHED_FIFO refused ({exc})", file=sys.stderr)
    session = open_session(link)
    pub = session.declare_publisher(args.key, "application/json", "data_high", express=True)
    where = args.connect or args.listen or DEFAULT_ENDPOINT
    print(f"offboard mocap replay: {args.source} -> {args.key} on {where}", flush=True)
    noise = Noise(args.noise_m, random.Random(args.seed))
    delayer = Delayer(pub.put, args.latency_s / args.speed)  # wall seconds
    log = open(args.log, "w", encoding="utf-8") if args.log else None  # noqa: SIM115
    try:
        for fix in fixes:
            t_mono = time.monotonic()
            out = noise.apply(fix if args.body is None else replace(fix, body=args.body))
            delayer.push(out.t, encode_fix(out))
            if log is not None:
                rec = {"t": out.t, "t_mono": t_mono, "p_true": fix.p_L, "p_sent": out.p_L}
                log.write(json.dumps(rec) + "\n")
        delayer.drain(stop)
    finally:
        delayer.close()
        session.close()
        if log is not None:
            log.close()
    published = delayer.published
    if args.json:
        print(json.dumps({"published": published, "key": args.key}), flush=True)
    return 0
