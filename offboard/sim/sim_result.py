"""What ``offboard sim`` reports of a run: the metrics (the JSON object of ``--json``) and the
series (numpy arrays), from the recorded states, rotor forces and the cascade's ticks."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.sim.cascade import Cascade
from offboard.sim.metrics import observer_figures, tracking_figures

if TYPE_CHECKING:
    from offboard.config.scenario import Scenario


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


@dataclass
class Run:
    """A finished run: what it was asked (names, rates, duration) and what it recorded."""

    scenario: Scenario
    controller: str
    observer: str
    rates_hz: tuple[float, float]  # outer, inner
    duration_s: float
    h: float  # the plant step (s)
    wall_s: float
    X: np.ndarray  # (N, 12) states after every plant step, the first the initial one
    F: np.ndarray  # (N, 4) rotor forces
    cascade: Cascade
    diverged: bool
    sensing_metrics: dict[str, float]
    d_fine: np.ndarray  # (2 N + 1, 6) disturbances at plant steps and half steps


def stack(rows: Sequence[tuple[float, ...]], width: int) -> np.ndarray:
    """(len(rows), width) float array of equal-length tuples (np.asarray, without its per-row
    type discovery)."""
    flat = itertools.chain.from_iterable(rows)
    return np.fromiter(flat, np.float64, count=width * len(rows)).reshape(len(rows), width)


def result(r: Run, keep_series: bool) -> SimResult:
    t = np.arange(len(r.X), dtype=np.float64) * r.h
    samples = r.scenario.trajectory.sample(t)
    err = np.asarray(r.X[:, :3] - samples.p, dtype=np.float64)
    from_s = getattr(r.scenario, "metrics_from_s", 5.0)
    metrics = _header(r, t)
    metrics.update(tracking_figures(t, err, from_s))
    T_o = np.asarray(r.cascade.t_outer)
    E_cmd = stack([c.euler_r for c in r.cascade.cmds], 3)
    metrics["att_rms_rad"] = _attitude_rms(t, T_o, E_cmd, r.X, from_s)
    thrust = r.F.sum(axis=1)
    metrics.update(_actuator_figures(r, thrust))
    d_steps = r.d_fine[0 : 2 * len(r.X) : 2]
    metrics["observer_error"], d_hat_steps = _observer_errors(r, t, d_steps)
    metrics.update(r.sensing_metrics)
    if r.sensing_metrics:
        metrics["sensing"] = getattr(r.scenario.sensing, "kind", None)
    if not keep_series:
        return SimResult(metrics, {})
    cmds = r.cascade.cmds
    return SimResult(metrics, {
        "t": t,
        "p": r.X[:, :3],
        "v": r.X[:, 3:6],
        "euler": r.X[:, 6:9],
        "euler_rate": r.X[:, 9:12],
        "forces": r.F,
        "thrust": thrust,
        "p_ref": samples.p,
        "v_ref": samples.v,
        "d_true": d_steps,
        "d_hat": d_hat_steps,
        "t_outer": T_o,
        "euler_cmd": E_cmd,
        "thrust_cmd": np.asarray([c.thrust_n for c in cmds]),
        "feasible": np.asarray([c.feasible for c in cmds]),
    })


def _header(r: Run, t: np.ndarray) -> dict[str, Any]:
    return {
        "scenario": r.scenario.name,
        "controller": r.controller,
        "observer": r.observer,
        "rate_hz": r.rates_hz[0],
        "inner_rate_hz": r.rates_hz[1],
        "plant_rate_hz": 1.0 / r.h,
        "duration_s": r.duration_s,
        "simulated_s": float(t[-1]),
        "wall_s": r.wall_s,
        "realtime_factor": float(t[-1]) / r.wall_s if r.wall_s > 0 else None,
        "sensing": r.scenario.sensing.kind if not r.sensing_metrics else None,
    }


def _attitude_rms(
    t: np.ndarray, T_o: np.ndarray, E_cmd: np.ndarray, X: np.ndarray, from_s: float
) -> dict[str, float | None]:
    """RMS attitude error against the (held) virtual attitude command, from ``from_s``."""
    if not len(T_o):
        return {"roll": None, "pitch": None, "yaw": None}
    idx = np.clip(np.searchsorted(T_o, t, side="right") - 1, 0, len(T_o) - 1)
    att_err = E_cmd[idx] - X[:, 6:9]
    att_err[:, 2] = (att_err[:, 2] + np.pi) % (2 * np.pi) - np.pi
    sel = t >= from_s
    if not np.any(sel):
        sel = np.ones_like(t, dtype=bool)
    rms = np.sqrt(np.mean(att_err[sel] ** 2, axis=0))
    return dict(zip(("roll", "pitch", "yaw"), map(float, rms)))


def _actuator_figures(r: Run, thrust: np.ndarray) -> dict[str, Any]:
    c = r.cascade
    margin = c.margin()
    return {
        "thrust_max_n": float(np.max(thrust)),
        "rotor_force_range_n": [float(np.min(r.F)), float(np.max(r.F))],
        "rotor_saturation_ticks": c.saturated,
        "rotor_near_saturation_ticks": c.near_saturated,
        # one flight's extreme, where the counts above are rare events: its mean over noise
        # seeds compares saturation risk smoothly (None without an inner tick)
        "rotor_command_margin_n": margin if math.isfinite(margin) else None,
        "feasibility_violations": c.infeasible,
        "diverged": r.diverged,
    }


def _observer_errors(
    r: Run, t: np.ndarray, d_steps: np.ndarray
) -> tuple[dict[str, Any] | None, np.ndarray]:
    """Observer errors against the injected disturbance at the observers' own ticks, and the
    held estimates at plant steps."""
    c = r.cascade
    if r.observer == "none" or not c.dh_p:
        return None, np.zeros((len(t), 6))
    h = r.h
    tp, ta = np.asarray(c.t_outer), np.asarray(c.t_obs_a)
    Dp, Da = stack(c.dh_p, 3), stack(c.dh_a, 3)
    ip = np.round(tp / h).astype(np.int64)
    ia = np.round(ta / h).astype(np.int64)
    # one common time base per subsystem: evaluate each on its own ticks
    figs_p = observer_figures(tp, np.hstack([Dp, np.zeros((len(tp), 3))]),
                              np.hstack([d_steps[ip, :3], np.zeros((len(tp), 3))]))
    figs_a = observer_figures(ta, np.hstack([np.zeros((len(ta), 3)), Da]),
                              np.hstack([np.zeros((len(ta), 3)), d_steps[ia, 3:]]))
    errors = {
        **{k: figs_p[k] for k in ("dx", "dy", "dz")},
        **{k: figs_a[k] for k in ("droll", "dpitch", "dyaw")},
    }
    jp = np.clip(np.searchsorted(tp, t, side="right") - 1, 0, len(tp) - 1)
    ja = np.clip(np.searchsorted(ta, t, side="right") - 1, 0, len(ta) - 1)
    return errors, np.hstack([Dp[jp], Da[ja]])
