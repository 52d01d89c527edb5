"""The vehicle's telemetry publisher: bounded drop-oldest queue, drained off the control loop.

API for the flight service (ONE publisher per vehicle; every ``offer_*`` call is non-blocking:
a rate check, one ``deque.append`` and an ``Event.set``; encoding and the Zenoh put happen on
the publisher's worker thread)::

    from offboard.io.zenoh_link import open_session, service_link
    from offboard.io.telemetry_pub import TelemetryPublisher, StreamRates
    from offboard.io.telemetry import HealthSample

    session = open_session(service_link("tcp/127.0.0.1:7447"))   # or with auth=ZenohAuth(...)
    pub = TelemetryPublisher(session, "uav1", StreamRates(state_hz=100, health_hz=2))
    pub.start()
    # each control tick (t = the loop's monotonic time in s):
    pub.offer_state(t, state, armed=True, mode="offboard")        # State
    pub.offer_setpoint(t, ref, cmd, thrust_norm=0.52)             # TrajectoryPoint, AttitudeCommand
    pub.offer_observer(t, d_hat, truth=None)                      # DisturbanceEstimate
    pub.offer_health(HealthSample(t, loop_rate_hz=100.0, jitter_p99_s=2e-4, overruns=0,
                                  link_age_s=0.01, vision_age_s=0.03, armed=True,
                                  mode="offboard", estimate_ok=True))
    pub.event("mode", "offboard -> hold", level="info")          # never rate-limited
    ...
    pub.stats()    # PublisherStats: offered / decimated / dropped / sent / errors per stream
    pub.close()    # stops the worker (drains what is queued, up to 0.5 s)

Each ``offer_*`` returns True when the sample was queued, False when the stream's rate
decimated it. A full queue drops its OLDEST sample (counted in ``stats().dropped``) and the
newest wins. Zenoh puts use congestion control DROP, so a stalled subscriber never blocks the
worker either.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from offboard.core.types import AttitudeCommand, DisturbanceEstimate, State, TrajectoryPoint
from offboard.io import telemetry as tm
from offboard.io.telemetry import (
    Event,
    HealthSample,
    ObserverSample,
    Sample,
    SetpointSample,
    StateSample,
    Stream,
)
from offboard.io.zenoh_link import Session

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class StreamRates:
    """Publication rates (Hz) per stream; 0 turns a stream off. Events are never limited."""

    state_hz: float = 100.0
    setpoint_hz: float = 50.0
    observer_hz: float = 50.0
    health_hz: float = 2.0

    def __post_init__(self) -> None:
        for name in ("state_hz", "setpoint_hz", "observer_hz", "health_hz"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 1000.0):
                raise ValueError(f"telemetry rate {name}={v!r}: must be in [0, 1000] Hz")

    def period(self, stream: Stream) -> float:
        hz = {
            "state": self.state_hz,
            "setpoint": self.setpoint_hz,
            "observer": self.observer_hz,
            "health": self.health_hz,
        }.get(stream, 0.0)
        return math.inf if hz <= 0.0 else 1.0 / hz


@dataclass(slots=True)
class StreamCounters:
    offered: int = 0
    decimated: int = 0
    dropped: int = 0
    sent: int = 0
    errors: int = 0


@dataclass(frozen=True, slots=True)
class PublisherStats:
    """Counters per stream, the total dropped from the queue and the queue's high-water mark."""

    streams: dict[str, StreamCounters]
    dropped_total: int
    queue_len: int
    queue_high_water: int

    @property
    def sent_total(self) -> int:
        return sum(c.sent for c in self.streams.values())


class _Decimator:
    """Keeps samples at a target rate despite jitter in the offered times: a phase accumulator
    whose tolerance is half the smaller of the period and the spacing of the offers."""

    __slots__ = ("due", "last", "period", "spacing")

    def __init__(self, period: float) -> None:
        self.period = period
        self.due = -math.inf
        self.last = -math.inf
        self.spacing = period

    def keep(self, t: float) -> bool:
        p = self.period
        if p == math.inf:
            return False
        gap = t - self.last
        if 0.0 < gap < math.inf:
            self.spacing = gap
        self.last = t
        if t < self.due - 0.5 * min(p, self.spacing):
            return False
        # next due one period after this one; resynchronise after a gap or a clock jump
        self.due = self.due + p if abs(t - self.due) < p else t + p
        return True


@dataclass(slots=True)
class _Item:
    stream: Stream
    sample: Sample
    t_send_ns: int


