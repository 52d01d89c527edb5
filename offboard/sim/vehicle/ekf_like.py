"""An EKF2-like error on the simulated vehicle's own local position (what PX4 estimates from SIH's
GPS, baro and IMU, without external vision): truth plus a slowly wandering error whose
statistics are those of the recorded flights' estimate-vs-ground-truth.

Per lab axis: an Ornstein-Uhlenbeck process o (time constant tau, stationary sigma) around a mean
m, seen through two first-order smoothers in series (tau_s each): o -> e1 -> e, so that the
position error e, its velocity error de/dt = (e1 - e) / tau_s and its acceleration stay smooth
(an estimate whose error jerked would disagree with the IMU that a client fuses it with); plus,
horizontally, a constant bias drawn at boot.
Before the first arming the vertical mean is the on-ground offset z0 (baro and EKF2 settle
above the floor after boot); from arming it is zero and the error wanders from there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offboard.core.types import Vec3


@dataclass(frozen=True, slots=True)
class EkfLikeConfig:
    """Error statistics (lab frame; z up: a positive z error reads the vehicle too high)."""

    sigma_xy_m: float = 0.15
    tau_xy_s: float = 3.5
    # constant horizontal bias per boot (lab x East, y North): the recorded flights' north error
    # sat at -0.29, -0.17, +0.04 m, the east one near zero
    bias_mean_m: tuple[float, float] = (0.0, -0.14)
    bias_sigma_m: tuple[float, float] = (0.04, 0.12)
    sigma_z_m: float = 0.46
    tau_z_s: float = 6.5
    smooth_s: float = 1.0
    ground_z_m: float = 0.27  # NED -0.27 m at arming
    ground_z_sigma_m: float = 0.04
    ground_sigma_m: float = 0.02  # wander around the offsets while disarmed on the floor
    ground_tau_s: float = 2.0


class EkfLikeError:
    """The error process; ``step`` once per vehicle tick."""

    def __init__(self, cfg: EkfLikeConfig, seed: int) -> None:
        self.cfg = cfg
        self._rng = np.random.default_rng([seed, 0x5E1F])
        r = self._rng
        self.bias: Vec3 = (
            float(r.normal(cfg.bias_mean_m[0], cfg.bias_sigma_m[0])),
            float(r.normal(cfg.bias_mean_m[1], cfg.bias_sigma_m[1])),
            0.0,
        )
        self.z0 = float(cfg.ground_z_m + r.normal(0.0, cfg.ground_z_sigma_m))
        self.flying = False
        self._o = [0.0, 0.0, 0.0]
        self._e1 = [0.0, 0.0, 0.0]
        self._e = [0.0, 0.0, 0.0]
        self._pool: list[float] = []
        self._k = 0

    def _n(self) -> float:
        if self._k >= len(self._pool):
            self._pool = self._rng.standard_normal(3000).tolist()
            self._k = 0
        self._k += 1
        return self._pool[self._k - 1]

    def step(self, dt: float, armed: bool) -> tuple[Vec3, Vec3]:
        """Advance by dt; returns (position error, velocity error), lab frame."""
        c = self.cfg
        if armed:
            self.flying = True
        v = [0.0, 0.0, 0.0]
        for i in range(3):
            if self.flying:
                sigma, tau = (c.sigma_z_m, c.tau_z_s) if i == 2 else (c.sigma_xy_m, c.tau_xy_s)
                mean = 0.0
            else:
                sigma, tau = c.ground_sigma_m, c.ground_tau_s
                mean = self.z0 if i == 2 else 0.0
            a = math.exp(-dt / tau)
            self._o[i] = mean + a * (self._o[i] - mean) + sigma * math.sqrt(1.0 - a * a) * self._n()
            k = 1.0 - math.exp(-dt / c.smooth_s)
            self._e1[i] += k * (self._o[i] - self._e1[i])
            self._e[i] += k * (self._e1[i] - self._e[i])
            v[i] = (self._e1[i] - self._e[i]) / c.smooth_s
        b = self.bias
        return (
            (self._e[0] + b[0], self._e[1] + b[1], self._e[2] + b[2]),
            (v[0], v[1], v[2]),
        )
