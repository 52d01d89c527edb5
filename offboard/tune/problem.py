"""What ``offboard tune`` optimises: the gains problem, and a toy problem with a known optimum.

:class:`GainsProblem`: a search point -> gains -> one :class:`SimTask` per (scenario, noise seed,
disturbance variant); the trial's cost is the mean J (:mod:`offboard.tune.cost`).

:class:`ToyProblem`: f(x) = sum_i (log10 x_i - log10 c_i)^2 over the same kind of log-uniform
parameters, evaluated by the same executors and study; its optimum is x = c exactly (tests and
benchmarks check that the machinery finds it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.core.gains import Gains
from offboard.tune.cost import CostWeights
from offboard.tune.evaluate import TUNE_SEED0, VARIANTS, SimTask, run_task
from offboard.tune.space import Param, SearchSpace


@dataclass(frozen=True)
class EvalSettings:
    """How each simulation of a trial runs (besides gains and seed)."""

    sensing: str | None = None          # ideal | noisy | kinect (None: the scenario's)
    rate_hz: float | None = None        # outer loop (None: the scenario's)
    inner_rate_hz: float | None = None
    duration_s: float | None = None     # None: the scenario's
    weights: CostWeights = field(default_factory=CostWeights)


def make_tasks(scenarios: Sequence[str], controller: str, observer: str, gains: Gains,
               seeds: Sequence[int], variants: int, settings: EvalSettings) -> list[SimTask]:
    """One task per (scenario, seed, variant), in that order."""
    if not 1 <= variants <= len(VARIANTS):
        raise ValueError(f"variants: must be 1..{len(VARIANTS)}, got {variants}")
    sensing = {"kind": settings.sensing} if settings.sensing else {}
    out = []
    for sc in scenarios:
        for seed in seeds:
            for vi in range(variants):
                scale, tscale, turb = VARIANTS[vi]
                out.append(SimTask(
                    scenario=sc, controller=controller, observer=observer, gains=gains,
                    seed=int(seed), rate_hz=settings.rate_hz,
                    inner_rate_hz=settings.inner_rate_hz, duration_s=settings.duration_s,
                    sensing=sensing, dist_scale=scale, dist_time_scale=tscale,
                    turbulence_sigma=turb, weights=settings.weights,
                    tag={"variant": vi}))
    return out


def summarise(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean cost and figures over a trial's simulations (JSON-ready)."""
    costs = [r["cost"] for r in results]
    rms = [r["pos_rms_norm"] for r in results if r["pos_rms_norm"] is not None]
    mx = [r["pos_max_norm"] for r in results if r["pos_max_norm"] is not None]
    by_sc: dict[str, list[float]] = {}
    for r in results:
        by_sc.setdefault(r["scenario"], []).append(r["cost"])
    return {
        "cost": float(np.mean(costs)),
        "pos_rms_norm_mean": float(np.mean(rms)) if rms else None,
        "pos_max_norm_max": float(np.max(mx)) if mx else None,
        "saturation_ticks": int(sum(r["saturation_ticks"] for r in results)),
        "saturation_fraction_mean": float(np.mean([r["saturation_fraction"] for r in results])),
        "feasibility_violations": int(sum(r["feasibility_violations"] for r in results)),
        "diverged": int(sum(bool(r["diverged"]) for r in results)),
        "cost_by_scenario": {k: float(np.mean(v)) for k, v in by_sc.items()},
        "n_sims": len(results),
    }


def saturation_constraint(rel: float) -> Any:
    """Feasible (<= 0) when a trial's mean saturated fraction of inner ticks is at most ``rel``
    times trial 0's (the baseline gains): "no more rotor saturation than the thesis gains"."""

    def constraint(attrs: dict[str, Any], base: dict[str, Any]) -> float:
        return float(attrs["saturation_fraction_mean"]) - rel * float(
            base["saturation_fraction_mean"])

    return constraint


@dataclass(frozen=True)
class GainsProblem:
    scenarios: tuple[str, ...]
    space: SearchSpace
    base: Gains
    seeds: tuple[int, ...] = tuple(range(TUNE_SEED0, TUNE_SEED0 + 2))
    variants: int = 1
    settings: EvalSettings = field(default_factory=EvalSettings)
    worker = staticmethod(run_task)

    @property
    def params(self) -> tuple[Param, ...]:
        return self.space.params

    def gains(self, values: dict[str, float]) -> Gains:
        return self.space.to_gains(values, self.base)

    def tasks(self, values: dict[str, float]) -> list[Any]:
        return list(make_tasks(self.scenarios, self.space.controller, self.space.observer,
                               self.gains(values), self.seeds, self.variants, self.settings))

    def aggregate(self, values: dict[str, float],
                  results: Sequence[dict[str, Any]]) -> tuple[float, dict[str, Any]]:
        s = summarise(results)
        return s["cost"], s


@dataclass(frozen=True)
class ToyTask:
    x: tuple[float, ...]
    c: tuple[float, ...]


def toy_worker(task: ToyTask) -> dict[str, Any]:
    f = sum((math.log10(x) - math.log10(c)) ** 2 for x, c in zip(task.x, task.c))
    return {"cost": f}


@dataclass(frozen=True)
class ToyProblem:
    """Known optimum at ``optimum``; each trial is split into ``split`` identical tasks so the
    executors have something to spread."""

    optimum: tuple[float, ...] = (3.0, 0.2, 40.0)
    low: float = 0.01
    high: float = 100.0
    split: int = 2
    worker = staticmethod(toy_worker)

    @property
    def params(self) -> tuple[Param, ...]:
        return tuple(Param(f"x{i}", self.low, self.high) for i in range(len(self.optimum)))

    def tasks(self, values: dict[str, float]) -> list[Any]:
        x = tuple(float(values[f"x{i}"]) for i in range(len(self.optimum)))
        return [ToyTask(x, self.optimum) for _ in range(self.split)]

    def aggregate(self, values: dict[str, float],
                  results: Sequence[dict[str, Any]]) -> tuple[float, dict[str, Any]]:
        c = float(np.mean([r["cost"] for r in results]))
        return c, {"cost": c, **values}


__all__ = ["EvalSettings", "GainsProblem", "ToyProblem", "make_tasks", "saturation_constraint",
           "summarise", "toy_worker"]
