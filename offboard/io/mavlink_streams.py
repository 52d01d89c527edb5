"""The streams PX4 sends, as :class:`offboard.io.mavlink_link.MavlinkLink` keeps them: the newest
value of each (NED/FRD, as on the wire) with its receive time, filled by one handler per message
id. The hot ones are read straight from the payload (no pymavlink message built)."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from offboard.io.mavlink_rx import RxMessage, field_reader
from offboard.io.mavlink_types import Attitude, Battery, Heartbeat, Imu, Latest, LocalPosition


class StreamState:
    """The telemetry half of the link (see the module doc)."""

    def __init__(self, target_system: int) -> None:
        self.target_system = target_system
        self.attitude: Latest[Attitude] = Latest()
        self.imu: Latest[Imu] = Latest()
        self.heartbeat: Latest[Heartbeat] = Latest()
        self.landed_state: Latest[int] = Latest()
        self.local_position: Latest[LocalPosition] = Latest()
        self.attitude_target: Latest[Any] = Latest()
        self.battery: Latest[Battery] = Latest()
        self.statustext: asyncio.Queue[str] = asyncio.Queue(maxsize=100)

    def stream_handlers(self) -> dict[int, Callable[[RxMessage, float], None]]:
        return {
            mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._on_attitude,
            mav.MAVLINK_MSG_ID_HIGHRES_IMU: self._on_imu,
            mav.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._on_extended_sys_state,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._on_local_position,
            mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: self.attitude_target.set,
            mav.MAVLINK_MSG_ID_SYS_STATUS: self._on_sys_status,
            mav.MAVLINK_MSG_ID_STATUSTEXT: self._on_statustext,
        }

    def _on_attitude(self, msg: RxMessage, t: float) -> None:
        tb, q1, q2, q3, q4, p, q, r = _READ_ATTITUDE_QUATERNION(msg.payload)
        self.attitude.set(Attitude((q1, q2, q3, q4), (p, q, r), tb), t)

    def _on_imu(self, msg: RxMessage, t: float) -> None:
        tu, ax, ay, az, gx, gy, gz = _READ_HIGHRES_IMU(msg.payload)
        self.imu.set(Imu((ax, ay, az), (gx, gy, gz), tu), t)

    def _on_local_position(self, msg: RxMessage, t: float) -> None:
        tb, x, y, z, vx, vy, vz = _READ_LOCAL_POSITION_NED(msg.payload)
        self.local_position.set(LocalPosition((x, y, z), (vx, vy, vz), tb), t)

    def _on_extended_sys_state(self, msg: RxMessage, t: float) -> None:
        self.landed_state.set(int(_READ_LANDED_STATE(msg.payload)[0]), t)

    def _on_heartbeat(self, msg: RxMessage, t: float) -> None:
        if msg.sys == self.target_system and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
            self.heartbeat.set(Heartbeat(msg.base_mode, msg.custom_mode, msg.system_status), t)

    def _on_sys_status(self, msg: RxMessage, t: float) -> None:
        mv, rem = int(msg.voltage_battery), int(msg.battery_remaining)
        self.battery.set(
            Battery(
                mv * 1e-3 if mv not in (0, 0xFFFF) else math.nan,
                float(rem) if rem >= 0 else math.nan,
            ),
            t,
        )

    def _on_statustext(self, msg: RxMessage, _t: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        if self.statustext.full():
            self.statustext.get_nowait()
        self.statustext.put_nowait(text.rstrip("\x00"))


# the hot streams, read straight from the payload (no pymavlink message built)
_READ_ATTITUDE_QUATERNION = field_reader(
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    ("time_boot_ms", "q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed"),
)
_READ_HIGHRES_IMU = field_reader(
    mav.MAVLINK_MSG_ID_HIGHRES_IMU,
    ("time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro"),
)
_READ_LOCAL_POSITION_NED = field_reader(
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz")
)
_READ_LANDED_STATE = field_reader(mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, ("landed_state",))
