"""The flight log of ``offboard sim --log``: the same records as a flight (offboard.io.flightlog),
written at the outer ticks."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from offboard.core import model
from offboard.core.frames import rotation_from_euler
from offboard.core.gains import Gains
from offboard.core.types import AttitudeCommand, State, TrajectoryPoint, Vec3

if TYPE_CHECKING:
    from offboard.config.scenario import Scenario
    from offboard.sim.plant import Plant


def open_log(
    path: str | Path | None,
    scenario: Scenario,
    ctl: str,
    obs: str,
    outer_hz: float,
    inner_hz: float,
    gains: Gains,
) -> Any:
    if path is None:
        return None
    from offboard.config.gains import gains_to_dict
    from offboard.io.flightlog import FlightLogWriter

    v = scenario.vehicle
    meta = {
        "source": "sim",
        "scenario": scenario.name,
        "controller": ctl,
        "observer": obs,
        "rate_hz": outer_hz,
        "inner_rate_hz": inner_hz,
        "vehicle": {
            "name": v.name,
            "mass_kg": v.mass_kg,
            "inertia_kg_m2": list(v.inertia_kg_m2),
            "arm_m": v.arm_m,
            "layout": v.layout,
        },
        "model_error": {
            "mass_scale": scenario.model_error.mass_scale,
            "inertia_scale": scenario.model_error.inertia_scale,
            "thrust_scale": scenario.model_error.thrust_scale,
        },
        "gains": gains_to_dict(gains),
    }
    return FlightLogWriter(path, meta)


def log_tick(
    writer: Any,
    t: float,
    s: State,
    ref: TrajectoryPoint,
    cmd: AttitudeCommand,
    d_hat_p: Vec3,
    d_hat_a: Vec3,
    plant: Plant,
    d_p_true: Vec3,
) -> None:
    st = {"p_L": s.p_L, "v_L": s.v_L, "euler": s.euler, "euler_rate": s.euler_rate}
    writer.write(
        {
            "type": "tick",
            "t": t,
            "state": st,
            "ref": {"p": ref.p, "v": ref.v, "a": ref.a, "yaw": ref.yaw,
                    "yaw_rate": ref.yaw_rate, "yaw_acc": ref.yaw_acc},
            "cmd": {"euler_r": cmd.euler_r, "thrust_n": cmd.thrust_n, "u_zd": cmd.u_zd,
                    "feasible": cmd.feasible},
            "d_hat_p": d_hat_p,
            "d_hat_euler": d_hat_a,
        }
    )
    x = plant.x
    u1, tau, _ = plant.wrench()
    acc = plant.accel(d_p_true)
    writer.write({"type": "actuators", "t": t, "forces_n": plant.forces, "thrust_n": u1,
                  "torque_b": tau})
    # IMU: specific force in body FLU, f_b = R^T (a + g e_z)
    R = rotation_from_euler((x[6], x[7], x[8]))
    gz = plant.params.gravity_m_s2
    a = (acc[0], acc[1], acc[2] + gz)
    f_b = tuple(R[0][i] * a[0] + R[1][i] * a[1] + R[2][i] * a[2] for i in range(3))
    writer.write({"type": "imu", "t": t, "accel_b": f_b,
                  "gyro_b": model.body_rates((x[6], x[7], x[8]), (x[9], x[10], x[11])),
                  "euler": (x[6], x[7], x[8])})
    writer.write({"type": "truth", "t": t, "state": {"p_L": x[0:3], "v_L": x[3:6],
                  "euler": x[6:9], "euler_rate": x[9:12]}, "d_p": d_p_true})
