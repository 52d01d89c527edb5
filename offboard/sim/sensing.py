"""What the controller sees of the simulated vehicle (the simulator-sensing seam).

A ``Sensing`` is told the truth at every plant step and answers, at control ticks, with the
state the controller is allowed to know. ``ideal`` returns the truth; ``noisy`` models a camera
(rate, noise, latency) plus attitude and rate noise and an estimator; ``kinect``
renders frames, detects the marker and runs the IMU-aided Kalman filter.
"""

from __future__ import annotations

from typing import Protocol

from offboard.core.model import State12
from offboard.core.types import State, Vec3


class Sensing(Protocol):
    name: str

    def reset(self, seed: int, t0: float, x0: State12) -> None: ...

    def step(self, t: float, x: State12, accel_L: Vec3) -> None:
        """Called after every plant step with the true state and true acceleration (L)."""
        ...

    def state(self, t: float) -> State:
        """The controller's view of the state at time t."""
        ...

    def metrics(self) -> dict[str, float]:
        """Extra figures for the JSON output (e.g. est_pos_rms_m, est_vel_rms_m_s)."""
        ...
