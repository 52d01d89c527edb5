"""Nonlinear disturbance observer, eq. (3.6) / (5.19), attitude bracket as corrected in
docs/design/control.md:

    z' = -L z - L [L x' + f(x) + U],   d_hat = z + L x'

with f + U the known acceleration of the subsystem (G + U_p for position; Phi + U_Theta for
attitude). Then d_hat' = -L (d_hat - d) (eq. 3.34). Discretised by explicit Euler over each
interval (state at its start, the input held over it), the estimation error on a constant
disturbance decays exactly like (1 - L dt)^k.
"""

from __future__ import annotations

from offboard.core.gains import ObserverGains
from offboard.core.observers.base import Subsystem
from offboard.core.observers.common import SubsystemObserver, clamp3
from offboard.core.types import AppliedInput, Measurement, Vec3, VehicleParams


class NDO(SubsystemObserver):
    name = "ndo"

    def __init__(self, params: VehicleParams, gains: ObserverGains, subsystem: Subsystem) -> None:
        self.gain = gains.ndo.l_p if subsystem == "position" else gains.ndo.l_theta
        super().__init__(params, gains, subsystem)

    def _forget(self) -> None:
        self._z: list[float] | None = None

    def resume(self, meas: Measurement, d_hat: Vec3) -> None:
        """After a gap in the updates (the process stalled): go on from ``d_hat`` at the present
        state, integrating nothing across the gap (z = d_hat - L x')."""
        L = self.gain
        v = meas.state.v_L if self._position else meas.state.euler_rate
        self._z = [d_hat[0] - L * v[0], d_hat[1] - L * v[1], d_hat[2] - L * v[2]]
        self._prev = meas.state

    def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
        L = self.gain
        st = meas.state
        v0, v1, v2 = st.v_L if self._position else st.euler_rate  # rate_of
        z = self._z
        prev = self._prev
        if z is None or prev is None:
            # d_hat(0) = d0: z(0) = d0 - L x'(0)
            z = self._z = [self.d0 - L * v0, self.d0 - L * v1, self.d0 - L * v2]
        else:
            vp = prev.v_L if self._position else prev.euler_rate
            k = self._known(self._c, prev, applied)
            # eq. 3.6a/3.6b, explicit Euler
            z[0] += dt * (-L * z[0] - L * (L * vp[0] + k[0]))
            z[1] += dt * (-L * z[1] - L * (L * vp[1] + k[1]))
            z[2] += dt * (-L * z[2] - L * (L * vp[2] + k[2]))
        self._prev = st
        lim = self.limit
        a, b, c = z[0] + L * v0, z[1] + L * v1, z[2] + L * v2
        if -lim <= a <= lim and -lim <= b <= lim and -lim <= c <= lim:
            return (a, b, c)
        return clamp3((a, b, c), lim)
