"""Flight logs: one JSON object per line (``*.jsonl``), exact to the bit.

Python's ``json`` writes floats with ``repr``, which round-trips every float64 exactly, so a
replay reads back the very numbers the controller saw. The first line is the header::

    {"type": "meta", "schema": "offboard.flightlog/1", "source": "sim"|"service", "vehicle": {...},
     "controller": "...", "observer": "...", "gains": {...}, "rate_hz": ..., ...}

then records, each with ``type`` and ``t`` (s, the log's monotonic clock):

- ``tick``: one control-loop tick: ``state`` {p_L, v_L, euler, euler_rate} (the estimate the
  controller used), ``ref`` {p, v, a, yaw, yaw_rate, yaw_acc}, ``cmd`` {euler_r, thrust_n,
  u_zd, feasible}, ``thrust_norm``, ``d_hat_p``, ``d_hat_euler``, ``mode``.
- ``imu``: ``accel_b`` (specific force, FLU, m/s^2), ``gyro_b`` (rad/s), ``euler``.
- ``vision``: ``t_capture``, ``p_L`` (camera measurement), ``ok``.
- ``actuators``: ``forces_n`` (per rotor) or ``pwm_us``.
- ``truth`` (simulation only): ``state``, ``d_p``, ``d_euler``.
- ``event``: ``name``, ``detail`` (``log-dropped``: records the writer could not queue).
"""

from __future__ import annotations

import contextlib
import json
import lzma
import math
import os
import threading
from collections import deque
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

SCHEMA = "offboard.flightlog/1"


class FlightLogError(ValueError):
    """A malformed flight log: names the file and the line."""


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, tuple | list):
        return [_clean(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _clean(v) for k, v in value.items()}
    return value


def encode(record: Mapping[str, Any]) -> str:
    """One record as a JSON line (no newline); non-finite floats as null / "inf" / "-inf"."""
    try:  # the common case: every float finite, no copy of the record
        return json.dumps(record, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps(_clean(record), separators=(",", ":"))


class FlightLogWriter:
    """Append-only writer; flushes every ``flush_every`` records so a crash loses little."""

    def __init__(self, path: str | Path, meta: Mapping[str, Any], flush_every: int = 100) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] = self.path.open("w", encoding="utf-8")
        self._n = 0
        self._flush_every = flush_every
        self.write({"type": "meta", "schema": SCHEMA, **meta})

    def write(self, record: Mapping[str, Any], flush: bool = False) -> None:
        """Append ``record``; ``flush``: to the file now (a rare record that must survive a
        crash, or that someone watches the file for)."""
        self._f.write(encode(record) + "\n")
        self._n += 1
        if flush or self._n % self._flush_every == 0:
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_flight_log(path: str | Path) -> tuple[dict[str, Any], Iterator[dict[str, Any]]]:
    """Return (meta, records) of a ``.jsonl`` or ``.jsonl.xz`` log.

    Raises FlightLogError naming the file and line on bad input.
    """
    p = Path(path)
    try:
        # a shipped log may be xz-compressed (``*.jsonl.xz``): read it as it is
        f: IO[str] = (
            lzma.open(p, "rt", encoding="utf-8")  # noqa: SIM115 (closed by records())
            if p.suffix == ".xz"
            else p.open(encoding="utf-8")
        )
    except OSError as exc:
        raise FlightLogError(f"{p}: cannot open: {exc.strerror}") from exc
    try:
        first = f.readline()
    except (lzma.LZMAError, EOFError) as exc:
        f.close()
        raise FlightLogError(f"{p}: not an xz file ({exc})") from exc
    try:
        meta = json.loads(first)
    except json.JSONDecodeError as exc:
        f.close()
        raise FlightLogError(f"{p}:1: not a flight log (bad JSON: {exc.msg})") from exc
    if not isinstance(meta, dict) or meta.get("type") != "meta" or meta.get("schema") != SCHEMA:
        f.close()
        raise FlightLogError(f"{p}:1: not a flight log (expected a meta line with schema {SCHEMA})")

    def records() -> Iterator[dict[str, Any]]:
        with f:
            for lineno, line in enumerate(f, start=2):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError as exc:
                    raise FlightLogError(f"{p}:{lineno}: bad JSON: {exc.msg}") from exc
                if not isinstance(rec, dict) or "type" not in rec:
                    raise FlightLogError(f"{p}:{lineno}: record without a type")
                yield rec

    return meta, records()


class QueuedFlightLog:
    """A :class:`FlightLogWriter` behind a bounded queue and a writer thread, for the control
    loop's thread: ``write`` is one ``deque.append`` (the record must not change afterwards);
    encoding, writing and flushing happen on the thread, which wakes every ``period_s``.

    Nothing is lost while the writer keeps up; a full queue (``maxlen`` records: minutes of a
    flight at 100 Hz) drops the NEWEST record, counts it in ``dropped`` and, once there is room
    again, writes an ``event`` record ``log-dropped`` with the count, so a gap in the log is
    never silent. ``priority`` > 0: SCHED_FIFO for the thread (see the flight service: a thread
    that holds the GIL must not be preempted by normal tasks while the loop waits for it)."""

    def __init__(
        self,
        path: str | Path,
        meta: Mapping[str, Any],
        maxlen: int = 50_000,
        period_s: float = 0.05,
        priority: int = 0,
    ) -> None:
        self._w = FlightLogWriter(path, meta, flush_every=1 << 30)
        self.path = self._w.path
        self._q: deque[Mapping[str, Any]] = deque()
        self._maxlen = maxlen
        self._period = period_s
        self._priority = priority
        self.dropped = 0
        self._reported = 0
        self.written = 0
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flight-log", daemon=True)
        self._thread.start()

    def write(self, record: Mapping[str, Any], flush: bool = False) -> None:
        """Queue ``record``; ``flush``: wake the writer now (an event someone watches for)."""
        if len(self._q) >= self._maxlen:
            self.dropped += 1
            return
        self._q.append(record)
        if flush:
            self._wake.set()

    def _drain(self) -> None:
        q, w = self._q, self._w
        while q:
            if self.dropped > self._reported:  # room again: say what was lost, in place
                n = self.dropped
                w.write({"type": "event", "t": q[0].get("t"), "name": "log-dropped",
                         "detail": f"{n - self._reported} records dropped (queue full)"})
                self._reported = n
            w.write(q.popleft())
            self.written += 1
        w._f.flush()

    def _run(self) -> None:
        if self._priority > 0:
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self._priority))
        while not self._stop.is_set():
            self._wake.wait(self._period)
            self._wake.clear()
            self._drain()

    def close(self) -> None:
        """Write what is queued, then close the file (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=10.0)
        self._drain()
        if self.dropped > self._reported:
            self._w.write({"type": "event", "t": None, "name": "log-dropped",
                           "detail": f"{self.dropped - self._reported} records dropped"})
            self._reported = self.dropped
        self._w.close()

    def __enter__(self) -> QueuedFlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
