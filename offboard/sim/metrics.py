"""Figures of a flight, computed from time series (shared by ``offboard sim`` and ``demo``).

Position figures are taken over t >= ``from_s`` (5 s by default). Observer convergence follows
the thesis (Tables 5.1-5.4): the time of the last exit of the estimation error from +-0.1.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

AXES = ("x", "y", "z")
OBS_CHANNELS = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")

FloatArray = NDArray[np.float64]


def _f(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def tracking_figures(t: FloatArray, err: FloatArray, from_s: float) -> dict[str, Any]:
    """pos_rms_m and pos_max_m ({x, y, z, norm}) of the position error (N, 3) over t >= from_s."""
    sel = t >= from_s
    if not np.any(sel):
        sel = np.ones_like(t, dtype=bool)
    e = err[sel]
    norm = np.linalg.norm(e, axis=1)
    rms = {a: _f(float(np.sqrt(np.mean(e[:, i] ** 2)))) for i, a in enumerate(AXES)}
    rms["norm"] = _f(float(np.sqrt(np.mean(norm**2))))
    mx = {a: _f(float(np.max(np.abs(e[:, i])))) for i, a in enumerate(AXES)}
    mx["norm"] = _f(float(np.max(norm)))
    return {"pos_rms_m": rms, "pos_max_m": mx}


def convergence_time(t: FloatArray, err: FloatArray, band: float = 0.1) -> float | None:
    """Last exit of |err| from the band: the first time after which it stays inside.

    0.0 if it never leaves the band; None if it is outside at the end (never converged)."""
    outside = np.abs(err) > band
    if not np.any(outside):
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


def observer_figures(
    t: FloatArray, d_hat: FloatArray, d_true: FloatArray, after_s: float = 5.0
) -> dict[str, dict[str, float | None]]:
    """For each channel: convergence_s, max_abs_after_5s and max_abs_after_convergence."""
    out: dict[str, dict[str, float | None]] = {}
    for i, name in enumerate(OBS_CHANNELS):
        e = d_hat[:, i] - d_true[:, i]
        conv = convergence_time(t, e)
        after = t >= after_s
        m5 = float(np.max(np.abs(e[after]))) if np.any(after) else math.nan
        if conv is None:
            mc = math.nan
        else:
            sel = t >= conv
            mc = float(np.max(np.abs(e[sel]))) if np.any(sel) else math.nan
        out[name] = {
            "convergence_s": conv,
            "max_abs_after_5s": _f(m5),
            "max_abs_after_convergence": _f(mc),
        }
    return out
