"""``offboard sim SCENARIO``: closed-loop simulation with a readable table, JSON and plots."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from offboard.app import args as checks
from offboard.app.progress import ProgressBar
from offboard.config.errors import ConfigError
from offboard.config.gains import load_gains
from offboard.config.scenario import Scenario, load_scenario
from offboard.sim import closed_loop
from offboard.sim.closed_loop import SimResult


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a YAML under mission_configs/scenarios/ or its short name")
    p.add_argument("--controller", help="backstepping | bsmc | smc | pid")
    p.add_argument("--observer", help="none | ndo | sto | kdo")
    p.add_argument("--rate", type=checks.rate_hz(), help="outer (position) loop rate, Hz")
    p.add_argument("--inner-rate", type=checks.rate_hz(), help="inner (attitude) loop rate, Hz")
    p.add_argument("--duration", type=checks.duration_s(), help="simulated seconds")
    p.add_argument("--sensing", choices=("ideal", "noisy", "kinect"), help="measurement model")
    p.add_argument("--estimator", choices=("imu", "cv"), help="velocity estimator (noisy/kinect)")
    p.add_argument("--gains", help="gains YAML (name under mission_configs/gains/ or path)")
    p.add_argument("--seed", type=checks.seed(), help="noise and turbulence seed")
    p.add_argument(
        "--mass-scale", type=checks.real(gt=0.0, le=10.0), help="airframe mass / vehicle-file mass"
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument(
        "--plot", type=checks.out_dir(), metavar="DIR", help="write thesis-style PNG figures to DIR"
    )
    p.add_argument(
        "--log", type=checks.out_file(), metavar="FILE", help="write a flight log (JSONL)"
    )
    p.add_argument(
        "--compare", metavar="C/O,C/O", help="run several controller/observer pairs, overlaid"
    )


def _pairs(args: argparse.Namespace, sc: Scenario) -> list[tuple[str, str]]:
    if not args.compare:
        return [(args.controller or sc.controller, args.observer or sc.observer)]
    pairs = []
    for item in args.compare.split(","):
        c, sep, o = item.strip().partition("/")
        if not sep or not c or not o:
            raise ValueError(f"--compare: {item!r} is not CONTROLLER/OBSERVER")
        pairs.append((c, o))
    return pairs


def simulate(args: argparse.Namespace) -> tuple[Scenario, list[SimResult]]:
    sc = load_scenario(args.scenario)
    if args.gains:
        sc = replace(sc, gains=load_gains(args.gains))
    sensing = sc.sensing
    if args.sensing:
        sensing = replace(sensing, kind=args.sensing)
    if args.estimator:
        sensing = replace(sensing, estimator=args.estimator)
    model_error = sc.model_error
    if args.mass_scale is not None:
        model_error = replace(model_error, mass_scale=args.mass_scale)
    sc = replace(sc, sensing=sensing, model_error=model_error)
    bad = checks.sim_overrides(args.rate, args.inner_rate, args.duration, sc)
    if bad is not None:
        raise checks.OptionError(bad)
    results = []
    pairs = _pairs(args, sc)
    for c, o in pairs:
        bar = ProgressBar(f"{sc.name} {c}/{o}") if not args.json else None
        res = closed_loop.run(
            sc,
            controller=c,
            observer=o,
            rate_hz=args.rate,
            inner_rate_hz=args.inner_rate,
            duration_s=args.duration,
            seed=args.seed,
            progress=bar.update if bar is not None and bar.enabled else None,
            log_path=args.log if len(pairs) == 1 else None,
        )
        if bar is not None:
            bar.close()
        results.append(res)
    return sc, results


def _fmt(v: Any, spec: str = ".4f") -> str:
    return "-" if v is None else format(v, spec)


def _getter(key: str) -> Callable[[dict[str, Any]], str]:
    def get(m: dict[str, Any]) -> str:
        return _fmt(m.get(key))

    return get


def table(results: list[SimResult]) -> str:
    rows: list[tuple[str, Callable[[dict[str, Any]], str]]] = [
        ("controller/observer", lambda m: f"{m['controller']}/{m['observer']}"),
        ("rates outer/inner Hz", lambda m: f"{m['rate_hz']:g}/{m['inner_rate_hz']:g}"),
        ("pos RMS x y z (m)", lambda m: " ".join(_fmt(m["pos_rms_m"][a]) for a in "xyz")),
        ("pos RMS norm (m)", lambda m: _fmt(m["pos_rms_m"]["norm"])),
        ("pos max x y z (m)", lambda m: " ".join(_fmt(m["pos_max_m"][a]) for a in "xyz")),
        ("pos max norm (m)", lambda m: _fmt(m["pos_max_m"]["norm"])),
        (
            "att RMS r p y (rad)",
            lambda m: " ".join(_fmt(m["att_rms_rad"][a]) for a in ("roll", "pitch", "yaw")),
        ),
        ("thrust max (N)", lambda m: _fmt(m["thrust_max_n"], ".2f")),
        (
            "rotor force range (N)",
            lambda m: "{:.2f} .. {:.2f}".format(*m["rotor_force_range_n"]),
        ),
        ("feasibility violations", lambda m: str(m["feasibility_violations"])),
        ("diverged", lambda m: "yes" if m["diverged"] else "no"),
        ("wall (s) / realtime x", lambda m: f"{m['wall_s']:.2f} / {m['realtime_factor']:.1f}"),
    ]
    extra = [
        k for k in ("est_pos_rms_m", "est_vel_rms_m_s", "detection_rate") if k in results[0].metrics
    ]
    for k in extra:
        rows.append((k, _getter(k)))
    cells = [[name] + [fn(r.metrics) for r in results] for name, fn in rows]
    obs = [r.metrics.get("observer_error") for r in results]
    if any(o is not None for o in obs):
        for ch in ("dx", "dy", "dz", "droll", "dpitch", "dyaw"):
            cells.append(
                [f"{ch} conv s / max>5s"]
                + [
                    "-"
                    if o is None
                    else f"{_fmt(o[ch]['convergence_s'], '.3f')} / "
                    f"{_fmt(o[ch]['max_abs_after_5s'], '.2e')}"
                    for o in obs
                ]
            )
    widths = [max(len(row[i]) for row in cells) for i in range(len(cells[0]))]
    lines = [
        f"scenario {results[0].metrics['scenario']} "
        f"({results[0].metrics['duration_s']:g} s, figures over t >= 5 s)"
    ]
    for row in cells:
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)))
    return "\n".join(lines)


def run_command(args: argparse.Namespace) -> int:
    sc, results = simulate(args)
    if args.plot:
        from offboard.sim.plots import write_figures

        paths = write_figures(sc, results, args.plot)
        if not args.json:
            print(f"wrote {len(paths)} figures to {args.plot}", file=sys.stderr)
    if args.json:
        out: Any = [r.metrics for r in results] if args.compare else results[0].metrics
        print(json.dumps(out))
    else:
        print(table(results))
    return 1 if any(r.metrics["diverged"] for r in results) else 0


def run(args: argparse.Namespace) -> int:
    try:
        return run_command(args)
    except (ConfigError, ValueError, RuntimeError, OSError) as exc:
        print(f"offboard sim: {exc}", file=sys.stderr)
        return 2
