"""The cost that ``offboard tune`` minimises, from the figures of one simulation.

Per simulation (all figures over t >= ``metrics_from_s``, 5 s by default)::

    J = pos_rms_norm                       tracking RMS, m
      + w_max    * pos_max_norm            worst tracking error, m
      + w_effort * effort                  RMS rotor-force deviation from hover / f_max
      + w_sat    * saturation_fraction     inner ticks with a commanded rotor force < 0 or > f_max
      + w_feas   * infeasible_fraction     outer ticks with U_zd clamped (Remark 4.6)
    J = divergence_cost                    if the flight diverged (or a figure is not finite)

and J never exceeds divergence_cost (a flight that wanders off but stays finite is as bad).

A trial's cost is the mean of J over every (scenario, noise seed, disturbance variant), plus
w_sat x the mean saturated fraction of its start-up flights if it has any
(:func:`offboard.tune.problem.summarise_trial`). The
weights are in metres per unit: with the defaults, 1 % of saturated inner ticks costs as much as
5 cm of RMS error, so a tuned gain set that saturates more than the thesis' rarely wins.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class CostWeights:
    w_max: float = 0.25
    w_effort: float = 0.02
    w_sat: float = 5.0
    w_feas: float = 5.0
    divergence_cost: float = 100.0


def _num(value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v


def cost_terms(figs: Mapping[str, Any], w: CostWeights = CostWeights()) -> dict[str, float]:
    """The weighted terms of J and their sum ``cost`` for one simulation's figures.

    ``figs`` holds pos_rms_norm, pos_max_norm, effort, saturation_fraction,
    infeasible_fraction and diverged (see :func:`offboard.tune.evaluate.figures`)."""
    rms = _num(figs.get("pos_rms_norm"))
    mx = _num(figs.get("pos_max_norm"))
    eff = _num(figs.get("effort"))
    sat = _num(figs.get("saturation_fraction"))
    feas = _num(figs.get("infeasible_fraction"))
    terms = {
        "rms": rms,
        "max": w.w_max * mx,
        "effort": w.w_effort * eff,
        "saturation": w.w_sat * sat,
        "feasibility": w.w_feas * feas,
    }
    total = sum(terms.values())
    if bool(figs.get("diverged")) or not math.isfinite(total):
        return {**{k: 0.0 for k in terms}, "divergence": w.divergence_cost,
                "cost": w.divergence_cost}
    return {**terms, "divergence": 0.0, "cost": min(total, w.divergence_cost)}


def cost(figs: Mapping[str, Any], w: CostWeights = CostWeights()) -> float:
    """J of one simulation (see the module docstring)."""
    return cost_terms(figs, w)["cost"]


__all__ = ["CostWeights", "cost", "cost_terms"]
