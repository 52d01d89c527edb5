"""One simulation as a picklable task, and the worker that runs it.

A :class:`SimTask` names its scenario (a short name or a path, loaded once per worker process)
and carries everything else by value: controller, observer, rates, gains, sensing and model
error overrides, noise seed, and a disturbance transform (amplitude and time scale, optional
extra turbulence). Every random draw of a simulation is seeded by the task, so a task gives the
same figures on any worker, in any order.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from offboard.config.scenario import Scenario, load_scenario
from offboard.core import model
from offboard.core.disturbances import Disturbance, make_disturbance
from offboard.core.gains import Gains
from offboard.core.safety import SafetyLimits
from offboard.core.types import ModelError, Vec3
from offboard.tune.cost import CostWeights, cost_terms

# Disturbance variants a trial is averaged over (``--variants N`` takes the first N):
# (amplitude scale, time scale, extra turbulence sigma_p in m/s^2 or 0).
VARIANTS: tuple[tuple[float, float, float], ...] = (
    (1.0, 1.0, 0.0),    # the scenario's disturbance
    (1.25, 1.0, 0.0),   # 25 % stronger
    (1.0, 1.0, 0.3),    # plus Ornstein-Uhlenbeck turbulence (0.3 m/s^2, 0.5 s)
    (0.8, 1.3, 0.0),    # weaker but 30 % faster
)
TURBULENCE_CORRELATION_S = 0.5

# Seeds: tuning draws noise seeds from TUNE_SEED0 on (its start-up flights from STARTUP_SEED0 on);
# reports and acceptance use HELD_OUT_SEED0 on.
TUNE_SEED0 = 100
STARTUP_SEED0 = 500
HELD_OUT_SEED0 = 10_000


@dataclass(frozen=True)
class SimTask:
    """One closed-loop simulation. ``sensing`` overrides fields of the scenario's SensingSpec
    (``kind`` included); ``model_error`` replaces the scenario's when given."""

    scenario: str
    controller: str
    observer: str
    gains: Gains
    seed: int
    rate_hz: float | None = None
    inner_rate_hz: float | None = None
    duration_s: float | None = None
    sensing: Mapping[str, Any] = field(default_factory=dict)
    model_error: ModelError | None = None
    dist_scale: float = 1.0
    dist_time_scale: float = 1.0
    turbulence_sigma: float = 0.0
    weights: CostWeights = field(default_factory=CostWeights)
    tag: Mapping[str, Any] = field(default_factory=dict)  # echoed in the result (sweep samples)


@dataclass(frozen=True)
class _Warped:
    """d(t) = scale * base(time_scale * t)."""

    base: Disturbance
    scale: float
    time_scale: float

    def at(self, t: float) -> tuple[Vec3, Vec3]:
        dp, de = self.base.at(self.time_scale * t)
        s = self.scale
        return (dp[0] * s, dp[1] * s, dp[2] * s), (de[0] * s, de[1] * s, de[2] * s)

    def sample(self, t: npt.ArrayLike) -> npt.NDArray[np.float64]:
        tt = np.asarray(t, dtype=np.float64).reshape(-1)
        out: npt.NDArray[np.float64] = self.scale * self.base.sample(self.time_scale * tt)
        return out


@dataclass(frozen=True)
class TransformedScenario(Scenario):
    """A scenario whose disturbance is scaled in amplitude and time, plus optional turbulence."""

    dist_scale: float = 1.0
    dist_time_scale: float = 1.0
    turbulence_sigma: float = 0.0

    def build_disturbance(self, seed: int | None = None) -> Disturbance:
        spec: Mapping[str, Any] = self.disturbance_spec
        if self.turbulence_sigma > 0.0:
            turb = {"type": "turbulence", "sigma_p": self.turbulence_sigma,
                    "correlation_s": TURBULENCE_CORRELATION_S}
            spec = {"type": "sum", "parts": [dict(spec), turb]}
        mass = self.vehicle.mass_kg * self.model_error.mass_scale
        horizon = self.duration_s * max(self.dist_time_scale, 1.0) + 1.0
        base = make_disturbance(spec, mass, horizon, self.seed if seed is None else seed)
        if self.dist_scale == 1.0 and self.dist_time_scale == 1.0:
            return base
        return _Warped(base, self.dist_scale, self.dist_time_scale)


@functools.lru_cache(maxsize=32)
def _scenario(name: str) -> Scenario:
    return load_scenario(name)


