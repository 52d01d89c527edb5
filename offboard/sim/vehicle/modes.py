"""The inner-loop set-point of each flight mode, as PX4's flight tasks give it: OFFBOARD (the
client's set-points), AUTO.TAKEOFF, AUTO.LAND / Descend, AUTO.RTL, AUTO.MISSION, and hold for
AUTO.LOITER, POSCTL, ALTCTL. Lab frame (ENU)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from offboard.core.px4_mission import STATE_COMPLETE as MISSION_COMPLETE
from offboard.core.types import ZERO3, Vec3
from offboard.io.px4 import Px4Mode
from offboard.sim.vehicle.inner import InnerSetpoint
from offboard.sim.vehicle.position import PositionSetpoint

if TYPE_CHECKING:
    from offboard.sim.vehicle.vehicle import SimVehicle


def enter_mode(veh: SimVehicle) -> None:
    p_L, _v = veh.position_estimate_L()
    veh.hold_p_L = p_L
    veh.hold_yaw_L = veh.meas_state.euler[2]
    if veh.mode == Px4Mode.AUTO_TAKEOFF:
        veh.hold_p_L = (p_L[0], p_L[1], veh.home_p_L[2] + veh.takeoff_alt_m)
    if veh.mode == Px4Mode.AUTO_MISSION:
        veh.mission.start(veh.commander.landed)


def setpoint(veh: SimVehicle) -> InnerSetpoint | None:
    """The inner-loop set-point for the present mode; None = motors stopped."""
    c = veh.commander
    if not c.armed or c.mode == Px4Mode.TERMINATION:
        return None
    idle = InnerSetpoint(None, ZERO3, 0.05 * veh.vp.hover_thrust_n)
    mode = c.mode
    landed = c.landed
    p_L, v_L = veh.position_estimate_L()
    yaw = veh.meas_state.euler[2]
    if mode == Px4Mode.OFFBOARD:
        if veh.offboard_kind in ("attitude", "rates"):
            return veh.att_sp
        if veh.offboard_kind == "position":
            sp = veh.pos_sp
            if landed and not (math.isfinite(sp.p[2]) and sp.p[2] > p_L[2] + 0.05) and not (
                math.isfinite(sp.v[2]) and sp.v[2] > 0.05
            ):
                return idle
            return pos_control(veh, p_L, v_L, yaw, sp)
        return idle
    if mode == Px4Mode.AUTO_MISSION:
        return mission_setpoint(veh, p_L, v_L, yaw, idle)
    if mode == Px4Mode.AUTO_TAKEOFF:
        target = veh.hold_p_L
        veh.pos_ctl.z_vel_max_up = veh.params.get("MPC_TKO_SPEED")
        if p_L[2] >= target[2] - 0.05 or (abs(p_L[2] - target[2]) < 0.1 and abs(v_L[2]) < 0.1):
            c._set_mode(Px4Mode.AUTO_LOITER)
            # already above the take-off altitude: hold where it is, as PX4 does
            veh.hold_p_L = (target[0], target[1], max(target[2], p_L[2]))
            target = veh.hold_p_L
            veh.say(6, "Takeoff complete, holding position")
        sp = PositionSetpoint(target, yaw=veh.hold_yaw_L)
        return pos_control(veh, p_L, v_L, yaw, sp)
    if mode == Px4Mode.AUTO_LAND or (mode == Px4Mode.AUTO_RTL and rtl_home_reached(veh)):
        if landed:
            return idle
        speed = veh.params.get("MPC_LAND_SPEED")
        hp = veh.hold_p_L if mode == Px4Mode.AUTO_LAND else veh.home_p_L
        if veh.health().local_position_valid:
            sp = PositionSetpoint(
                (hp[0], hp[1], math.nan), (math.nan, math.nan, -speed), yaw=veh.hold_yaw_L
            )
        else:  # Descend: no position to hold, level and sink on the (dead-reckoned) velocity
            sp = PositionSetpoint(v=(0.0, 0.0, -speed), yaw=veh.hold_yaw_L)
        return pos_control(veh, p_L, v_L, yaw, sp)
    if mode == Px4Mode.AUTO_RTL:
        hp = veh.home_p_L
        sp = PositionSetpoint((hp[0], hp[1], max(veh.hold_p_L[2], 1.0)), yaw=veh.hold_yaw_L)
        return pos_control(veh, p_L, v_L, yaw, sp)
    # AUTO.LOITER, POSCTL (sticks centred: hold), ALTCTL and the rest: hold position
    if landed:
        return idle
    sp = PositionSetpoint(veh.hold_p_L, yaw=veh.hold_yaw_L)
    return pos_control(veh, p_L, v_L, yaw, sp)


def mission_setpoint(
    veh: SimVehicle, p_L: Vec3, v_L: Vec3, yaw: float, idle: InnerSetpoint
) -> InnerSetpoint:
    c = veh.commander
    tg = veh.mission.target(
        veh.t, p_L, veh.origin(), veh.home_p_L, veh.params.get("MPC_XY_CRUISE")
    )
    if tg.action == "rtl":
        c._set_mode(Px4Mode.AUTO_RTL)
        enter_mode(veh)
        return setpoint(veh) or idle
    if tg.action == "land":
        if c.landed:
            veh.mission.state = MISSION_COMPLETE  # touched down
            return idle
        speed = veh.params.get("MPC_LAND_SPEED")
        sp = PositionSetpoint((p_L[0], p_L[1], math.nan), (math.nan, math.nan, -speed),
                              yaw=veh.hold_yaw_L)
        return pos_control(veh, p_L, v_L, yaw, sp)
    if c.landed and tg.action == "hold":
        return idle
    sp = PositionSetpoint(tg.p, yaw=veh.hold_yaw_L)
    return pos_control(veh, p_L, v_L, yaw, sp, xy_speed=tg.speed)


def rtl_home_reached(veh: SimVehicle) -> bool:
    p_L, _v = veh.position_estimate_L()
    return math.hypot(p_L[0] - veh.home_p_L[0], p_L[1] - veh.home_p_L[1]) < 0.2


def pos_control(
    veh: SimVehicle, p: Vec3, v: Vec3, yaw: float, sp: PositionSetpoint, xy_speed: float = math.nan
) -> InnerSetpoint:
    pc = veh.pos_ctl
    pc.xy_vel_max = veh.params.get("MPC_XY_VEL_MAX")
    if veh.mode in (Px4Mode.AUTO_RTL, Px4Mode.AUTO_LOITER, Px4Mode.AUTO_TAKEOFF):
        pc.xy_vel_max = min(pc.xy_vel_max, veh.params.get("MPC_XY_CRUISE"))
    if math.isfinite(xy_speed) and xy_speed > 0.0:
        pc.xy_vel_max = min(pc.xy_vel_max, xy_speed)
    pc.z_vel_max_dn = veh.params.get("MPC_Z_VEL_MAX_DN")
    if veh.mode != Px4Mode.AUTO_TAKEOFF:
        pc.z_vel_max_up = veh.params.get("MPC_Z_VEL_MAX_UP")
    pc.tilt_max = math.radians(veh.params.get("MPC_TILTMAX_AIR"))
    q_sp, thrust, yaw_ff = pc.update(veh.dt, p, v, yaw, sp)
    return InnerSetpoint(q_sp, ZERO3, thrust, yaw_ff)
