"""The closed loop of ``offboard sim``: plant by RK4 at the plant rate, the position (outer) and
attitude (inner) loops at their own rates with zero-order hold, observers on both subsystems,
and the feasibility monitor of Remark 4.6.

Timing: every loop ticks on absolute multiples of its period, mapped to plant steps. At a tick
the loop sees the sensed state at that instant and its output is held until its next tick. The
observers are given the mean input over their last interval (rotor forces after motor lag,
integrated by the plant): what they integrate; the flight service gives its commanded input.
"""

from __future__ import annotations

import array
import functools
import gc
import importlib
import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, ParamSpec, TypeVar, cast

import numpy as np

from offboard.core import model
from offboard.core.controllers import make_controller
from offboard.core.frames import rotation_from_euler
from offboard.core.gains import Gains
from offboard.core.observers import make_observer
from offboard.core.types import (
    ZERO3,
    AppliedInput,
    AttitudeCommand,
    Measurement,
    ModelError,
    SensingSpec,
    State,
    TrajectoryPoint,
    Vec3,
    VehicleParams,
)
from offboard.sim.metrics import observer_figures, tracking_figures
from offboard.sim.plant import Plant, state12, state_of
from offboard.sim.sensing import Sensing

if TYPE_CHECKING:
    from offboard.config.scenario import Scenario

ProgressFn = Callable[[float], None]


@dataclass
class SimResult:
    """``metrics``: the JSON object of ``offboard sim --json``; ``series``: numpy arrays.

    series keys: t (plant steps), p (N,3 true position), v, euler (N,3), forces (N,4), thrust,
    p_ref, v_ref (N,3), d_true (N,6 at plant steps), t_outer, euler_cmd (M,3), thrust_cmd (M,),
    feasible (M,), t_obs_p, d_hat_p (K,3), t_obs_a, d_hat_a (J,3), and for convenience
    d_hat (N,6): the held estimates at plant steps.
    """

    metrics: dict[str, Any]
    series: dict[str, np.ndarray] = field(default_factory=dict)


class IdealSensing:
    """The controller sees the true state."""

    name = "ideal"

    def __init__(self) -> None:
        self._x: tuple[float, ...] = (0.0,) * 12

    def reset(self, seed: int, t0: float, x0: tuple[float, ...]) -> None:
        self._x = x0

    def step(self, t: float, x: tuple[float, ...], accel_L: Vec3) -> None:
        self._x = x

    def state(self, t: float) -> State:
        return state_of(self._x)

    def metrics(self) -> dict[str, float]:
        return {}


def make_sensing(spec: SensingSpec, params: VehicleParams) -> Sensing:
    """ideal here; noisy and kinect come from the vision pipeline (offboard.sim.sensing_vision)."""
    if spec.kind == "ideal":
        return IdealSensing()
    try:  # imported on demand: OpenCV and the vision pipeline are heavy
        sensing_vision = importlib.import_module("offboard.sim.sensing_vision")
    except ModuleNotFoundError as exc:  # pragma: no cover - until the vision pipeline lands
        raise RuntimeError(f"sensing {spec.kind!r} needs offboard.sim.sensing_vision") from exc
    cls = sensing_vision.NoisySensing if spec.kind == "noisy" else sensing_vision.KinectSensing
    sensing: Sensing = cls(spec, params)
    return sensing


def plant_params(params: VehicleParams, err: ModelError) -> VehicleParams:
    """The simulated airframe: the vehicle file scaled by the model error."""
    ix, iy, iz = params.inertia_kg_m2
    s = err.inertia_scale
    return replace(
        params,
        mass_kg=params.mass_kg * err.mass_scale,
        inertia_kg_m2=(ix * s, iy * s, iz * s),
    )


def _tick_steps(duration_s: float, period_s: float, h: float, n: int) -> list[int]:
    """Plant-step indices of a loop ticking at absolute multiples of its period."""
    k = np.arange(0.0, duration_s, period_s)
    idx = np.round(k / h).astype(np.int64)  # non-decreasing: drop repeats (np.unique, no sort)
    if len(idx) > 1:
        idx = idx[np.concatenate(([True], idx[1:] != idx[:-1]))]
    out: list[int] = idx[idx < n].tolist()
    return out


