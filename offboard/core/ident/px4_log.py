"""Mass and inertia from a PX4 log of an SIH quadrotor (PX4's frames: local NED, body FRD).

The rotor model is SIH's own (PX4 v1.16 ``simulator_sih/sih.cpp``, quadrotor): the motor command
u_i in [0, 1] (``actuator_motors.control[i]``, equal to SIH's ``actuator_outputs_sim`` for
PWM 1000-2000 and no thrust-model factor) passes SIH's first-order lag, an Euler step per
simulator step dt (u += dt / SIH_T_TAU (u_sp - u), a continuous lag of -dt / ln(1 - dt / tau)),
then

    T = T_MAX (u0 + u1 + u2 + u3)                 (along -z_FRD)
    tau_x = L_ROLL T_MAX (-u0 + u1 + u2 - u3)
    tau_y = L_PITCH T_MAX (u0 - u1 + u2 - u3)
    tau_z = Q_MAX (u0 + u1 - u2 - u3)

The geometry and T_MAX are assumed (read from the log's SIH_* parameters); the mass and the
inertias are identified against them, so a wrong T_MAX shows as an equivalent mass (or, the mass
being right, as a thrust scale) and the inertias are the effective ones over the same scale.

Thrust: the accelerometer's body-z specific force is -T / m, a regression through the origin of
-a_z on T (theta = 1 / m). Rotation: Euler's equation with SIH's angular damper, integrated over
short windows,

    int tau_i dt = I_i Delta omega_i + d_i int omega_i dt + b_i Delta t

(d: the damping, b: any constant torque; the small omega x I omega coupling is dropped). The logged
torque is the noisy side (the commands are snapshots of a signal that changes at the controller
rate), the gyro's rate increments the clean one, so the torque impulse is regressed on the rate
increment: noise in the regressand does not bias the slope, where noise in the regressor would.
Intervals are batch means over contiguous blocks, as in :mod:`offboard.core.ident.flight`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import stats

from offboard.core.ident.align import interp_columns
from offboard.core.ident.flight import Estimate, FlightDataError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class SihRotorModel:
    """SIH's quadrotor actuator model (its parameters SIH_T_MAX, SIH_Q_MAX, ...)."""

    t_max_n: float = 5.0
    q_max_nm: float = 0.1
    l_roll_m: float = 0.2
    l_pitch_m: float = 0.2
    tau_s: float = 0.05
    step_s: float = 0.0  # SIH's integration step (its IMU period); 0: the lag as continuous

    def lag_s(self) -> float:
        """The continuous time constant of SIH's discrete lag (Euler step of ``step_s``)."""
        if 0.0 < self.step_s < self.tau_s:
            return -self.step_s / math.log(1.0 - self.step_s / self.tau_s)
        return self.tau_s

    def torque_matrix(self) -> FloatArray:
        """(3, 4): body FRD torques per unit motor command."""
        lr, lp, t, q = self.l_roll_m, self.l_pitch_m, self.t_max_n, self.q_max_nm
        return np.array(
            [
                [-lr * t, lr * t, lr * t, -lr * t],
                [lp * t, -lp * t, lp * t, -lp * t],
                [q, q, -q, -q],
            ]
        )


def first_order_lag(t: FloatArray, u: FloatArray, tau_s: float) -> FloatArray:
    """y' = (u - y) / tau on samples of u (rows), exact for u linear between samples."""
    if tau_s <= 0.0 or u.shape[0] < 2:
        return np.asarray(u, dtype=np.float64).copy()
    y = np.empty_like(u, dtype=np.float64)
    y[0] = u[0]
    dt = np.diff(t)
    a = np.exp(-dt / tau_s)
    # the exact response to a ramp between samples: no half-sample delay from the hold
    safe = np.where(dt > 0.0, dt, 1.0)
    r = np.where(dt > 0.0, 1.0 - tau_s * (1.0 - a) / safe, 0.0)
    for k in range(1, u.shape[0]):
        y[k] = a[k - 1] * y[k - 1] + (1.0 - a[k - 1]) * u[k - 1] + r[k - 1] * (u[k] - u[k - 1])
    return y