def build_scenario(task: SimTask) -> Scenario:
    """The scenario of ``task`` with its gains, sensing, model error and disturbance applied."""
    sc = _scenario(task.scenario)
    sensing = replace(sc.sensing, **dict(task.sensing)) if task.sensing else sc.sensing
    sc = replace(sc, gains=task.gains, sensing=sensing,
                 model_error=task.model_error or sc.model_error)
    if task.duration_s is not None:
        sc = replace(sc, duration_s=float(task.duration_s))
    if task.dist_scale != 1.0 or task.dist_time_scale != 1.0 or task.turbulence_sigma > 0.0:
        base = {f.name: getattr(sc, f.name) for f in fields(Scenario)}
        sc = TransformedScenario(**base, dist_scale=task.dist_scale,
                                 dist_time_scale=task.dist_time_scale,
                                 turbulence_sigma=task.turbulence_sigma)
    return sc


def figures(sc: Scenario, metrics: Mapping[str, Any], series: Mapping[str, np.ndarray],
            limits: SafetyLimits | None = None) -> dict[str, Any]:
    """The figures the cost and the sweep use, from one simulation's metrics and series."""
    lim = limits or SafetyLimits()
    diverged = bool(metrics["diverged"])
    rms = metrics["pos_rms_m"]["norm"]
    mx = metrics["pos_max_m"]["norm"]
    inner_ticks = max(1.0, metrics["simulated_s"] * metrics["inner_rate_hz"])
    outer_ticks = max(1.0, metrics["simulated_s"] * metrics["rate_hz"])
    t = series["t"]
    F = series["forces"]
    p = series["p"]
    sel = t >= sc.metrics_from_s
    if not np.any(sel):
        sel = np.ones_like(t, dtype=bool)
    mass = sc.vehicle.mass_kg * sc.model_error.mass_scale
    hover = mass * sc.vehicle.gravity_m_s2 / 4.0
    f_max = model.max_rotor_force(sc.vehicle)
    effort = float(np.sqrt(np.mean((F[sel] - hover) ** 2))) / f_max if len(F) else math.nan
    lo = np.asarray(lim.geofence_min_L)
    hi = np.asarray(lim.geofence_max_L)
    inside = bool(np.all(np.isfinite(p)) and np.all(p >= lo) and np.all(p <= hi))
    return {
        "pos_rms_norm": rms,
        "pos_max_norm": mx,
        "pos_rms_m": dict(metrics["pos_rms_m"]),
        "effort": effort,
        "saturation_ticks": int(metrics["rotor_saturation_ticks"]),
        "saturation_fraction": metrics["rotor_saturation_ticks"] / inner_ticks,
        "near_saturation_ticks": int(metrics["rotor_near_saturation_ticks"]),
        "rotor_margin_n": metrics.get("rotor_command_margin_n"),
        "feasibility_violations": int(metrics["feasibility_violations"]),
        "infeasible_fraction": metrics["feasibility_violations"] / outer_ticks,
        "diverged": diverged,
        "geofence_ok": inside and not diverged,
        "thrust_max_n": metrics["thrust_max_n"],
        "est_vel_rms_m_s": metrics.get("est_vel_rms_m_s"),
        "wall_s": metrics["wall_s"],
    }


def run_task(task: SimTask) -> dict[str, Any]:
    """Simulate ``task``; its figures, the cost terms and ``cost`` (J), plus ``tag``."""
    from offboard.sim import closed_loop

    sc = build_scenario(task)
    # a search or a sweep flies gains that diverge: the state overflows on the way, which the
    # figures report (diverged, the divergence cost), so numpy's warnings would only be noise
    with np.errstate(over="ignore", invalid="ignore"):
        res = closed_loop.run(
            sc,
            controller=task.controller,
            observer=task.observer,
            rate_hz=task.rate_hz,
            inner_rate_hz=task.inner_rate_hz,
            seed=task.seed,
            keep_series=True,
        )
    figs = figures(sc, res.metrics, res.series)
    terms = cost_terms(figs, task.weights)
    return {**figs, "terms": terms, "cost": terms["cost"], "seed": task.seed,
            "scenario": task.scenario, "tag": dict(task.tag)}


__all__ = [
    "HELD_OUT_SEED0",
    "STARTUP_SEED0",
    "TUNE_SEED0",
    "VARIANTS",
    "SimTask",
    "TransformedScenario",
    "build_scenario",
    "figures",
    "run_task",
]
