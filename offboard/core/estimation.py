"""The estimator seam: camera positions + IMU -> position and velocity in the lab frame.

Implemented in ``vision.estimator`` (IMU-aided Kalman filter with latency compensation, and the
position-only constant-velocity baseline); used by the simulator's sensing models and by the
flight service. Pure: no clocks, every call carries its time stamp.
"""

from __future__ import annotations

from typing import Protocol

from offboard.core.types import ZERO3, Vec3


class PositionEstimator(Protocol):
    def reset(self, t: float, p_L: Vec3, v_L: Vec3 = ZERO3) -> None: ...

    def predict_imu(self, t: float, accel_L: Vec3) -> None:
        """Propagate to t with the measured acceleration in L (specific force rotated by the
        attitude, gravity removed). Position-only filters ignore accel_L."""
        ...

    def update_position(self, t_capture: float, p_L: Vec3) -> bool:
        """Fuse a camera position taken at t_capture (<= the latest predict time).
        Returns False when the measurement was gated out as an outlier."""
        ...

    def estimate(self, t: float) -> tuple[Vec3, Vec3, bool]:
        """(p_L, v_L, stale) predicted to t; stale once no measurement was fused for too long."""
        ...