def batch_lstsq(
    y: FloatArray, X: FloatArray, blocks: int
) -> tuple[FloatArray, FloatArray, int]:
    """Least squares y = X beta with batch-means 95 % half-widths: (beta, half, blocks used)."""
    n, p = X.shape
    if n < max(2 * blocks, 2 * p):
        raise FlightDataError(f"too few informative samples ({n}) for {blocks} blocks")
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    per = []
    for yb, Xb in zip(np.array_split(y, blocks), np.array_split(X, blocks)):
        if Xb.shape[0] > p and np.linalg.matrix_rank(Xb) == p:
            per.append(np.linalg.lstsq(Xb, yb, rcond=None)[0])
    if len(per) < 2:
        raise FlightDataError("no excitation in most blocks")
    P = np.asarray(per)
    se = np.asarray(P.std(axis=0, ddof=1), dtype=np.float64) / math.sqrt(P.shape[0])
    half = float(stats.t.ppf(0.975, P.shape[0] - 1)) * se
    return np.asarray(beta, dtype=np.float64), half, int(P.shape[0])


def _est(v: float, h: float, n: int, blocks: int) -> Estimate:
    return Estimate(float(v), float(v - h), float(v + h), n, blocks)


@dataclass(frozen=True, slots=True)
class MassFit:
    theta: Estimate  # specific force per newton of modelled thrust (1/kg)
    mass_kg: Estimate  # 1 / theta: the equivalent mass
    hover_thrust_n: Estimate  # g / theta, in modelled newtons
    hover_command: float  # the mean motor command that holds the hover, g m / (4 T_MAX)
    samples: int
    residual_rms_m_s2: float


def identify_mass(
    t_acc: FloatArray,
    acc_z_frd: FloatArray,
    t_u: FloatArray,
    u: FloatArray,
    model: SihRotorModel,
    use: BoolArray,
    blocks: int = 10,
    gravity_m_s2: float = 9.81,
) -> MassFit:
    """theta = 1 / m from -a_z^FRD = theta T_MAX sum(lag(u)) on the samples flagged in ``use``."""
    ui = interp_columns(t_u, u, t_acc)
    thrust = model.t_max_n * first_order_lag(t_acc, ui, model.lag_s()).sum(axis=1)
    x, y = thrust[use], -acc_z_frd[use]
    beta, half, nb = batch_lstsq(y, x[:, None], blocks)
    th = _est(beta[0], half[0], x.size, nb)
    if not th.ci_low > 0.0:
        raise FlightDataError("the specific force does not rise with the thrust: check the log")
    mass = th.inverted()
    hover = mass.scaled(gravity_m_s2)
    return MassFit(
        theta=th,
        mass_kg=mass,
        hover_thrust_n=hover,
        hover_command=hover.value / (4.0 * model.t_max_n),
        samples=int(x.size),
        residual_rms_m_s2=float(np.sqrt(np.mean((y - th.value * x) ** 2))),
    )


