"""Mapping a sensor's capture clock onto the service's clock (pure)."""

from __future__ import annotations

import math


class ClockMap:
    """Maps a source's capture clock onto the service clock: offset = the minimum of (receive
    time - capture time) over the frames, i.e. the least delayed frame defines the offset (the
    transport's latency then shows up as the difference, not as noise). The minimum leaks
    upwards by ``drift`` s/s so that a source clock running slow (a lagging simulator, a drifting
    device clock) is followed; ``latency_s`` is a known delay before delivery (exposure)."""

    def __init__(self, latency_s: float = 0.0, drift: float = 1e-3) -> None:
        self.offset = math.inf
        self.latency_s = latency_s
        self.drift = drift
        self._t_last = math.nan

    def to_local(self, t_source: float, t_rx: float) -> float:
        if math.isfinite(self.offset) and math.isfinite(self._t_last):
            self.offset += max(t_rx - self._t_last, 0.0) * self.drift
        self._t_last = t_rx
        self.offset = min(self.offset, t_rx - t_source)
        return t_source + self.offset - self.latency_s
