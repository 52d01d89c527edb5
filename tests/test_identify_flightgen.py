"""A small flight generator for the identification tests: offboard.sim.plant.Plant flown by a
plain PD cascade that believes the vehicle FILE, while the airframe differs by a model error.

It writes the records of ``offboard.io.flightlog`` (tick, imu, actuators, truth) the way the
simulator and the flight service do, with IMU noise and bias, and excites all three axes (a
wandering position reference, attitude sines and a pseudo-random torque sequence).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from offboard.core import model
from offboard.core.frames import rotation_from_euler
from offboard.core.types import State, VehicleParams
from offboard.io.flightlog import FlightLogWriter
from offboard.sim.plant import Plant

FILE_PARAMS = VehicleParams(layout="x")


def simulate_flight(
    path: Path,
    mass_scale: float = 1.0,
    thrust_scale: float = 1.0,
    inertia_scale: float = 1.0,
    duration_s: float = 20.0,
    seed: int = 0,
    plant_hz: float = 500.0,
    tick_hz: float = 100.0,
    imu_every: int = 2,
    accel_sigma: float = 0.05,
    accel_bias: float = 0.03,
    gyro_sigma: float = 0.005,
    params: VehicleParams = FILE_PARAMS,
    d_euler_amp: float = 0.0,
    act_every: int | None = None,
    ground_s: float = 0.0,
) -> VehicleParams:
    """Fly and log; return the true airframe's parameters. ``d_euler_amp``: an external pitch
    disturbance (rad/s^2, as DESIGN 3.6 reads the chapter-3 d2), not in the logged torques.
    ``act_every``: log the rotor forces every that many plant steps (default: at the ticks).
    ``ground_s``: start resting on the floor at idle thrust for that long, then take off."""
    ix, iy, iz = params.inertia_kg_m2
    true = replace(params, mass_kg=params.mass_kg * mass_scale,
                   inertia_kg_m2=(ix * inertia_scale, iy * inertia_scale, iz * inertia_scale))
    rng = np.random.default_rng(seed)
    plant = Plant(true)
    if ground_s > 0.0:
        plant.reset(State(), hover=False)
    else:
        plant.reset(State(p_L=(0.0, 0.0, 1.0)), hover=True)
    h = 1.0 / plant_hz
    n = int(round(duration_s * plant_hz))
    tick_every = int(round(plant_hz / tick_hz))
    g = params.gravity_m_s2
    m = params.mass_kg
    z_int = 0.0
    u1 = params.hover_thrust_n
    euler_r = (0.0, 0.0, 0.0)
    tau_x = np.zeros(3)
    meta = {"source": "test", "vehicle": {"name": params.name, "mass_kg": m},
            "model_error": {"mass_scale": mass_scale, "thrust_scale": thrust_scale,
                            "inertia_scale": inertia_scale}}
    with FlightLogWriter(path, meta) as log:
        for k in range(n):
            t = k * h
            x = plant.x
            p, v = np.array(x[0:3]), np.array(x[3:6])
            e, er = x[6:9], x[9:12]
            if k % tick_every == 0:
                w = 0.5
                p_r = np.array([0.4 * math.sin(w * t), 0.4 * math.cos(w * t) - 0.4,
                                1.0 + 0.25 * math.sin(0.7 * t)])
                v_r = np.array([0.4 * w * math.cos(w * t), -0.4 * w * math.sin(w * t),
                                0.175 * math.cos(0.7 * t)])
                if ground_s > 0.0:  # smooth lift to the pattern over 3 s after the rest
                    r = min(max((t - ground_s) / 3.0, 0.0), 1.0)
                    ramp = r * r * (3.0 - 2.0 * r)
                    p_r, v_r = p_r * ramp, v_r * ramp
                z_int += (p_r[2] - p[2]) / tick_hz
                a = 3.0 * (p_r - p) + 3.0 * (v_r - v)
                a[2] += 1.5 * z_int
                psi_r = 0.4 * math.sin(2 * math.pi * 0.2 * t)
                cps, sps = math.cos(e[2]), math.sin(e[2])
                th_r = (a[0] * cps + a[1] * sps) / g + 0.06 * math.sin(2 * math.pi * 1.1 * t)
                ph_r = (a[0] * sps - a[1] * cps) / g + 0.06 * math.sin(2 * math.pi * 0.8 * t)
                euler_r = (ph_r, th_r, psi_r)
                u1 = m * (a[2] + g) / (math.cos(e[0]) * math.cos(e[1]))
                resting = t < ground_s
                if resting:  # idle on the floor: a third of the weight, level, no excitation
                    z_int, u1, euler_r = 0.0, m * g / 3.0, (0.0, 0.0, 0.0)
                log.write({"type": "tick", "t": t,
                           "state": {"p_L": x[0:3], "v_L": x[3:6], "euler": e, "euler_rate": er},
                           "cmd": {"euler_r": euler_r, "thrust_n": u1, "u_zd": a[2] + g,
                                   "feasible": True},
                           "thrust_norm": model.thrust_norm_from_force(params, u1)})
                if act_every is None:
                    log.write({"type": "actuators", "t": t, "forces_n": plant.forces})
                log.write({"type": "truth", "t": t,
                           "state": {"p_L": x[0:3], "v_L": x[3:6], "euler": e, "euler_rate": er}})
                tau_x = 0.03 * rng.choice([-1.0, 1.0], size=3) * np.array([1.0, 1.0, 0.5])
                if resting:
                    tau_x = np.zeros(3)
            if act_every is not None and k % act_every == 0:
                log.write({"type": "actuators", "t": t, "forces_n": plant.forces})
            if k % imu_every == 0:
                acc = plant.accel()
                R = rotation_from_euler((e[0], e[1], e[2]))
                a_l = (acc[0], acc[1], acc[2] + g)
                f_b = [sum(R[r][i] * a_l[r] for r in range(3)) for i in range(3)]
                f_b = [fi + accel_bias + accel_sigma * float(rng.standard_normal()) for fi in f_b]
                om = model.body_rates((e[0], e[1], e[2]), (er[0], er[1], er[2]))
                om_n = [o + gyro_sigma * float(rng.standard_normal()) for o in om]
                log.write({"type": "imu", "t": t, "accel_b": f_b, "gyro_b": om_n, "euler": e})
            # attitude PD on the Euler angles (believes the file's inertia) at the plant rate
            err = [euler_r[i] - e[i] for i in range(3)]
            err[2] = (err[2] + math.pi) % (2 * math.pi) - math.pi
            acc_r = [60.0 * err[i] - 15.0 * er[i] for i in range(3)]
            tau = model.psi_inverse_apply(params, (e[0], e[1], e[2]),
                                          (acc_r[0], acc_r[1], acc_r[2]))
            tau_b = (tau[0] + tau_x[0], tau[1] + tau_x[1], tau[2] + tau_x[2])
            f_cmd = model.allocate(params, u1, tau_b)
            f_cmd = (f_cmd[0] * thrust_scale, f_cmd[1] * thrust_scale,
                     f_cmd[2] * thrust_scale, f_cmd[3] * thrust_scale)
            d_e = (0.0, d_euler_amp * math.sin(2 * math.pi * 0.8 * t + 1.0), 0.0)
            plant.step(h, f_cmd, d_euler=d_e)
    return true
