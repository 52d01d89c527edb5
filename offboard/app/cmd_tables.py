"""``offboard tables``: the thesis' observer Tables 5.1-5.4, regenerated beside its values.

offboard tables [--json] [--observers ndo,sto,kdo] [--rate HZ] [--plot DIR | --no-plot]
                [--sensing noisy --pos-sigma 0.01 --att-sigma 0.002] [--jobs N]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from typing import Any

from offboard import children
from offboard.app import args as checks
from offboard.config.gains import load_gains
from offboard.core.gains import Gains
from offboard.core.observers import OBSERVERS as REGISTRY
from offboard.core.types import SensingSpec
from offboard.sim import tables


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--observers", default="ndo,sto,kdo", help="comma-separated observer names")
    p.add_argument(
        "--rate", type=checks.rate_hz(), default=1000.0, help="loop rate (both loops), Hz"
    )
    p.add_argument(
        "--duration", type=checks.duration_s(), help="simulated seconds (default: the scenario's)"
    )
    p.add_argument("--tables", default="5.1,5.2,5.3,5.4", help="which tables")
    p.add_argument("--gains", help="gains YAML (name under mission_configs/gains/ or path)")
    p.add_argument(
        "--kdo-window", type=checks.real(gt=0.0, le=60.0, unit="s"), help="KDO window length, s"
    )
    p.add_argument("--sensing", choices=("ideal", "noisy"), default="ideal")
    metres, radians = checks.real(ge=0.0, le=1.0, unit="m"), checks.real(ge=0.0, le=1.0, unit="rad")
    p.add_argument("--pos-sigma", type=metres, default=0.01, help="noisy: camera sigma, m")
    p.add_argument("--att-sigma", type=radians, default=0.002, help="noisy: attitude sigma, rad")
    p.add_argument(
        "--camera-rate", type=checks.rate_hz(1000.0), default=30.0, help="noisy: camera rate, Hz"
    )
    p.add_argument("--seed", type=checks.seed(), help="noise seed")
    p.add_argument(
        "--plot",
        type=checks.out_dir(),
        metavar="DIR",
        default="tables-plots",
        help="figure directory",
    )
    p.add_argument("--no-plot", action="store_true", help="no figures")
    p.add_argument(
        "--jobs", type=checks.count(1, 256), default=1, help="simulations in parallel (processes)"
    )
    p.add_argument(
        "--replay-noise",
        metavar="SIGMA,SIGMA",
        help="noise study: the KDO open loop on a clean Table 5.1 flight with camera-rate "
        "positions of these sigmas (m) and --att-sigma angles",
    )


def _sensing(args: argparse.Namespace) -> SensingSpec | None:
    if args.sensing == "ideal":
        return None
    return SensingSpec(
        kind="noisy",
        camera_rate_hz=args.camera_rate,
        pos_sigma_m=args.pos_sigma,
        att_sigma_rad=args.att_sigma,
    )


def _gains(args: argparse.Namespace) -> Gains | None:
    return load_gains(args.gains) if args.gains else None


def _kdo_overrides(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if args.kdo_window is not None:
        out["window_s"] = args.kdo_window
    if args.sensing == "noisy":  # the KDO's ridge is set from the measurement noise
        out["noise_pos_m"] = args.pos_sigma
        out["noise_att_rad"] = args.att_sigma
    return out


def _one(job: tuple[Any, ...]) -> tables.TableRun:
    spec, obs, rate, sensing, gains, duration, keep, seed, kdo = job
    return tables.run_one(spec, obs, rate, sensing, gains, duration, keep, seed, kdo)


def _replay(args: argparse.Namespace) -> int:
    from offboard.config.scenario import load_scenario
    from offboard.sim import closed_loop

    sigmas = [float(v) for v in args.replay_noise.split(",") if v.strip()]
    spec = tables.TABLES[0]
    sc = load_scenario(spec.scenario)
    base = _gains(args) or sc.gains
    if args.kdo_window is not None:
        kdo0 = replace(base.observer.kdo, window_s=args.kdo_window)
        base = replace(base, observer=replace(base.observer, kdo=kdo0))
    clean = closed_loop.run(
        sc,
        controller="smc",
        observer="kdo",
        rate_hz=args.rate,
        inner_rate_hz=args.rate,
        duration_s=args.duration,
        gains=base,
        observer_d0=0.45,
    )
    out: dict[str, Any] = {
        "table": spec.number,
        "camera_hz": args.camera_rate,
        "att_sigma_rad": args.att_sigma,
        "rate_hz": args.rate,
        "runs": [],
    }
    for sigma in sigmas:
        kdo = replace(base.observer.kdo, noise_pos_m=sigma, noise_att_rad=args.att_sigma)
        g = replace(base, observer=replace(base.observer, kdo=kdo))
        figs = tables.replay_kdo(
            clean.series,
            g,
            sc.vehicle,
            args.camera_rate,
            sigma,
            args.att_sigma,
            seed=args.seed or 1,
        )
        out["runs"].append({"pos_sigma_m": sigma, "window_s": kdo.window_s, "figures": figs})
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
    else:
        for r in out["runs"]:
            print(
                f"KDO replay, camera {args.camera_rate:g} Hz sigma {r['pos_sigma_m']:g} m, "
                f"attitude sigma {args.att_sigma:g} rad, window {r['window_s']:g} s:"
            )
            for ch, f in r["figures"].items():
                m5 = f["max_abs_after_5s"]
                print(f"  {ch:7} max |error| after 5 s: {m5:.3g}" if m5 is not None else ch)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.replay_noise:
        return _replay(args)
    observers = [o.strip() for o in args.observers.split(",") if o.strip()]
    unknown = [o for o in observers if o not in REGISTRY]
    if unknown or not observers:
        print(
            f"offboard tables: unknown observer(s) {unknown} (choose from {', '.join(REGISTRY)})",
            file=sys.stderr,
        )
        return 2
    wanted = [t.strip() for t in args.tables.split(",") if t.strip()]
    specs = [t for t in tables.TABLES if t.number in wanted]
    if not specs:
        print(f"offboard tables: no such table in {args.tables!r}", file=sys.stderr)
        return 2
    from offboard.config.scenario import load_scenario

    for spec in specs:  # both loops at --rate, as each table's scenario allows
        bad = checks.sim_overrides(
            args.rate, args.rate, args.duration, load_scenario(spec.scenario)
        )
        if bad is not None:
            raise checks.OptionError(bad.replace("--inner-rate", "--rate"))
    sensing = _sensing(args)
    gains = _gains(args)
    kdo = _kdo_overrides(args)
    keep = not args.no_plot
    jobs = [
        (spec, obs, args.rate, sensing, gains, args.duration, keep, args.seed, kdo)
        for spec in specs
        for obs in observers
    ]
    if args.jobs > 1:
        with children.process_pool(args.jobs) as pool:
            runs = list(pool.map(_one, jobs))
    else:
        runs = []
        for job in jobs:
            if not args.json:
                print(
                    f"  Table {job[0].number} ({job[0].disturbance}), {job[1]} ...",
                    file=sys.stderr,
                    flush=True,
                )
            runs.append(_one(job))
    label = (
        "ideal"
        if sensing is None
        else (
            f"noisy: camera {sensing.camera_rate_hz:g} Hz sigma {sensing.pos_sigma_m:g} m, "
            f"attitude sigma {sensing.att_sigma_rad:g} rad"
        )
    )
    doc = tables.tables_json(runs, args.rate, label)
    if keep:
        paths = tables.plot_worst(runs, args.plot, table=specs[0].number)
        doc["plots"] = [str(p) for p in paths]
    if args.json:
        json.dump(doc, sys.stdout, indent=1)
        print()
    else:
        print(tables.tables_text(doc))
        for p in doc.get("plots", []):
            print(f"figure: {p}")
    return 0
