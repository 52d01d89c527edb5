"""The one controller interface: a position law (outer loop, companion side) and an attitude law
(inner loop, run by PX4 on the real vehicle and by the simulator here).

``position`` returns the virtual attitude and thrust (eq. 5.87-5.88, 5.92); ``attitude`` returns
body torques T_prop = I W U_Theta (eq. 4.92). Integrator and filter state lives inside and only
``reset()`` clears it.
"""

from __future__ import annotations

from typing import Protocol

from offboard.core.types import AttitudeCommand, State, TrajectoryPoint, Vec3


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def position(
        self, dt: float, state: State, ref: TrajectoryPoint, d_hat_p: Vec3
    ) -> AttitudeCommand:
        """Outer loop: dt is the outer period (s); d_hat_p the position disturbance estimate."""
        ...

    def attitude(
        self, dt: float, state: State, cmd: AttitudeCommand, d_hat_a: Vec3, omega_r: float = 0.0
    ) -> Vec3:
        """Inner loop: dt is the inner period (s), d_hat_a the attitude disturbance estimate
        (rad/s^2, Euler), omega_r the rotor speed sum of the gyroscopic term (rad/s). Returns
        body torques (N m, FLU)."""
        ...