def _points(traj: Any, t: np.ndarray) -> list[TrajectoryPoint]:
    s = traj.sample(t)
    return list(
        map(
            TrajectoryPoint,
            map(tuple, s.p.tolist()),
            map(tuple, s.v.tolist()),
            map(tuple, s.a.tolist()),
            s.yaw.tolist(),
            s.yaw_rate.tolist(),
            s.yaw_acc.tolist(),
        )
    )


def _stack(rows: Sequence[tuple[float, ...]], width: int) -> np.ndarray:
    """(len(rows), width) float array of equal-length tuples (np.asarray, without its per-row
    type discovery)."""
    flat = itertools.chain.from_iterable(rows)
    return np.fromiter(flat, np.float64, count=width * len(rows)).reshape(len(rows), width)


def _rows3(a: np.ndarray) -> list[Vec3]:
    """The rows of an (N, 3) array as tuples of floats."""
    return cast(list[Vec3], list(map(tuple, a.tolist())))


# Inner ticks with a commanded rotor force within this of 0 or f_max count as near saturation
# (``rotor_near_saturation_ticks``): about 15 % of the S500's hover force per rotor. Saturation
# itself is rare (a few ticks in 10^5 with good gains), so its count says little over one
# flight; the near count measures the same margin with 15-50 times the events (ch3 gust circle,
# Kinect: the thesis gains 48 near ticks to 1, tuned ones 146 to 6 and 418 to 30).
NEAR_SATURATION_N = 0.5

P = ParamSpec("P")
R = TypeVar("R")


def _gc_paused(fn: Callable[P, R]) -> Callable[P, R]:
    """Run ``fn`` with the cyclic garbage collector paused.

    A run allocates millions of short-lived objects while keeping ~10^6 alive (the references,
    the disturbance samples, the logs): the collector would rescan those again and again (15 %
    of the loop, and more in the set-up). Nothing here makes reference cycles."""

    @functools.wraps(fn)
    def paused(*args: P.args, **kwargs: P.kwargs) -> R:
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            return fn(*args, **kwargs)
        finally:
            if was_enabled:
                gc.enable()

    return paused


