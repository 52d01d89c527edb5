"""The recorded side of the ``px4-sih`` calibration: PX4 v1.16 SIH ULogs (``tests/data/px4-sih``,
xz-compressed or plain) read with pyulog, reduced to the figures of ``offboard.core.px4sih``.

Per flight: accelerometer noise (sensor_combined, airborne), EKF2 local position against SIH's
ground truth (vehicle_local_position vs vehicle_local_position_groundtruth, armed), the local z at
arming, the attitude step model (vehicle_attitude_setpoint -> vehicle_attitude_groundtruth,
airborne) and the hover thrust (vehicle_attitude_setpoint.thrust_body, airborne).
"""

from __future__ import annotations

import lzma
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from offboard.core import px4sih

DATA_DIR = Path(__file__).resolve().parents[2] / "tests" / "data" / "px4-sih"
FLIGHTS = ("service-nogust", "service-gust", "px4stock-gust")
TOPICS = [
    "sensor_combined",
    "vehicle_local_position",
    "vehicle_local_position_groundtruth",
    "actuator_armed",
    "vehicle_land_detected",
    "vehicle_attitude_setpoint",
    "vehicle_attitude_groundtruth",
]


class UlogError(ValueError):
    """A ULog that lacks what the calibration reads."""


@dataclass(frozen=True, slots=True)
class FlightFigures:
    name: str
    accel_noise: tuple[float, ...]
    error: px4sih.EstimateError
    ground_z_ned_m: float
    step: px4sih.StepFit | None
    hover_thrust: float
    flight_s: float


def _topic(ulog: Any, name: str, path: Path) -> dict[str, np.ndarray]:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return {k: np.asarray(v) for k, v in d.data.items()}
    raise UlogError(f"{path}: no topic {name!r}")


