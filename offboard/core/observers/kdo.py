"""Kernel disturbance observer (thesis section 5.5.1, eq. 5.9-5.18; kernels in docs/design/kdo.md).

Each channel of the subsystem (x, y, z or phi, theta, psi) is fitted over the moving window
[t - T, t] by the 4th-order surrogate y'''' + a_3 y''' + ... + a_0 y = 0 (5.9) through its
integral representation (5.10-5.15); the fitted kernels give y, y', y'' at the evaluation point
(5.16-5.17), and the disturbance is the estimated acceleration minus the model (5.18):
    d_p     = p''_hat - (R(Theta) e_z U1 / m - g e_z)
    d_Theta = Theta''_hat - Phi(Theta_hat, Theta'_hat, omega_r) - Psi(Theta_hat) T_prop
(the corrected model of docs/design/model.md), the model terms taken at the same instant as the
estimate.

Real time: the kernels and quadrature weights are precomputed for the window length and the
sample period (:mod:`kdo_kernels`, rebuilt only when those change); an update is one product
B @ Y for the three channels plus three 4x4 solves (:mod:`kdo_core`). Samples that are not on
the uniform grid (dropped frames, jitter) are resampled onto it by local cubic interpolation
(:mod:`kdo_window`); a window with a gap above ``max_gap_frac`` T holds the last estimate.
"""

from __future__ import annotations

import math
from collections import deque
from functools import lru_cache
from typing import Any

import numpy as np

from offboard.core import model
from offboard.core.gains import KDOGains, ObserverGains
from offboard.core.observers.base import Subsystem
from offboard.core.observers.common import clamp3
from offboard.core.observers.kdo_core import FloatArray, WindowSolver
from offboard.core.observers.kdo_kernels import KernelBank, build_bank
from offboard.core.observers.kdo_window import SampleRing, lagrange_resample
from offboard.core.types import AppliedInput, Measurement, Vec3, VehicleParams

_REGULAR_TOL = 1e-4  # a step within this fraction of the nominal period counts as on-grid
_RATE_PROBE = 16  # consecutive off-nominal steps that agree -> a new sample period
_WIDTH = 12  # row after t: y(3), Q(3), Q'(3), a_m(3)
_REBASE = 1e3  # |Q| above this: re-base the stored double integrals
_MAX_SAMPLES = 2001  # largest window grid


@lru_cache(maxsize=32)
def cached_bank(order: int, n_samples: int, n_knots: int, eval_point: float) -> KernelBank:
    """Banks are shared by every observer with the same window geometry."""
    return build_bank(order, n_samples, n_knots, eval_point)


