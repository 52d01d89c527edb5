"""Streaming quantiles of a non-negative quantity (a loop's lateness): a fixed log-spaced
histogram, O(1) per sample and O(bins) per quantile, its size fixed at construction.

Bin 0 holds [0, lo); bin i >= 1 holds [lo * r**(i-1), lo * r**i) with r = 1 + rel; the last
bin also takes everything above ``hi``. A quantile is reported as the upper edge of the bin it
falls in, so it over-states the exact order statistic by less than ``rel`` (relative) or ``lo``
(absolute), never under-states it. :class:`WindowedQuantiles` keeps two such histograms of
``window`` samples each and answers over both: the last ``window`` to ``2 * window`` samples.
"""

from __future__ import annotations

import math

import numpy as np


class LogHistogram:
    def __init__(self, lo: float = 1e-6, hi: float = 10.0, rel: float = 0.05) -> None:
        if not (0.0 < lo < hi and 0.0 < rel < 1.0):
            raise ValueError(f"LogHistogram: need 0 < lo < hi and 0 < rel < 1, got {lo} {hi} {rel}")
        self.lo = lo
        self._inv = 1.0 / math.log1p(rel)
        self.nbins = int(math.ceil(math.log(hi / lo) * self._inv)) + 2
        self._edges = lo * (1.0 + rel) ** np.arange(self.nbins)  # upper edges
        self.counts = np.zeros(self.nbins, dtype=np.int64)
        self.n = 0
        self.max = 0.0

    def index(self, x: float) -> int:
        if not x >= self.lo:  # also NaN
            return 0
        return min(int(math.log(x / self.lo) * self._inv) + 1, self.nbins - 1)

    def add(self, x: float) -> None:
        self.counts[self.index(x)] += 1
        self.n += 1
        if x > self.max:
            self.max = x

    def clear(self) -> None:
        self.counts[:] = 0
        self.n = 0
        self.max = 0.0

    def upper_edge(self, i: int) -> float:
        return float(self._edges[i])


def quantile(hists: list[LogHistogram], q: float) -> float:
    """The q-quantile (0..1) over the union of histograms of the same bins (NaN if empty)."""
    n = sum(h.n for h in hists)
    if n == 0:
        return math.nan
    rank = max(1, math.ceil(q * n))
    counts = hists[0].counts if len(hists) == 1 else np.sum([h.counts for h in hists], axis=0)
    i = int(np.searchsorted(np.cumsum(counts), rank))
    top = max(h.max for h in hists)
    # the top bin is open-ended: the true maximum bounds it better than an edge
    return min(hists[0].upper_edge(i), top) if i < hists[0].nbins else top


class WindowedQuantiles:
    """Quantiles over the most recent ``window`` .. ``2 * window`` samples."""

    def __init__(self, window: int = 500, **bins: float) -> None:
        if window < 1:
            raise ValueError(f"WindowedQuantiles: window {window} < 1")
        self.window = window
        self._cur = LogHistogram(**bins)
        self._prev = LogHistogram(**bins)

    def add(self, x: float) -> None:
        if self._cur.n >= self.window:
            self._prev, self._cur = self._cur, self._prev
            self._cur.clear()
        self._cur.add(x)

    @property
    def n(self) -> int:
        return self._cur.n + self._prev.n

    def quantile(self, q: float) -> float:
        return quantile([self._prev, self._cur], q)

    @property
    def max(self) -> float:
        return max(self._prev.max, self._cur.max) if self.n else math.nan
