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
- ``event``: ``name``, ``detail``.
"""

from __future__ import annotations

import json
import lzma
import math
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
        self._f.write(json.dumps(_clean(record), separators=(",", ":")) + "\n")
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