@lru_cache(maxsize=32)
def window_matrices(
    order: int, n_samples: int, n_knots: int, eval_point: float, remove_mean: bool, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Bt_e (N_s, rows + 1: the bank's Bt in the window solver's column order, with the
    window-mean column) and the anchor responses R (2, rows + 1) = [1; tau] @ Bt_e. Shared, like
    the banks, by every observer with the same geometry (the position and the attitude observer
    then stream the same matrix)."""
    bank = cached_bank(order, n_samples, n_knots, eval_point)
    bt = bank.Bt
    nr = bank.n_regression_rows
    if remove_mean:
        bt = bt - bt.mean(axis=0, keepdims=True)
        mean_col = np.full((n_samples, 1), 1.0 / n_samples)
    else:
        mean_col = np.zeros((n_samples, 1))
    bt_e: FloatArray = np.ascontiguousarray(np.hstack([bt[:, :nr], mean_col, bt[:, nr:]]))
    tau = np.arange(n_samples, dtype=np.float64) * dt
    r_anchor: FloatArray = np.vstack([np.ones(n_samples) @ bt_e, tau @ bt_e])
    bt_e.setflags(write=False)
    r_anchor.setflags(write=False)
    return bt_e, r_anchor


def window_samples(gains: KDOGains, dt: float) -> int:
    """N_s = T f_s + 1, at least ``min_samples`` (the window then lasts (N_s - 1) dt)."""
    return max(int(round(gains.window_s / dt)) + 1, gains.min_samples, 2 * gains.order + 1)


def grid_period(gains: KDOGains, dt: float) -> float:
    """The bank's sample period: the measured one, or coarser if a window would need more than
    _MAX_SAMPLES (a burst of samples must not build a huge bank; the data are then resampled)."""
    if window_samples(gains, dt) > _MAX_SAMPLES:
        return gains.window_s / (_MAX_SAMPLES - 1)
    return dt


class KDO:
    """The KDO for one subsystem (three channels): ``update(dt, meas, applied) -> d_hat``."""

    name = "kdo"

    def __init__(self, params: VehicleParams, gains: ObserverGains, subsystem: Subsystem) -> None:
        if subsystem not in ("position", "attitude"):
            raise ValueError(f"kdo: subsystem must be 'position' or 'attitude', got {subsystem!r}")
        g = gains.kdo
        if g.window_s <= 0.0 or g.order < 3 or g.n_knots < g.order:
            raise ValueError(f"kdo: need window_s > 0, order >= 3 and n_knots >= order, got {g}")
        self.params = params
        self.gains = g
        self.subsystem: Subsystem = subsystem
        self.saturation = gains.saturation_m_s2
        self.sigma = g.noise_pos_m if subsystem == "position" else g.noise_att_rad
        self._position = subsystem == "position"
        self._comp = g.input_compensation
        self._consts = model.constants(params)
        self.reset(gains.d0)

    # --- state -----------------------------------------------------------------------------------

    def reset(self, d0: float = 0.0) -> None:
        self.d0 = float(d0)
        self.d_hat: Vec3 = (self.d0, self.d0, self.d0)
        self.dt_nominal: float | None = None
        self.bank: KernelBank | None = None
        self._ring: SampleRing | None = None
        self._pre: list[list[float]] = []
        self._t_last: float | None = None
        self._n_regular = 0
        self._off: deque[float] = deque(maxlen=_RATE_PROBE)
        self._lam = np.zeros(self.gains.order)
        self._q: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._qd: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._a_prev: Vec3 | None = None
        self._prev_sample: tuple[float, Vec3] | None = None
        self._rate: Vec3 | None = None
        self._rate_acc: Vec3 = (0.0, 0.0, 0.0)
        self._rate_t = 0.0
        self._tau: FloatArray = np.zeros(1)
        self._bt_e: FloatArray = np.zeros((1, 1))
        self._r_anchor: FloatArray = np.zeros((2, 1))
        self._r_store: FloatArray = np.zeros((2, 1))
        self._solver: WindowSolver | None = None
        self._anchor: FloatArray = np.zeros((3, 1))
        self._hot: tuple[Any, ...] = ()
        # diagnostics: y, y', y'' of each channel at the last evaluation point (SI)
        self._last: tuple[Any, ...] | None = None
        self._alpha: list[list[float]] = [[0.0] * self.gains.order for _ in range(3)]
        self._yk: list[list[float]] = [[0.0] * self.gains.order for _ in range(3)]
        self._t_win = 1.0
        self.n_windows = 0
        self.n_fallback = 0
        self.n_resampled = 0
        self.n_held = 0

    @property
    def estimate(self) -> tuple[Vec3, Vec3, Vec3]:
        """y, y', y'' of the three channels at the last evaluation point (SI; zeros before)."""
        if self._last is None:
            return ((0.0, 0.0, 0.0),) * 3
        yk, e, f, o, te, inv_t, comp = self._last
        c3 = range(3)
        if comp:
            acc = [yk[c][2] * inv_t * inv_t + e[10 + c] for c in c3]
            vel = [yk[c][1] * inv_t + e[7 + c] - f[3 + c] for c in c3]
            pos = [yk[c][0] + o[c] + e[4 + c] - f[c] - f[3 + c] * te for c in c3]
        else:
            acc = [yk[c][2] * inv_t * inv_t for c in c3]
            vel = [yk[c][1] * inv_t for c in c3]
            pos = [yk[c][0] + o[c] for c in c3]
        return ((pos[0], pos[1], pos[2]), (vel[0], vel[1], vel[2]), (acc[0], acc[1], acc[2]))

    @property
    def alpha(self) -> FloatArray:
        """The surrogate parameters of the last window (3, n; normalised time; zeros before)."""
        return np.array(self._alpha, dtype=np.float64)

    @property
    def window_length_s(self) -> float:
        """The window actually used ((N_s - 1) dt); 0 before the sample period is known."""
        if self.bank is None or self.dt_nominal is None:
            return 0.0
        return (self.bank.n_samples - 1) * self.dt_nominal

    def _configure(self, dt: float) -> None:
        """(Re)build for the sample period dt: bank, ring, ridge weights."""
        g = self.gains
        dt = grid_period(g, dt)
        n_s = window_samples(g, dt)
        self.dt_nominal = dt
        self.bank = cached_bank(g.order, n_s, g.n_knots, g.eval_point)
        old = self._ring.last(self._ring.count).copy() if self._ring is not None else None
        self._ring = SampleRing(2 * n_s + 32, _WIDTH)
        rows = list(old) if old is not None else []
        rows += [np.asarray(r) for r in self._pre]
        self._pre = []
        for r in rows[-self._ring.capacity :]:
            self._ring.push(list(r))
        self._n_regular = 0
        t_win = (n_s - 1) * dt
        n = g.order
        self._tau = np.arange(n_s, dtype=np.float64) * dt
        if self.sigma > 0.0:
            prior = (g.prior_rad_s * t_win) ** (n - np.arange(n))  # alpha_i ~ (w T)^(n-i)
            self._lam = np.asarray((self.sigma / prior) ** 2, dtype=np.float64)
        else:
            self._lam = np.zeros(n)
        # the hot path's buffers: mu = Y^T Bt_e is written straight into the solver
        self._solver = WindowSolver(
            self.bank, 3, self._lam, g.rho, g.cond_max, g.root_max, g.fit_gain_min, extra=1
        )
        # Bt_e and the responses of Bt_e to the anchor's constant and linear parts (rows: Q(a),
        # Q'(a)), in the solver's column order (regression rows, window mean, evaluation rows)
        assert self._solver.n_regression == self.bank.n_regression_rows
        self._bt_e, self._r_anchor = window_matrices(
            g.order, n_s, g.n_knots, g.eval_point, g.remove_mean, dt
        )
        # the anchor product over the solver's whole store (zero responses past mu): one
        # contiguous product and one contiguous add (adding exact zeros to the rest)
        store = self._solver.store
        r_store = np.zeros((2, store.shape[1]))
        r_store[:, : self._r_anchor.shape[1]] = self._r_anchor
        self._r_store = r_store
        self._anchor = np.zeros(store.shape)
        buf = self._ring.buffer  # its views stay valid for the ring's life
        # everything the hot path reads, in one tuple (one unpack instead of many look-ups)
        self._hot = (
            n_s,
            self.bank.eval_index,
            g.input_compensation,
            [0.0, 0.0, 0.0] if g.input_compensation and not g.remove_mean else None,
            self._ring,
            buf[:, 1:4].T,  # the w columns as (3, rows)
            self._bt_e,
            buf,
            # each row's anchor (Q(a), Q'(a)) as a (3, 2) matrix
            buf[:, 4:10].reshape(buf.shape[0], 2, 3).transpose(0, 2, 1),
            self._r_store,
            self._anchor,
            store,
            self._solver.mu,
            self._solver,
            t_win,
            float(self._tau[self.bank.eval_index]),
        )

    # --- update ----------------------------------------------------------------------------------

    def _model_accel(self, t: float, euler: Vec3, applied: AppliedInput) -> Vec3:
        """The known part of the acceleration over the interval that ends at this sample
        (eq. 5.5-5.8 with docs/design/model.md): the held input, the angles at the interval's
        middle."""
        e = euler
        prev = self._prev_sample
        if prev is not None:
            ep = prev[1]
            e = (0.5 * (e[0] + ep[0]), 0.5 * (e[1] + ep[1]), 0.5 * (e[2] + ep[2]))
        if self._position:
            ez = model.thrust_direction(e)
            a = applied.thrust_n / self.params.mass_kg
            return (ez[0] * a, ez[1] * a, ez[2] * a - self.params.gravity_m_s2)
        rate = self._rate
        if rate is not None:
            # the last estimate, carried to the middle of this interval by its acceleration
            t_r, acc = self._rate_t, self._rate_acc
            dt_mid = 0.5 * (t + (prev[0] if prev is not None else t)) - t_r
            rate = (
                rate[0] + acc[0] * dt_mid,
                rate[1] + acc[1] * dt_mid,
                rate[2] + acc[2] * dt_mid,
            )
        else:
            rate = (0.0, 0.0, 0.0)
            if prev is not None:
                h = t - prev[0]
                if h > 0.0:
                    en, ep = euler, prev[1]
                    rate = ((en[0] - ep[0]) / h, (en[1] - ep[1]) / h, (en[2] - ep[2]) / h)
        # Phi + Psi T_prop with one set of trigonometry (phi_term + psi_apply, same arithmetic)
        return model.euler_accel_c(self._consts, e, rate, applied.torque_b, applied.rotor_speed_sum)

    def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
        t = meas.t
        t_last = self._t_last
        if t_last is not None and t <= t_last:
            if t < t_last - 1e-9:  # time went backwards: the history is meaningless
                self._drop_history()
            return self.d_hat
        # plain floats from here on (the same values: numpy scalars would make every sum below
        # a much slower numpy scalar operation)
        state = meas.state
        eu = state.euler
        euler = (float(eu[0]), float(eu[1]), float(eu[2]))
        if self._position:
            p = state.p_L
            y = (float(p[0]), float(p[1]), float(p[2]))
        else:
            y = euler
        a_m = self._model_accel(t, euler, applied)
        if not math.isfinite(t + y[0] + y[1] + y[2] + a_m[0] + a_m[1] + a_m[2]):
            self.n_held += 1
            return self.d_hat  # bad sample: skip it, keep the last estimate
        self._prev_sample = (t, euler)
        # Cumulative double integral Q of the model acceleration: z = y - Q then has z'' = d,
        # the part the surrogate has to fit. ``applied`` is the input held over the interval
        # that ends at t (its mean), so the step uses it throughout (exact for a held input).
        q, qd, ap = self._q, self._qd, self._a_prev
        if t_last is None or ap is None:
            step = None
        else:
            step = t - t_last
            # int (t_k - s) a(s) ds over the step from the interval means: exact when a is
            # linear in time across the last two intervals (h^2 (a_k/2 - (a_k - a_k-1)/12))
            h = step
            h2 = h * h / 12.0
            q = (
                q[0] + h * qd[0] + h2 * (5.0 * a_m[0] + ap[0]),
                q[1] + h * qd[1] + h2 * (5.0 * a_m[1] + ap[1]),
                q[2] + h * qd[2] + h2 * (5.0 * a_m[2] + ap[2]),
            )
            qd = (qd[0] + h * a_m[0], qd[1] + h * a_m[1], qd[2] + h * a_m[2])
        self._q, self._qd, self._a_prev = q, qd, a_m
        self._t_last = t
        if self._comp:
            row = [t, y[0] - q[0], y[1] - q[1], y[2] - q[2], *q, *qd, *a_m]
        else:
            row = [t, *y, *q, *qd, *a_m]

        if self.dt_nominal is None:
            self._pre.append(row)
            if len(self._pre) > _RATE_PROBE // 2:
                times = np.array([r[0] for r in self._pre])
                self._configure(float(np.median(np.diff(times))))
                self._count_regular()
            return self.d_hat
        assert self._ring is not None and self.bank is not None
        if step is None:  # first sample after the history was dropped
            self._ring.push(row)
            return self.d_hat
        dtn = self.dt_nominal
        if abs(step - dtn) <= _REGULAR_TOL * dtn:
            self._n_regular += 1
            if self._off:
                self._off.clear()
        else:
            self._n_regular = 0
            self._off.append(step)
            if len(self._off) == _RATE_PROBE:
                med = float(np.median(self._off))
                if np.all(np.abs(np.asarray(self._off) - med) <= 1e-3 * med):
                    self._ring.push(row)
                    self._configure(med)
                    self._count_regular()
                    self._off.clear()
                    return self._estimate(t)
        self._ring.push(row)
        if abs(q[0]) + abs(q[1]) + abs(q[2]) > _REBASE:
            self._rebase()
            return self._estimate(t)
        return self._estimate(t, row)

    def _rebase(self) -> None:
        """Subtract Q(t_r) + Q'(t_r)(t - t_r) from every stored Q (keeps z'' and the numbers
        small); the newest row is the reference."""
        assert self._ring is not None
        data = self._ring.data
        ref = self._ring.last(1)[0].copy()
        dtau = data[:, 0] - ref[0]
        shift = ref[4:7] + dtau[:, None] * ref[7:10]
        data[:, 4:7] -= shift
        data[:, 7:10] -= ref[7:10]
        if self.gains.input_compensation:
            data[:, 1:4] += shift  # w = y - Q
        self._q = (0.0, 0.0, 0.0)
        self._qd = (0.0, 0.0, 0.0)

    def _drop_history(self) -> None:
        if self._ring is not None:
            self._ring.clear()
        self._pre = []
        self._n_regular = 0
        self._t_last = None
        self._a_prev = None
        self._prev_sample = None

    def _count_regular(self) -> None:
        """Regular steps at the end of the ring (after a (re)configuration)."""
        assert self._ring is not None and self.dt_nominal is not None
        rows = self._ring.last(self._ring.count)
        steps = np.diff(rows[:, 0])[::-1]
        off = np.abs(steps - self.dt_nominal) > _REGULAR_TOL * self.dt_nominal
        self._n_regular = int(np.argmax(off)) if off.any() else int(steps.size)

    def _estimate(self, t: float, newest: list[float] | None = None) -> Vec3:
        """The estimate of the window that ends at t. ``newest``: the row just pushed (the
        ring's newest row, as floats), when it is."""
        (n_s, k_e, comp, offset0, ring, w_t, bt_e, buf, anchor_rows, r_store, anchor, store,
         mu_e, solver, t_win, tau_e) = self._hot  # fmt: skip
        # One product gives every integral of the window (docs/design/kdo.md). The ring holds
        # w = y - Q; the fitted signal is z = w + Q(a) + Q'(a)(tau - a): the output minus the
        # model's own response since the window start. With ``remove_mean`` z also loses its
        # window mean (folded into Bt_e, whose last column then gives the mean; the constant
        # part of the anchor drops out); the anchor is one small product with its responses.
        if self._n_regular >= n_s - 1 and ring.count >= n_s:
            # the newest n_s rows of the ring are the window (views of its store, no copy)
            end = ring.end
            i0 = end - n_s
            np.matmul(w_t[:, i0:end], bt_e, out=mu_e)
            f = buf[i0, 4:10].tolist()  # the window start's Q(a), Q'(a)
            if comp:
                np.dot(anchor_rows[i0], r_store, out=anchor)
                np.add(store, anchor, out=store)
            e = newest if newest is not None and k_e == n_s - 1 else buf[i0 + k_e].tolist()
        else:
            assert self.dt_nominal is not None
            t_win = (n_s - 1) * self.dt_nominal
            got = self._resampled_window(t, t_win, n_s)
            if got is None:
                self.n_held += 1
                return self.d_hat
            win, tau = got
            self.n_resampled += 1
            first = win[0]
            np.matmul(win[:, 1:4].T, bt_e, out=mu_e)
            f = first[4:10].tolist()
            if comp:
                np.dot(first[4:10].reshape(2, 3).T, r_store, out=anchor)
                np.add(store, anchor, out=store)
            e = win[k_e].tolist()
            tau_e = float(tau[k_e])
        # the window mean of z (it includes Q(a) through the anchor product), or zeros
        offset = offset0 if offset0 is not None else mu_e[:, solver.n_regression].tolist()
        yk, fitted = solver.solve()
        self.n_windows += 1
        if not fitted:
            self.n_fallback += 1
        inv_t = 1.0 / t_win
        inv_t2 = inv_t * inv_t
        self._alpha, self._yk, self._t_win = solver.alpha, yk, t_win
        self._last = (yk, e, f, offset, tau_e, inv_t, comp)
        # eq. 5.18: d_hat = (estimated second derivative) - (model terms at the same instant);
        # with the compensation y''_hat = T^-2 Z'' + a_m, so d_hat = T^-2 Z'' (docs/design/kdo.md)
        y0, y1, y2 = yk
        if comp:
            d = (y0[2] * inv_t2, y1[2] * inv_t2, y2[2] * inv_t2)
        else:
            d = (y0[2] * inv_t2 - e[10], y1[2] * inv_t2 - e[11], y2[2] * inv_t2 - e[12])
        if not self._position:
            if comp:
                self._rate = (
                    y0[1] * inv_t + e[7] - f[3],
                    y1[1] * inv_t + e[8] - f[4],
                    y2[1] * inv_t + e[9] - f[5],
                )
            else:
                self._rate = (y0[1] * inv_t, y1[1] * inv_t, y2[1] * inv_t)
            self._rate_acc = (d[0] + e[10], d[1] + e[11], d[2] + e[12])
            self._rate_t = e[0]
        if math.isfinite(d[0] + d[1] + d[2]):
            self.d_hat = clamp3(d, self.saturation)
        else:
            self.n_held += 1
        return self.d_hat

    def _resampled_window(
        self, t: float, t_win: float, n_s: int
    ) -> tuple[FloatArray, FloatArray] | None:
        """The window on the uniform grid ending at t (rows as in the ring, and tau - a), or
        None if the data do not cover it."""
        assert self._ring is not None and self.bank is not None and self.dt_nominal is not None
        rows = self._ring.last(self._ring.count)
        t0 = t - t_win
        times = rows[:, 0]
        if times.size < 2 or times[0] > t0 + 1e-9 * max(1.0, abs(t0)):
            return None  # not yet one window of data
        first = max(int(np.searchsorted(times, t0, side="right")) - 2, 0)
        rows = rows[first:]
        times = rows[:, 0]
        inside = times >= t0
        edges = np.concatenate([[t0], times[inside]])
        if np.max(np.diff(edges)) > self.gains.max_gap_frac * t_win:
            return None
        grid: FloatArray = t0 + np.arange(n_s, dtype=np.float64) * self.dt_nominal
        grid[-1] = t
        out = np.empty((n_s, rows.shape[1]))
        out[:, 0] = grid
        out[:, 1:10] = lagrange_resample(times, rows[:, 1:10], grid)
        # the model acceleration at the grid points: the sample at or after (inputs are held)
        k = np.minimum(np.searchsorted(times, grid - 1e-12), times.size - 1)
        out[:, 10:13] = rows[k, 10:13]
        return out, grid - grid[0]
