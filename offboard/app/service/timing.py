"""Fixed-rate timing on absolute deadlines (STYLE 8).

Tick k is due at ``t0 + k * period``: no drift however long a tick takes. A tick that starts
later than one period after its deadline is an *overrun*: the ticker counts the missed ticks and
runs at once on the latest deadline passed (no burst of catch-up ticks, and no extra period of
delay after a stall). Jitter is the lateness of each tick's wake-up against its deadline.

Every tick yields to the event loop at least once, late or not: the loop shares its thread with
the MAVLink reader, the camera fixes and the safety guard. A loop too slow for its rate (each
tick past the next deadline) used to run tick after tick without yielding: no message was read
and the guard never ran, so the vehicle flew blind on a stale estimate until the mission left
that phase (a SITL test caught it as a 2.4 m tracking error in a fresh-clone CI run).

The safety guard reads two things of the last 100 ticks: how many of them were *late* (started
after an overrun) and the longest *stall* (how late the worst of them was). One scheduler stall
of 100 ms is one late tick that skipped 10 deadlines; a loop too slow for its rate makes tick
after tick late. Measured on the 2-core development machine: the whole machine stalls 40-130 ms
now and then (a plain sleeping probe outside the service sees the same gap at the same instant).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from offboard.core.quantiles import WindowedQuantiles


@dataclass(frozen=True, slots=True)
class TimingStats:
    ticks: int
    overruns: int
    jitter_p50_s: float
    jitter_p99_s: float
    jitter_max_s: float
    rate_hz: float

    @property
    def overrun_fraction(self) -> float:
        return self.overruns / max(self.ticks + self.overruns, 1)


class Ticker:
    """``await ticker.wait_next()`` returns at each deadline: an asyncio sleep of whole
    milliseconds (epoll's resolution), a blocking ``time.sleep`` of the 1-2 ms left but
    ``spin_s`` (nanosleep: tens of microseconds late, none under SCHED_FIFO), then a spin of
    ``spin_s`` to the deadline. The spin used to cover the whole 1-2 ms: 10-20 % of a core per
    service at 100 Hz, which starved the vehicles and services next to it on two cores."""

    def __init__(
        self,
        rate_hz: float,
        clock: Callable[[], float] = time.monotonic,
        spin_s: float = 0.0002,
        window: int = 100_000,
        time_scale: float = 1.0,
    ) -> None:
        if not 1.0 <= rate_hz <= 1000.0:
            raise ValueError(f"rate_hz {rate_hz} out of range 1-1000")
        self.period = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self.clock = clock
        self.spin_s = spin_s
        self.time_scale = time_scale  # clock seconds per wall second (a sped-up simulation)
        self.t0 = math.nan
        self.k = 0
        self.ticks = 0
        self.overruns = 0
        # per tick of the last 100: how late it started past the deadline it missed (0 if none)
        self.recent_stall_s: deque[float] = deque(maxlen=100)
        self.lateness: deque[float] = deque(maxlen=window)
        # the live figure for the health stream: O(1) per tick, read at any time
        self.recent = WindowedQuantiles(window=max(int(5 * rate_hz), 1))
        self._jit: tuple[float, float] = (math.nan, math.nan)
        self._jit_ticks = -1
        self.last_tick_t = -math.inf

    def start(self, t0: float | None = None) -> None:
        self.t0 = self.clock() if t0 is None else t0
        self.k = 0

    def deadline(self, k: int) -> float:
        return self.t0 + k * self.period

    async def wait_next(self) -> tuple[int, float]:
        """Sleep until the next deadline; return (tick index, deadline)."""
        if math.isnan(self.t0):
            self.start()
            due = self.t0
        else:
            self.k += 1
            due = self.deadline(self.k)
            now = self.clock()
            if now > due + self.period:  # overrun: skip the missed deadlines, no burst
                skipped = int((now - due) / self.period)
                self.k += skipped
                self.overruns += skipped
                self.recent_stall_s.append(now - due)
                due = self.deadline(self.k)
            else:
                self.recent_stall_s.append(0.0)
        now = self.clock()
        rem_wall = (due - now) / self.time_scale
        if rem_wall > self.spin_s + 2e-3:
            # asyncio's epoll waits whole milliseconds, rounded UP (and float round-off in the
            # seconds -> ns -> ms conversion can add one more): ask for whole ms ending at least
            # spin_s + 1 ms before the deadline, then spin the rest (at most about 2.2 ms).
            await asyncio.sleep(math.floor((rem_wall - self.spin_s - 1e-3) * 1e3) * 1e-3)
        else:  # late, or nearly due: still one pass of the event loop (I/O, timers, guard)
            await asyncio.sleep(0)
        # datagrams arriving now wait in the socket buffer and are read right after the tick
        rem_wall = (due - self.clock()) / self.time_scale
        if rem_wall > self.spin_s:
            time.sleep(rem_wall - self.spin_s)  # noqa: ASYNC251 (at most 2.2 ms, on purpose)
        while self.clock() < due:  # the last fraction of a millisecond: spin
            pass
        t = self.clock()
        self.lateness.append(t - due)
        self.recent.add(t - due)
        self.ticks += 1
        self.last_tick_t = t
        return self.k, due

    def overruns_recent(self) -> int:
        """Deadlines missed over the last 100 ticks (each late tick skipped int(stall / period))."""
        return sum(int(s / self.period) for s in self.recent_stall_s)

    def late_ticks_recent(self) -> int:
        """Ticks of the last 100 that started after an overrun (each counts once, however many
        deadlines it missed)."""
        return sum(1 for s in self.recent_stall_s if s > 0.0)

    def longest_stall_recent_s(self) -> float:
        """How late the latest-starting of the last 100 ticks was (s past its deadline; 0 if
        none overran)."""
        return max(self.recent_stall_s, default=0.0)

    def recent_jitter_s(self) -> tuple[float, float]:
        """(p99, max) lateness of the last 5-10 s of ticks (NaN before the first tick): a
        streaming histogram, cheap enough for every pass of the safety guard; the p99 errs
        high by less than 5 %; recomputed at most every 25 ticks."""
        if self._jit_ticks < 0 or self.ticks - self._jit_ticks >= 25:
            self._jit = (self.recent.quantile(0.99), self.recent.max)
            self._jit_ticks = self.ticks if self.recent.n else -1
        return self._jit

    def stats(self) -> TimingStats:
        """Exact figures over the whole window (a numpy pass over up to ``window`` samples):
        for the end of a run, not for the loop's thread while it flies."""
        lat = np.asarray(self.lateness) if self.lateness else np.zeros(1)
        return TimingStats(
            ticks=self.ticks,
            overruns=self.overruns,
            jitter_p50_s=float(np.percentile(lat, 50)),
            jitter_p99_s=float(np.percentile(lat, 99)),
            jitter_max_s=float(np.max(lat)),
            rate_hz=self.rate_hz,
        )
