"""Step responses of the simulated vehicle toward an offboard client (DESIGN 5's measured PX4
v1.16.0 SIH figures are the target): roll/pitch/yaw attitude steps and a thrust step, flown in
OFFBOARD from a hover, measured on the true state."""

from __future__ import annotations

import math
from dataclasses import replace

from offboard.core import frames, model
from offboard.io.px4 import MavCmd, Px4Mode, set_mode_params
from offboard.sim.vehicle.targets import AttitudeTarget
from offboard.sim.vehicle.vehicle import SimVehicle, VehicleConfig


def _hover_vehicle(cfg: VehicleConfig) -> tuple[SimVehicle, float]:
    cfg = replace(cfg, start_p_L=(0.0, 0.0, 1.0))
    v = SimVehicle(cfg)
    # start in the air, at hover
    v.plant.reset(v.plant.state, 0.0, hover=True)
    hover_norm = model.thrust_norm_from_force(v.vp, v.vp.hover_thrust_n)
    q_level = frames.quat_lab_to_ned(frames.quat_from_euler((0.0, 0.0, cfg.start_yaw_L)))
    v.set_attitude_target(AttitudeTarget(q_level, None, hover_norm))
    v.command(MavCmd.COMPONENT_ARM_DISARM, (1.0, 21196.0, 0, 0, 0, 0, 0))
    v.command(MavCmd.DO_SET_MODE, (*set_mode_params(Px4Mode.OFFBOARD), 0, 0, 0, 0))
    v.inner._thrust = v.vp.hover_thrust_n
    for _ in range(int(1.0 / v.dt)):
        v.set_attitude_target(AttitudeTarget(q_level, None, hover_norm))
        v.step()
    return v, hover_norm


def _metrics(ts: list[float], ys: list[float], target: float) -> dict[str, float]:
    def first(frac: float) -> float:
        for t, y in zip(ts, ys):
            if y >= frac * target:
                return t
        return math.nan

    peak = max(ys)
    settle = 0.0
    for t, y in zip(ts, ys):
        if abs(y - target) > 0.05 * abs(target):
            settle = t
    return {
        "dead_s": first(0.02),
        "rise_s": first(0.9) - first(0.1),
        "overshoot": peak / target - 1.0,
        "settle_s": settle,
    }


def attitude_step(
    cfg: VehicleConfig, axis: int = 0, step_deg: float = 10.0, duration_s: float = 2.0
) -> dict[str, float]:
    """+step on roll (0), pitch (1) or yaw (2), in NED/FRD terms; returns dead, rise, overshoot."""
    v, hover_norm = _hover_vehicle(cfg)
    e0 = frames.euler_lab_to_ned(v.true_state.euler)
    target = list(frames.euler_lab_to_ned((0.0, 0.0, cfg.start_yaw_L)))
    target[axis] += math.radians(step_deg)
    q = frames.quat_from_euler((target[0], target[1], target[2]))
    ts: list[float] = []
    ys: list[float] = []
    t0 = v.t
    for _ in range(int(duration_s / v.dt)):
        v.set_attitude_target(AttitudeTarget(q, None, hover_norm))
        v.step()
        e = frames.euler_lab_to_ned(v.true_state.euler)
        d = frames.wrap_pi(e[axis] - e0[axis])
        ts.append(v.t - t0)
        ys.append(math.degrees(d))
    return _metrics(ts, ys, step_deg)


def thrust_step(
    cfg: VehicleConfig, step: float = 0.05, duration_s: float = 0.6
) -> dict[str, float]:
    """Normalised-thrust step from hover: time constant of the vertical specific force."""
    v, hover_norm = _hover_vehicle(cfg)
    q_level = frames.quat_lab_to_ned(frames.quat_from_euler((0.0, 0.0, cfg.start_yaw_L)))
    f0 = v.plant.wrench()[0]
    f_target = model.force_from_thrust_norm(v.vp, hover_norm + step)
    ts: list[float] = []
    ys: list[float] = []
    t0 = v.t
    for _ in range(int(duration_s / v.dt)):
        v.set_attitude_target(AttitudeTarget(q_level, None, hover_norm + step))
        v.step()
        ts.append(v.t - t0)
        ys.append((v.plant.wrench()[0] - f0) / (f_target - f0))
    tau = math.nan
    for t, y in zip(ts, ys):
        if y >= 1.0 - math.exp(-1.0):
            tau = t
            break
    return {"tau_s": tau}
