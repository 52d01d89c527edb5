"""The ground station: subscribes to ``offboard/<id>/**`` (one vehicle or all), keeps a live
picture of every vehicle, records to MCAP, and feeds the terminal view and the web dashboard.

Start one programmatically (e.g. from ``offboard demo``)::

    from offboard.app.ground.station import GroundStation
    from offboard.io.zenoh_link import ground_link

    gs = GroundStation(ground_link(["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]),
                       vehicle="all", record="out/flight.mcap")
    gs.start()             # opens the Zenoh session and subscribes (non-blocking)
    gs.snapshot()          # dict: every vehicle's latest values (what the web page shows)
    gs.close()             # unsubscribes, closes the recording and the session

or run the whole tool (view + web) with ``offboard.app.cmd_ground.run_ground(...)``.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.app.ground.recorder import McapRecorder
from offboard.core.types import Vec3
from offboard.io import telemetry as tm
from offboard.io.telemetry import (
    Event,
    HealthSample,
    Message,
    ObserverSample,
    SetpointSample,
    StateSample,
)
from offboard.io.zenoh_link import LinkConfig, Session, open_session

log = logging.getLogger(__name__)


@dataclass(slots=True)
class VehicleView:
    """What the ground station knows of one vehicle (updated on Zenoh's threads, under the
    station's lock)."""

    vehicle_id: str
    state: StateSample | None = None
    setpoint: SetpointSample | None = None
    observer: ObserverSample | None = None
    health: HealthSample | None = None
    events: collections.deque[tuple[float, Event]] = field(
        default_factory=lambda: collections.deque(maxlen=8)
    )
    received: collections.Counter[str] = field(default_factory=collections.Counter)
    lost: collections.Counter[str] = field(default_factory=collections.Counter)
    last_seq: dict[str, int] = field(default_factory=dict)
    last_rx: dict[str, float] = field(default_factory=dict)
    state_rx_times: collections.deque[float] = field(
        default_factory=lambda: collections.deque(maxlen=200)
    )
    latency_ms: float = math.nan

    def state_rate_hz(self, now: float) -> float:
        ts = [t for t in self.state_rx_times if now - t <= 2.0]
        if len(ts) < 2:
            return 0.0
        return (len(ts) - 1) / max(ts[-1] - ts[0], 1e-6)

    def error(self) -> Vec3 | None:
        """Tracking error p - p_ref (m) at the latest state's time: the latest reference is
        carried to that time along its velocity (the streams have different rates)."""
        if self.state is None or self.setpoint is None:
            return None
        p, ref = self.state.state.p_L, self.setpoint.ref
        dt = self.state.t - self.setpoint.t
        if not abs(dt) < 0.2:
            dt = 0.0
        r = (ref.p[0] + ref.v[0] * dt, ref.p[1] + ref.v[1] * dt, ref.p[2] + ref.v[2] * dt)
        return (p[0] - r[0], p[1] - r[1], p[2] - r[2])


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


class GroundStation:
    """See the module docstring. ``vehicle`` is an id or ``"all"``."""

    def __init__(
        self,
        link: LinkConfig | None,
        vehicle: str = "all",
        record: str | Path | None = None,
    ) -> None:
        if vehicle != "all":
            tm.check_vehicle_id(vehicle)
        self.link = link
        self.vehicle = vehicle
        self._lock = threading.Lock()
        self.vehicles: dict[str, VehicleView] = {}
        self.recorder = McapRecorder(record) if record else None
        self.session: Session | None = None
        self.decode_errors = 0
        self.messages = 0
        self._listeners: list[Any] = []

    @property
    def key_exprs(self) -> list[str]:
        """One subscription per stream (a router's access control grants exactly these)."""
        v = "*" if self.vehicle == "all" else self.vehicle
        return [f"{tm.ROOT}/{v}/{s}" for s in tm.STREAMS]

    def start(self) -> GroundStation:
        if self.link is not None and self.session is None:
            self.session = open_session(self.link)
            for k in self.key_exprs:
                self.session.subscribe(k, self.ingest)
        return self

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.recorder is not None:
            self.recorder.close()

    def __enter__(self) -> GroundStation:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_listener(self, fn: Any) -> None:
        """``fn(message)`` called for every decoded message (after the station's update)."""
        self._listeners.append(fn)

    # ------------------------------------------------------------------ ingest
    def ingest(self, key: str, payload: bytes, _encoding: str = "") -> None:
        """Zenoh callback: decode one sample of ``offboard/<id>/<stream>``."""
        try:
            vid, rest = tm.parse_key(key)
        except ValueError:
            return
        if rest not in tm.STREAMS:
            return  # cmd/** and ack are not telemetry
        try:
            msg = tm.decode(payload, vid, rest)
        except tm.TelemetryDecodeError as exc:
            self.decode_errors += 1
            if self.decode_errors <= 5:
                log.warning("%s", exc)
            return
        self.ingest_message(msg)

    def ingest_message(self, msg: Message, rx_wall_ns: int | None = None) -> None:
        now_ns = time.time_ns() if rx_wall_ns is None else rx_wall_ns
        now = time.monotonic()
        with self._lock:
            self.messages += 1
            v = self.vehicles.get(msg.vehicle_id)
            if v is None:
                v = self.vehicles[msg.vehicle_id] = VehicleView(msg.vehicle_id)
            s = msg.stream
            v.received[s] += 1
            last = v.last_seq.get(s)
            if last is not None:
                gap = (msg.seq - last - 1) & 0xFFFFFFFF
                if 0 < gap < 0x7FFFFFFF:
                    v.lost[s] += gap
            v.last_seq[s] = msg.seq
            v.last_rx[s] = now
            smp = msg.sample
            if isinstance(smp, StateSample):
                v.state = smp
                v.state_rx_times.append(now)
                if msg.t_send_ns:
                    v.latency_ms = (now_ns - msg.t_send_ns) / 1e6
            elif isinstance(smp, SetpointSample):
                v.setpoint = smp
            elif isinstance(smp, ObserverSample):
                v.observer = smp
            elif isinstance(smp, HealthSample):
                v.health = smp
            elif isinstance(smp, Event):
                v.events.append((time.time(), smp))
            if self.recorder is not None:
                self.recorder.write(msg, now_ns)
        for fn in self._listeners:
            try:
                fn(msg)
            except Exception:  # a listener never breaks ingestion
                log.exception("ground listener failed")

    # ------------------------------------------------------------------ views
    def snapshot(self) -> dict[str, Any]:
        """JSON-ready picture of every vehicle (the web dashboard's feed)."""
        now = time.monotonic()
        out: dict[str, Any] = {"t_wall": time.time(), "vehicles": {}}
        with self._lock:
            for vid, v in sorted(self.vehicles.items()):
                d: dict[str, Any] = {
                    "received": dict(v.received),
                    "lost": dict(v.lost),
                    "state_rate_hz": round(v.state_rate_hz(now), 2),
                    "latency_ms": _num(v.latency_ms),
                    "age_s": {k: round(now - t, 3) for k, t in v.last_rx.items()},
                }
                if v.state is not None:
                    d["state"] = tm.sample_to_dict(v.state)
                if v.setpoint is not None:
                    d["setpoint"] = tm.sample_to_dict(v.setpoint)
                if v.observer is not None:
                    d["observer"] = tm.sample_to_dict(v.observer)
                if v.health is not None:
                    d["health"] = tm.sample_to_dict(v.health)
                err = v.error()
                d["error"] = None if err is None else [_num(e) for e in err]
                d["events"] = [{"t_wall": tw, **tm.sample_to_dict(e)} for tw, e in list(v.events)]
                out["vehicles"][vid] = d
        return out
