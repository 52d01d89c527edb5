"""``offboard ground replay FILE``: play a recording back through the ground station (view,
web) at its recorded pace, and optionally re-publish it on Zenoh byte for byte."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from offboard.app.ground.recorder import read_recording
from offboard.app.ground.station import GroundStation
from offboard.io import telemetry as tm
from offboard.io.telemetry import Message
from offboard.io.zenoh_link import Session


def republish(session: Session) -> Callable[[Message], None]:
    """A sink that puts each message on its original key with its original seq and stamp, so
    subscribers receive the very payloads that were recorded."""

    def put(msg: Message) -> None:
        payload = tm.encode(msg.sample, msg.seq, msg.t_send_ns)
        session.put(tm.key(msg.vehicle_id, msg.stream), payload, tm.encoding(msg.stream))

    return put


def replay(
    path: str | Path,
    station: GroundStation | None = None,
    sinks: tuple[Callable[[Message], None], ...] = (),
    speed: float = 1.0,
    stop: threading.Event | None = None,
) -> int:
    """Feed the recording to ``station`` and ``sinks``; ``speed`` <= 0 plays as fast as it can.
    Returns the number of messages played."""
    n = 0
    t0_rec: int | None = None
    t0 = time.monotonic()
    for rec in read_recording(path):
        if stop is not None and stop.is_set():
            break
        if t0_rec is None:
            t0_rec = rec.log_time_ns
        if speed > 0:
            due = t0 + (rec.log_time_ns - t0_rec) / 1e9 / speed
            delay = due - time.monotonic()
            if delay > 0:
                if stop is not None:
                    if stop.wait(delay):
                        break
                else:
                    time.sleep(delay)
        if station is not None:
            station.ingest_message(rec.message)
        for sink in sinks:
            sink(rec.message)
        n += 1
    return n
