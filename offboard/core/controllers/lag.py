"""The inner loop's lag in the position law (docs/design/control.md, "The inner loop's lag").

The position law (eq. 3.52 as corrected, or 5.79) cancels the disturbance with ``-d_hat_p`` and
assumes the attitude it asks for (eq. 5.87-5.88) is there at once. Between the estimate and the
airframe stand the observer, ``d_hat = L_p / (s + L_p) d`` (eq. 3.6 / 5.19), and on a vehicle
whose attitude loop is PX4's, a first order with dead time from the virtual attitude to the
tilt, ``G(s) = exp(-L s) / (1 + tau s)``, so the cancelling acceleration arrives as
``G(s) L_p / (s + L_p) d``. The compensator feeds the position law the estimate predicted
over that chain, its truncated inverse:

    d_pred = (1 + T_o s)(1 + tau s)(1 + L s) d_hat  ~  d_hat + T1 d_hat' + T2 d_hat''
    T1 = L + tau + T_o,   T2 = L tau + (L + tau) T_o,   T_o = 1 / L_p

with d_hat' and d_hat'' from a critically damped second-order filter (the attitude law's command
filter), which rolls them off above ``filter_rad_s``. Only the horizontal axes: thrust reaches
the rotors without the attitude loop. Only the estimate: the position feedback is slow (about 2
rad/s) beside the inner loop, and the estimate carries the fast part of the demand (the gust).

After missed ticks the flight service holds the observer's estimate (nothing integrates across
a gap). A held estimate is an instant of the gust that has passed; fed forward, and led, it tilts
the vehicle into a push that is no longer there. While held, the estimate's slow part (a
first-order low-pass, ``hold_tau_s``) is fed forward instead, and the lead starts again after.
"""

from __future__ import annotations

import math

from offboard.core.controllers.common import CommandFilter
from offboard.core.gains import InnerLagGains
from offboard.core.types import Vec3


def lead_times(g: InnerLagGains) -> tuple[float, float]:
    """(T1 in s, T2 in s^2) of the truncated inverse."""
    dead, tau, obs = g.delay_s, g.tau_s, g.observer_s
    return dead + tau + obs, dead * tau + (dead + tau) * obs


class InnerLagCompensator:
    """Predicts the horizontal disturbance estimate (m/s^2, L) over the inner loop's lag."""

    def __init__(self, g: InnerLagGains) -> None:
        self.g = g
        self.t1, self.t2 = lead_times(g)
        self.enabled = self.t1 > 0.0
        self.filter = CommandFilter(g.filter_rad_s)
        self.reset()

    def reset(self) -> None:
        self.filter.reset()
        self._slow: list[float] | None = None
        self._held = False

    def hold(self) -> None:
        """The next estimate is held across missed ticks (the observer integrated nothing):
        it stands for an instant of the disturbance that is gone, so the step feeds forward the
        estimate's slow part, and the lead starts again."""
        self.filter.reset()
        self._held = True

    def step(self, dt: float, d_hat: Vec3) -> Vec3:
        """dt: the outer period (s); returns d_pred (d_hat itself when disabled)."""
        if not self.enabled:
            return d_hat
        if not (math.isfinite(d_hat[0]) and math.isfinite(d_hat[1])):
            self.reset()  # a NaN must not stay in the filters after the estimate recovers
            return d_hat
        slow = self._slow
        if slow is None:
            slow = self._slow = [d_hat[0], d_hat[1]]
        if self._held:
            self._held = False
            return (slow[0], slow[1], d_hat[2])
        k = 1.0 - math.exp(-dt / self.g.hold_tau_s) if self.g.hold_tau_s > 0.0 else 1.0
        slow[0] += k * (d_hat[0] - slow[0])
        slow[1] += k * (d_hat[1] - slow[1])
        (_, dx, ddx), (_, dy, ddy) = self.filter.step(dt, d_hat[0], d_hat[1])
        t1, t2 = self.t1, self.t2
        return (d_hat[0] + t1 * dx + t2 * ddx, d_hat[1] + t1 * dy + t2 * ddy, d_hat[2])