@_gc_paused
def run(
    scenario: Scenario,
    controller: str | None = None,
    observer: str | None = None,
    rate_hz: float | None = None,
    inner_rate_hz: float | None = None,
    duration_s: float | None = None,
    sensing: SensingSpec | None = None,
    gains: Gains | None = None,
    seed: int | None = None,
    observer_d0: float | None = None,
    model_error: ModelError | None = None,
    progress: ProgressFn | None = None,
    log_path: str | Path | None = None,
    keep_series: bool = True,
) -> SimResult:
    """Simulate ``scenario`` in closed loop; arguments override the scenario's defaults."""
    ctl_name = controller or scenario.controller
    obs_name = observer or scenario.observer
    outer_hz = float(rate_hz or scenario.rate_hz)
    inner_hz = float(inner_rate_hz or scenario.inner_rate_hz)
    if not (outer_hz > 0 and inner_hz > 0):
        raise ValueError("rates must be > 0")
    duration = float(duration_s or scenario.duration_s)
    sense_spec = sensing or scenario.sensing
    g = gains or scenario.gains
    d0 = scenario.observer_d0 if observer_d0 is None else observer_d0
    g = replace(g, observer=replace(g.observer, d0=d0))
    seed_v = scenario.seed if seed is None else seed
    err = model_error or scenario.model_error

    params = scenario.vehicle
    plant_rate = max(float(scenario.plant_rate_hz), inner_hz, 1000.0)
    h = 1.0 / plant_rate
    n = int(round(duration * plant_rate))

    ctl = make_controller(ctl_name, params, g.controller)
    obs_p = make_observer(obs_name, params, g.observer, "position")
    obs_a = make_observer(obs_name, params, g.observer, "attitude")
    sense = make_sensing(sense_spec, params)

    plant = Plant(plant_params(params, err), ground=getattr(scenario, "floor", True))
    plant.reset(scenario.initial_state, 0.0, hover=scenario.start_hover)
    thrust_scale = err.thrust_scale
    believed = 1.0 / thrust_scale

    # Disturbances at plant steps and half steps (RK4 stages), references at outer ticks.
    dist = scenario.build_disturbance(seed_v)
    d_fine = dist.sample(np.arange(2 * n + 1) * (0.5 * h))
    dp_l = _rows3(d_fine[:, :3])
    de_l = _rows3(d_fine[:, 3:])

    outer_steps = _tick_steps(duration, 1.0 / outer_hz, h, n)
    inner_steps = _tick_steps(duration, 1.0 / inner_hz, h, n)
    refs = _points(scenario.trajectory, np.array(outer_steps, dtype=float) * h)
    is_outer = np.zeros(n + 1, dtype=bool)
    is_outer[outer_steps] = True
    is_inner = np.zeros(n + 1, dtype=bool)
    is_inner[inner_steps] = True
    outer_flags = is_outer.tolist()
    inner_flags = is_inner.tolist()
    dt_o, dt_i = 1.0 / outer_hz, 1.0 / inner_hz

    sense.reset(seed_v, 0.0, plant.x)
    # the state and rotor forces after every plant step, as flat float64 buffers: compact, and
    # each step's tuples are freed at once instead of piling up ~600 bytes per step
    xs = array.array("d", plant.x)
    fs = array.array("d", plant.forces)
    t_outer: list[float] = []
    cmds: list[AttitudeCommand] = []
    t_obs_p: list[float] = []
    dh_p: list[Vec3] = []
    t_obs_a: list[float] = []
    dh_a: list[Vec3] = []
    infeasible = 0
    saturated = 0
    near_saturated = 0  # within NEAR_SATURATION_N of a limit: the margin, in counts
    # the extremes of the rotor commands: their margin to [0, f_max] is derived at the end
    cmd_lo, cmd_hi = math.inf, -math.inf
    f_max = plant.f_max
    near_lo, near_hi = NEAR_SATURATION_N, f_max - NEAR_SATURATION_N
    cmd = AttitudeCommand((0.0, 0.0, 0.0), params.hover_thrust_n, params.gravity_m_s2)
    f_cmd = plant.forces
    d_hat_p: Vec3 = ZERO3
    d_hat_a: Vec3 = ZERO3
    i_ref = 0
    diverged = False
    writer = _open_log(log_path, scenario, ctl_name, obs_name, outer_hz, inner_hz, g)
    next_progress = 0.0
    wall0 = time.perf_counter()
    ctl.reset()
    obs_p.reset(d0)
    obs_a.reset(d0)

    ideal = isinstance(sense, IdealSensing)
    # running sums of the rotor forces' step means and the step count (s0..s3, sn): each
    # observer is given the mean over its own interval from the difference since its mark,
    # the sums at its last tick
    s0 = s1 = s2 = s3 = sn = 0.0
    mark_p: Mark = (0.0, 0.0, 0.0, 0.0, 0.0)
    mark_a: Mark = mark_p
    mark_p_prev: Mark | None = None  # the outer observer's previous mark, to share its input
    step, wrench, thrust_torque = plant.step, plant.wrench, plant.thrust_torque
    obs_p_update, obs_a_update = obs_p.update, obs_a.update
    ctl_position, ctl_attitude = ctl.position, ctl.attitude
    allocate = model.allocator(params)
    applied = AppliedInput(0.0)
    for k in range(n):
        t = k * h
        outer = outer_flags[k]
        inner = inner_flags[k]
        if outer or inner:
            s = state_of(plant.x) if ideal else sense.state(t)
            u1, tau, wr = wrench()
            meas = Measurement(t, s)
            mark: Mark = (s0, s1, s2, s3, sn)
            if outer:
                # the mean input over the observer's interval (what it integrates)
                applied = _mean_input(thrust_torque, mark, mark_p, u1, tau, wr, believed)
                mark_p_prev = mark_p
                mark_p = mark
                d_hat_p = obs_p_update(dt_o, meas, applied)
                ref_k = refs[i_ref]
                cmd = ctl_position(dt_o, s, ref_k, d_hat_p)
                i_ref += 1
                if not cmd.feasible:
                    infeasible += 1
                t_outer.append(t)
                cmds.append(cmd)
                t_obs_p.append(t)
                dh_p.append(d_hat_p)
                if writer is not None:
                    _log_tick(writer, t, s, ref_k, cmd, d_hat_p, d_hat_a, plant, dp_l[2 * k])
            if inner:
                if not (outer and mark_a == mark_p_prev):
                    applied = _mean_input(thrust_torque, mark, mark_a, u1, tau, wr, believed)
                mark_a = mark
                d_hat_a = obs_a_update(dt_i, meas, applied)
                tau_cmd = ctl_attitude(dt_i, s, cmd, d_hat_a, wr)
                f_cmd = allocate(cmd.thrust_n, tau_cmd)
                if thrust_scale != 1.0:
                    f_cmd = (
                        f_cmd[0] * thrust_scale,
                        f_cmd[1] * thrust_scale,
                        f_cmd[2] * thrust_scale,
                        f_cmd[3] * thrust_scale,
                    )
                f_lo = min(f_cmd)
                f_hi = max(f_cmd)
                if f_lo < cmd_lo:
                    cmd_lo = f_lo
                if f_hi > cmd_hi:
                    cmd_hi = f_hi
                if f_lo < near_lo or f_hi > near_hi:
                    near_saturated += 1
                    if f_lo < 0.0 or f_hi > f_max:
                        saturated += 1
                t_obs_a.append(t)
                dh_a.append(d_hat_a)
        j = 2 * k
        step(h, f_cmd, dp_l[j], de_l[j], dp_l[j + 1], de_l[j + 1], dp_l[j + 2], de_l[j + 2])
        mf = plant.mean_forces
        s0 += mf[0]
        s1 += mf[1]
        s2 += mf[2]
        s3 += mf[3]
        sn += 1.0
        x = plant.x
        # |p| < 1 km and a finite yaw (NaN fails every comparison)
        if not (
            -1e3 < x[0] < 1e3 and -1e3 < x[1] < 1e3 and -1e3 < x[2] < 1e3
            and -math.inf < x[8] < math.inf
        ):
            diverged = True
            xs.extend(x)
            fs.extend(plant.forces)
            break
        if not ideal:
            sense.step(t + h, x, plant.accel(dp_l[j + 2]))
        xs.extend(x)
        fs.extend(plant.forces)
        if progress is not None and t >= next_progress:
            progress(t / duration)
            next_progress = t + duration / 100.0
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(1.0)
    if writer is not None:
        writer.close()

    return _result(
        scenario, ctl_name, obs_name, outer_hz, inner_hz, duration, wall, h, xs, fs,
        t_outer, cmds, t_obs_p, dh_p, t_obs_a, dh_a, infeasible, saturated, near_saturated,
        min(cmd_lo, f_max - cmd_hi),
        diverged, sense.metrics(), d_fine, keep_series,
    )


