"""The one observer interface (docs/design/control.md): ``update(dt, measurement, applied input) ->
d_hat``.

An observer serves one subsystem of the cascade: ``position`` (d_p, m/s^2 in L) or ``attitude``
(d_Theta, rad/s^2). The flight service runs only position observers (PX4 flies the attitude);
the simulator and the simulated vehicle's SMC inner loop run both.
"""

from __future__ import annotations

from typing import Literal, Protocol

from offboard.core.types import AppliedInput, Measurement, Vec3

Subsystem = Literal["position", "attitude"]


class Observer(Protocol):
    name: str
    subsystem: Subsystem

    def reset(self, d0: float = 0.0) -> None:
        """Forget all state; the next update returns d0 in every component."""
        ...

    def update(self, dt: float, meas: Measurement, applied: AppliedInput) -> Vec3:
        """Advance by dt (s) to meas.t; ``applied`` is the input held over that interval.

        The first call after reset only initialises and returns (d0, d0, d0)."""
        ...
