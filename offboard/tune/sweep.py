"""Monte Carlo robustness sweep of a gain set (``offboard sweep``).

Sample i draws, from ``numpy.random.default_rng([seed, i])`` (so the samples do not depend on the
workers or their order), the uncertainties of a real flight:

==================  ============================  ==============================================
name                distribution                  applied as
==================  ============================  ==============================================
mass_scale          U(0.8, 1.2)                   airframe mass / vehicle-file mass
inertia_scale       U(0.8, 1.2)                   airframe inertia / vehicle-file inertia
thrust_scale        U(0.9, 1.1)                   motor-curve scale: rotor force per commanded
latency_s           U(0, 0.06)                    camera latency
noise_scale         U(0.5, 2.5)                   x every sensing sigma (camera, attitude, rates,
                                                  accelerometer) of the scenario's SensingSpec
gust_scale          U(0.5, 1.5)                   x the disturbance amplitude
gust_time_scale     U(0.5, 1.5)                   x the disturbance frequency (d(t) -> d(s t))
imu_bias_m_s2       U(-0.15, 0.15) per axis       accelerometer bias (body axes)
==================  ============================  ==============================================

and simulates with noise seed ``SWEEP_SEED0 + i``. A sample succeeds when the flight does not
diverge, never leaves the geofence (the lab box of :class:`offboard.core.safety.SafetyLimits`) and
does not saturate its rotors: at most ``max_saturation`` (default 1 %) of the inner ticks with a
commanded rotor force < 0 or > f_max (isolated ticks are clipped by the motors and harmless;
0 makes the rule strict).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.config.scenario import load_scenario
from offboard.core.gains import Gains
from offboard.core.types import ModelError
from offboard.tune.evaluate import SimTask, run_task
from offboard.tune.figures import pyplot, save

SWEEP_SEED0 = 20_000
RANGES: dict[str, tuple[float, float]] = {
    "mass_scale": (0.8, 1.2),
    "inertia_scale": (0.8, 1.2),
    "thrust_scale": (0.9, 1.1),
    "latency_s": (0.0, 0.06),
    "noise_scale": (0.5, 2.5),
    "gust_scale": (0.5, 1.5),
    "gust_time_scale": (0.5, 1.5),
}
BIAS_MAX_M_S2 = 0.15
PERCENTILES = (50, 95, 99)
MAX_SATURATION = 0.01


@dataclass(frozen=True)
class SweepSettings:
    scenario: str
    controller: str
    observer: str
    gains: Gains
    sensing: str = "noisy"
    rate_hz: float | None = None
    inner_rate_hz: float | None = None
    duration_s: float | None = None
    seed: int = 0
    max_saturation: float = MAX_SATURATION  # allowed fraction of saturated inner ticks
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=lambda: dict(RANGES))


def draw(seed: int, i: int, ranges: Mapping[str, tuple[float, float]] = RANGES
         ) -> dict[str, Any]:
    """The uncertainties of sample ``i`` (see the module docstring)."""
    rng = np.random.default_rng([seed, i])
    out: dict[str, Any] = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in ranges.items()}
    b = rng.uniform(-BIAS_MAX_M_S2, BIAS_MAX_M_S2, 3)
    out["imu_bias_m_s2"] = [float(b[0]), float(b[1]), float(b[2])]
    return out


def sample_task(s: SweepSettings, i: int) -> SimTask:
    u = draw(s.seed, i, s.ranges)
    base = load_scenario(s.scenario).sensing
    k = u["noise_scale"]
    sensing = {
        "kind": s.sensing,
        "latency_s": u["latency_s"],
        "pos_sigma_m": base.pos_sigma_m * k,
        "att_sigma_rad": base.att_sigma_rad * k,
        "rate_sigma_rad_s": base.rate_sigma_rad_s * k,
        "accel_sigma_m_s2": base.accel_sigma_m_s2 * k,
        "gyro_sigma_rad_s": base.gyro_sigma_rad_s * k,
        "accel_bias_m_s2": tuple(u["imu_bias_m_s2"]),
    }
    err = ModelError(mass_scale=u["mass_scale"], inertia_scale=u["inertia_scale"],
                     thrust_scale=u["thrust_scale"])
    return SimTask(
        scenario=s.scenario, controller=s.controller, observer=s.observer, gains=s.gains,
        seed=SWEEP_SEED0 + i, rate_hz=s.rate_hz, inner_rate_hz=s.inner_rate_hz,
        duration_s=s.duration_s, sensing=sensing, model_error=err,
        dist_scale=u["gust_scale"], dist_time_scale=u["gust_time_scale"],
        tag={"sample": i, **u},
    )


def tasks(s: SweepSettings, n: int) -> list[SimTask]:
    return [sample_task(s, i) for i in range(n)]


def success(r: Mapping[str, Any], max_saturation: float = MAX_SATURATION) -> tuple[bool, str]:
    """(ok, reason): the first failed criterion, or "ok"."""
    if r["diverged"]:
        return False, "diverged"
    if not r["geofence_ok"]:
        return False, "geofence"
    if r["saturation_fraction"] > max_saturation:
        return False, "saturation"
    return True, "ok"


def _pct(values: Sequence[float]) -> dict[str, float | None]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if not len(v):
        return {f"p{p}": None for p in PERCENTILES}
    return {f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}


def summarise(s: SweepSettings, results: Sequence[Mapping[str, Any]],
              wall_s: float | None = None) -> dict[str, Any]:
    """Success rate, failure reasons, percentiles of the tracking error, and every sample."""
    samples = []
    reasons: dict[str, int] = {}
    for r in results:
        ok, why = success(r, s.max_saturation)
        reasons[why] = reasons.get(why, 0) + 1
        samples.append({
            **r["tag"], "ok": ok, "reason": why,
            "pos_rms_norm": r["pos_rms_norm"], "pos_max_norm": r["pos_max_norm"],
            "saturation_ticks": r["saturation_ticks"],
            "feasibility_violations": r["feasibility_violations"],
            "diverged": r["diverged"], "geofence_ok": r["geofence_ok"],
        })
    n = len(samples)
    out: dict[str, Any] = {
        "scenario": s.scenario, "controller": s.controller, "observer": s.observer,
        "sensing": s.sensing, "rate_hz": s.rate_hz, "duration_s": s.duration_s,
        "seed": s.seed, "samples_n": n,
        "success_rate": sum(x["ok"] for x in samples) / n if n else None,
        "outcomes": reasons,
        "pos_rms_norm_m": _pct([x["pos_rms_norm"] for x in samples]),
        "pos_max_norm_m": _pct([x["pos_max_norm"] for x in samples]),
        "max_saturation": s.max_saturation,
        "ranges": {k: list(v) for k, v in s.ranges.items()},
        "imu_bias_max_m_s2": BIAS_MAX_M_S2,
        "samples": samples,
    }
    if wall_s is not None:
        out["wall_s"] = wall_s
        out["samples_per_s"] = n / wall_s if wall_s > 0 else None
    return out


def plot(summary: Mapping[str, Any], path: str | Path) -> Path:
    """Histogram of the RMS error and its scatter against every uncertainty (PNG)."""
    plt = pyplot()
    samples = summary["samples"]
    keys = [*RANGES, "imu_bias_norm"]
    rms = np.array([x["pos_rms_norm"] if x["pos_rms_norm"] is not None else np.nan
                    for x in samples])
    ok = np.array([x["ok"] for x in samples], dtype=bool)
    fig, axes = plt.subplots(3, 3, figsize=(11, 9))
    ax0 = axes[0][0]
    finite = rms[np.isfinite(rms)]
    ax0.hist(finite, bins=30, color="tab:blue")
    for pc, colour in zip(PERCENTILES, ("tab:green", "tab:orange", "tab:red")):
        val = summary["pos_rms_norm_m"][f"p{pc}"]
        if val is not None:
            ax0.axvline(val, color=colour, ls="--", label=f"p{pc} {val:.3f} m")
    ax0.set_xlabel("pos RMS norm (m)")
    ax0.set_title(f"success {100 * (summary['success_rate'] or 0):.1f} % of {len(samples)}")
    ax0.legend(fontsize=7)
    for ax, k in zip([a for row in axes for a in row][1:], keys):
        if k == "imu_bias_norm":
            x = np.array([float(np.linalg.norm(s["imu_bias_m_s2"])) for s in samples])
        else:
            x = np.array([s[k] for s in samples])
        ax.scatter(x[ok], rms[ok], s=8, color="tab:blue", label="success")
        ax.scatter(x[~ok], rms[~ok], s=8, color="tab:red", label="failure")
        ax.set_xlabel(k)
        ax.set_ylabel("pos RMS (m)")
        ax.set_yscale("log")
    axes[0][1].legend(fontsize=7)
    fig.suptitle(f"offboard sweep {summary['scenario']} {summary['controller']}/"
                 f"{summary['observer']} ({summary['sensing']})")
    return save(fig, path, 100)


def with_gains(s: SweepSettings, g: Gains) -> SweepSettings:
    return replace(s, gains=g)


__all__ = ["RANGES", "SWEEP_SEED0", "SweepSettings", "draw", "plot", "run_task", "sample_task",
           "success", "summarise", "tasks"]