def _euler_rp(q: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    w, x, y, z = q
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def _intervals(t: np.ndarray, flag: np.ndarray, t_end: float) -> list[tuple[float, float]]:
    """[start, end) intervals where a logged boolean topic is true (held between samples)."""
    out = []
    start = None
    for ti, f in zip(t, flag):
        if f and start is None:
            start = float(ti)
        elif not f and start is not None:
            out.append((start, float(ti)))
            start = None
    if start is not None:
        out.append((start, t_end))
    return out


def _inside(t: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray:
    m = np.zeros(len(t), dtype=bool)
    for a, b in spans:
        m |= (t >= a) & (t < b)
    return m


def load_ulog(path: Path) -> Any:
    """A pyulog ULog of ``path`` (``.xz`` decompressed to a temporary file first)."""
    from pyulog import ULog

    if not path.exists():
        raise UlogError(f"{path}: no such file")
    if path.suffix == ".xz":
        with tempfile.NamedTemporaryFile(suffix=".ulg") as tmp:
            with lzma.open(path) as src:
                while chunk := src.read(1 << 20):
                    tmp.write(chunk)
            tmp.flush()
            return ULog(tmp.name, TOPICS)
    return ULog(str(path), TOPICS)


def flight_figures(path: Path, fit_step: bool = True) -> FlightFigures:
    """The figures of one recorded flight."""
    u = load_ulog(path)
    t_end = u.last_timestamp * 1e-6
    arm = _topic(u, "actuator_armed", path)
    armed = _intervals(arm["timestamp"] * 1e-6, arm["armed"] != 0, t_end)
    if not armed:
        raise UlogError(f"{path}: the vehicle never armed")
    land = _topic(u, "vehicle_land_detected", path)
    air = _intervals(land["timestamp"] * 1e-6, land["landed"] == 0, t_end)
    if not air:
        raise UlogError(f"{path}: the vehicle never left the ground")
    t_arm = armed[0][0]
    sc = _topic(u, "sensor_combined", path)
    ts = sc["timestamp"] * 1e-6
    acc = np.stack([sc[f"accelerometer_m_s2[{i}]"] for i in range(3)], axis=1)
    noise = px4sih.accel_noise(acc, _inside(ts, air))
    lp = _topic(u, "vehicle_local_position", path)
    gt = _topic(u, "vehicle_local_position_groundtruth", path)
    tl = lp["timestamp"] * 1e-6
    tg = gt["timestamp"] * 1e-6
    before = tl < t_arm
    if not np.any(before):
        raise UlogError(f"{path}: no local position before arming")
    ground_z = float(lp["z"][before][-1])
    m = _inside(tl, armed)
    est = np.stack([lp[a][m] for a in "xyz"], axis=1)
    truth = np.stack([np.interp(tl[m], tg, gt[a]) for a in "xyz"], axis=1)
    err = px4sih.estimate_error(tl[m], est, truth)
    sp = _topic(u, "vehicle_attitude_setpoint", path)
    tsp = sp["timestamp"] * 1e-6
    air_sp = _inside(tsp, [(a + 2.0, b - 1.0) for a, b in air])
    thrust = -sp["thrust_body[2]"]
    hover = px4sih.hover_thrust(thrust, air_sp)
    step = None
    if fit_step:
        att = _topic(u, "vehicle_attitude_groundtruth", path)
        ta = att["timestamp"] * 1e-6
        rs, ps = _euler_rp([sp[f"q_d[{i}]"] for i in range(4)])
        ra, pa = _euler_rp([att[f"q[{i}]"] for i in range(4)])
        a0, a1 = air[0][0] + 2.0, air[0][1] - 1.0
        sel = (ta > a0) & (ta < a1)
        S = np.stack([np.interp(ta[sel], tsp, rs), np.interp(ta[sel], tsp, ps)], axis=1)
        Y = np.stack([ra[sel], pa[sel]], axis=1)
        step = px4sih.fit_attitude_step(ta[sel], S, Y)
    flight = sum(b - a for a, b in armed)
    return FlightFigures(path.name, noise, err, ground_z, step, hover, flight)


def recorded_table(flights: list[FlightFigures], step_flight: str = "service-nogust"
                   ) -> dict[str, float]:
    """The recorded column: means over the flights; the attitude step and the hover thrust from
    the flight without gust (the gust's torque moves the attitude without any set-point, and
    its upward force unloads the rotors)."""
    def mean(vals: list[float]) -> float:
        v = [x for x in vals if math.isfinite(x)]
        return float(np.mean(v)) if v else math.nan

    out: dict[str, float] = {}
    for i, a in enumerate("xyz"):
        out[f"accel_noise_{a}"] = mean([f.accel_noise[i] for f in flights])
    for i, a in enumerate("xyz"):
        out[f"ekf_rms_{a}"] = mean([f.error.rms_m[i] for f in flights])
    out["ekf_rms_norm"] = mean([f.error.rms_norm_m for f in flights])
    out["ekf_drift_xy"] = mean([0.5 * (f.error.drift_s[0] + f.error.drift_s[1]) for f in flights])
    out["ekf_drift_z"] = mean([f.error.drift_s[2] for f in flights])
    out["ground_z_ned"] = mean([f.ground_z_ned_m for f in flights])
    ref = [f for f in flights if f.name.startswith(step_flight)]
    if ref and ref[0].step is not None:
        out["att_rise"] = ref[0].step.rise_s
        out["att_dead"] = ref[0].step.delay_s
        out["hover_thrust"] = ref[0].hover_thrust
    return out


UNITS = {
    "accel_noise_x": "m/s^2",
    "accel_noise_y": "m/s^2",
    "accel_noise_z": "m/s^2",
    "ekf_rms_x": "m",
    "ekf_rms_y": "m",
    "ekf_rms_z": "m",
    "ekf_rms_norm": "m",
    "ekf_drift_xy": "s",
    "ekf_drift_z": "s",
    "ground_z_ned": "m",
    "att_rise": "s",
    "att_dead": "s",
    "hover_thrust": "",
}


def attitude_setpoints(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t from 0 s, roll, pitch (NED, rad), normalised thrust) of the attitude set-points over
    the first airborne span, for replaying into the simulated vehicle."""
    u = load_ulog(path)
    t_end = u.last_timestamp * 1e-6
    land = _topic(u, "vehicle_land_detected", path)
    air = _intervals(land["timestamp"] * 1e-6, land["landed"] == 0, t_end)
    if not air:
        raise UlogError(f"{path}: the vehicle never left the ground")
    sp = _topic(u, "vehicle_attitude_setpoint", path)
    tsp = sp["timestamp"] * 1e-6
    sel = (tsp > air[0][0] + 2.0) & (tsp < air[0][1] - 1.0)
    rs, ps = _euler_rp([sp[f"q_d[{i}]"][sel] for i in range(4)])
    return tsp[sel] - tsp[sel][0], rs, ps, -sp["thrust_body[2]"][sel]
