"""Replay protection of ground commands: a freshness window on the sender's clock and a cache of
the command ids seen within it. Pure (no I/O, no clock of its own: the caller passes ``now``).

A command stamped ``t_unix`` by its sender is fresh while ``|now - t_unix| <= window_s`` on the
vehicle's clock ``now``; outside that it is ``stale`` (the offset is reported, so a ground
station whose clock disagrees with the vehicle's sees by how much). A fresh command whose id was
already seen is ``replayed``. An id is remembered until its command can no longer be fresh
(``t_unix + window_s``), so every replay inside the window is caught and nothing is kept for
longer: there is no per-sender sequence number, and no command, however far its clock runs
ahead, can make a later fresh command look old.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

DEFAULT_WINDOW_S = 5.0
DEFAULT_MAX_IDS = 10_000


@dataclass(frozen=True, slots=True)
class Check:
    reason: str  # "" (fresh, first time), "stale" or "replayed"
    offset_s: float  # t_unix - now: how far the sender's stamp is ahead of the vehicle's clock


@dataclass(slots=True)
class ReplayGuard:
    window_s: float = DEFAULT_WINDOW_S
    max_ids: int = DEFAULT_MAX_IDS
    evicted: int = 0  # ids forgotten early because the cache was full (a flood of commands)
    _expiry: dict[str, float] = field(default_factory=dict)
    _heap: list[tuple[float, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.window_s > 0.0:
            raise ValueError(f"replay window {self.window_s} s: must be > 0")
        if self.max_ids < 1:
            raise ValueError(f"replay cache size {self.max_ids}: must be >= 1")

    def __len__(self) -> int:
        return len(self._expiry)

    def check(self, cmd_id: str, t_unix: float, now: float) -> Check:
        """Judge one command and, when it is accepted, remember its id."""
        self._expire(now)
        offset = t_unix - now
        if not abs(offset) <= self.window_s:
            return Check("stale", offset)
        if cmd_id in self._expiry:
            return Check("replayed", offset)
        while len(self._expiry) >= self.max_ids:
            _t, old = heapq.heappop(self._heap)
            if self._expiry.pop(old, None) is not None:
                self.evicted += 1
        expiry = t_unix + self.window_s
        self._expiry[cmd_id] = expiry
        heapq.heappush(self._heap, (expiry, cmd_id))
        return Check("", offset)

    def _expire(self, now: float) -> None:
        while self._heap and self._heap[0][0] < now:
            _t, old = heapq.heappop(self._heap)
            self._expiry.pop(old, None)
