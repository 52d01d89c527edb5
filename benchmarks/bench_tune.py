"""Sweep throughput on 1 and 2 local workers, and the optimiser's own cost per trial.

The sweep rows run the same Monte Carlo samples (ch3-circle-gust, bsmc/ndo, noisy sensing,
100 Hz outer loop) through the serial executor and through a 2-process pool; the pool is started
before the clock starts (a long sweep pays its ~2 s start once). The machine is shared: each row
notes the 1-minute load average before and after, so a loaded measurement reads as one.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from offboard.config.gains import load_gains
from offboard.tune.executors import ProcessExecutor, SerialExecutor
from offboard.tune.problem import ToyProblem
from offboard.tune.study import open_study, optimise
from offboard.tune.sweep import SweepSettings, run_task, tasks

SAMPLES = 12
DURATION_S = 15.0
CMD = "python -m benchmarks tune"


def _gains() -> str:
    here = Path(__file__).resolve().parents[1] / "mission_configs" / "gains"
    main = here / "ch3-circle-gust-kinect.yaml"  # the shipped tuned gains
    tuned = sorted(p for p in here.glob("*.yaml") if p.stem != "thesis")
    return str(main) if main.exists() else (str(tuned[0]) if tuned else "thesis")


def _load() -> float:
    return os.getloadavg()[0]


def sweep_rows(rounds: int = 3) -> list[dict[str, Any]]:
    """``rounds`` pairs of (1 worker, 2 workers) over the same samples, alternating, so a change
    of the machine's load hits both sides of a pair alike; the rows give the median pair."""
    gains = _gains()
    s = SweepSettings("ch3-circle-gust", "bsmc", "ndo", load_gains(gains), rate_hz=100.0,
                      duration_s=DURATION_S)
    ts = tasks(s, SAMPLES)
    run_task(ts[0])  # warm imports and caches in this process
    load0 = _load()
    pool = ProcessExecutor(2)
    pairs: list[tuple[float, float]] = []
    same = True
    try:
        pool.map(run_task, ts[:2])  # start and warm both workers
        for _ in range(rounds):
            t0 = time.perf_counter()
            one = SerialExecutor().map(run_task, ts)
            w1 = time.perf_counter() - t0
            t0 = time.perf_counter()
            two = pool.map(run_task, ts)
            w2 = time.perf_counter() - t0
            pairs.append((w1, w2))
            same = same and ([r["pos_rms_norm"] for r in one]
                             == [r["pos_rms_norm"] for r in two])
    finally:
        pool.close()
    load1 = _load()
    ratios = sorted(w1 / w2 for w1, w2 in pairs)
    w1, w2 = sorted(pairs, key=lambda p: p[0] / p[1])[len(pairs) // 2]
    note = (f"{SAMPLES} samples x {DURATION_S:g} s, gains {Path(gains).stem}, {rounds} "
            f"alternating rounds, speed-ups {', '.join(f'{r:.2f}' for r in ratios)}; load "
            f"average {load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores; results identical: "
            f"{same}")
    return [
        {"name": "sweep throughput, 1 worker", "value": SAMPLES / w1, "unit": "samples/s",
         "command": CMD, "note": note},
        {"name": "sweep throughput, 2 workers", "value": SAMPLES / w2, "unit": "samples/s",
         "command": CMD, "note": note},
        {"name": f"sweep speed-up, 2 workers vs 1, median of {rounds} (load avg {load0:.1f})",
         "value": w1 / w2, "unit": "x", "budget": ">= 1.7", "command": CMD, "note": note},
        {"name": "sweep speed-up, 2 workers vs 1, lowest round", "value": ratios[0],
         "unit": "x", "command": CMD, "note": note},
    ]


def optimiser_rows() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory() as d:
        study = open_study(Path(d) / "toy.log", "toy", "tpe", 0)
        n = 60
        t0 = time.perf_counter()
        optimise(ToyProblem(), study, SerialExecutor(), n, batch=4, seed=0)
        w = time.perf_counter() - t0
    return [{"name": "optuna TPE + journal overhead per trial (toy objective)",
             "value": 1000.0 * w / n, "unit": "ms", "command": CMD,
             "note": f"{n} trials, 3 parameters, batch 4"}]


def run() -> list[dict[str, Any]]:
    return sweep_rows() + optimiser_rows()
