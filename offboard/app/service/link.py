"""The link the flight service flies through: what it reads of PX4 and what it sends.

:class:`offboard.io.mavlink_link.MavlinkLink` (MAVLink over UDP or serial) satisfies
:class:`VehicleLink`, and so does :class:`offboard.app.service.fake_link.FakeLink` (the simulated
vehicle in-process, for tests without sockets). The streams the service asks PX4 for are in
:data:`STREAM_RATES_HZ`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from offboard.core.types import Vec3, Vec4
from offboard.io.mavlink_link import Attitude, Battery, Heartbeat, Imu, Latest, LocalPosition

MSG_ATTITUDE_QUATERNION = 31
MSG_HIGHRES_IMU = 105
MSG_LOCAL_POSITION_NED = 32
MSG_EXTENDED_SYS_STATE = 245
# the streams the service asks PX4 for (message id -> Hz); MAVSDK may not change them
# HIGHRES_IMU carries one accelerometer sample, not a mean: at 100 Hz the estimator averages
# 2.5x fewer of PX4's noisy samples (px4-sih: 0.12 m own-estimate RMS against 0.07 at 250 Hz)
STREAM_RATES_HZ = {
    MSG_ATTITUDE_QUATERNION: 100.0,
    MSG_HIGHRES_IMU: 250.0,
    MSG_LOCAL_POSITION_NED: 50.0,
    MSG_EXTENDED_SYS_STATE: 10.0,
}


class VehicleLink(Protocol):
    """PX4 as the service sees it: the newest value of each stream (receive time on the
    service clock), listeners called on the event loop, commands that raise
    :class:`offboard.io.mavlink_link.CommandError` when refused."""

    attitude: Latest[Attitude]
    imu: Latest[Imu]
    heartbeat: Latest[Heartbeat]
    landed_state: Latest[int]
    local_position: Latest[LocalPosition]
    battery: Latest[Battery]
    setpoints_sent: int

    @property
    def connected(self) -> bool: ...

    async def open(self) -> None: ...

    def close(self) -> None: ...

    def add_listener(self, fn: Callable[[Any, float], None]) -> None: ...

    def add_lost_listener(self, fn: Callable[[str], None]) -> None: ...

    def send_heartbeat(self) -> bool: ...

    def send_attitude_target(self, q_ned_frd: Vec4, thrust_norm: float) -> bool: ...

    def send_vision_position(
        self, t_capture_usec: int, p_ned: Vec3, rpy_ned: Vec3, pos_var_m2: Vec3, ang_var_rad2: float
    ) -> bool: ...

    def send_odometry(
        self,
        t_capture_usec: int,
        p_ned: Vec3,
        q_ned_frd: Vec4,
        v_ned: Vec3,
        pos_var_m2: Vec3,
        vel_var_m2_s2: Vec3,
        ang_var_rad2: float = ...,
    ) -> bool: ...

    async def arm(self, force: bool = False) -> int: ...

    async def disarm(self, force: bool = False) -> int: ...

    async def set_mode(self, main_mode: int, sub_mode: int = 0) -> int: ...

    async def land(self) -> int: ...

    async def request_interval(self, msg_id: int, rate_hz: float) -> int: ...

    async def get_param(self, name: str, timeout_s: float = 0.5, retries: int = 3) -> float: ...