Mark = tuple[float, float, float, float, float]  # running sums of rotor forces, step count


def _mean_input(
    thrust_torque: Callable[[float, float, float, float], tuple[float, Vec3]],
    sums: Mark,
    last: Mark,
    u1: float,
    tau: Vec3,
    wr: float,
    believed: float,
) -> AppliedInput:
    """The mean input over the plant steps since the mark ``last`` (the exact integral an
    observer needs over its interval); at the first tick, the input in effect.

    ``believed`` = 1 / thrust_scale maps the airframe's forces back to what the controller
    believes it commanded (the same lag and saturation, the nominal motor curve): a motor-curve
    error must reach the observer as a disturbance, as it would in flight."""
    n = sums[4] - last[4]
    if n <= 0.0:
        return AppliedInput(u1 * believed, (tau[0] * believed, tau[1] * believed,
                                            tau[2] * believed), wr)
    k = believed / n
    mu, mt = thrust_torque(
        (sums[0] - last[0]) * k,
        (sums[1] - last[1]) * k,
        (sums[2] - last[2]) * k,
        (sums[3] - last[3]) * k,
    )
    return AppliedInput(mu, mt, wr)


def _result(
    scenario: Scenario,
    ctl_name: str,
    obs_name: str,
    outer_hz: float,
    inner_hz: float,
    duration: float,
    wall: float,
    h: float,
    xs: array.array[float],
    fs: array.array[float],
    t_outer: list[float],
    cmds: list[AttitudeCommand],
    t_obs_p: list[float],
    dh_p: list[Vec3],
    t_obs_a: list[float],
    dh_a: list[Vec3],
    infeasible: int,
    saturated: int,
    near_saturated: int,
    margin: float,
    diverged: bool,
    sensing_metrics: dict[str, float],
    d_fine: np.ndarray,
    keep_series: bool,
) -> SimResult:
    X = np.frombuffer(xs, dtype=np.float64).reshape(-1, 12)
    F = np.frombuffer(fs, dtype=np.float64).reshape(-1, 4)
    m = len(X)
    t = np.arange(m, dtype=np.float64) * h
    samples = scenario.trajectory.sample(t)
    err = np.asarray(X[:, :3] - samples.p, dtype=np.float64)
    from_s = getattr(scenario, "metrics_from_s", 5.0)
    metrics: dict[str, Any] = {
        "scenario": scenario.name,
        "controller": ctl_name,
        "observer": obs_name,
        "rate_hz": outer_hz,
        "inner_rate_hz": inner_hz,
        "plant_rate_hz": 1.0 / h,
        "duration_s": duration,
        "simulated_s": float(t[-1]),
        "wall_s": wall,
        "realtime_factor": float(t[-1]) / wall if wall > 0 else None,
        "sensing": scenario.sensing.kind if not sensing_metrics else None,
    }
    metrics.update(tracking_figures(t, err, from_s))
    # Attitude error against the (held) virtual attitude command.
    T_o = np.asarray(t_outer)
    E_cmd = _stack([c.euler_r for c in cmds], 3)
    if len(T_o):
        idx = np.clip(np.searchsorted(T_o, t, side="right") - 1, 0, len(T_o) - 1)
        att_err = E_cmd[idx] - X[:, 6:9]
        att_err[:, 2] = (att_err[:, 2] + np.pi) % (2 * np.pi) - np.pi
        sel = t >= from_s
        if not np.any(sel):
            sel = np.ones_like(t, dtype=bool)
        rms = np.sqrt(np.mean(att_err[sel] ** 2, axis=0))
        metrics["att_rms_rad"] = dict(zip(("roll", "pitch", "yaw"), map(float, rms)))
    else:
        metrics["att_rms_rad"] = {"roll": None, "pitch": None, "yaw": None}
    thrust = F.sum(axis=1)
    metrics["thrust_max_n"] = float(np.max(thrust))
    metrics["rotor_force_range_n"] = [float(np.min(F)), float(np.max(F))]
    metrics["rotor_saturation_ticks"] = saturated
    metrics["rotor_near_saturation_ticks"] = near_saturated
    # one flight's extreme, where the counts above are rare events: its mean over noise seeds
    # compares saturation risk smoothly (None without an inner tick)
    metrics["rotor_command_margin_n"] = margin if math.isfinite(margin) else None
    metrics["feasibility_violations"] = infeasible
    metrics["diverged"] = diverged

    # Observer errors against the injected disturbance at the observers' own ticks.
    d_steps = d_fine[0 : 2 * m : 2]
    if obs_name == "none" or not dh_p:
        metrics["observer_error"] = None
        d_hat_steps = np.zeros((m, 6))
    else:
        tp, ta = np.asarray(t_obs_p), np.asarray(t_obs_a)
        Dp, Da = _stack(dh_p, 3), _stack(dh_a, 3)
        ip = np.round(tp / h).astype(np.int64)
        ia = np.round(ta / h).astype(np.int64)
        # one common time base per subsystem: evaluate each on its own ticks
        figs_p = observer_figures(tp, np.hstack([Dp, np.zeros((len(tp), 3))]),
                                  np.hstack([d_steps[ip, :3], np.zeros((len(tp), 3))]))
        figs_a = observer_figures(ta, np.hstack([np.zeros((len(ta), 3)), Da]),
                                  np.hstack([np.zeros((len(ta), 3)), d_steps[ia, 3:]]))
        metrics["observer_error"] = {
            **{k: figs_p[k] for k in ("dx", "dy", "dz")},
            **{k: figs_a[k] for k in ("droll", "dpitch", "dyaw")},
        }
        jp = np.clip(np.searchsorted(tp, t, side="right") - 1, 0, len(tp) - 1)
        ja = np.clip(np.searchsorted(ta, t, side="right") - 1, 0, len(ta) - 1)
        d_hat_steps = np.hstack([Dp[jp], Da[ja]])
    metrics.update(sensing_metrics)
    if sensing_metrics:
        metrics["sensing"] = getattr(scenario.sensing, "kind", None)
    series: dict[str, np.ndarray] = {}
    if keep_series:
        series = {
            "t": t,
            "p": X[:, :3],
            "v": X[:, 3:6],
            "euler": X[:, 6:9],
            "euler_rate": X[:, 9:12],
            "forces": F,
            "thrust": thrust,
            "p_ref": samples.p,
            "v_ref": samples.v,
            "d_true": d_steps,
            "d_hat": d_hat_steps,
            "t_outer": T_o,
            "euler_cmd": E_cmd,
            "thrust_cmd": np.asarray([c.thrust_n for c in cmds]),
            "feasible": np.asarray([c.feasible for c in cmds]),
        }
    return SimResult(metrics, series)


def _open_log(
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


def _log_tick(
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


__all__ = ["IdealSensing", "SimResult", "make_sensing", "plant_params", "run", "state12"]
