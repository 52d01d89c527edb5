"""Figures that characterise a PX4 SIH flight, computed the same way on a recorded ULog and on the
simulated vehicle's ``px4-sih`` profile, and their comparison (the calibration table).

Every function takes plain arrays (seconds, metres, m/s^2, rad) and returns numbers: no I/O.

- accelerometer noise: the white part of the signal per axis, from the first differences (which
  remove the flight's own slow accelerations) by their median absolute deviation (robust to
  the few touch-down impacts): 1.4826 MAD(diff(a)) / sqrt(2), over the airborne samples;
- estimate-vs-truth: RMS per axis and the drift time scale, the lag at which the error's
  autocorrelation first falls below 1/e;
- on-ground z: the estimate's z (NED) at arming, the truth being on the floor;
- attitude step response: a second-order-plus-dead-time model fitted from the attitude
  set-point to the attitude (roll and pitch together), reported as the 10-90 % rise of its step;
- hover thrust: the median normalised collective thrust while airborne.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

TOLERANCE = 0.30  # a simulated figure within 30 % of the recorded one


def accel_noise(acc: npt.ArrayLike, mask: npt.ArrayLike | None = None) -> tuple[float, ...]:
    """White-noise sigma per axis of an (N, 3) accelerometer series sampled at a fixed rate.

    ``mask`` selects the samples to use (motors on); runs of selected samples are differenced
    within themselves only, so a gap never counts as a step."""
    a = np.asarray(acc, dtype=float)
    m = np.ones(len(a), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    both = m[1:] & m[:-1]
    d = np.diff(a, axis=0)[both]
    if len(d) < 10:
        raise ValueError(f"accel_noise: {len(d)} usable samples, need at least 10")
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return tuple(float(s) for s in 1.4826 * mad / math.sqrt(2.0))


def decorrelation_time(t: npt.ArrayLike, e: npt.ArrayLike) -> float:
    """Lag (s) at which the autocorrelation of ``e`` (mean removed) first drops below 1/e.
    ``t`` must be (nearly) evenly spaced."""
    tt = np.asarray(t, dtype=float)
    x = np.asarray(e, dtype=float)
    x = x - x.mean()
    if len(x) < 20 or not np.any(x):
        return math.nan
    dt = float(np.median(np.diff(tt)))
    n = len(x)
    f = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    ac = ac / ac[0]
    below = np.nonzero(ac < math.exp(-1.0))[0]
    return float(below[0] * dt) if len(below) else math.nan


@dataclass(frozen=True, slots=True)
class EstimateError:
    """Estimate minus truth over one flight (per axis x, y, z of the frame given)."""

    rms_m: tuple[float, float, float]
    rms_norm_m: float
    drift_s: tuple[float, float, float]


def estimate_error(t: npt.ArrayLike, est: npt.ArrayLike, truth: npt.ArrayLike) -> EstimateError:
    """RMS and drift time scale of ``est - truth`` ((N, 3) arrays on the same times ``t``),
    resampled to an even 20 Hz grid for the autocorrelation."""
    tt = np.asarray(t, dtype=float)
    e = np.asarray(est, dtype=float) - np.asarray(truth, dtype=float)
    if len(tt) < 20:
        raise ValueError(f"estimate_error: {len(tt)} samples, need at least 20")
    rms = np.sqrt(np.mean(e**2, axis=0))
    grid = np.arange(tt[0], tt[-1], 0.05)
    drift = tuple(decorrelation_time(grid, np.interp(grid, tt, e[:, i])) for i in range(3))
    return EstimateError(
        (float(rms[0]), float(rms[1]), float(rms[2])),
        float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
        (drift[0], drift[1], drift[2]),
    )


def _second_order(u: Array, dt: float, wn: float, zeta: float, delay_n: int) -> Array:
    """Unit-gain second-order response of ``u`` (delayed by delay_n samples, at rest on its
    first value), bilinear discretisation."""
    from scipy.signal import bilinear, lfilter

    b, a = bilinear([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn], fs=1.0 / dt)
    u0 = float(u[0])
    ud = u - u0
    if delay_n:
        ud = np.concatenate([np.zeros(delay_n), ud[: len(ud) - delay_n]])
    y: Array = np.asarray(lfilter(b, a, ud), dtype=float) + u0
    return y


@dataclass(frozen=True, slots=True)
class StepFit:
    """Second-order-plus-dead-time model of attitude set-point -> attitude, and its step."""

    delay_s: float
    wn_rad_s: float
    zeta: float
    rise_s: float  # 10-90 % of the model's step, dead time excluded
    overshoot: float
    fit_r2: float


def step_metrics(wn: float, zeta: float, delay_s: float = 0.0) -> tuple[float, float]:
    """(10-90 % rise s, overshoot fraction) of a unit second-order step (dead time excluded)."""
    dt = 1e-3
    u = np.ones(int(20.0 / max(wn, 0.5) / dt) + 10)
    u[0] = 0.0
    y = _second_order(u, dt, wn, zeta, 0)
    t10 = float(np.argmax(y >= 0.1) * dt)
    t90 = float(np.argmax(y >= 0.9) * dt)
    return t90 - t10, max(0.0, float(y.max()) - 1.0)


def fit_attitude_step(
    t: npt.ArrayLike, sp: npt.ArrayLike, y: npt.ArrayLike, rate_hz: float = 100.0
) -> StepFit:
    """Fit set-point -> attitude (one or more columns: roll, pitch in rad, fitted jointly) with a
    second-order-plus-dead-time model by grid search on (delay, wn, zeta)."""
    tt = np.asarray(t, dtype=float)
    S = np.asarray(sp, dtype=float).reshape(len(tt), -1)
    Y = np.asarray(y, dtype=float).reshape(len(tt), -1)
    dt = 1.0 / rate_hz
    grid = np.arange(tt[0], tt[-1], dt)
    if len(grid) < 100:
        raise ValueError("fit_attitude_step: less than 1 s of data")
    Sg = np.stack([np.interp(grid, tt, S[:, i]) for i in range(S.shape[1])], axis=1)
    Yg = np.stack([np.interp(grid, tt, Y[:, i]) for i in range(Y.shape[1])], axis=1)
    var = float(np.sum((Yg - Yg.mean(axis=0)) ** 2))
    if var <= 0.0:
        raise ValueError("fit_attitude_step: the attitude never moves")
    best = (math.inf, 0.0, 0.0, 0.0)

    def cost(d: int, wn: float, z: float) -> float:
        return float(
            sum(np.sum((_second_order(Sg[:, i], dt, wn, z, d) - Yg[:, i]) ** 2)
                for i in range(Sg.shape[1]))
        )

    for d in range(0, 16, 1):
        for wn in np.arange(4.0, 40.0, 2.0):
            for z in (0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2):
                c = cost(d, float(wn), z)
                if c < best[0]:
                    best = (c, float(d), float(wn), z)
    # refine wn and zeta around the best grid point
    _c0, d0, wn0, z0 = best
    for wn in np.arange(wn0 - 2.0, wn0 + 2.01, 0.25):
        for z in np.arange(max(0.2, z0 - 0.1), z0 + 0.101, 0.02):
            c = cost(int(d0), float(wn), float(z))
            if c < best[0]:
                best = (c, d0, float(wn), float(z))
    c_best, d_best, wn_best, z_best = best
    rise, over = step_metrics(wn_best, z_best)
    return StepFit(d_best * dt, wn_best, z_best, rise, over, 1.0 - c_best / var)


def hover_thrust(thrust: npt.ArrayLike, airborne: npt.ArrayLike) -> float:
    """Median normalised collective thrust over the airborne samples."""
    th = np.asarray(thrust, dtype=float)[np.asarray(airborne, dtype=bool)]
    th = th[np.isfinite(th)]
    if len(th) == 0:
        raise ValueError("hover_thrust: no airborne samples")
    return float(np.median(th))


@dataclass(frozen=True, slots=True)
class Row:
    """One line of the calibration table."""

    name: str
    recorded: float
    simulated: float
    unit: str

    @property
    def rel_error(self) -> float:
        if self.recorded == 0.0:
            return math.inf if self.simulated != 0.0 else 0.0
        return abs(self.simulated - self.recorded) / abs(self.recorded)

    @property
    def ok(self) -> bool:
        return math.isfinite(self.simulated) and self.rel_error <= TOLERANCE


def compare(
    recorded: dict[str, float], simulated: dict[str, float], units: dict[str, str] | None = None
) -> list[Row]:
    """Rows for every figure in ``recorded`` (a figure missing from ``simulated`` is NaN, so it
    fails)."""
    u = units or {}
    return [
        Row(k, float(v), float(simulated.get(k, math.nan)), u.get(k, ""))
        for k, v in recorded.items()
    ]


def format_table(rows: list[Row]) -> str:
    lines = [f"{'figure':34}{'recorded':>11}{'simulated':>11}{'error':>8}  ok"]
    for r in rows:
        lines.append(
            f"{r.name + (' (' + r.unit + ')' if r.unit else ''):34}{r.recorded:11.3f}"
            f"{r.simulated:11.3f}{100 * r.rel_error:7.0f}%  {'yes' if r.ok else 'NO'}"
        )
    return "\n".join(lines)
