"""Super-twisting observer, eq. (4.11)-(4.14) / (5.20)-(5.23), with the error taken as estimate
minus measurement (docs/design/control.md; as printed it is unstable):

    xh'' = f(x) + U + v,   e = xh' - x',   v = -lambda |e|^1/2 sign(e) + u,   u' = -alpha sign(e),
    d_hat = v   (eq. 4.14).

Explicit Euler chatters at these gains below 1 kHz, so each step is solved implicitly
(backward Euler in e, the set-valued sign included), which has a closed form: with
w = xh'_k + h (f + U) + h u_k - x'_{k+1}, e_{k+1} = 0 when |w| <= h^2 alpha, otherwise
sqrt|e| = (-h lambda + sqrt(h^2 lambda^2 + 4 (|w| - h^2 alpha))) / 2 with the sign of w.
"""

from __future__ import annotations

import math

from offboard.core.gains import ObserverGains
from offboard.core.observers.base import Subsystem
from offboard.core.observers.common import SubsystemObserver, clamp3
from offboard.core.types import AppliedInput, Measurement, Vec3, VehicleParams


def implicit_super_twisting_step(
    w: float, h: float, lam: float, alpha: float
) -> tuple[float, float]:
    """Solve e = w - h lam |e|^1/2 sign(e) - h^2 alpha sign(e) for (e, sign(e) in [-1, 1])."""
    a = h * h * alpha
    if abs(w) <= a:
        return 0.0, (w / a if a > 0.0 else 0.0)
    s = 1.0 if w > 0.0 else -1.0
    hl = h * lam
    r = 0.5 * (-hl + math.sqrt(hl * hl + 4.0 * (abs(w) - a)))
    return s * r * r, s


class STO(SubsystemObserver):
    name = "sto"

    def __init__(self, params: VehicleParams, gains: ObserverGains, subsystem: Subsystem) -> None:
        g = gains.sto
        self.lam = g.lambda_p if subsystem == "position" else g.lambda_theta
        self.alpha = g.alpha_p if subsystem == "position" else g.alpha_theta
        self._u = [0.0, 0.0, 0.0]
        self._d: Vec3 = (0.0, 0.0, 0.0)
        super().__init__(params, gains, subsystem)

    def _forget(self) -> None:
        self._xh: list[float] | None = None  # the rate estimate xh'

    def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
        st = meas.state
        v = st.v_L if self._position else st.euler_rate  # rate_of
        prev = self._prev
        if self._xh is None or prev is None:
            self._xh = list(v)
            self._u = [self.d0, self.d0, self.d0]
            self._d = (self.d0, self.d0, self.d0)
            self._prev = st
            return self._d
        k = self._known(self._c, prev, applied)
        xh, u = self._xh, self._u
        lam, alpha = self.lam, self.alpha
        # implicit_super_twisting_step, inlined: its constants are the same for the three axes
        a = dt * dt * alpha
        hl = dt * lam
        hl2 = hl * hl
        d = [0.0, 0.0, 0.0]
        for i in range(3):
            w = xh[i] + dt * (k[i] + u[i]) - v[i]
            if abs(w) <= a:
                sgn = w / a if a > 0.0 else 0.0
                u[i] -= dt * alpha * sgn  # eq. 4.13: u' = -alpha sign(e)
                vi = u[i]  # e = 0: the sqrt term vanishes
            else:
                sgn = 1.0 if w > 0.0 else -1.0
                r = 0.5 * (-hl + math.sqrt(hl2 + 4.0 * (abs(w) - a)))
                e = sgn * r * r
                u[i] -= dt * alpha * sgn  # eq. 4.13
                vi = -lam * math.sqrt(abs(e)) * (1.0 if e > 0.0 else -1.0 if e < 0.0 else 0.0)
                vi += u[i]
            xh[i] += dt * (k[i] + vi)  # eq. 4.11
            d[i] = vi  # eq. 4.14
        self._prev = st
        self._d = clamp3((d[0], d[1], d[2]), self.limit)
        return self._d
