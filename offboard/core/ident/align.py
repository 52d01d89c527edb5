"""Our flight log beside PX4's ULog: one clock for both, the delay between two signals, errors.

Clock: each tick of the service's log carries ``t_px4``, PX4's boot time (s) of the newest
attitude sample extrapolated to the tick (``t`` minus the sample's receive time), which is the
clock of the ULog's ``timestamp``. The two clocks need not run at the same rate (PX4 in lockstep
with a simulator runs slower than the wall clock when the machine is loaded), so the map is
t_px4 = offset + rate t, fitted by least squares after dropping the ticks whose residual is
beyond 5 median deviations (a late attitude message); the spread of the rest says how well the
clocks are tied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class AlignError(ValueError):
    """The two logs cannot be aligned (no common clock, no overlap); says why."""


@dataclass(frozen=True, slots=True)
class ClockFit:
    offset_s: float  # t_px4 = offset + rate t
    rate: float
    spread_s: float  # median absolute residual of the ticks kept
    samples: int

    def to_px4(self, t: FloatArray) -> FloatArray:
        return np.asarray(self.offset_s + self.rate * t, dtype=np.float64)


def fit_clock(t: FloatArray, t_px4: FloatArray) -> ClockFit:
    ok = np.isfinite(t) & np.isfinite(t_px4)
    if np.count_nonzero(ok) < 10:
        raise AlignError("fewer than 10 ticks carry t_px4: the logs share no clock")
    x, y = t[ok], t_px4[ok]
    x0 = float(np.median(x))
    keep = np.ones(x.size, dtype=bool)
    for _ in range(3):
        rate, c = np.polyfit(x[keep] - x0, y[keep], 1)
        r = y - (c + rate * (x - x0))
        mad = float(np.median(np.abs(r[keep])))
        keep = np.abs(r) <= max(5.0 * mad, 1e-6)
    rate, c = np.polyfit(x[keep] - x0, y[keep], 1)
    r = y[keep] - (c + rate * (x[keep] - x0))
    return ClockFit(float(c - rate * x0), float(rate), float(np.median(np.abs(r))),
                    int(np.count_nonzero(keep)))


def overlap(t_a: FloatArray, t_b: FloatArray) -> tuple[float, float]:
    lo, hi = max(float(t_a[0]), float(t_b[0])), min(float(t_a[-1]), float(t_b[-1]))
    if not hi > lo:
        raise AlignError("the two logs do not overlap in time")
    return lo, hi


@dataclass(frozen=True, slots=True)
class DelayFit:
    delay_s: float  # the receiver's sample at t matches what the sender held at t - delay
    rms_at_delay: float
    rms_at_zero: float
    samples: int


def interp_columns(t_src: FloatArray, x_src: FloatArray, t: FloatArray) -> FloatArray:
    """Every column of ``x_src`` (sampled at ``t_src``) linearly interpolated at ``t``."""
    return np.column_stack([np.interp(t, t_src, x_src[:, j]) for j in range(x_src.shape[1])])


def estimate_delay(
    t_sent: FloatArray,
    x_sent: FloatArray,
    t_recv: FloatArray,
    x_recv: FloatArray,
    max_delay_s: float = 0.5,
    step_s: float = 0.001,
) -> DelayFit:
    """How long after it was sent a command shows in the receiver's (sparser) log.

    The receiver logs copies of some of the sender's commands. For each shift d in [-max, max]
    the RMS of x_recv(t) - x_sent(t - d) over the receiver's samples is computed, x_sent
    interpolated linearly between its (denser) samples: a copy matches exactly only at the
    instant its command was sent, so the RMS is smallest at d = the latency. Columns (n, k) are
    summed in the RMS.
    """
    if not (math.isfinite(max_delay_s) and max_delay_s > 0 and math.isfinite(step_s)
            and step_s > 0):
        raise AlignError("max delay and step must be finite and > 0")
    lo, hi = overlap(t_recv, t_sent)
    sel = (t_recv >= lo + max_delay_s) & (t_recv <= hi - max_delay_s)
    if np.count_nonzero(sel) < 10:
        raise AlignError("the logs overlap for less than twice the delay searched")
    tr = t_recv[sel]
    xr = x_recv[sel].reshape(tr.size, -1)
    xs = x_sent.reshape(t_sent.size, -1)

    def rms(d: float) -> float:
        e = xr - interp_columns(t_sent, xs, tr - d)
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

    lags = np.arange(-max_delay_s, max_delay_s + 0.5 * step_s, step_s)
    r = np.array([rms(float(d)) for d in lags])
    i = int(np.argmin(r))
    return DelayFit(round(float(lags[i]), 9), float(r[i]), rms(0.0), int(tr.size))


def rms_error(
    t_a: FloatArray, x_a: FloatArray, t_b: FloatArray, x_b: FloatArray
) -> tuple[FloatArray, float, int]:
    """Per-column and total (norm) RMS of a - b over a's samples inside b's span."""
    lo, hi = overlap(t_a, t_b)
    sel = (t_a >= lo) & (t_a <= hi)
    if np.count_nonzero(sel) < 2:
        raise AlignError("fewer than 2 samples overlap")
    xa = x_a[sel]
    bi = np.column_stack([np.interp(t_a[sel], t_b, x_b[:, j]) for j in range(x_b.shape[1])])
    e = xa - bi
    return (
        np.sqrt(np.mean(e**2, axis=0)),
        float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
        int(np.count_nonzero(sel)),
    )


def changes(t: FloatArray, values: list[str]) -> list[tuple[float, str]]:
    """(time, value) at the first sample and at each change of a state signal."""
    out: list[tuple[float, str]] = []
    for ti, v in zip(t, values):
        if not out or out[-1][1] != v:
            out.append((float(ti), v))
    return out
