"""Motion capture as a position source: the ``offboard.mocap/1`` fix schema and the Zenoh source.

A mocap bridge (OptiTrack, Vicon, ``offboard mocap replay``) publishes one JSON object per
capture on a Zenoh key (UTF-8, encoding ``application/json``)::

    {"schema": "offboard.mocap/1",      # required, exactly this string
     "t": 1765000000.123456,            # required: capture time (s), see "clock" below
     "p": [0.12, -0.30, 1.02],          # required: position (m) in the lab frame L
     "q": [1.0, 0.0, 0.0, 0.0],         # optional: attitude of body B in L, (w, x, y, z), unit
     "cov": [1e-6, 1e-6, 1e-6],         # optional: position covariance (m^2): 3 variances or
                                        #   the 3x3 matrix row by row (9 numbers, symmetric)
     "seq": 1234,                       # optional: the bridge's frame counter
     "body": "s500-1"}                  # optional: rigid-body name

The capture time is read on one of two clocks (``camera.clock`` in the run config):

- ``synced``: UNIX time on a clock synchronised with the companion's (chrony or PTP on both);
  the fix's age is measured directly, so the bridge's latency is compensated exactly;
- ``map``: any monotonic clock of the bridge; the least-delayed fix defines the clock offset
  (``ClockMap``), ``camera.latency_s`` adds the known delay before delivery.

A fix that is not JSON, breaks the schema, holds a non-finite number, is older than
``max_age_s`` or not newer than the previous one, or is stamped in the future, is counted under
its reason in :attr:`ZenohMocapSource.dropped` and dropped; an event names it (the first of each
reason at once, then at most one a second with the count). Nothing a bridge sends can raise into
the control loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from offboard.core.types import Vec3

SCHEMA = "offboard.mocap/1"
KEYS = ("schema", "t", "p", "q", "cov", "seq", "body")
DROP_REASONS = ("json", "schema", "non-finite", "old", "out-of-order", "future")
FUTURE_TOLERANCE_S = 0.05  # clock sync error accepted before a stamp counts as "in the future"

FixCallback = Callable[[float, Vec3, float], None]  # (t_capture, p_L, t_received), service clock
EventCallback = Callable[[str, str, str], None]  # (name, detail, level)


@dataclass(frozen=True, slots=True)
class MocapFix:
    """One decoded fix (times on the bridge's clock)."""

    t: float
    p_L: Vec3
    q_LB: tuple[float, float, float, float] | None = None
    cov: tuple[float, ...] | None = None  # 3x3 row-major
    seq: int | None = None
    body: str | None = None


class FixError(ValueError):
    """A malformed fix: ``reason`` is one of DROP_REASONS, the message says what was wrong."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _numbers(v: object, n: tuple[int, ...], what: str) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) not in n:
        sizes = " or ".join(str(k) for k in n)
        raise FixError("schema", f"{what}: expected a list of {sizes} numbers")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise FixError("schema", f"{what}: expected numbers, got {x!r}")
        if not math.isfinite(x):
            raise FixError("non-finite", f"{what}: non-finite value {x!r}")
        out.append(float(x))
    return tuple(out)


def fix_from_mapping(d: Mapping[str, Any]) -> MocapFix:
    """Validate one decoded object against ``offboard.mocap/1``; FixError says why not."""
    if d.get("schema") != SCHEMA:
        raise FixError("schema", f"schema: expected {SCHEMA!r}, got {d.get('schema')!r}")
    unknown = sorted(set(d) - set(KEYS))
    if unknown:
        raise FixError("schema", f"unknown key(s) {', '.join(unknown)}")
    for k in ("t", "p"):
        if k not in d:
            raise FixError("schema", f"missing key {k!r}")
    t = d["t"]
    if isinstance(t, bool) or not isinstance(t, int | float):
        raise FixError("schema", f"t: expected a number (s), got {t!r}")
    if not math.isfinite(t):
        raise FixError("non-finite", f"t: non-finite value {t!r}")
    px, py, pz = _numbers(d["p"], (3,), "p")
    q = None
    if d.get("q") is not None:
        qw, qx, qy, qz = _numbers(d["q"], (4,), "q")
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if abs(norm - 1.0) > 1e-2:
            raise FixError("schema", f"q: not a unit quaternion (norm {norm:.4f})")
        q = (qw / norm, qx / norm, qy / norm, qz / norm)
    cov = None
    if d.get("cov") is not None:
        c = _numbers(d["cov"], (3, 9), "cov")
        if len(c) == 3:
            c = (c[0], 0.0, 0.0, 0.0, c[1], 0.0, 0.0, 0.0, c[2])
        if min(c[0], c[4], c[8]) < 0.0 or any(
            abs(c[i] - c[j]) > 1e-12 + 1e-6 * abs(c[i]) for i, j in ((1, 3), (2, 6), (5, 7))
        ):
            raise FixError("schema", "cov: variances must be >= 0 and the matrix symmetric")
        cov = c
    seq = d.get("seq")
    if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int)):
        raise FixError("schema", f"seq: expected an integer, got {seq!r}")
    body = d.get("body")
    if body is not None and not isinstance(body, str):
        raise FixError("schema", f"body: expected a string, got {body!r}")
    return MocapFix(float(t), (px, py, pz), q, cov, seq, body)


def decode_fix(payload: bytes) -> MocapFix:
    """Bytes on the wire -> a validated fix (FixError: reason and message)."""
    try:
        d = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise FixError("json", f"not JSON: {exc}") from None
    if not isinstance(d, dict):
        raise FixError("json", f"expected a JSON object, got {type(d).__name__}")
    return fix_from_mapping(d)


def encode_fix(fix: MocapFix) -> bytes:
    """A fix -> its ``offboard.mocap/1`` JSON (the optional keys only when set)."""
    d: dict[str, Any] = {"schema": SCHEMA, "t": fix.t, "p": list(fix.p_L)}
    if fix.q_LB is not None:
        d["q"] = list(fix.q_LB)
    if fix.cov is not None:
        d["cov"] = list(fix.cov)
    if fix.seq is not None:
        d["seq"] = fix.seq
    if fix.body is not None:
        d["body"] = fix.body
    return json.dumps(d, allow_nan=False).encode()


class FixClock:
    """The bridge's capture time -> the service clock, and the fix's age (service seconds).

    ``synced``: ``t`` is UNIX time; age = (wall now - t) x time_scale (a simulated vehicle may run
    faster than real time, and the service clock with it). ``map``: a ClockMap."""

    def __init__(
        self,
        mode: str,
        clock: Callable[[], float],
        time_scale: float = 1.0,
        latency_s: float = 0.0,
        wall: Callable[[], float] = time.time,
    ) -> None:
        from offboard.core.clock import ClockMap

        if mode not in ("synced", "map"):
            raise ValueError(f"mocap clock {mode!r}: expected 'synced' or 'map'")
        self.mode = mode
        self.clock = clock
        self.wall = wall
        self.time_scale = time_scale
        self.map = ClockMap(latency_s)

    def to_local(self, t: float) -> tuple[float, float, float]:
        """(t_capture, t_received) on the service clock and the fix's age (s)."""
        t_rx = self.clock()
        if self.mode == "synced":
            age = (self.wall() - t) * self.time_scale
            return t_rx - age, t_rx, age
        t_cap = self.map.to_local(t, t_rx)
        return t_cap, t_rx, t_rx - t_cap


class ZenohMocapSource:
    """Mocap fixes from a Zenoh key to the service: ``start(loop, on_fix)``, ``stop()``.

    Decoding and checks run on Zenoh's thread; only a good fix (and the drop events) hop to the
    event loop, through ``call_soon_threadsafe``."""

    def __init__(
        self,
        open_session: Callable[[], Any],
        key: str,
        fix_clock: FixClock,
        max_age_s: float = 0.2,
        on_event: EventCallback | None = None,
        event_period_s: float = 1.0,
    ) -> None:
        self.open_session = open_session
        self.key = key
        self.fix_clock = fix_clock
        self.max_age_s = max_age_s
        self.on_event = on_event
        self.event_period_s = event_period_s
        self.fixes = 0
        self.dropped: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.last: MocapFix | None = None
        self._t_last = -math.inf
        self._said: dict[str, float] = {}
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._on_fix: FixCallback | None = None
        self._session: Any = None

    def start(self, loop: asyncio.AbstractEventLoop, on_fix: FixCallback) -> None:
        self._loop, self._on_fix = loop, on_fix
        self._session = self.open_session()
        self._session.subscribe(self.key, self._on_sample)
        self._emit("mocap", f"listening for {SCHEMA} fixes on {self.key}", "info")

    def stop(self) -> None:
        self._on_fix = None
        if self._session is not None:
            self._session.close()
            self._session = None

    # --- Zenoh's thread ---------------------------------------------------------------------

    def _on_sample(self, _key: str, payload: bytes, _encoding: str) -> None:
        try:
            self.handle(payload)
        except Exception as exc:  # a bug here must not kill the subscriber either
            self._drop("schema", f"unexpected {type(exc).__name__}: {exc}")

    def handle(self, payload: bytes) -> bool:
        """Check one payload and pass it on; False when dropped (counted, event said)."""
        try:
            fix = decode_fix(payload)
        except FixError as exc:
            self._drop(exc.reason, str(exc))
            return False
        t_cap, t_rx, age = self.fix_clock.to_local(fix.t)
        with self._lock:
            if age > self.max_age_s:
                reason, why = "old", f"{age * 1e3:.0f} ms old (max {self.max_age_s * 1e3:.0f})"
            elif age < -FUTURE_TOLERANCE_S:
                reason, why = "future", f"stamped {-age * 1e3:.0f} ms in the future"
            elif fix.t <= self._t_last:
                reason = "out-of-order"
                why = f"capture time {fix.t:.6f} not after the previous {self._t_last:.6f}"
            else:
                reason, why = "", ""
                self._t_last = fix.t
                self.fixes += 1
                self.last = fix
        if reason:
            self._drop(reason, why)
            return False
        self._call(self._deliver, t_cap, fix.p_L, t_rx)
        return True

    def _deliver(self, t_cap: float, p: Vec3, t_rx: float) -> None:
        on_fix = self._on_fix
        if on_fix is not None:
            on_fix(t_cap, p, t_rx)

    def _drop(self, reason: str, why: str) -> None:
        now = time.monotonic()
        with self._lock:
            self.dropped[reason] = self.dropped.get(reason, 0) + 1
            n = self.dropped[reason]
            last = self._said.get(reason)
            if last is not None and now - last < self.event_period_s:
                return
            self._said[reason] = now
        self._emit(
            "mocap-drop", f"{reason} fix on {self.key} dropped: {why} ({n} so far)", "warning"
        )

    def _emit(self, name: str, detail: str, level: str) -> None:
        if self.on_event is not None:
            self._call(self.on_event, name, detail, level)

    def _call(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None:
            fn(*args)
            return
        with contextlib.suppress(RuntimeError):  # the loop is closed: shutting down
            loop.call_soon_threadsafe(fn, *args)


def mocap_source(camera: Any, svc: Any) -> ZenohMocapSource:
    """The source of a run config's ``camera: {source: zenoh, ...}`` for a FlightService (its
    clock, time scale and event log)."""
    from offboard.io.zenoh_link import LinkConfig, open_session

    if camera.listen:
        link = LinkConfig(mode="peer", listen=(camera.endpoint,))
    else:
        link = LinkConfig(mode="peer", connect=(camera.endpoint,))
    fix_clock = FixClock(
        camera.clock, svc.clock, float(getattr(svc, "time_scale", 1.0)), camera.latency_s
    )
    return ZenohMocapSource(
        lambda: open_session(link),
        camera.key,
        fix_clock,
        max_age_s=camera.max_age_s,
        on_event=svc.event,
    )
