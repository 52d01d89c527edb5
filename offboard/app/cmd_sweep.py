"""``offboard sweep SCENARIO --gains FILE``: Monte Carlo robustness of a gain set.

Prints the success rate (no divergence, no geofence breach, no rotor saturation) and the
p50/p95/p99 tracking error over ``--samples`` draws of mass, inertia, motor curve, camera
latency, noise, gust amplitude and frequency and IMU bias (see :mod:`offboard.tune.sweep`);
``--json`` prints the whole summary (every sample included), ``--plot`` writes a PNG.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from offboard.app import args as checks
from offboard.app.progress import ProgressBar
from offboard.config.gains import load_gains
from offboard.config.scenario import load_scenario
from offboard.tune.executors import make_executor
from offboard.tune.report import write_json
from offboard.tune.sweep import (
    MAX_SATURATION,
    RANGES,
    SweepSettings,
    plot,
    run_task,
    summarise,
    tasks,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a scenario name or path")
    p.add_argument("--gains", help="gains YAML (default: the scenario's)")
    p.add_argument("--controller", help="default: the scenario's")
    p.add_argument("--observer", help="default: the scenario's")
    p.add_argument(
        "--samples", type=checks.count(1), default=200, help="Monte Carlo samples (default 200)"
    )
    p.add_argument(
        "--sensing",
        choices=("ideal", "noisy", "kinect"),
        default="noisy",
        help="measurement model (default noisy: latency, noise and bias apply)",
    )
    checks.add_sim_overrides(p, "simulated seconds (default: scenario's)")
    p.add_argument("--seed", type=checks.seed(), default=0, help="seed of the uncertainty draws")
    p.add_argument(
        "--max-saturation",
        type=checks.fraction(),
        default=MAX_SATURATION,
        help="fraction of saturated inner ticks still counted a success "
        f"(default {MAX_SATURATION:g}; 0: strict)",
    )
    p.add_argument(
        "--workers", type=checks.count(1, 1024), help="local processes (default: the local cores)"
    )
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: auto | local | host:port")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument(
        "--out", type=checks.out_file(), metavar="FILE", help="also write the summary JSON to FILE"
    )
    p.add_argument(
        "--plot", type=checks.out_file(), metavar="FILE", help="write the sweep figure (PNG)"
    )


def run(args: argparse.Namespace) -> int:
    if args.samples < 1:
        print("offboard sweep: --samples must be >= 1", file=sys.stderr)
        return 2
    sc = load_scenario(args.scenario)
    bad = checks.sim_overrides(args.rate, args.inner_rate, args.duration, sc)
    if bad is not None:
        raise checks.OptionError(bad)
    gains = load_gains(args.gains) if args.gains else sc.gains
    s = SweepSettings(
        scenario=args.scenario,
        controller=args.controller or sc.controller,
        observer=args.observer or sc.observer,
        gains=gains,
        sensing=args.sensing,
        rate_hz=args.rate,
        inner_rate_hz=args.inner_rate,
        duration_s=args.duration,
        seed=args.seed,
        max_saturation=args.max_saturation,
        ranges=dict(RANGES),
    )
    ts = tasks(s, args.samples)
    executor = make_executor(args.workers, args.ray)
    bar = ProgressBar(f"sweep {sc.name} ({executor.describe()})")
    done = [0]

    def tick(_i: int) -> None:
        done[0] += 1
        bar.update(done[0] / len(ts))

    t0 = time.perf_counter()
    try:
        results = executor.map(run_task, ts, on_done=tick)
    finally:
        executor.close()
        bar.close()
    wall = time.perf_counter() - t0
    summary = summarise(s, results, wall)
    summary["gains"] = args.gains or "scenario"
    summary["executor"] = executor.describe()
    if args.out:
        write_json(summary, args.out)
    if args.plot:
        plot(summary, args.plot)
    if args.json:
        print(json.dumps(summary))
        return 0
    r, m = summary["pos_rms_norm_m"], summary["pos_max_norm_m"]

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.4f}"

    print(
        f"sweep {sc.name} {s.controller}/{s.observer} gains {summary['gains']} sensing "
        f"{s.sensing}: {len(ts)} samples in {wall:.1f} s ({summary['samples_per_s']:.2f}/s, "
        f"{executor.describe()})"
    )
    print(
        f"success rate      {100 * summary['success_rate']:.1f} %  "
        f"({', '.join(f'{k} {v}' for k, v in sorted(summary['outcomes'].items()))})"
    )
    print(f"pos RMS norm (m)  p50 {f(r['p50'])}  p95 {f(r['p95'])}  p99 {f(r['p99'])}")
    print(f"pos max norm (m)  p50 {f(m['p50'])}  p95 {f(m['p95'])}  p99 {f(m['p99'])}")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0
