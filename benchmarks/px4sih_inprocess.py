"""The px4-sih gust flight in process, for tuning the position law against PX4's attitude loop:
the profile's vehicle (``SimVehicle``, no sockets) under the thesis gust from 0.5 m, the flight
service's own control step (``ControlCore``) at 100 Hz on the ``ch3-circle`` mission, with the
estimate PX4 gives (``px4``), an IMU Kalman filter on 30 Hz camera fixes of 1 cm noise
(``kinect``), or the truth. ``--stalls S``: a stall every S s on average (exponential), during
which PX4 flies the last set-point for ``--stall-s`` and after which the service holds the
observer for 0.3 s, as the flight service does on a loaded machine.

``python -m benchmarks.px4sih_inprocess [--mode kinect] [--gains px4sih] [--tilt-deg 45]
[--controller bsmc --observer ndo] [--seeds 1,2] [--stalls 5]`` prints the circle's RMS and
max (own estimate and truth against the reference) and the take-off's max own error. Not real
time, so a loaded machine does not change its figures; the real-time flights are
``benchmarks.bench_px4sih_flights``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from offboard.app.service.control import ControlCore
from offboard.app.service.sim_vehicle import AirborneOnly
from offboard.config.gains import load_gains
from offboard.config.mission import load_mission
from offboard.config.vehicle import load_vehicle
from offboard.core import frames, model
from offboard.core import mission as missions
from offboard.core.disturbances import Gust
from offboard.core.safety import SafetyLimits
from offboard.core.types import ZERO3, State, Vec3
from offboard.io.px4 import MavCmd, Px4Mode, set_mode_params
from offboard.sim.vehicle.profiles import apply_profile, sih_vehicle
from offboard.sim.vehicle.vehicle import SimVehicle, VehicleConfig

MISSION = Path(__file__).resolve().parents[1] / "mission_configs" / "missions" / "ch3-circle.yaml"
PERIOD_S = 0.01
SETTLE_S = 0.3  # the service's EST_SETTLE_S: the observer holds this long after a gap


@dataclass
class Options:
    mode: str = "kinect"
    controller: str = "bsmc"
    observer: str = "ndo"
    gains: str = "px4sih"
    vehicle: str = "s500"
    tilt_deg: float = 45.0
    stalls_s: float = 0.0
    stall_s: float = 0.15
    # set-points reach the vehicle one tick late: what the real-time flights measure (the
    # service's attitude and estimate are a message old when the tick reads them)
    late_ticks: int = 1


def _estimator(
    v: SimVehicle, mode: str, seed: int
) -> tuple[Callable[[], None], Callable[[], tuple[Vec3, Vec3]]]:
    """(feed at every vehicle step, (p_L, v_L) as the service sees them)."""
    if mode == "px4":
        return (lambda: None), v.position_estimate_L
    if mode == "truth":
        return (lambda: None), (lambda: (v.true_state.p_L, v.true_state.v_L))
    from vision.estimator import ImuKalmanEstimator, ImuKalmanSpec

    kf = ImuKalmanEstimator(ImuKalmanSpec(pos_sigma_m=0.01, stale_after_s=0.3))
    kf.reset(v.t, v.true_state.p_L, v.true_state.v_L)
    rng = np.random.default_rng([seed, 77])
    next_fix = [v.t]

    def feed() -> None:
        euler, _ = v.attitude_estimate()
        f = frames.apply(frames.rotation_from_euler(euler), frames.frd_to_flu(v.imu.accel_frd))
        kf.predict_imu(v.t, (f[0], f[1], f[2] - v.vp.gravity_m_s2))
        if v.t >= next_fix[0]:
            next_fix[0] += 1.0 / 30.0
            p = v.true_state.p_L
            n = rng.normal(0.0, 0.01, 3)
            kf.update_position(v.t, (p[0] + n[0], p[1] + n[1], p[2] + n[2]))

    def estimate() -> tuple[Vec3, Vec3]:
        p_L, v_L, _stale = kf.estimate(v.t)
        return p_L, v_L

    return feed, estimate


def _boot(seed: int) -> SimVehicle:
    dist = AirborneOnly(Gust(sih_vehicle().mass_kg), z_on_m=0.5)
    v = SimVehicle(apply_profile(VehicleConfig(disturbance=dist, seed=seed), "px4-sih"))
    dist.vehicle = v
    for _ in range(int(3.0 / v.dt)):
        v.step()
    return v


def fly(o: Options, seed: int) -> list[tuple[Any, ...]]:
    """One flight up to the landing; rows (phase, t, own p, true p, reference p)."""
    v = _boot(seed)
    params = sih_vehicle() if o.vehicle == "sih" else load_vehicle(o.vehicle)
    limits = SafetyLimits(max_tilt_rad=math.radians(o.tilt_deg))
    core = ControlCore(params, o.controller, o.observer, load_gains(o.gains), limits)
    feed, estimate = _estimator(v, o.mode, seed)

    def state() -> State:
        p, vel = estimate()
        e, om = v.attitude_estimate()
        return State(p, vel, e, model.euler_rates_from_body(e, om))

    s = state()
    phases = missions.plan(load_mission(MISSION), s.p_L, yaw_start=s.euler[2])
    level = frames.quat_lab_to_ned(frames.quat_from_euler((0.0, 0.0, s.euler[2])))
    v.set_attitude_target(level, (0.0, 0.0, 0.0), 0.0, 7, (0.0, 0.0, 0.0))
    v.command(MavCmd.COMPONENT_ARM_DISARM, (1.0, 0, 0, 0, 0, 0, 0))
    v.command(MavCmd.DO_SET_MODE, (*set_mode_params(Px4Mode.OFFBOARD), 0, 0, 0, 0))
    core.reset()
    rng = np.random.default_rng([seed, 991])
    t0, t_next, settle_until, rows = v.t, 0.0, -1.0, []
    queue: list[Any] = []
    next_stall = rng.exponential(o.stalls_s) if o.stalls_s > 0.0 else math.inf
    for ph in phases[:-1]:
        tp = 0.0
        while tp < ph.duration_s:
            tr = v.t - t0
            if tr >= next_stall:  # PX4 flies the last set-point while the loop is stalled
                t_next += o.stall_s
                next_stall = tr + rng.exponential(o.stalls_s)
                settle_until = t_next + SETTLE_S
            if tr + 1e-9 >= t_next:
                s = state()
                ref = ph.trajectory.at(tp)
                queue.append(core.step(v.t, PERIOD_S, s, ref, gap=tr <= settle_until))
                if len(queue) > o.late_ticks:
                    out = queue.pop(0)
                    thrust = min(1.0, max(0.0, out.thrust_norm))
                    v.set_attitude_target(out.q_ned_frd, (0.0, 0.0, 0.0), thrust, 7, ZERO3)
                rows.append((ph.name, v.t, s.p_L, v.true_state.p_L, ref.p))
                t_next += PERIOD_S
                tp += PERIOD_S
            v.step()
            feed()
    return rows


def figures(rows: list[tuple[Any, ...]]) -> dict[str, float]:
    circle = [r for r in rows if r[0] == "circle"]
    own = np.linalg.norm([np.subtract(r[2], r[4]) for r in circle], axis=1)
    true = np.linalg.norm([np.subtract(r[3], r[4]) for r in circle], axis=1)
    takeoff = [np.linalg.norm(np.subtract(r[2], r[4])) for r in rows if r[0] == "takeoff"]
    return {
        "own_rms": float(np.sqrt(np.mean(own**2))),
        "own_max": float(own.max()),
        "truth_rms": float(np.sqrt(np.mean(true**2))),
        "truth_max": float(true.max()),
        "takeoff_own_max": float(max(takeoff)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.px4sih_inprocess")
    ap.add_argument("--mode", choices=("kinect", "px4", "truth"), default="kinect")
    ap.add_argument("--controller", default="bsmc")
    ap.add_argument("--observer", default="ndo")
    ap.add_argument("--gains", default="px4sih", help="a gains file's name or path")
    ap.add_argument("--vehicle", default="s500", help="the service's vehicle file ('sih': SIH's)")
    ap.add_argument("--tilt-deg", type=float, default=45.0)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--stalls", type=float, default=0.0, help="mean time between stalls (s)")
    ap.add_argument("--stall-s", type=float, default=0.15)
    ap.add_argument("--late-ticks", type=int, default=1)
    a = ap.parse_args(argv)
    o = Options(a.mode, a.controller, a.observer, a.gains, a.vehicle, a.tilt_deg, a.stalls,
                a.stall_s, a.late_ticks)
    for seed in (int(s) for s in a.seeds.split(",")):
        f = figures(fly(o, seed))
        print(f"seed {seed}: " + ", ".join(f"{k} {v:.3f}" for k, v in f.items()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
