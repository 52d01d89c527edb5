"""Controller/observer step cost and simulator speed (foundation issue).

A "step" is one full 1 kHz control cycle of the thesis loop: position observer update, position
law, attitude observer update, attitude law. Inputs come from a recorded closed-loop run of
ch3-circle-gust, so every branch sees realistic values.
"""

from __future__ import annotations

import contextlib
import gc
import os
import time
from collections.abc import Iterator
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
    # Python floats, as the loop and the flight estimator give them (numpy float64 scalars would
    # make every operation a numpy scalar operation, several times slower)
    p, v, e, r = (s[k].tolist() for k in ("p", "v", "euler", "euler_rate"))
    p_ref, v_ref = s["p_ref"].tolist(), s["v_ref"].tolist()
    thrust = s["forces"].sum(axis=1).tolist()
    for k in range(N_STEPS):
        st = State(tuple(p[k]), tuple(v[k]), tuple(e[k]), tuple(r[k]))
        ref = TrajectoryPoint(tuple(p_ref[k]), tuple(v_ref[k]))
        out.append((st, ref, AppliedInput(thrust[k], (0.001, -0.002, 0.0005), 100.0)))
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


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """The cyclic collector paused for a timed run: a simulation keeps ~10^6 objects alive (the
    references, disturbance samples, records) that a collection would rescan again and again.
    The harness decides this, not the library (gc is process-wide)."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def sim_speed() -> list[dict[str, Any]]:
    sc = load_scenario("ch3-circle-gust")
    walls, loops = [], []
    load = os.getloadavg()[0]
    for _ in range(3):
        with gc_paused():
            t0 = time.perf_counter()
            res = simulate(sc, controller="bsmc", observer="ndo", rate_hz=1000, inner_rate_hz=1000)
            walls.append(time.perf_counter() - t0)
        loops.append(float(res.metrics["wall_s"]))
    best = min(walls)
    return [
        {"name": "ch3-circle-gust 80 s at 1 kHz, wall (best of 3)", "value": best, "unit": "s",
         "budget": "<= 3.2 s",
         "command": "offboard sim ch3-circle-gust --controller bsmc --observer ndo --json"},
        {"name": "ch3-circle-gust realtime factor", "value": 80.0 / best, "unit": "x",
         "budget": ">= 25x"},
        {"name": "ch3-circle-gust loop only (json wall_s, best of 3)", "value": min(loops),
         "unit": "s",
         "command": "offboard sim ch3-circle-gust --controller bsmc --observer ndo --json"},
        {"name": "load average (1 min) at the start of the speed runs", "value": load,
         "unit": "", "command": "uptime"},
    ]


def run() -> list[dict[str, Any]]:
    return sim_speed() + step_costs()
