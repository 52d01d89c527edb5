"""``offboard identify flight FLIGHT.ulg[.xz]``: mass and inertias from a PX4 ULog of SIH.

The rotor model (T_MAX, Q_MAX, arms, motor lag) is read from the log's SIH_* parameters and
assumed; the mass (or, with ``--attribute thrust-scale``, the thrust scale) and the inertias are
identified against it (``offboard.core.ident.px4_log``).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.cmd_identify.common import emit, estimate_json, load_vehicle_file, maybe_write
from offboard.core.ident import flight as fl
from offboard.core.ident import px4_log as pl
from offboard.io.ulog import Topic, Ulog, read_ulog

TOPICS = (
    "actuator_motors",
    "sensor_combined",
    "vehicle_land_detected",
    "vehicle_torque_setpoint",
    "vehicle_angular_velocity",
    "vehicle_angular_velocity_groundtruth",
)


def sih_model(log: Ulog, step_s: float = 0.0) -> pl.SihRotorModel:
    if int(log.parameters.get("SIH_VEHICLE_TYPE", -1.0)) != 0:
        raise fl.FlightDataError(
            f"{log.path}: not an SIH quadrotor (SIH_VEHICLE_TYPE 0): the rotor model is unknown"
        )
    return pl.SihRotorModel(
        t_max_n=log.param("SIH_T_MAX"),
        q_max_nm=log.param("SIH_Q_MAX"),
        l_roll_m=log.param("SIH_L_ROLL"),
        l_pitch_m=log.param("SIH_L_PITCH"),
        tau_s=log.parameters.get("SIH_T_TAU", 0.0),
        step_s=step_s,
    )


class Airborne:
    """Flying: PX4's land detector says so and the rotors carry the vehicle (mean command > u_min).

    The command matters: a vehicle pushed around on the ground (a gust through the landing) can
    keep the land detector from ever seeing it land, while the floor, not the rotors, carries it;
    EKF2's height is no help then (it drifts by decimetres on the ground in these logs).
    """

    def __init__(self, land: Topic, t_u: np.ndarray, u: np.ndarray, u_min: float, t0: float,
                 t1: float) -> None:
        self.land, self.t0, self.t1 = land, t0, t1
        self.t_u, self.u_mean, self.u_min = t_u, u.mean(axis=1), u_min

    @staticmethod
    def _hold(ts: np.ndarray, x: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.asarray(x[np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 1)])

    def __call__(self, t: np.ndarray) -> np.ndarray:
        flying = self._hold(self.land.t, self.land.get("landed"), t) == 0
        carried = np.interp(t, self.t_u, self.u_mean) > self.u_min
        inside = (t >= self.land.t[0]) & (t >= self.t0) & (t <= self.t1)
        return np.asarray(flying & carried & inside, dtype=bool)


def identify(log: Ulog, rates: str, window_s: float, blocks: int, t0: float, t1: float,
             u_min: float = 0.1) -> dict[str, Any]:
    """All fits on one parsed log; the report of :func:`run_ulog` without the vehicle file."""
    sc = log.topic("sensor_combined")
    # SIH steps once per IMU sample (lockstep): its lag is an Euler step of that period
    model = sih_model(log, float(np.median(np.diff(sc.t))))
    am = log.topic("actuator_motors")
    t_u, u = am.t_sample(), am.vec("control[{}]", 4)
    airborne = Airborne(log.topic("vehicle_land_detected"), t_u, u, u_min, t0, t1)
    mass = pl.identify_mass(
        sc.t, sc.get("accelerometer_m_s2[2]"), t_u, u, model,
        airborne(sc.t), blocks=blocks,
    )
    if rates == "auto":
        rates = "groundtruth" if log.has("vehicle_angular_velocity_groundtruth") else "gyro"
    wt = log.topic("vehicle_angular_velocity_groundtruth" if rates == "groundtruth"
                   else "vehicle_angular_velocity")
    t_w, w = wt.t_sample(), wt.vec("xyz[{}]", 3)
    use = airborne(t_w)
    tau_u = u @ model.torque_matrix().T
    sparse = pl.identify_inertia(t_w, w, t_u, tau_u, model, use, window_s, blocks)
    dense = None
    if log.has("vehicle_torque_setpoint"):
        ts = log.topic("vehicle_torque_setpoint")
        dense = pl.densify_torque(t_u, u, tau_u, ts.t_sample(), ts.vec("xyz[{}]", 3))
    axes: list[dict[str, Any]] = []
    if dense is not None:
        t_d, tau_d, gains = dense
        fit = pl.identify_inertia(t_w, w, t_d, tau_d, model, use, window_s, blocks)
        h_d, h_s = float(np.median(np.diff(t_d))), float(np.median(np.diff(t_u)))
        for ax in range(3):
            est, term = pl.widen_for_sampling(
                fit.inertia_kg_m2[ax], sparse.inertia_kg_m2[ax], h_d, h_s
            )
            axes.append({"inertia": est, "sampling_term": term,
                         "motors_only": sparse.inertia_kg_m2[ax],
                         "damping": fit.damping_nm_s[ax]})
        torque_src = (
            f"actuator_motors through SIH's rotor model, at the {1.0 / h_d:.0f} Hz steps of "
            f"vehicle_torque_setpoint (gains {', '.join(f'{g:.4g}' for g in gains)} fitted on "
            f"the common steps)"
        )
        windows = fit.windows
    else:
        for ax in range(3):
            axes.append({"inertia": sparse.inertia_kg_m2[ax], "sampling_term": None,
                         "motors_only": sparse.inertia_kg_m2[ax],
                         "damping": sparse.damping_nm_s[ax]})
        torque_src = "actuator_motors through SIH's rotor model"
        windows = sparse.windows
    return {
        "model": model,
        "mass": mass,
        "axes": axes,
        "rates": wt.name,
        "torque_source": torque_src,
        "windows": windows,
        "window_s": sparse.window_s,
    }


def run_ulog(args: argparse.Namespace) -> int:
    path = Path(args.input)
    log = read_ulog(path, TOPICS)
    r = identify(log, args.rates, args.window, args.blocks, args.t0, args.t1, args.u_min)
    model: pl.SihRotorModel = r["model"]
    mass: pl.MassFit = r["mass"]
    params, prov, _ = load_vehicle_file(args.vehicle)
    text = [
        f"PX4 ULog {path}: SIH rotor model assumed (T_MAX {model.t_max_n:g} N, Q_MAX "
        f"{model.q_max_nm:g} N m, arms {model.l_roll_m:g} / {model.l_pitch_m:g} m, lag "
        f"{model.tau_s:g} s in {1e3 * model.step_s:.0f} ms steps)",
        f"  thrust: sensor_combined specific force vs T_MAX sum(u), {mass.samples} samples, "
        f"residual rms {mass.residual_rms_m_s2:.3f} m/s^2",
        f"  mass {mass.mass_kg.value:.4f} kg (95 % CI {mass.mass_kg.ci_low:.4f} .. "
        f"{mass.mass_kg.ci_high:.4f}); or thrust scale {mass.theta.value * params.mass_kg:.4f}"
        f" for the file's {params.mass_kg:g} kg; hover command {mass.hover_command:.3f}",
        f"  rotation: {r['torque_source']}; rates {r['rates']}; {r['windows']} windows of "
        f"{r['window_s']:.3f} s",
    ]
    inertia = []
    for ax, a in zip("xyz", r["axes"]):
        e: fl.Estimate = a["inertia"]
        inertia.append(e)
        text.append(
            f"    I_{ax} = {e.value:.5f} kg m^2 (95 % CI {e.ci_low:.5f} .. {e.ci_high:.5f}), "
            f"damping {a['damping'].value:.4f} N m s"
        )
    report: dict[str, Any] = {
        "input": str(path),
        "rotor_model": {"t_max_n": model.t_max_n, "q_max_nm": model.q_max_nm,
                        "l_roll_m": model.l_roll_m, "l_pitch_m": model.l_pitch_m,
                        "tau_s": model.tau_s, "step_s": model.step_s},
        "thrust": {
            "mass_kg": estimate_json(mass.mass_kg),
            "theta_per_kg": estimate_json(mass.theta),
            "thrust_scale": estimate_json(mass.theta.scaled(params.mass_kg)),
            "hover_thrust_n": estimate_json(mass.hover_thrust_n),
            "hover_command": mass.hover_command,
            "residual_rms_m_s2": mass.residual_rms_m_s2,
        },
        "inertia": {
            "rates_source": r["rates"],
            "torque_source": r["torque_source"],
            "window_s": r["window_s"],
            "inertia_kg_m2": [estimate_json(e) for e in inertia],
            "motors_only_kg_m2": [estimate_json(a["motors_only"]) for a in r["axes"]],
            "sampling_term_kg_m2": [a["sampling_term"] for a in r["axes"]],
            "damping_nm_s": [estimate_json(a["damping"]) for a in r["axes"]],
        },
    }
    src = f"offboard identify flight {path.as_posix()}: SIH rotor model (T_MAX {model.t_max_n:g} N)"
    if args.attribute == "mass":
        prov["mass_kg"] = (
            f"{src}; 95 % CI {mass.mass_kg.ci_low:.4f} .. {mass.mass_kg.ci_high:.4f} kg"
        )
        params = replace(params, mass_kg=round(mass.mass_kg.value, 4))
    else:
        s = mass.theta.value * params.mass_kg
        c = params.motor
        params = replace(params, motor=replace(c, a2=c.a2 / s**2, a1=c.a1 / s),
                         thrust_factor=params.thrust_factor * s)
        for k in ("motor.a2", "motor.a1", "thrust_factor"):
            prov[k] = f"{src}; scaled by the thrust scale {s:.4f}"
    if args.inertia:
        if not all(e.ci_low > 0.0 for e in inertia):
            raise fl.FlightDataError("inertia not written: an axis has an interval reaching 0")
        params = replace(params, inertia_kg_m2=tuple(round(e.value, 6) for e in inertia))  # type: ignore[arg-type]
        cis = ", ".join(f"{e.ci_low:.5f}..{e.ci_high:.5f}" for e in inertia)
        prov["inertia_kg_m2"] = f"{src}: torque impulse on rate increments; 95 % CI [{cis}]"
    maybe_write(args, params, prov, report)
    emit(args, report, text)
    return 0