def densify_torque(
    t_u: FloatArray,
    u: FloatArray,
    tau_u: FloatArray,
    t_sp: FloatArray,
    tau_sp: FloatArray,
    tol: float = 1e-3,
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """The torques at the (denser) setpoint times, when PX4's allocation is linear in them.

    Unsaturated, PX4's mixer makes each motor-derived torque a fixed multiple of the normalised
    torque setpoint of the same controller step (same ``timestamp_sample``). Fitted per axis on
    the common steps with every command off its limits: returns (t_sp, gain * tau_sp, gains), or
    None when the steps do not line up or a relative residual exceeds ``tol`` (another mixer).
    """
    _, ia, ib = np.intersect1d(
        np.round(t_u * 1e6), np.round(t_sp * 1e6), return_indices=True
    )
    inside = (u[ia].min(axis=1) > 0.01) & (u[ia].max(axis=1) < 0.99)
    ia, ib = ia[inside], ib[inside]
    if ia.size < 20:
        return None
    gains = np.empty(3)
    for ax in range(3):
        x, y = tau_sp[ib, ax], tau_u[ia, ax]
        sxx = float(x @ x)
        if sxx <= 0.0:
            return None
        gains[ax] = float(x @ y) / sxx
        scale = float(np.sqrt(np.mean(y**2)))
        if scale <= 0.0 or float(np.sqrt(np.mean((y - gains[ax] * x) ** 2))) > tol * scale:
            return None
    return t_sp, tau_sp * gains, gains


@dataclass(frozen=True, slots=True)
class InertiaFit:
    inertia_kg_m2: tuple[Estimate, Estimate, Estimate]  # body x, y, z (FRD = FLU diagonal)
    damping_nm_s: tuple[Estimate, Estimate, Estimate]  # angular damper per axis
    windows: int
    window_s: float


def identify_inertia(
    t_w: FloatArray,
    w_frd: FloatArray,
    t_tau: FloatArray,
    tau_frd: FloatArray,
    model: SihRotorModel,
    use: BoolArray,
    window_s: float = 0.1,
    blocks: int = 10,
) -> InertiaFit:
    """I_i from the torque impulse regressed on the rate increment (module docstring)."""
    ti = interp_columns(t_tau, tau_frd[:, :3], t_w)
    tau = first_order_lag(t_w, ti, model.lag_s())
    t, w, tau = t_w[use], w_frd[use], tau[use]
    if t.size < 8 * blocks:
        raise FlightDataError(f"only {t.size} airborne rate samples in the selected span")
    dt = np.diff(t)
    cum_tau = np.vstack([np.zeros(3), np.cumsum(0.5 * (tau[1:] + tau[:-1]) * dt[:, None], axis=0)])
    cum_w = np.vstack([np.zeros(3), np.cumsum(0.5 * (w[1:] + w[:-1]) * dt[:, None], axis=0)])
    dt_med = float(np.median(dt))
    step = max(2, int(round(window_s / max(dt_med, 1e-6))))
    i0 = np.arange(0, t.size - step, step)
    i1 = i0 + step
    ok = (t[i1] - t[i0]) < 1.5 * step * dt_med  # no window across a gap (take-off, landing)
    i0, i1 = i0[ok], i1[ok]
    span = t[i1] - t[i0]
    inertia, damping = [], []
    for ax in range(3):
        X = np.column_stack([w[i1, ax] - w[i0, ax], cum_w[i1, ax] - cum_w[i0, ax], span])
        y = cum_tau[i1, ax] - cum_tau[i0, ax]
        beta, half, nb = batch_lstsq(y, X, blocks)
        inertia.append(_est(beta[0], half[0], i0.size, nb))
        damping.append(_est(beta[1], half[1], i0.size, nb))
    return InertiaFit(
        (inertia[0], inertia[1], inertia[2]),
        (damping[0], damping[1], damping[2]),
        int(i0.size),
        step * dt_med,
    )


def widen_for_sampling(
    dense: Estimate, sparse: Estimate, h_dense_s: float, h_sparse_s: float
) -> tuple[Estimate, float]:
    """The dense-torque estimate with its interval widened by the torque-sampling error.

    The torque between logged samples is interpolated, which misses what the controller did in
    between; the estimate moves as the sampling interval h shrinks. Extrapolating that change
    linearly to h = 0 from the two intervals gives the error left at h_dense, added to the
    half-width (a systematic term that batch means cannot see). Returns (estimate, term).
    """
    if not h_sparse_s > h_dense_s > 0.0:
        return dense, 0.0
    term = abs(dense.value - sparse.value) * h_dense_s / (h_sparse_s - h_dense_s)
    return (
        Estimate(dense.value, dense.ci_low - term, dense.ci_high + term, dense.n, dense.blocks),
        term,
    )
