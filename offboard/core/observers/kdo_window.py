"""Sample history of the kernel observer: a linear ring buffer and the resampling of an
irregular window (dropped camera frames, jitter) onto the bank's uniform grid.

Rows are (t, values...). The buffer is written forward, one row per sample, and the newest
``capacity - 1`` rows are moved back to its start when it is full (once every ``slack``
samples), so the newest ``k`` rows are always one contiguous slice: no copy on the fast path
and one row write per sample.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class SampleRing:
    """Fixed-capacity history of rows (t, v_1..v_w), newest last.

    ``buffer`` is the whole store (fixed for the ring's life, so views of it stay valid); the
    valid rows are ``buffer[end - count : end]``."""

    def __init__(self, capacity: int, width: int, slack: int | None = None) -> None:
        if capacity < 4:
            raise ValueError(f"kdo: ring capacity must be >= 4, got {capacity}")
        self.capacity = capacity
        self.width = width
        self.size = capacity + max(slack if slack is not None else 4 * capacity, capacity)
        self.buffer: FloatArray = np.zeros((self.size, width + 1))
        self.end = 0
        self.count = 0

    @property
    def data(self) -> FloatArray:
        """The valid rows, oldest first (a view, for in-place column updates)."""
        out: FloatArray = self.buffer[self.end - self.count : self.end]
        return out

    def clear(self) -> None:
        self.end = 0
        self.count = 0

    def push(self, row: list[float]) -> None:
        end = self.end
        if end == self.size:  # full: keep the newest capacity - 1 rows, at the start
            keep = min(self.count, self.capacity - 1)
            self.buffer[:keep] = self.buffer[end - keep : end]  # no overlap: size >= 2 cap
            end = keep
        self.buffer[end] = row
        self.end = end + 1
        if self.count < self.capacity:
            self.count += 1

    def last(self, k: int) -> FloatArray:
        """The newest k rows (k <= count), oldest first; a view."""
        end = self.end
        out: FloatArray = self.buffer[end - k : end]
        return out


def lagrange_resample(t_src: FloatArray, v_src: FloatArray, t_dst: FloatArray) -> FloatArray:
    """Values at t_dst by local cubic Lagrange interpolation through the 4 nearest samples
    (error O(h^4 y'''')); linear when fewer than 4 samples. t_src increasing."""
    m = t_src.size
    if m < 4:
        return np.stack([np.interp(t_dst, t_src, v_src[:, j]) for j in range(v_src.shape[1])], 1)
    idx = np.clip(np.searchsorted(t_src, t_dst) - 2, 0, m - 4)
    nodes = idx[:, None] + np.arange(4)[None, :]
    x = t_src[nodes]  # (N, 4)
    d = t_dst[:, None] - x  # (N, 4)
    w = np.ones_like(x)
    for j in range(4):
        for k in range(4):
            if j != k:
                w[:, j] *= d[:, k] / (x[:, j] - x[:, k])
    out: FloatArray = np.einsum("nj,njc->nc", w, v_src[nodes])
    return out
