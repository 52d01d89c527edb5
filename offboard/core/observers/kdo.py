"""Kernel disturbance observer (thesis section 5.5.1, eq. 5.9-5.18; kernels in KDO.md).

Each channel of the subsystem (x, y, z or phi, theta, psi) is fitted over the moving window
[t - T, t] by the 4th-order surrogate y'''' + a_3 y''' + ... + a_0 y = 0 (5.9) through its
integral representation (5.10-5.15); the fitted kernels give y, y', y'' at the evaluation point
(5.16-5.17), and the disturbance is the estimated acceleration minus the model (5.18):
    d_p     = p''_hat - (R(Theta) e_z U1 / m - g e_z)
    d_Theta = Theta''_hat - Phi(Theta_hat, Theta'_hat, omega_r) - Psi(Theta_hat) T_prop
(the corrected model of DESIGN 3.3), the model terms taken at the same instant as the estimate.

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

import numpy as np

from offboard.core.gains import KDOGains, ObserverGains
from offboard.core.observers.base import Subsystem
from offboard.core.observers.common import clamp3, known_accel
from offboard.core.observers.kdo_core import FloatArray, solve_window
from offboard.core.observers.kdo_kernels import KernelBank, build_bank
from offboard.core.observers.kdo_window import SampleRing, lagrange_resample
from offboard.core.types import AppliedInput, Measurement, State, Vec3, VehicleParams

_REGULAR_TOL = 1e-4  # a step within this fraction of the nominal period counts as on-grid
_RATE_PROBE = 16  # consecutive off-nominal steps that agree -> a new sample period
_WIDTH = 11  # row: y(3), euler(3), U1, torque_b(3), omega_r


@lru_cache(maxsize=32)
def cached_bank(order: int, n_samples: int, n_knots: int, eval_point: float) -> KernelBank:
    """Banks are shared by every observer with the same window geometry."""
    return build_bank(order, n_samples, n_knots, eval_point)


def window_samples(gains: KDOGains, dt: float) -> int:
    """N_s = T f_s + 1, at least ``min_samples`` (the window then lasts (N_s - 1) dt)."""
    return max(int(round(gains.window_s / dt)) + 1, gains.min_samples, 2 * gains.order + 1)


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
        # diagnostics
        self.alpha: FloatArray = np.zeros((3, self.gains.order))
        self._yk: list[list[float]] = [[0.0] * self.gains.order for _ in range(3)]
        self._t_win = 1.0
        self.n_windows = 0
        self.n_fallback = 0
        self.n_resampled = 0
        self.n_held = 0

    @property
    def derivatives(self) -> FloatArray:
        """(3, n): y, y', y'', ... of each channel at the last evaluation point (SI units)."""
        n = self.gains.order
        return np.asarray(self._yk) * self._t_win ** -np.arange(n, dtype=np.float64)

    @property
    def window_length_s(self) -> float:
        """The window actually used ((N_s - 1) dt); 0 before the sample period is known."""
        if self.bank is None or self.dt_nominal is None:
            return 0.0
        return (self.bank.n_samples - 1) * self.dt_nominal

    def _configure(self, dt: float) -> None:
        """(Re)build for the sample period dt: bank, ring, ridge weights."""
        g = self.gains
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
        if self.sigma > 0.0:
            prior = (g.prior_rad_s * t_win) ** (n - np.arange(n))  # alpha_i ~ (w T)^(n-i)
            self._lam = np.asarray((self.sigma / prior) ** 2, dtype=np.float64)
        else:
            self._lam = np.zeros(n)

    # --- update ----------------------------------------------------------------------------------

    def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
        st = meas.state
        y = st.p_L if self.subsystem == "position" else st.euler
        row = [
            meas.t,
            *y,
            *st.euler,
            applied.thrust_n,
            *applied.torque_b,
            applied.rotor_speed_sum,
        ]
        if not math.isfinite(math.fsum(row)):
            self.n_held += 1
            return self.d_hat  # bad sample: skip it, keep the last estimate
        t = meas.t
        if self._t_last is not None and t <= self._t_last:
            if t < self._t_last - 1e-9:  # time went backwards: the history is meaningless
                self._drop_history()
            return self.d_hat
        step = None if self._t_last is None else t - self._t_last
        self._t_last = t

        if self.dt_nominal is None:
            self._pre.append(row)
            if len(self._pre) > _RATE_PROBE // 2:
                times = np.array([r[0] for r in self._pre])
                self._configure(float(np.median(np.diff(times))))
                self._count_regular()
            return self.d_hat
        assert self._ring is not None and self.bank is not None and step is not None
        dtn = self.dt_nominal
        if abs(step - dtn) <= _REGULAR_TOL * dtn:
            self._n_regular += 1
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
        return self._estimate(t)

    def _drop_history(self) -> None:
        if self._ring is not None:
            self._ring.clear()
        self._pre = []
        self._n_regular = 0
        self._t_last = None

    def _count_regular(self) -> None:
        """Regular steps at the end of the ring (after a (re)configuration)."""
        assert self._ring is not None and self.dt_nominal is not None
        rows = self._ring.last(self._ring.count)
        steps = np.diff(rows[:, 0])[::-1]
        off = np.abs(steps - self.dt_nominal) > _REGULAR_TOL * self.dt_nominal
        self._n_regular = int(np.argmax(off)) if off.any() else int(steps.size)

    def _estimate(self, t: float) -> Vec3:
        bank, ring, dtn = self.bank, self._ring, self.dt_nominal
        assert bank is not None and ring is not None and dtn is not None
        n_s = bank.n_samples
        t_win = (n_s - 1) * dtn
        if self._n_regular >= n_s - 1 and ring.count >= n_s:
            win = ring.last(n_s)
            ywin = win[:, 1:4]
            extra = win[bank.eval_index]
        else:
            got = self._resampled_window(t, t_win, n_s)
            if got is None:
                self.n_held += 1
                return self.d_hat
            ywin, extra = got
            self.n_resampled += 1
        g = self.gains
        mu = ywin.T @ bank.Bt  # every integral of the window: one product (KDO.md 3, step 5)
        alpha, yk = solve_window(bank, mu, self._lam, g.rho, g.cond_max, root_max=g.root_max)
        self.n_windows += 1
        if not alpha.any():
            self.n_fallback += 1
        inv_t = 1.0 / t_win
        d0 = [row[0] for row in yk]  # y^(k) = T^-k Y^(k)  (KDO.md 1)
        d1 = [row[1] * inv_t for row in yk]
        d2 = [row[2] * inv_t * inv_t for row in yk]
        self.alpha, self._yk, self._t_win = alpha, yk, t_win
        acc = d2
        if self.subsystem == "position":
            ex = extra[4:8].tolist()
            state = State(p_L=(d0[0], d0[1], d0[2]), euler=(ex[0], ex[1], ex[2]))
            applied = AppliedInput(thrust_n=ex[3])
        else:
            ex = extra[8:12].tolist()
            state = State(euler=(d0[0], d0[1], d0[2]), euler_rate=(d1[0], d1[1], d1[2]))
            applied = AppliedInput(
                thrust_n=0.0, torque_b=(ex[0], ex[1], ex[2]), rotor_speed_sum=ex[3]
            )
        known = known_accel(self.params, self.subsystem, state, applied)
        # eq. 5.18: d_hat = (estimated second derivative) - (model terms at the same instant)
        d = (acc[0] - known[0], acc[1] - known[1], acc[2] - known[2])
        if all(math.isfinite(v) for v in d):
            self.d_hat = clamp3(d, self.saturation)
        else:
            self.n_held += 1
        return self.d_hat

    def _resampled_window(
        self, t: float, t_win: float, n_s: int
    ) -> tuple[FloatArray, FloatArray] | None:
        """The window on the uniform grid ending at t, or None if the data do not cover it."""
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
        y = lagrange_resample(times, rows[:, 1:4], grid)
        t_eval = grid[self.bank.eval_index]
        k = min(int(np.searchsorted(times, t_eval - 1e-12)), times.size - 1)
        return y, rows[k]
