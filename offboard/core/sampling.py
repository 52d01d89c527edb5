"""Time bases of the vectorised ``sample(t)`` of trajectories and disturbances, and the
tabulated signals the disturbances evaluate (:class:`Table`)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def as_times(t: npt.ArrayLike) -> FloatArray:
    """``t`` as a 1-D float64 array of times (s); a scalar becomes one sample."""
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"sample: expected a 1-D array of times, got shape {arr.shape}")
    return arr


class Table:
    """Values y_k (and optionally slopes) of m channels on the grid t_k = k h, k = 0..n-1.
    Evaluation clamps t to [0, t_end]: cubic Hermite with slopes, else linear."""

    hdy: FloatArray | None

    def __init__(self, h: float, y: FloatArray, dy: FloatArray | None) -> None:
        self.h = h
        self.n = y.shape[0]
        self.t_end = (self.n - 1) * h
        self.y = y
        self.hdy = None if dy is None else h * dy
        self._y_rows: list[tuple[float, ...]] = [tuple(r) for r in y.tolist()]
        self._hdy_rows: list[tuple[float, ...]] | None = (
            None if self.hdy is None else [tuple(r) for r in self.hdy.tolist()]
        )

    def at(self, t: float) -> list[float]:
        if t <= 0.0:
            return list(self._y_rows[0])
        if t >= self.t_end:
            return list(self._y_rows[-1])
        x = t / self.h
        k = int(x)
        if k >= self.n - 1:
            k = self.n - 2
        u = x - k
        y0, y1 = self._y_rows[k], self._y_rows[k + 1]
        if self._hdy_rows is None:
            return [a + u * (b - a) for a, b in zip(y0, y1)]
        d0, d1 = self._hdy_rows[k], self._hdy_rows[k + 1]
        um = 1.0 - u
        h00 = (1.0 + 2.0 * u) * um * um
        h10 = u * um * um
        h01 = u * u * (3.0 - 2.0 * u)
        h11 = u * u * (u - 1.0)
        return [h00 * a + h10 * da + h01 * b + h11 * db for a, da, b, db in zip(y0, d0, y1, d1)]

    def sample(self, t: FloatArray) -> FloatArray:
        tc = np.clip(t, 0.0, self.t_end)
        x = tc / self.h
        k = np.minimum(x.astype(np.int64), self.n - 2)
        u = (x - k)[:, None]
        y0, y1 = self.y[k], self.y[k + 1]
        if self.hdy is None:
            out: FloatArray = y0 + u * (y1 - y0)
        else:
            um = 1.0 - u
            out = (
                (1.0 + 2.0 * u) * um * um * y0
                + u * um * um * self.hdy[k]
                + u * u * (3.0 - 2.0 * u) * y1
                + u * u * (u - 1.0) * self.hdy[k + 1]
            )
        return out
