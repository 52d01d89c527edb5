"""A plain pymavlink ground client for the simulated vehicle (``offboard.sim.vehicle``): the
facade of the SITL tests and benchmarks. Test support, not product: nothing in ``offboard`` or
``vision`` imports it."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import Any

from offboard.core.types import Vec3, Vec4
from offboard.io import px4
from offboard.io.px4 import MavCmd


class PymavlinkPilot:
    """A small MAVLink ground client (the tests' facade): listens on ``port`` like a companion
    (``udpin``), answers to whoever sends to it, keeps the newest message of each type.

    ``advance(dt)`` drives time: a lockstep vehicle's ``advance`` (the default wait then costs no
    wall time), or ``None`` for a vehicle running on its own (then waits sleep).
    """

    def __init__(
        self,
        port: int,
        advance: Callable[[float], None] | None = None,
        clock: Callable[[], float] | None = None,
        host: str = "127.0.0.1",
    ) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(
            f"udpin:{host}:{port}", source_system=255, source_component=190
        )
        self.conn.mav.robust_parsing = True
        self.advance = advance
        self.clock = clock or time.monotonic
        self.latest: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.acks: list[Any] = []
        self.texts: list[str] = []
        self.heartbeats: list[tuple[float, Any]] = []
        self.target_system = 1

    def close(self) -> None:
        self.conn.close()

    def pump(self) -> None:
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                return
            t = m.get_type()
            self.latest[t] = m
            self.counts[t] = self.counts.get(t, 0) + 1
            if t == "COMMAND_ACK":
                self.acks.append(m)
            elif t == "STATUSTEXT":
                self.texts.append(str(m.text))
            elif t == "HEARTBEAT" and m.get_srcComponent() == px4.AUTOPILOT_COMPONENT_ID:
                self.target_system = m.get_srcSystem()
                self.heartbeats.append((self.clock(), m))

    def step(self, dt: float = 0.01) -> None:
        if self.advance is not None:
            self.advance(dt)
        else:
            time.sleep(dt)
        self.pump()

    def wait(self, pred: Callable[[], bool], timeout_s: float, dt: float = 0.01) -> bool:
        """Step until ``pred()`` holds; False after ``timeout_s`` of the driving clock."""
        t_end = self.clock() + timeout_s
        self.pump()
        while not pred():
            if self.clock() > t_end:
                return False
            self.step(dt)
        return True

    def wait_heartbeat(self, timeout_s: float = 5.0) -> Any:
        self.wait(lambda: "HEARTBEAT" in self.latest, timeout_s)
        return self.latest.get("HEARTBEAT")

    # --- state ---------------------------------------------------------------------------------

    @property
    def mode(self) -> str:
        hb = self.latest.get("HEARTBEAT")
        return px4.mode_name(hb.custom_mode) if hb is not None else "NONE"

    @property
    def armed(self) -> bool:
        hb = self.latest.get("HEARTBEAT")
        return hb is not None and px4.is_armed(hb.base_mode)

    @property
    def landed_state(self) -> int:
        m = self.latest.get("EXTENDED_SYS_STATE")
        return int(m.landed_state) if m is not None else -1

    # --- commands ------------------------------------------------------------------------------

    def command(
        self, cmd: int, *params: float, timeout_s: float = 2.0, use_int: bool = False
    ) -> int:
        """COMMAND_LONG (or COMMAND_INT) and its COMMAND_ACK result; -1 if none came."""
        p = [*params, *([0.0] * (7 - len(params)))]
        n_before = len(self.acks)
        if use_int:
            self.conn.mav.command_int_send(
                self.target_system, 1, 1, int(cmd), 0, 0, p[0], p[1], p[2], p[3], int(p[4]),
                int(p[5]), p[6],
            )
        else:
            self.conn.mav.command_long_send(
                self.target_system, 1, int(cmd), 0, p[0], p[1], p[2], p[3], p[4], p[5], p[6]
            )

        def acked() -> bool:
            return any(a.command == int(cmd) for a in self.acks[n_before:])

        if not self.wait(acked, timeout_s, dt=0.004):
            return -1
        return int(next(a.result for a in self.acks[n_before:] if a.command == int(cmd)))

    def arm(self, force: bool = False) -> int:
        return self.command(MavCmd.COMPONENT_ARM_DISARM, 1.0, 21196.0 if force else 0.0)

    def disarm(self, force: bool = False) -> int:
        return self.command(MavCmd.COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else 0.0)

    def set_mode(self, mode: px4.Px4Mode) -> int:
        return self.command(MavCmd.DO_SET_MODE, *px4.set_mode_params(mode))

    def takeoff(self, alt_amsl_m: float = math.nan) -> int:
        return self.command(MavCmd.NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_amsl_m)

    def land(self) -> int:
        return self.command(MavCmd.NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def attitude_setpoint(self, q_ned_frd: Vec4, thrust: float, type_mask: int = 7) -> None:
        self.conn.mav.set_attitude_target_send(
            int(self.clock() * 1000) & 0xFFFFFFFF, self.target_system, 1, type_mask,
            list(q_ned_frd), 0.0, 0.0, 0.0, thrust,
        )

    def position_setpoint(self, p_ned: Vec3, yaw_ned: float = 0.0) -> None:
        mask = (
            px4.POS_IGNORE_VX | px4.POS_IGNORE_VY | px4.POS_IGNORE_VZ | px4.POS_IGNORE_AX
            | px4.POS_IGNORE_AY | px4.POS_IGNORE_AZ | px4.POS_IGNORE_YAW_RATE
        )
        self.conn.mav.set_position_target_local_ned_send(
            int(self.clock() * 1000) & 0xFFFFFFFF, self.target_system, 1,
            px4.MAV_FRAME_LOCAL_NED, mask, p_ned[0], p_ned[1], p_ned[2], 0, 0, 0, 0, 0, 0,
            yaw_ned, 0.0,
        )

    def get_param(self, name: str, timeout_s: float = 2.0) -> float | None:
        self.latest.pop("PARAM_VALUE", None)
        self.conn.mav.param_request_read_send(self.target_system, 1, name.encode(), -1)
        return self._param_reply(name, timeout_s)

    def set_param(
        self, name: str, value: float, is_int: bool, timeout_s: float = 2.0
    ) -> float | None:
        self.latest.pop("PARAM_VALUE", None)
        if is_int:
            f = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            self.conn.mav.param_set_send(self.target_system, 1, name.encode(), f,
                                         px4.MAV_PARAM_TYPE_INT32)
        else:
            self.conn.mav.param_set_send(self.target_system, 1, name.encode(), float(value),
                                         px4.MAV_PARAM_TYPE_REAL32)
        return self._param_reply(name, timeout_s)

    def _param_reply(self, name: str, timeout_s: float) -> float | None:
        """The PARAM_VALUE for ``name`` that answers a read or a set; None if none came."""

        def got() -> bool:
            m = self.latest.get("PARAM_VALUE")
            return m is not None and str(m.param_id) == name

        if not self.wait(got, timeout_s, dt=0.004):
            return None
        return decode_param(self.latest["PARAM_VALUE"])


def decode_param(msg: Any) -> float:
    """PARAM_VALUE -> number (INT32 decoded bytewise, as PX4 encodes it)."""
    if msg.param_type == px4.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
    return float(msg.param_value)
