"""What ``offboard tune`` optimises: the gains problem, and a toy problem with a known optimum.

:class:`GainsProblem`: a search point -> gains -> one :class:`SimTask` per (scenario, noise seed,
disturbance variant); the trial's cost is the mean J (:mod:`offboard.tune.cost`). Optionally
(``startup_seeds``) each trial also flies short start-up flights (nominal disturbance, their own
noise seeds): with Kinect sensing nearly every saturated rotor command falls in the first 2 s
(hover start, gust switched on, estimator and observer converging) and their number varies
several-fold with the noise seed, so "no more saturation" needs many seeds, and short flights
give them cheaply. They add w_sat x their mean saturated fraction to the cost and their ticks to
the trial's total, which the saturation constraint compares with trial 0's on the same flights.

:class:`ToyProblem`: f(x) = sum_i (log10 x_i - log10 c_i)^2 over the same kind of log-uniform
parameters, evaluated by the same executors and study; its optimum is x = c exactly (tests and
benchmarks check that the machinery finds it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from offboard.core.gains import Gains
from offboard.sim.closed_loop import NEAR_SATURATION_N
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


def make_startup_tasks(scenarios: Sequence[str], controller: str, observer: str, gains: Gains,
                       seeds: Sequence[int], duration_s: float,
                       settings: EvalSettings) -> list[SimTask]:
    """One short flight per (scenario, start-up seed): nominal disturbance, ``duration_s``,
    tagged ``startup``."""
    if seeds and not duration_s > 0.0:
        raise ValueError(f"startup duration: must be > 0 s, got {duration_s}")
    short = replace(settings, duration_s=float(duration_s))
    out = make_tasks(scenarios, controller, observer, gains, seeds, 1, short)
    return [replace(t, tag={**t.tag, "startup": True}) for t in out]


def _mean_or_none(values: Sequence[Any]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.mean(vals)) if vals else None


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
        "near_saturation_ticks": int(sum(r.get("near_saturation_ticks", 0) for r in results)),
        "rotor_margin_n_mean": _mean_or_none([r.get("rotor_margin_n") for r in results]),
        "saturation_fraction_mean": float(np.mean([r["saturation_fraction"] for r in results])),
        "feasibility_violations": int(sum(r["feasibility_violations"] for r in results)),
        "diverged": int(sum(bool(r["diverged"]) for r in results)),
        "cost_by_scenario": {k: float(np.mean(v)) for k, v in by_sc.items()},
        "n_sims": len(results),
    }


def summarise_trial(results: Sequence[dict[str, Any]],
                    weights: CostWeights | None = None) -> dict[str, Any]:
    """:func:`summarise` over the trial's main flights, plus its start-up flights (tag
    ``startup``): their ticks go into ``saturation_ticks_all`` (every flight of the trial), and
    the cost gains w_sat x their mean saturated fraction (the divergence cost if one diverged;
    J stays <= the divergence cost)."""
    w = weights or CostWeights()
    main = [r for r in results if not r["tag"].get("startup")]
    start = [r for r in results if r["tag"].get("startup")]
    s = summarise(main)
    s["saturation_ticks_all"] = s["saturation_ticks"]
    if start:
        sat = float(np.mean([r["saturation_fraction"] for r in start]))
        diverged = int(sum(bool(r["diverged"]) for r in start))
        extra = w.divergence_cost if diverged else w.w_sat * sat
        s["startup_saturation_ticks"] = int(sum(r["saturation_ticks"] for r in start))
        s["startup_saturation_fraction_mean"] = sat
        s["startup_diverged"] = diverged
        s["startup_n"] = len(start)
        s["saturation_ticks_all"] += s["startup_saturation_ticks"]
        s["cost"] = min(s["cost"] + extra, w.divergence_cost)
    return s


def saturation_constraint(rel: float | None, near_rel: float | None = None,
                          margin_n: float | None = None) -> Any:
    """Feasible (<= 0) when a trial's saturated inner ticks, summed over all its flights, are at
    most ``rel`` times trial 0's (the baseline gains on the same seeds, durations and
    variants: like with like): "no more rotor saturation than the thesis gains". The value is
    ticks / baseline ticks - rel (a baseline without any saturated tick counts as 1).

    ``near_rel`` adds the same test on the near-saturation ticks of the main flights (a rotor
    command within NEAR_SATURATION_N of a limit): saturation is too rare to compare over a few
    flights (the thesis gains: 1 tick in 400 s), its margin is not.

    ``margin_n`` adds a test on the mean over the main flights of each flight's rotor-command
    margin (``rotor_margin_n``: its smallest distance of a rotor command to [0, f_max]): at
    least trial 0's + ``margin_n`` newtons. One number per flight, so it compares where the
    counts are zero or a few: a trial with no saturated tick over four flights but 4 times the
    thesis' saturation over 40 had a smaller mean margin on those four. Its value is the
    shortfall divided by NEAR_SATURATION_N (so 1 is a shortfall as large as the near band).

    The value is the largest of the tests given."""

    def ticks(a: dict[str, Any]) -> float:
        return float(a.get("saturation_ticks_all", a["saturation_ticks"]))

    def constraint(attrs: dict[str, Any], base: dict[str, Any]) -> float:
        if attrs.get("startup_diverged"):
            return 1.0e3
        out = -math.inf
        if rel is not None:
            out = ticks(attrs) / max(ticks(base), 1.0) - rel
        if near_rel is not None:
            near = float(attrs.get("near_saturation_ticks", 0))
            out = max(out, near / max(float(base.get("near_saturation_ticks", 0)), 1.0) - near_rel)
        if margin_n is not None:
            m, m0 = attrs.get("rotor_margin_n_mean"), base.get("rotor_margin_n_mean")
            if m is None or m0 is None:
                return 1.0e3  # not measured (a study begun before the figure): not comparable
            out = max(out, (float(m0) + margin_n - float(m)) / NEAR_SATURATION_N)
        return out

    return constraint


@dataclass(frozen=True)
class GainsProblem:
    scenarios: tuple[str, ...]
    space: SearchSpace
    base: Gains
    seeds: tuple[int, ...] = tuple(range(TUNE_SEED0, TUNE_SEED0 + 2))
    variants: int = 1
    settings: EvalSettings = field(default_factory=EvalSettings)
    startup_seeds: tuple[int, ...] = ()
    startup_duration_s: float = 3.0
    worker = staticmethod(run_task)

    @property
    def params(self) -> tuple[Param, ...]:
        return self.space.params

    def gains(self, values: dict[str, float]) -> Gains:
        return self.space.to_gains(values, self.base)

    def tasks(self, values: dict[str, float]) -> list[Any]:
        g = self.gains(values)
        c, o = self.space.controller, self.space.observer
        return [*make_tasks(self.scenarios, c, o, g, self.seeds, self.variants, self.settings),
                *make_startup_tasks(self.scenarios, c, o, g, self.startup_seeds,
                                    self.startup_duration_s, self.settings)]

    def aggregate(self, values: dict[str, float],
                  results: Sequence[dict[str, Any]]) -> tuple[float, dict[str, Any]]:
        s = summarise_trial(results, self.settings.weights)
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


__all__ = ["EvalSettings", "GainsProblem", "ToyProblem", "make_startup_tasks", "make_tasks",
           "saturation_constraint", "summarise", "summarise_trial", "toy_worker"]
