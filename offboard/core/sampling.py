"""Time bases of the vectorised ``sample(t)`` of trajectories and disturbances."""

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
