"""Sample history of the kernel observer: a mirrored ring buffer and the resampling of an
irregular window (dropped camera frames, jitter) onto the bank's uniform grid.

Rows are (t, values...). The buffer is written twice (at i and i + cap), so the newest ``k``
rows are always one contiguous slice: no copy on the fast path.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class SampleRing:
    """Fixed-capacity history of rows (t, v_1..v_w), newest last."""

    def __init__(self, capacity: int, width: int) -> None:
        if capacity < 4:
            raise ValueError(f"kdo: ring capacity must be >= 4, got {capacity}")
        self.capacity = capacity
        self.width = width
        self._data = np.zeros((2 * capacity, width + 1))
        self._i = -1
        self.count = 0

    @property
    def data(self) -> FloatArray:
        """The whole mirrored store (for in-place column updates of every row)."""
        return self._data

    def clear(self) -> None:
        self._i = -1
        self.count = 0

    def push(self, row: list[float]) -> None:
        self._i = (self._i + 1) % self.capacity
        self._data[self._i] = row
        self._data[self._i + self.capacity] = row
        self.count = min(self.count + 1, self.capacity)

    def last(self, k: int) -> FloatArray:
        """The newest k rows (k <= count), oldest first; a view."""
        end = self._i + self.capacity + 1
        out: FloatArray = self._data[end - k : end]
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
