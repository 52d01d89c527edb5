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
import importlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from offboard.core import model
from offboard.core.controllers import make_controller
from offboard.core.gains import Gains
from offboard.core.observers import make_observer
from offboard.core.types import (
    AttitudeCommand,
    ModelError,
    SensingSpec,
    State,
    TrajectoryPoint,
    Vec3,
    VehicleParams,
)
from offboard.sim.cascade import NEAR_SATURATION_N, Cascade
from offboard.sim.plant import Plant, state12, state_of
from offboard.sim.sensing import Sensing
from offboard.sim.sim_log import open_log
from offboard.sim.sim_result import Run, SimResult, result

if TYPE_CHECKING:
    from offboard.config.scenario import Scenario

ProgressFn = Callable[[float], None]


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


def _rows3(a: np.ndarray) -> list[Vec3]:
    """The rows of an (N, 3) array as tuples of floats."""
    return cast(list[Vec3], list(map(tuple, a.tolist())))


@dataclass(frozen=True)
class _Options:
    """The run's settings: the scenario's defaults with the caller's overrides applied."""

    controller: str
    observer: str
    outer_hz: float
    inner_hz: float
    duration: float
    sensing: SensingSpec
    gains: Gains
    d0: float
    seed: int
    model_error: ModelError


def _options(scenario: Scenario, **over: Any) -> _Options:
    outer_hz = float(over["rate_hz"] or scenario.rate_hz)
    inner_hz = float(over["inner_rate_hz"] or scenario.inner_rate_hz)
    if not (outer_hz > 0 and inner_hz > 0):
        raise ValueError("rates must be > 0")
    g = over["gains"] or scenario.gains
    d0 = scenario.observer_d0 if over["observer_d0"] is None else over["observer_d0"]
    return _Options(
        controller=over["controller"] or scenario.controller,
        observer=over["observer"] or scenario.observer,
        outer_hz=outer_hz,
        inner_hz=inner_hz,
        duration=float(over["duration_s"] or scenario.duration_s),
        sensing=over["sensing"] or scenario.sensing,
        gains=replace(g, observer=replace(g.observer, d0=d0)),
        d0=d0,
        seed=scenario.seed if over["seed"] is None else over["seed"],
        model_error=over["model_error"] or scenario.model_error,
    )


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
    o = _options(
        scenario, controller=controller, observer=observer, rate_hz=rate_hz,
        inner_rate_hz=inner_rate_hz, duration_s=duration_s, sensing=sensing, gains=gains,
        seed=seed, observer_d0=observer_d0, model_error=model_error,
    )
    params = scenario.vehicle
    plant_rate = max(float(scenario.plant_rate_hz), o.inner_hz, 1000.0)
    h = 1.0 / plant_rate
    n = int(round(o.duration * plant_rate))
    ctl = make_controller(o.controller, params, o.gains.controller)
    obs = tuple(make_observer(o.observer, params, o.gains.observer, s)
                for s in ("position", "attitude"))
    sense = make_sensing(o.sensing, params)
    plant = Plant(plant_params(params, o.model_error), ground=getattr(scenario, "floor", True))
    plant.reset(scenario.initial_state, 0.0, hover=scenario.start_hover)

    # Disturbances at plant steps and half steps (RK4 stages), references at outer ticks.
    d_fine = scenario.build_disturbance(o.seed).sample(np.arange(2 * n + 1) * (0.5 * h))
    outer_steps = _tick_steps(o.duration, 1.0 / o.outer_hz, h, n)
    flags = _flags(n, outer_steps), _flags(n, _tick_steps(o.duration, 1.0 / o.inner_hz, h, n))
    refs = _points(scenario.trajectory, np.array(outer_steps, dtype=float) * h)

    sense.reset(o.seed, 0.0, plant.x)
    writer = open_log(log_path, scenario, o.controller, o.observer, o.outer_hz, o.inner_hz,
                      o.gains)
    wall0 = time.perf_counter()
    ctl.reset()
    for ob in obs:
        ob.reset(o.d0)
    cascade = Cascade(
        plant, ctl, (obs[0], obs[1]), model.allocator(params), refs,
        (1.0 / o.outer_hz, 1.0 / o.inner_hz), o.model_error.thrust_scale, writer,
        AttitudeCommand((0.0, 0.0, 0.0), params.hover_thrust_n, params.gravity_m_s2),
    )
    # the state and rotor forces after every plant step, as flat float64 buffers: compact, and
    # each step's tuples are freed at once instead of piling up ~600 bytes per step
    xs, fs = array.array("d", plant.x), array.array("d", plant.forces)
    diverged = _fly(plant, sense, cascade, flags, (_rows3(d_fine[:, :3]), _rows3(d_fine[:, 3:])),
                    (n, h, o.duration), progress, (xs, fs))
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(1.0)
    if writer is not None:
        writer.close()
    X = np.frombuffer(xs, dtype=np.float64).reshape(-1, 12)
    F = np.frombuffer(fs, dtype=np.float64).reshape(-1, 4)
    return result(Run(scenario, o.controller, o.observer, (o.outer_hz, o.inner_hz), o.duration,
                      h, wall, X, F, cascade, diverged, sense.metrics(), d_fine), keep_series)


def _flags(n: int, steps: list[int]) -> list[bool]:
    flags = np.zeros(n + 1, dtype=bool)
    flags[steps] = True
    out: list[bool] = flags.tolist()
    return out


def _fly(
    plant: Plant,
    sense: Sensing,
    cascade: Cascade,
    flags: tuple[list[bool], list[bool]],
    dist: tuple[list[Vec3], list[Vec3]],
    span: tuple[int, float, float],
    progress: ProgressFn | None,
    out: tuple[array.array[float], array.array[float]],
) -> bool:
    """Step the plant n times, the cascade at its ticks; append every state and rotor forces
    to ``out``. True if the vehicle diverged (|p| >= 1 km or a non-finite yaw)."""
    n, h, duration = span
    outer_flags, inner_flags = flags
    dp_l, de_l = dist
    xs, fs = out
    ideal = isinstance(sense, IdealSensing)
    # running sums of the rotor forces' step means and the step count (the cascade's marks)
    s0 = s1 = s2 = s3 = sn = 0.0
    step, tick = plant.step, cascade.tick
    f_cmd = plant.forces
    next_progress = 0.0
    for k in range(n):
        t = k * h
        j = 2 * k
        outer = outer_flags[k]
        inner = inner_flags[k]
        if outer or inner:
            s = state_of(plant.x) if ideal else sense.state(t)
            f_cmd = tick(t, s, outer, inner, (s0, s1, s2, s3, sn), dp_l[j])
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
            xs.extend(x)
            fs.extend(plant.forces)
            return True
        if not ideal:
            sense.step(t + h, x, plant.accel(dp_l[j + 2]))
        xs.extend(x)
        fs.extend(plant.forces)
        if progress is not None and t >= next_progress:
            progress(t / duration)
            next_progress = t + duration / 100.0
    return False


__all__ = [
    "NEAR_SATURATION_N",
    "IdealSensing",
    "SimResult",
    "make_sensing",
    "plant_params",
    "run",
    "state12",
]
