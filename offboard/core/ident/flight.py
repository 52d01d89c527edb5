"""Vehicle parameters from a recorded flight (the flight-log format of ``offboard.io.flightlog``).

Two regressions, each on data the log already holds:

Thrust (eq. 3.2a, DESIGN 3.6): the accelerometer reads the specific force, whose body-z
component is the collective thrust over the mass, so with U1 the thrust the log says was applied

    a_z^B = theta U1,   theta = s / m

where s is the ratio of the real thrust to the logged one (1 when the logged forces are the real
ones, the thrust-curve scale when they come from commands through the motor curve). One number,
two readings: the equivalent mass 1/theta (when the curve is right) or the thrust scale
theta m_file (when the mass is right); either gives the hover thrust g / theta in logged newtons.
Without IMU records the integral form over short windows of the state estimate is used instead:
Delta v_L + g e_z Delta t = theta int R(Theta) e_z U1 dt.

Rotation (Euler's equation, eq. 3.2b in body rates): over a short window,

    Delta omega_i = kappa_i int [tau_i - (omega x I omega)_i - (omega x J_r omega_r e_z)_i] dt

with the torques tau from the logged rotor forces through the mixer (eq. 2.28 / DESIGN 3.5) and
the small coupling terms from the file's inertia. kappa_i = 1 / I_i is the angular acceleration
per newton metre; 1 / kappa_i is the effective inertia (the real inertia over the same force
scale s). The integral form avoids differentiating the gyro.

Confidence intervals come from batch means: the samples are cut into ``blocks`` contiguous
blocks, each block gives its own estimate, and the interval is the global estimate +- t(0.975,
blocks - 1) times the blocks' standard error. Coloured residuals (the controller, the motor
lag, gusts) make the ordinary least-squares interval far too narrow; batch means do not.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy import stats

from offboard.core import model
from offboard.core.types import VehicleParams

FloatArray = npt.NDArray[np.float64]
ThrustSource = Literal["auto", "actuators", "cmd"]


class FlightDataError(ValueError):
    """The log lacks what a regression needs (says which records or fields)."""


@dataclass(frozen=True, slots=True)
class FlightSeries:
    """Time series pulled out of a flight log (each kind sorted by time)."""

    tick_t: FloatArray  # (n,)
    tick_p: FloatArray  # (n, 3) estimate, L
    tick_v: FloatArray  # (n, 3)
    tick_euler: FloatArray  # (n, 3)
    tick_euler_rate: FloatArray  # (n, 3)
    tick_thrust_n: FloatArray  # (n,) commanded U1
    imu_t: FloatArray  # (k,)
    imu_accel_b: FloatArray  # (k, 3)
    imu_gyro_b: FloatArray  # (k, 3)
    act_t: FloatArray  # (j,)
    act_forces_n: FloatArray | None  # (j, 4) logged rotor forces
    act_pwm_us: FloatArray | None  # (j, 4)
    skipped: dict[str, int] = field(default_factory=dict)  # record kind -> malformed count


def _vec(rec: Mapping[str, Any], *keys: str, n: int = 3) -> list[float] | None:
    v: Any = rec
    for k in keys:
        if not isinstance(v, Mapping) or k not in v:
            return None
        v = v[k]
    if not isinstance(v, list | tuple) or len(v) != n:
        return None
    try:
        out = [float(x) for x in v]
    except (TypeError, ValueError):
        return None
    return out if all(math.isfinite(x) for x in out) else None


def extract_series(records: Iterable[Mapping[str, Any]]) -> FlightSeries:
    """Collect tick, imu and actuators records; malformed ones are counted, not fatal."""
    tk: list[list[float]] = []
    im: list[list[float]] = []
    af: list[list[float]] = []
    ap: list[list[float]] = []
    skipped: dict[str, int] = {}

    def skip(kind: str) -> None:
        skipped[kind] = skipped.get(kind, 0) + 1

    for rec in records:
        kind = rec.get("type")
        t_raw = rec.get("t")
        if kind not in ("tick", "imu", "actuators"):
            continue
        if not isinstance(t_raw, int | float) or not math.isfinite(float(t_raw)):
            skip(str(kind))
            continue
        t = float(t_raw)
        if kind == "tick":
            p, v = _vec(rec, "state", "p_L"), _vec(rec, "state", "v_L")
            e, er = _vec(rec, "state", "euler"), _vec(rec, "state", "euler_rate")
            cmd = rec.get("cmd")
            u1 = cmd.get("thrust_n") if isinstance(cmd, Mapping) else None
            if p is None or v is None or e is None or er is None \
                    or not isinstance(u1, int | float) or not math.isfinite(float(u1)):
                skip("tick")
                continue
            tk.append([t, *p, *v, *e, *er, float(u1)])
        elif kind == "imu":
            a, g = _vec(rec, "accel_b"), _vec(rec, "gyro_b")
            if a is None or g is None:
                skip("imu")
                continue
            im.append([t, *a, *g])
        else:
            f = _vec(rec, "forces_n", n=4)
            w = _vec(rec, "pwm_us", n=4)
            if f is not None:
                af.append([t, *f])
            elif w is not None:
                ap.append([t, *w])
            else:
                skip("actuators")
    T = np.asarray(tk, dtype=np.float64).reshape(-1, 14)
    T = T[np.argsort(T[:, 0], kind="stable")]
    I = np.asarray(im, dtype=np.float64).reshape(-1, 7)
    I = I[np.argsort(I[:, 0], kind="stable")]
    use_f = len(af) >= len(ap)
    A = np.asarray(af if use_f else ap, dtype=np.float64).reshape(-1, 5)
    A = A[np.argsort(A[:, 0], kind="stable")]
    return FlightSeries(
        tick_t=T[:, 0], tick_p=T[:, 1:4], tick_v=T[:, 4:7], tick_euler=T[:, 7:10],
        tick_euler_rate=T[:, 10:13], tick_thrust_n=T[:, 13],
        imu_t=I[:, 0], imu_accel_b=I[:, 1:4], imu_gyro_b=I[:, 4:7],
        act_t=A[:, 0],
        act_forces_n=A[:, 1:5] if (use_f and A.shape[0]) else None,
        act_pwm_us=A[:, 1:5] if (not use_f and A.shape[0]) else None,
        skipped=skipped,
    )


# --- helpers ---------------------------------------------------------------------------------


def _zoh(t_src: FloatArray, x_src: FloatArray, t: FloatArray) -> FloatArray:
    """Zero-order hold: the last source sample at or before each t (the first one before it)."""
    i = np.searchsorted(t_src, t, side="right") - 1
    return np.asarray(x_src[np.clip(i, 0, t_src.size - 1)], dtype=np.float64)


def _lag(t: FloatArray, u: FloatArray, tau_s: float) -> FloatArray:
    """First-order lag of a zero-order-held input (the motor lag of the simulator, DESIGN 3.7)."""
    if tau_s <= 0.0 or u.size < 2:
        return u.copy()
    y = np.empty_like(u)
    y[0] = u[0]
    for k in range(1, u.size):
        d = math.exp(-(t[k] - t[k - 1]) / tau_s)
        y[k] = u[k - 1] + (y[k - 1] - u[k - 1]) * d
    return y


def _rotor_forces(series: FlightSeries, params: VehicleParams) -> FloatArray | None:
    if series.act_forces_n is not None:
        return series.act_forces_n
    if series.act_pwm_us is not None:
        c = params.motor
        out = np.vectorize(lambda w: model.force_from_pwm(c, float(w)))(series.act_pwm_us)
        return np.asarray(out, dtype=np.float64)
    return None


@dataclass(frozen=True, slots=True)
class Estimate:
    """A scalar estimate with its 95 % confidence interval (batch means)."""

    value: float
    ci_low: float
    ci_high: float
    n: int  # samples or windows used
    blocks: int

    @property
    def half_width(self) -> float:
        return 0.5 * (self.ci_high - self.ci_low)

    @property
    def rel_half_width(self) -> float:
        return self.half_width / abs(self.value) if self.value else math.inf

    def inverted(self) -> Estimate:
        """1 / x with the interval mapped through (valid when the interval excludes 0)."""
        lo, hi = sorted((1.0 / self.ci_high, 1.0 / self.ci_low)) if self.ci_low > 0.0 \
            else (-math.inf, math.inf)
        return Estimate(1.0 / self.value, lo, hi, self.n, self.blocks)

    def scaled(self, k: float) -> Estimate:
        lo, hi = sorted((self.ci_low * k, self.ci_high * k))
        return Estimate(self.value * k, lo, hi, self.n, self.blocks)


def _origin_slope(y: FloatArray, x: FloatArray, blocks: int) -> Estimate:
    """Least squares y = theta x with a batch-means 95 % interval (rows in time order)."""
    n = y.size
    sxx = float(x @ x)
    if n < 2 * blocks or sxx <= 0.0:
        raise FlightDataError(f"too few informative samples ({n}) for {blocks} blocks")
    theta = float(x @ y) / sxx
    parts = [(yb, xb) for yb, xb in zip(np.array_split(y, blocks), np.array_split(x, blocks))]
    per = np.array([float(xb @ yb) / float(xb @ xb) for yb, xb in parts if float(xb @ xb) > 0.0])
    if per.size < 2:
        raise FlightDataError("no excitation in most blocks")
    se = float(np.std(per, ddof=1)) / math.sqrt(per.size)
    h = float(stats.t.ppf(0.975, per.size - 1)) * se
    return Estimate(theta, theta - h, theta + h, n, int(per.size))


# --- thrust ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ThrustResult:
    theta: Estimate  # acceleration per logged newton (1/kg)
    mass_kg: Estimate  # 1 / theta
    thrust_scale: Estimate  # theta * m_file
    hover_thrust_n: Estimate  # g / theta, in logged newtons
    hover_thrust_norm: float  # through the file's motor curve (DESIGN 5)
    method: str  # "imu specific force" | "velocity increments"
    thrust_source: str
    residual_rms_m_s2: float
    accel_bias_z_m_s2: float | None = None  # removed, estimated on the ground at rest
    rest_samples: int = 0


def accel_bias_at_rest(series: FlightSeries, params: VehicleParams, z_lift_m: float = 0.05,
                       margin_s: float = 0.5, min_samples: int = 20) -> tuple[float | None, int]:
    """Body-z accelerometer bias from samples on the ground at rest before take-off.

    Resting on the ground the specific force is g along the lab's up axis whatever the thrust
    (the floor carries the rest of the weight): a_z^B = g cos(phi) cos(theta). Rest: more than
    ``margin_s`` before the estimate first rises above ``z_lift_m``, gyro below 0.05 rad/s and
    speed below 0.1 m/s. None when fewer than ``min_samples`` such samples.
    """
    if series.imu_t.size == 0 or series.tick_t.size == 0:
        return None, 0
    up = np.flatnonzero(series.tick_p[:, 2] > z_lift_m)
    if up.size == 0:
        return None, 0
    t_lift = float(series.tick_t[up[0]]) - margin_s
    t = series.imu_t
    e = _zoh(series.tick_t, series.tick_euler, t)
    speed = np.linalg.norm(_zoh(series.tick_t, series.tick_v, t), axis=1)
    still = np.linalg.norm(series.imu_gyro_b, axis=1) < 0.05
    rest = (t < t_lift) & (t >= series.tick_t[0]) & still & (speed < 0.1)
    n = int(np.count_nonzero(rest))
    if n < min_samples:
        return None, n
    g_b = params.gravity_m_s2 * np.cos(e[rest, 0]) * np.cos(e[rest, 1])
    return float(np.mean(series.imu_accel_b[rest, 2] - g_b)), n


def _thrust_input(series: FlightSeries, params: VehicleParams, source: ThrustSource,
                  t: FloatArray) -> tuple[FloatArray, str]:
    forces = _rotor_forces(series, params) if source in ("auto", "actuators") else None
    if forces is not None:
        what = "actuators forces_n" if series.act_forces_n is not None \
            else "actuators pwm_us through the motor curve"
        return _zoh(series.act_t, forces.sum(axis=1), t), what
    if source == "actuators":
        raise FlightDataError("no actuators records with forces_n or pwm_us in the log")
    if series.tick_t.size < 2:
        raise FlightDataError("no tick records with cmd.thrust_n in the log")
    # The commanded thrust, held between ticks, through the motor lag, sampled at t.
    grid = np.union1d(series.tick_t, t)
    u = _zoh(series.tick_t, series.tick_thrust_n, grid)
    y = _lag(grid, u, params.motor_time_constant_s)
    return np.interp(t, grid, y), "tick cmd.thrust_n through the motor lag"


def _airborne(series: FlightSeries, t: FloatArray, z_min_m: float) -> npt.NDArray[np.bool_]:
    if series.tick_t.size == 0:
        return np.ones(t.size, dtype=bool)
    z = _zoh(series.tick_t, series.tick_p[:, 2], t)
    return np.asarray(z > z_min_m, dtype=bool)


def identify_thrust(
    series: FlightSeries,
    params: VehicleParams,
    source: ThrustSource = "auto",
    t_start: float = -math.inf,
    t_end: float = math.inf,
    z_min_m: float = 0.15,
    blocks: int = 10,
    use_imu: bool = True,
    rest_bias: bool = True,
) -> ThrustResult:
    """theta = s / m from the specific force (or velocity increments) against the logged U1.

    With ``rest_bias``, an accelerometer bias measured on the ground before take-off (see
    :func:`accel_bias_at_rest`) is removed from the specific force first.
    """
    g = params.gravity_m_s2
    bias: float | None = None
    n_rest = 0
    if use_imu and series.imu_t.size >= 2 * blocks:
        t = series.imu_t
        sel = (t >= t_start) & (t <= t_end) & _airborne(series, t, z_min_m)
        u1, what = _thrust_input(series, params, source, t[sel])
        y = series.imu_accel_b[sel, 2]
        if rest_bias:
            bias, n_rest = accel_bias_at_rest(series, params)
            if bias is not None:
                y = y - bias
        x = u1
        method = "imu specific force"
    else:
        tt = series.tick_t
        sel = (tt >= t_start) & (tt <= t_end) & (series.tick_p[:, 2] > z_min_m)
        idx = np.flatnonzero(sel)
        if idx.size < 4 * blocks:
            raise FlightDataError(f"only {idx.size} airborne tick records in the selected span")
        t = tt[idx]
        u1, what = _thrust_input(series, params, source, t)
        e = series.tick_euler[idx]
        dirs = np.array([model.thrust_direction((float(a), float(b), float(c))) for a, b, c in e])
        # windows of `step` ticks: Delta v + g e_z Delta t = theta int R e_z U1 dt
        step = max(1, int(round(0.1 / max(float(np.median(np.diff(t))), 1e-6))))
        i0 = np.arange(0, t.size - step, step)
        i1 = i0 + step
        contiguous = (idx[i1] - idx[i0]) == step
        i0, i1 = i0[contiguous], i1[contiguous]
        fu = dirs * u1[:, None]
        cum = np.vstack([np.zeros(3), np.cumsum(0.5 * (fu[1:] + fu[:-1]) * np.diff(t)[:, None],
                                                axis=0)])
        dv = series.tick_v[idx][i1] - series.tick_v[idx][i0]
        dv[:, 2] += g * (t[i1] - t[i0])
        y = dv.reshape(-1)
        x = (cum[i1] - cum[i0]).reshape(-1)
        method = "velocity increments"
    theta = _origin_slope(y, x, blocks)
    if theta.value <= 0.0:
        raise FlightDataError("acceleration does not rise with thrust: check the thrust source")
    resid = y - theta.value * x
    mass = theta.inverted()
    hover = mass.scaled(g)
    return ThrustResult(
        theta=theta,
        mass_kg=mass,
        thrust_scale=theta.scaled(params.mass_kg),
        hover_thrust_n=hover,
        hover_thrust_norm=model.thrust_norm_from_force(params, hover.value),
        method=method,
        thrust_source=what,
        residual_rms_m_s2=float(np.sqrt(np.mean(resid**2))),
        accel_bias_z_m_s2=bias,
        rest_samples=n_rest,
    )


# --- rotation ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class InertiaResult:
    kappa: tuple[Estimate, Estimate, Estimate]  # rad/s^2 per N m, body x, y, z
    inertia_kg_m2: tuple[Estimate, Estimate, Estimate]  # 1 / kappa
    window_s: float
    rates_source: str


def identify_inertia(
    series: FlightSeries,
    params: VehicleParams,
    window_s: float = 0.1,
    t_start: float = -math.inf,
    t_end: float = math.inf,
    z_min_m: float = 0.15,
    blocks: int = 10,
) -> InertiaResult:
    """kappa_i = 1 / I_i from rate increments against the torque impulse of the logged forces."""
    forces = _rotor_forces(series, params)
    if forces is None:
        raise FlightDataError(
            "no actuators records (forces_n or pwm_us): the torques are unknown, so the inertias "
            "cannot be identified from this log")
    if series.imu_t.size >= 4 * blocks:
        t = series.imu_t
        w = series.imu_gyro_b
        src = "imu gyro_b"
    else:
        t = series.tick_t
        w = np.array([model.body_rates((float(e[0]), float(e[1]), float(e[2])),
                                       (float(r[0]), float(r[1]), float(r[2])))
                      for e, r in zip(series.tick_euler, series.tick_euler_rate)])
        src = "tick euler rates through W (eq. 3.1)"
    sel = (t >= t_start) & (t <= t_end) & _airborne(series, t, z_min_m)
    t, w = t[sel], w[sel]
    if t.size < 8 * blocks:
        raise FlightDataError(f"only {t.size} airborne rate samples in the selected span")
    M = np.asarray(model.mixer(params), dtype=np.float64)
    # rotor forces are continuous (motor lag): interpolate linearly between records
    f = np.column_stack([np.interp(t, series.act_t, forces[:, j]) for j in range(4)])
    tau = f @ M[1:].T  # (n, 3) body torques
    wr = np.array([model.rotor_speed_sum(params, (float(a), float(b), float(c), float(d)))
                   for a, b, c, d in f])
    I = np.asarray(params.inertia_kg_m2, dtype=np.float64)
    jr = params.rotor_inertia_kg_m2
    h = np.zeros_like(w)
    h[:, 2] = jr * wr
    coupling = np.cross(w, w * I) + np.cross(w, h)
    # normalise the coupling by I so that kappa multiplies (tau - coupling) exactly (Euler eq.)
    drive = tau - coupling
    cum = np.vstack([np.zeros(3), np.cumsum(0.5 * (drive[1:] + drive[:-1]) * np.diff(t)[:, None],
                                            axis=0)])
    dt_med = float(np.median(np.diff(t)))
    step = max(2, int(round(window_s / max(dt_med, 1e-6))))
    i0 = np.arange(0, t.size - step, step)
    i1 = i0 + step
    ok = (t[i1] - t[i0]) < 1.5 * step * dt_med  # no gaps (take-off/landing cuts)
    i0, i1 = i0[ok], i1[ok]
    kap = []
    for ax in range(3):
        y = w[i1, ax] - w[i0, ax]
        x = cum[i1, ax] - cum[i0, ax]
        kap.append(_origin_slope(y, x, blocks))
    k3 = (kap[0], kap[1], kap[2])
    inv = tuple(k.inverted() for k in k3)
    return InertiaResult(k3, (inv[0], inv[1], inv[2]), step * dt_med, src)
