"""The ``px4-sih`` profile's side of the calibration table: the simulated vehicle flown in process
(no sockets) the way the recorded PX4 SIH flights were, its figures computed by the very
functions of ``offboard.core.px4sih`` that read the ULogs.

- ``hover_flight``: boot disarmed on the floor, arm, PX4 take-off to 1 m, hold: IMU noise
  (disarmed and armed), the estimate's z at arming, estimate-vs-truth over the armed flight,
  hover thrust;
- ``replay_attitude``: the recorded attitude and thrust set-points streamed in OFFBOARD from a
  hover well above the floor; the attitude step model fitted on the response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.core import frames, model, px4sih
from offboard.io.px4 import MavCmd, Px4Mode, set_mode_params
from offboard.sim.vehicle.profiles import apply_profile
from offboard.sim.vehicle.targets import AttitudeTarget
from offboard.sim.vehicle.vehicle import SimVehicle, VehicleConfig

NAN7 = (math.nan,) * 7


def profile_vehicle(seed: int, start_z: float = 0.0) -> SimVehicle:
    cfg = apply_profile(VehicleConfig(seed=seed, start_p_L=(0.0, 0.0, start_z)), "px4-sih")
    return SimVehicle(cfg)


@dataclass(frozen=True, slots=True)
class HoverFigures:
    accel_idle: tuple[float, ...]
    accel_armed: tuple[float, ...]
    ground_z_ned_m: float
    error: px4sih.EstimateError
    hover_thrust: float


def hover_flight(seed: int, boot_s: float = 10.0, hold_s: float = 60.0) -> HoverFigures:
    """One simulated flight: boot, arm, take off to 1 m, hold ``hold_s``."""
    v = profile_vehicle(seed)
    idle: list[tuple[float, float, float]] = []
    for _ in range(int(boot_s / v.dt)):
        v.step()
        idle.append(v.imu.accel_frd)
    p_est, _ = v.position_estimate_L()
    ground_z_ned = -p_est[2]
    v.params.set("MIS_TAKEOFF_ALT", 1.0, persist=False)
    v.command(MavCmd.NAV_TAKEOFF, NAN7)
    v.command(MavCmd.COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    armed_acc: list[tuple[float, float, float]] = []
    t: list[float] = []
    est: list[tuple[float, ...]] = []
    truth: list[tuple[float, ...]] = []
    thrust: list[float] = []
    airborne: list[bool] = []
    for _ in range(int(hold_s / v.dt)):
        v.step()
        armed_acc.append(v.imu.accel_frd)
        p, _v = v.position_estimate_L()
        t.append(v.t)
        est.append(p)
        truth.append(v.true_state.p_L)
        thrust.append(model.thrust_norm_from_force(v.thrust_params, v.applied_sp.thrust_n))
        airborne.append(v.true_state.p_L[2] > 0.5 and v.t - t[0] > 5.0)
    return HoverFigures(
        px4sih.accel_noise(idle),
        px4sih.accel_noise(armed_acc),
        ground_z_ned,
        px4sih.estimate_error(t, est, truth),
        px4sih.hover_thrust(thrust, airborne),
    )


def replay_attitude(
    t_sp: Any, roll_sp: Any, pitch_sp: Any, thrust_sp: Any, seed: int = 0, sp_rate_hz: float = 20.0
) -> px4sih.StepFit:
    """Stream recorded set-points (NED roll/pitch rad, normalised thrust; times from 0) and fit
    the response as the ULog is fitted: set-points sampled at ``sp_rate_hz`` (PX4's logging
    rate of vehicle_attitude_setpoint), attitude at every tick."""
    v = profile_vehicle(seed, start_z=50.0)
    v.plant.reset(v.plant.state, 0.0, hover=True)
    ts = np.asarray(t_sp, dtype=float)
    rs, ps, th = (np.asarray(a, dtype=float) for a in (roll_sp, pitch_sp, thrust_sp))
    yaw_ned = frames.yaw_lab_to_ned(v.cfg.start_yaw_L)

    def send(i: int) -> None:
        q = frames.quat_from_euler((float(rs[i]), float(ps[i]), yaw_ned))
        v.set_attitude_target(AttitudeTarget(q, None, float(th[i])))

    send(0)
    v.command(MavCmd.COMPONENT_ARM_DISARM, (1.0, 21196.0, 0, 0, 0, 0, 0))
    v.command(MavCmd.DO_SET_MODE, (*set_mode_params(Px4Mode.OFFBOARD), 0, 0, 0, 0))
    t0 = v.t
    log_t: list[float] = []
    log_sp: list[tuple[float, float]] = []
    att_t: list[float] = []
    att: list[tuple[float, float]] = []
    next_log = 0.0
    j = 0
    while v.t - t0 < ts[-1]:
        tr = v.t - t0
        while j + 1 < len(ts) and ts[j + 1] <= tr:
            j += 1
        send(j)
        v.step()
        e = frames.euler_lab_to_ned(v.true_state.euler)
        att_t.append(v.t - t0)
        att.append((e[0], e[1]))
        if tr >= next_log:
            log_t.append(tr)
            log_sp.append((float(rs[j]), float(ps[j])))
            next_log += 1.0 / sp_rate_hz
    a_t = np.asarray(att_t)
    sp_i = np.stack([np.interp(a_t, log_t, [s[k] for s in log_sp]) for k in range(2)], axis=1)
    return px4sih.fit_attitude_step(a_t, sp_i, np.asarray(att))

