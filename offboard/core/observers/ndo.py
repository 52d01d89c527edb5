"""Nonlinear disturbance observer, eq. (3.6) / (5.19), attitude bracket as corrected in DESIGN 4:

    z' = -L z - L [L x' + f(x) + U],   d_hat = z + L x'

with f + U the known acceleration of the subsystem (G + U_p for position; Phi + U_Theta for
attitude). Then d_hat' = -L (d_hat - d) (eq. 3.34). Discretised by explicit Euler over each
interval (state at its start, the input held over it), the estimation error on a constant
disturbance decays exactly like (1 - L dt)^k.
"""

from __future__ import annotations

from offboard.core.gains import ObserverGains
from offboard.core.observers.base import Subsystem
from offboard.core.observers.common import clamp3, known_accel, rate_of
from offboard.core.types import AppliedInput, Measurement, State, Vec3, VehicleParams


class NDO:
    name = "ndo"

    def __init__(self, params: VehicleParams, gains: ObserverGains, subsystem: Subsystem) -> None:
        self.params = params
        self.subsystem: Subsystem = subsystem
        self.gain = gains.ndo.l_p if subsystem == "position" else gains.ndo.l_theta
        self.limit = gains.saturation_m_s2
        self.d0 = gains.d0
        self._z: list[float] | None = None
        self._prev: State | None = None

    def reset(self, d0: float | None = None) -> None:
        if d0 is not None:
            self.d0 = d0
        self._z = None
        self._prev = None

    def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
        L = self.gain
        v = rate_of(self.subsystem, meas.state)
        z = self._z
        if z is None or self._prev is None:
            # d_hat(0) = d0: z(0) = d0 - L x'(0)
            z = self._z = [self.d0 - L * v[0], self.d0 - L * v[1], self.d0 - L * v[2]]
        else:
            vp = rate_of(self.subsystem, self._prev)
            k = known_accel(self.params, self.subsystem, self._prev, applied)
            for i in range(3):  # eq. 3.6a/3.6b, explicit Euler
                z[i] += dt * (-L * z[i] - L * (L * vp[i] + k[i]))
        self._prev = meas.state
        return clamp3((z[0] + L * v[0], z[1] + L * v[1], z[2] + L * v[2]), self.limit)
