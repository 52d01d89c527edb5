"""KDO real-time cost (issue 3): one 6-channel update = the position and the attitude observer
updates of one 1 kHz control cycle, at the default window (KDOGains), against the naive way
(every kernel and quadrature weight rebuilt for each window, as the thesis describes it).

Inputs come from a recorded closed-loop run of ch5-path-chaotic1 (SMC + KDO), so the fit, the
fall-backs and the model terms see realistic values.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from offboard.config.scenario import load_scenario
from offboard.core.gains import ObserverGains
from offboard.core.observers.kdo import KDO
from offboard.core.observers.kdo_core import naive_window
from offboard.core.types import AppliedInput, Measurement, State
from offboard.sim.closed_loop import run as simulate
from offboard.sim.plant import Plant

N_UPDATES = 3000
N_NAIVE = 40
CMD = "python -m benchmarks kdo"


def _inputs(n: int) -> list[tuple[Measurement, AppliedInput]]:
    sc = load_scenario("ch5-path-chaotic1")
    res = simulate(sc, controller="smc", observer="kdo", duration_s=n / 1000.0 + 0.05)
    s = res.series
    plant = Plant(sc.vehicle)
    out = []
    for k in range(n):
        st = State(
            tuple(s["p"][k]), tuple(s["v"][k]), tuple(s["euler"][k]), tuple(s["euler_rate"][k])
        )
        u1, tau, wr = plant.wrench(tuple(float(f) for f in s["forces"][k]))
        out.append((Measurement(k * 1e-3, st), AppliedInput(u1, tau, wr)))
    return out


def run() -> list[dict[str, Any]]:
    sc = load_scenario("ch5-path-chaotic1")
    g = ObserverGains()
    warm = 400
    inputs = _inputs(N_UPDATES + warm)
    kp = KDO(sc.vehicle, g, "position")
    ka = KDO(sc.vehicle, g, "attitude")
    for m, a in inputs[:warm]:
        kp.update(1e-3, m, a)
        ka.update(1e-3, m, a)
    times = np.empty(N_UPDATES)
    for k, (m, a) in enumerate(inputs[warm:]):
        t0 = time.perf_counter_ns()
        kp.update(1e-3, m, a)
        ka.update(1e-3, m, a)
        times[k] = time.perf_counter_ns() - t0
    assert kp.bank is not None
    n_s = kp.bank.n_samples
    kg = g.kdo
    # naive: rebuild the kernels for both 3-channel windows, then the same solve
    wins = [r._ring.last(n_s)[:, 1:4].copy() for r in (kp, ka)]
    naive = np.empty(N_NAIVE)
    for k in range(N_NAIVE):
        t0 = time.perf_counter_ns()
        for w in wins:
            naive_window(
                kg.order,
                kg.n_knots,
                kg.eval_point,
                w - w.mean(axis=0),
                np.zeros(4),
                kg.rho,
                kg.cond_max,
                kg.root_max,
                kg.fit_gain_min,
            )
        naive[k] = time.perf_counter_ns() - t0
    med = float(np.median(times)) / 1e3
    p99 = float(np.percentile(times, 99)) / 1e3
    nmed = float(np.median(naive)) / 1e3
    return [
        {
            "name": f"kdo 6-channel update, median (window {kg.window_s:g} s, {n_s} samples, "
            "1 kHz)",
            "value": med,
            "unit": "us",
            "budget": "<= 100 us",
            "command": CMD,
        },
        {"name": "kdo 6-channel update, p99", "value": p99, "unit": "us", "command": CMD},
        {
            "name": "kdo 6-channel naive recomputation, median",
            "value": nmed,
            "unit": "us",
            "command": CMD,
        },
        {
            "name": "kdo speed-up over naive",
            "value": nmed / med,
            "unit": "x",
            "budget": ">= 100x",
            "command": CMD,
        },
    ]


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(f"{row['name']}: {row['value']:.4g} {row['unit']}")
