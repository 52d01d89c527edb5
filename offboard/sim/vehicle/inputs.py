"""What the simulated vehicle takes from outside, checked as PX4 checks it: commands
(COMMAND_LONG / COMMAND_INT), offboard set-points and vision samples, already decoded from
their messages (``offboard.sim.vehicle.targets``). NED/FRD in, lab frame (ENU/FLU) stored; each
returns why an input was refused (None: taken)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from offboard.core import frames, model
from offboard.core.types import ZERO3, Vec3, Vec4
from offboard.io.px4 import (
    EV_CTRL_HPOS,
    EV_CTRL_VEL,
    EV_CTRL_VPOS,
    MavCmd,
    MavResult,
    Px4Mode,
    mode_from_set_mode,
)
from offboard.sim.vehicle.config import MAX_ABS_M
from offboard.sim.vehicle.failures import inject_failure
from offboard.sim.vehicle.inner import InnerSetpoint
from offboard.sim.vehicle.modes import enter_mode
from offboard.sim.vehicle.position import PositionSetpoint
from offboard.sim.vehicle.targets import AttitudeTarget, PositionTarget, VisionSample

if TYPE_CHECKING:
    from offboard.sim.vehicle.vehicle import SimVehicle


def command(veh: SimVehicle, cmd: int, p: tuple[float, ...]) -> MavResult:
    """COMMAND_LONG / COMMAND_INT (params 1-7; for COMMAND_INT x, y as given and z = p[6])."""
    c = veh.commander
    h = veh.health()
    if cmd == MavCmd.COMPONENT_ARM_DISARM:
        if not math.isfinite(p[0]) or round(p[0]) not in (0, 1):
            veh.say(2, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
            return MavResult.UNSUPPORTED  # PX4 leaves the result at UNSUPPORTED
        forced = math.isfinite(p[1]) and round(p[1]) == 21196
        if round(p[0]) == 1:
            r = c.arm(veh.t, h, forced)
            if r == MavResult.ACCEPTED:
                veh.inner.reset()
                veh.pos_ctl.reset()
                p_L, _v = veh.position_estimate_L()
                veh.home_p_L = p_L
                enter_mode(veh)
            return r
        return c.disarm(veh.t, forced)
    if cmd == MavCmd.DO_SET_MODE:
        mode = mode_from_set_mode(p[0], p[1], p[2])
        before = c.mode
        r = c.request_mode(mode, veh.t, h)
        if r == MavResult.ACCEPTED and mode != before:
            enter_mode(veh)
        return r
    if cmd == MavCmd.NAV_TAKEOFF:
        r = c.takeoff(veh.t, h)
        if r == MavResult.ACCEPTED:
            alt = p[6]
            if math.isfinite(alt):
                veh.takeoff_alt_m = max(0.3, alt - veh.home_amsl_m())
            else:
                veh.takeoff_alt_m = veh.params.get("MIS_TAKEOFF_ALT")
            enter_mode(veh)
        return r
    if cmd == MavCmd.NAV_LAND:
        r = c.land()
        enter_mode(veh)
        return r
    if cmd == MavCmd.NAV_RETURN_TO_LAUNCH:
        r = c.request_mode(Px4Mode.AUTO_RTL, veh.t, h)
        if r == MavResult.ACCEPTED:
            enter_mode(veh)
        return r
    if cmd == MavCmd.DO_FLIGHTTERMINATION:
        if not (math.isfinite(p[0]) and p[0] > 0.5) or not veh.armed:
            return MavResult.DENIED
        c.request_mode(Px4Mode.TERMINATION, veh.t, h)
        veh.say(0, "Flight termination active")
        return MavResult.ACCEPTED
    if cmd == MavCmd.INJECT_FAILURE:
        return inject_failure(veh, p)
    return MavResult.UNSUPPORTED


def set_attitude_target(veh: SimVehicle, sp: AttitudeTarget) -> str | None:
    """SET_ATTITUDE_TARGET, decoded. Returns None when taken, else why it was rejected."""
    if sp.thrust is None:
        thrust_n = veh.att_sp.thrust_n
    else:
        if not math.isfinite(sp.thrust):
            return "thrust is NaN"
        if sp.thrust < -1e-3 or sp.thrust > 1.0 + 1e-3:
            return f"thrust {sp.thrust:.3g} outside [0, 1]"
        thrust_n = model.force_from_thrust_norm(veh.thrust_params, sp.thrust)
    q_sp: Vec4 | None = None
    if sp.q_ned_frd is not None:
        if not all(math.isfinite(c) for c in sp.q_ned_frd):
            return "quaternion is not finite"
        n = math.sqrt(sum(c * c for c in sp.q_ned_frd))
        if not 0.9 < n < 1.1:
            return f"quaternion norm {n:.3g} is not 1"
        q_sp = frames.quat_ned_to_lab(sp.q_ned_frd)
    rates: Vec3 = ZERO3
    if sp.rates_frd is not None:
        if not all(math.isfinite(c) for c in sp.rates_frd):
            return "body rates are not finite"
        if max(abs(c) for c in sp.rates_frd) > 20.0:
            return "body rates out of range"
        rates = frames.frd_to_flu(sp.rates_frd)
    if q_sp is None and sp.rates_frd is None:
        return "neither attitude nor rates"
    yaw_ff = rates[2] if (q_sp is not None and sp.rates_frd is not None) else 0.0
    veh.att_sp = InnerSetpoint(q_sp, rates, thrust_n, yaw_ff)
    veh.offboard_kind = "attitude" if q_sp is not None else "rates"
    veh.commander.t_last_setpoint = veh.t
    return None


def set_position_target(veh: SimVehicle, sp: PositionTarget) -> str | None:
    """SET_POSITION_TARGET_LOCAL_NED, decoded (NaN: ignored). None when taken."""
    p, v, a = sp.p_ned, sp.v_ned, sp.a_ned
    vals = [*p, *v, *a]
    if any(math.isinf(c) or (math.isfinite(c) and abs(c) > MAX_ABS_M) for c in vals):
        return "set-point out of range"
    if sp.body:  # MAV_FRAME_BODY_NED: velocity/acceleration in the yaw-rotated frame
        if any(math.isfinite(c) for c in p):
            return "position set-points in BODY_NED not supported"
        psi = frames.yaw_lab_to_ned(veh.meas_state.euler[2])
        c, s_ = math.cos(psi), math.sin(psi)
        v = (c * v[0] - s_ * v[1], s_ * v[0] + c * v[1], v[2])
        a = (c * a[0] - s_ * a[1], s_ * a[0] + c * a[1], a[2])
    if not any(math.isfinite(c) for c in vals):
        return "no finite set-point component"
    yaw, yaw_rate = sp.yaw_ned, sp.yaw_rate_ned
    if math.isinf(yaw) or math.isinf(yaw_rate):
        return "yaw out of range"
    veh.pos_sp = PositionSetpoint(
        frames.ned_to_lab(p),
        frames.ned_to_lab(v),
        frames.ned_to_lab(a),
        frames.yaw_ned_to_lab(yaw) if math.isfinite(yaw) else math.nan,
        -yaw_rate if math.isfinite(yaw_rate) else math.nan,
    )
    if veh.offboard_kind != "position":
        veh.pos_ctl.reset()
    veh.offboard_kind = "position"
    veh.commander.t_last_setpoint = veh.t
    return None


def vision(veh: SimVehicle, sample: VisionSample) -> str | None:
    """VISION_POSITION_ESTIMATE / ODOMETRY, decoded. None when fused (or ignored), else why not."""
    t_usec, p_ned, pos_var, v_ned, vel_var = (
        sample.t_usec, sample.p_ned, sample.pos_var, sample.v_ned, sample.vel_var
    )
    ev = veh.params.get_int("EKF2_EV_CTRL")
    if not ev or veh.vision_failed:
        return None  # not fused: ignored silently, as PX4 does
    if not all(math.isfinite(c) and abs(c) < MAX_ABS_M for c in p_ned):
        return "vision position not finite"
    t_now = veh.t
    t_meas = t_now
    if t_usec is not None and t_usec > 0:
        ts = t_usec * 1e-6
        if t_now - 1.0 <= ts <= t_now:
            t_meas = ts  # in our time base (the client time-synced)
    t_meas -= veh.params.get("EKF2_EV_DELAY") * 1e-3
    var = tuple(x if math.isfinite(x) and x > 0.0 else 0.0025 for x in pos_var)
    use_vel = bool(ev & EV_CTRL_VEL) and v_ned is not None
    if use_vel and v_ned is not None and not all(math.isfinite(c) for c in v_ned):
        use_vel = False
    axes = (bool(ev & EV_CTRL_HPOS), bool(ev & EV_CTRL_HPOS), bool(ev & EV_CTRL_VPOS))
    ok = veh.est.fuse(
        t_meas,
        frames.ned_to_lab(p_ned),
        (var[1], var[0], var[2]),
        frames.ned_to_lab(v_ned) if use_vel and v_ned is not None else None,
        (vel_var[1], vel_var[0], vel_var[2]),
        axes,
    )
    if not ok:
        return "vision sample rejected by the innovation gate"
    veh.ev_last_t = t_now
    return None
