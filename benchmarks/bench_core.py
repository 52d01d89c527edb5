"""Controller/observer step cost and simulator speed (foundation issue).

A "step" is one full 1 kHz control cycle of the thesis loop: position observer update, position
law, attitude observer update, attitude law. Inputs come from a recorded closed-loop run of
ch3-circle-gust, so every branch sees realistic values.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from offboard.config.scenario import load_scenario
from offboard.core.controllers import CONTROLLERS, make_controller
from offboard.core.gains import Gains
from offboard.core.observers import OBSERVERS, make_observer
from offboard.core.types import AppliedInput, Measurement, State, TrajectoryPoint
from offboard.sim.closed_loop import run as simulate

N_STEPS = 4000


def _inputs() -> list[tuple[State, TrajectoryPoint, AppliedInput]]:
    sc = load_scenario("ch3-circle-gust")
    res = simulate(sc, duration_s=N_STEPS / 1000.0 + 0.1)
    s = res.series
    out = []
    for k in range(N_STEPS):
        st = State(tuple(s["p"][k]), tuple(s["v"][k]), tuple(s["euler"][k]),
                   tuple(s["euler_rate"][k]))
        ref = TrajectoryPoint(tuple(s["p_ref"][k]), tuple(s["v_ref"][k]))
        f = s["forces"][k]
        out.append((st, ref, AppliedInput(float(f.sum()), (0.001, -0.002, 0.0005), 100.0)))
    return out


def step_costs() -> list[dict[str, Any]]:
    sc = load_scenario("ch3-circle-gust")
    params = sc.vehicle
    inputs = _inputs()
    rows = []
    for c in sorted(CONTROLLERS):
        for o in sorted(OBSERVERS):
            g = Gains()
            try:
                ctl = make_controller(c, params, g.controller)
                op = make_observer(o, params, g.observer, "position")
                oa = make_observer(o, params, g.observer, "attitude")
            except (ImportError, AttributeError):
                continue
            dt = 0.001
            times = np.empty(N_STEPS)
            for k, (st, ref, ap) in enumerate(inputs):
                t0 = time.perf_counter_ns()
                m = Measurement(k * dt, st)
                dp = op.update(dt, m, ap)
                cmd = ctl.position(dt, st, ref, dp)
                da = oa.update(dt, m, ap)
                ctl.attitude(dt, st, cmd, da, 100.0)
                times[k] = time.perf_counter_ns() - t0
            body = times[200:] / 1000.0
            budget = "<= 25 us median" if o in ("ndo", "sto") else ""
            rows.append({"name": f"step {c}/{o} median", "value": float(np.median(body)),
                         "unit": "us", "budget": budget})
            rows.append({"name": f"step {c}/{o} p99", "value": float(np.percentile(body, 99)),
                         "unit": "us"})
    return rows


def sim_speed() -> list[dict[str, Any]]:
    sc = load_scenario("ch3-circle-gust")
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        simulate(sc, controller="bsmc", observer="ndo", rate_hz=1000, inner_rate_hz=1000)
        walls.append(time.perf_counter() - t0)
    best = min(walls)
    return [
        {"name": "ch3-circle-gust 80 s at 1 kHz, wall (best of 3)", "value": best, "unit": "s",
         "budget": "<= 3.2 s",
         "command": "offboard sim ch3-circle-gust --controller bsmc --observer ndo --json"},
        {"name": "ch3-circle-gust realtime factor", "value": 80.0 / best, "unit": "x",
         "budget": ">= 25x"},
    ]


def run() -> list[dict[str, Any]]:
    return sim_speed() + step_costs()