class TelemetryPublisher:
    """One per vehicle. See the module docstring for the API the service calls."""

    def __init__(
        self,
        session: Session,
        vehicle_id: str,
        rates: StreamRates | None = None,
        queue_size: int = 512,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        if queue_size < 1:
            raise ValueError(f"telemetry queue_size={queue_size}: must be >= 1")
        self.vehicle_id = tm.check_vehicle_id(vehicle_id)
        self.rates = rates or StreamRates()
        self._session = session
        self._wall_ns = wall_ns
        self._q: deque[_Item] = deque(maxlen=queue_size)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._priority = 0
        self._counters: dict[str, StreamCounters] = {s: StreamCounters() for s in tm.STREAMS}
        self._dec: dict[str, _Decimator] = {
            s: _Decimator(self.rates.period(s)) for s in tm.STREAMS if s != "events"
        }
        self._seq: dict[str, int] = {s: 0 for s in tm.STREAMS}
        self._dropped_total = 0
        self._high_water = 0
        self._pubs: dict[str, Any] = {}

    # ----------------------------------------------------------------- lifecycle
    def start(self, priority: int = 0) -> TelemetryPublisher:
        """Declare the publishers and start the worker; ``priority`` > 0: SCHED_FIFO for it
        (below a real-time control loop: a worker preempted by normal tasks while it holds the
        GIL would stall the loop until the scheduler runs it again)."""
        if self._thread is not None:
            return self
        self._priority = priority
        prio = {
            "state": ("realtime", True),
            "setpoint": ("data_high", True),
            "observer": ("data_high", True),
            "health": ("data", False),
            "events": ("interactive", False),
        }
        for s in tm.STREAMS:
            p, express = prio[s]
            self._pubs[s] = self._session.declare_publisher(
                tm.key(self.vehicle_id, s), tm.encoding(s), priority=p, express=express
            )
        self._thread = threading.Thread(
            target=self._run, name=f"telemetry-{self.vehicle_id}", daemon=True
        )
        self._thread.start()
        return self

    def close(self, drain_s: float = 0.5) -> None:
        """Stop the worker after sending what is queued (at most ``drain_s``)."""
        if self._thread is None:
            return
        deadline = time.monotonic() + drain_s
        while self._q and time.monotonic() < deadline:
            self._wake.set()
            time.sleep(0.005)
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)
        self._thread = None
        for p in self._pubs.values():
            with contextlib.suppress(Exception):  # the session may already be closed
                p.undeclare()
        self._pubs.clear()

    def __enter__(self) -> TelemetryPublisher:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- the non-blocking API
    def _offer(self, stream: Stream, t: float, make: Callable[[], Sample]) -> bool:
        c = self._counters[stream]
        c.offered += 1
        dec = self._dec.get(stream)
        if dec is not None and not dec.keep(t):
            c.decimated += 1
            return False
        q = self._q
        if len(q) == q.maxlen:
            try:
                oldest = q[0]
                self._counters[oldest.stream].dropped += 1
            except IndexError:  # the worker emptied it meanwhile
                pass
            self._dropped_total += 1
        q.append(_Item(stream, make(), self._wall_ns()))
        n = len(q)
        if n > self._high_water:
            self._high_water = n
        if n == 1:  # the worker drains everything queued once woken: one wake-up per batch
            self._wake.set()
        return True

    def offer_state(self, t: float, state: State, *, armed: bool = False, mode: str = "") -> bool:
        return self._offer("state", t, lambda: StateSample(t, state, armed, mode))

    def offer_setpoint(
        self, t: float, ref: TrajectoryPoint, cmd: AttitudeCommand, thrust_norm: float = math.nan
    ) -> bool:
        return self._offer("setpoint", t, lambda: SetpointSample(t, ref, cmd, thrust_norm))

    def offer_observer(
        self, t: float, estimate: DisturbanceEstimate, truth: DisturbanceEstimate | None = None
    ) -> bool:
        return self._offer("observer", t, lambda: ObserverSample(t, estimate, truth))

    def offer_health(self, health: HealthSample) -> bool:
        return self._offer("health", health.t, lambda: health)

    def offer_sample(self, sample: Sample) -> bool:
        """Any telemetry sample (used by replay); rate limits apply except to events."""
        stream = tm.STREAM_OF[type(sample)]
        return self._offer(stream, sample.t, lambda: sample)

    def event(
        self, name: str, detail: str = "", level: str = "info", t: float | None = None
    ) -> None:
        """Queue an event (mode change, failsafe, command...). ``t`` defaults to monotonic."""
        tt = time.monotonic() if t is None else t
        lvl = level if level in ("debug", "info", "warning", "error") else "info"
        self._offer("events", tt, lambda: Event(tt, str(name), str(detail), lvl))  # type: ignore[arg-type]

    def stats(self) -> PublisherStats:
        return PublisherStats(
            {k: replace(v) for k, v in self._counters.items()},
            self._dropped_total,
            len(self._q),
            self._high_water,
        )

    # ----------------------------------------------------------------- worker
    def _run(self) -> None:
        if self._priority > 0:
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self._priority))
        q = self._q
        while True:
            self._wake.wait(0.2)
            self._wake.clear()
            while True:
                try:
                    item = q.popleft()
                except IndexError:
                    break
                self._send(item)
            if self._stop.is_set():
                return

    def _send(self, item: _Item) -> None:
        c = self._counters[item.stream]
        try:
            sample = item.sample
            if isinstance(sample, HealthSample):
                sample = replace(sample, telemetry_dropped=self._dropped_total)
            seq = self._seq[item.stream]
            self._seq[item.stream] = (seq + 1) & 0xFFFFFFFF
            payload = tm.encode(sample, seq, item.t_send_ns)
            self._pubs[item.stream].put(payload)
            c.sent += 1
        except Exception as exc:  # bad sample or a closed session: count, log, go on
            c.errors += 1
            if c.errors <= 5 or c.errors % 1000 == 0:
                log.warning(
                    "telemetry %s/%s not sent (%d errors): %s",
                    self.vehicle_id,
                    item.stream,
                    c.errors,
                    exc,
                )
