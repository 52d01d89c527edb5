"""``offboard tune SCENARIO[,SCENARIO...]``: search controller and observer gains.

Writes the gains YAML (``--out``), and beside it ``<out>.study.log`` (the optuna journal: run the
same command again to resume or extend), ``<out>.report.md`` / ``.report.json`` (baseline vs
tuned on held-out seeds, every scenario) and ``<out>.progress.png``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

from offboard.app import args as checks
from offboard.app.progress import ProgressBar
from offboard.config.gains import load_gains
from offboard.config.scenario import load_scenario
from offboard.sim.closed_loop import NEAR_SATURATION_N
from offboard.tune.cost import CostWeights
from offboard.tune.evaluate import HELD_OUT_SEED0, STARTUP_SEED0, TUNE_SEED0, VARIANTS
from offboard.tune.executors import make_executor
from offboard.tune.problem import EvalSettings, GainsProblem, saturation_constraint
from offboard.tune.report import (
    compare,
    improvement,
    markdown,
    progress_plot,
    write_gains,
    write_json,
)
from offboard.tune.space import SearchSpace
from offboard.tune.study import SAMPLERS, completed, open_study, optimise


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenarios",
        metavar="SCENARIO[,SCENARIO...]",
        help="scenario names or paths, comma-separated",
    )
    p.add_argument("--controller", help="backstepping | bsmc | smc | pid (default: scenario's)")
    p.add_argument("--observer", help="none | ndo | sto | kdo (default: scenario's)")
    p.add_argument(
        "--sensing",
        choices=("ideal", "noisy", "kinect"),
        help="measurement model of the search (default: scenario's)",
    )
    p.add_argument(
        "--seeds", type=checks.count(1, 1000), default=2, help="noise seeds per trial (default 2)"
    )
    p.add_argument(
        "--variants",
        type=checks.count(1, 1000),
        default=1,
        help=f"disturbance variants per trial, 1..{len(VARIANTS)} (default 1)",
    )
    p.add_argument(
        "--startup-seeds",
        type=checks.count(0, 1000),
        default=0,
        help="short start-up flights per trial (own noise seeds, from "
        f"{STARTUP_SEED0}): the gust switching on at hover (default 0)",
    )
    p.add_argument(
        "--startup-duration",
        type=checks.duration_s(),
        default=3.0,
        help="simulated seconds of a start-up flight (default 3)",
    )
    p.add_argument("--trials", type=checks.count(1), default=60, help="completed trials to reach")
    p.add_argument(
        "--batch",
        type=checks.count(1, 1024),
        default=4,
        help="trials asked at once (fixed: results do not depend on --workers)",
    )
    p.add_argument(
        "--workers", type=checks.count(1, 1024), help="local processes (default: the local cores)"
    )
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: auto | local | host:port")
    p.add_argument(
        "--out", type=checks.out_file(), default="out/tune/gains.yaml", help="gains YAML to write"
    )
    p.add_argument("--study", help="optuna journal file (default: <out>.study.log)")
    p.add_argument("--study-name", help="study name in the journal (default: from the args)")
    p.add_argument("--sampler", choices=SAMPLERS, default="tpe")
    p.add_argument("--seed", type=checks.seed(), default=0, help="sampler seed")
    p.add_argument(
        "--structure",
        choices=("critical", "free"),
        default="critical",
        help="critical: keep K1 - K2 = 2 (Table 3.2); free: K1, K2 independent",
    )
    p.add_argument(
        "--fix",
        metavar="NAME=VALUE[,...]",
        help="hold these searched gains at these values (e.g. att.ff_acc=0.6): they leave the "
        "search, every trial flies them",
    )
    p.add_argument(
        "--around",
        metavar="GAINS",
        help="local search: each searched gain within [g / span, g x span] of its value in GAINS "
        "(a gains file or name)",
    )
    p.add_argument(
        "--span",
        type=checks.real(gt=1.0, le=1000.0),
        default=2.0,
        help="the factor of --around (> 1, default 2)",
    )
    p.add_argument(
        "--rate", type=checks.rate_hz(), help="outer loop rate, Hz (default: scenario's)"
    )
    p.add_argument("--inner-rate", type=checks.rate_hz(), help="inner loop rate, Hz")
    p.add_argument(
        "--duration", type=checks.duration_s(), help="simulated seconds per trial simulation"
    )
    p.add_argument(
        "--enqueue",
        metavar="GAINS[,GAINS...]",
        help="gains files evaluated right after trial 0 in a new study (warm start)",
    )
    p.add_argument(
        "--baseline",
        default="thesis",
        help="gains the search starts from and the report compares against (default: thesis)",
    )
    p.add_argument(
        "--report-seeds",
        type=checks.count(0, 1000),
        default=5,
        help="held-out seeds (0: no report)",
    )
    p.add_argument(
        "--report-sensing",
        choices=("ideal", "noisy", "kinect"),
        help="sensing of the report (default: --sensing)",
    )
    p.add_argument(
        "--report-duration",
        type=checks.duration_s(),
        help="simulated seconds of the report (default: the scenario's)",
    )
    w = CostWeights()
    p.add_argument(
        "--w-max", type=checks.real(ge=0.0, le=1e6), default=w.w_max, help="weight of the max error"
    )
    p.add_argument(
        "--w-effort",
        type=checks.real(ge=0.0, le=1e6),
        default=w.w_effort,
        help="weight of the effort",
    )
    p.add_argument(
        "--w-sat",
        type=checks.real(ge=0.0, le=1e6),
        default=w.w_sat,
        help="weight of the saturated fraction of inner ticks",
    )
    p.add_argument(
        "--w-feas",
        type=checks.real(ge=0.0, le=1e6),
        default=w.w_feas,
        help="weight of the infeasible fraction of outer ticks",
    )
    p.add_argument(
        "--sat-limit",
        type=checks.real(ge=0.0, le=1e6),
        metavar="REL",
        help="constraint: saturated ticks <= REL x trial 0's (the baseline, or the --around "
        "gains; e.g. 1: no more rotor saturation than the thesis gains)",
    )
    p.add_argument(
        "--near-sat-limit",
        type=checks.real(ge=0.0, le=1e6),
        metavar="REL",
        help=f"constraint: ticks with a rotor command within {NEAR_SATURATION_N:g} N of a limit "
        "<= REL x trial 0's (the saturation margin: 15-50x the events of saturation)",
    )
    p.add_argument(
        "--margin-limit",
        type=checks.real(ge=-1e3, le=1e3, unit="N"),
        metavar="NEWTONS",
        help="constraint: mean over the flights of each flight's rotor-command margin (its "
        "smallest distance of a rotor command to [0, f_max]) >= trial 0's + NEWTONS (0: no "
        "less margin than trial 0; smooth where saturated ticks are a rare count)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def _paths(args: argparse.Namespace) -> dict[str, Path]:
    out = Path(args.out)
    stem = out.with_suffix("")
    return {
        "gains": out,
        "study": Path(args.study) if args.study else stem.with_name(stem.name + ".study.log"),
        "report_md": stem.with_name(stem.name + ".report.md"),
        "report_json": stem.with_name(stem.name + ".report.json"),
        "progress": stem.with_name(stem.name + ".progress.png"),
    }


def _study_name(args: argparse.Namespace, scenarios: list[str], c: str, o: str) -> str:
    if args.study_name:
        return str(args.study_name)
    parts = [
        ",".join(scenarios),
        c,
        o,
        args.sensing or "scenario",
        f"rate{args.rate or 0:g}",
        f"dur{args.duration or 0:g}",
        f"seeds{args.seeds}",
        f"var{args.variants}",
        args.structure,
        args.sampler,
        f"seed{args.seed}",
        f"base-{args.baseline}",
        f"w{args.w_max:g},{args.w_effort:g},{args.w_sat:g},{args.w_feas:g}",
    ]
    if args.sat_limit is not None:
        parts.append(f"satlimit{args.sat_limit:g}")
    if args.near_sat_limit is not None:
        parts.append(f"nearsat{args.near_sat_limit:g}")
    if args.margin_limit is not None:
        parts.append(f"margin{args.margin_limit:g}")
    if args.startup_seeds:
        parts.append(f"startup{args.startup_seeds}x{args.startup_duration:g}")
    if args.enqueue:
        parts.append(f"enqueue-{args.enqueue}")
    if args.fix:
        parts.append(f"fix-{args.fix}")
    if args.around:
        parts.append(f"around-{args.around}x{args.span:g}")
    return "/".join(parts)


def parse_fix(text: str | None) -> tuple[tuple[str, float], ...]:
    """``--fix NAME=VALUE[,...]`` as (name, value) pairs, or ValueError naming the bad item."""
    out: list[tuple[str, float]] = []
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        name, eq, value = item.partition("=")
        try:
            if not eq or not name.strip():
                raise ValueError
            out.append((name.strip(), float(value)))
        except ValueError:
            raise ValueError(f"--fix: {item!r} is not NAME=VALUE (e.g. att.ff_acc=0.6)") from None
    names = [n for n, _ in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"--fix: {', '.join(dup)} given twice")
    return tuple(out)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    if not scenarios:
        print("offboard tune: no scenario given", file=sys.stderr)
        return 2
    for s in scenarios:  # fail early on a bad name, or rates/duration a scenario refuses
        bad = checks.sim_overrides(args.rate, args.inner_rate, args.duration, load_scenario(s))
        if bad is not None:
            raise checks.OptionError(f"{bad} ({s})")
    first = load_scenario(scenarios[0])
    c = args.controller or first.controller
    o = args.observer or first.observer
    if args.seeds < 1:
        print("offboard tune: --seeds must be >= 1", file=sys.stderr)
        return 2
    if args.startup_seeds < 0 or not args.startup_duration > 0.0:
        print("offboard tune: --startup-seeds must be >= 0 and --startup-duration > 0",
              file=sys.stderr)
        return 2
    base = load_gains(args.baseline)
    # trial 0: the baseline, or in a local search the gains it is around (the saturation
    # limits compare every trial with trial 0)
    first_gains = load_gains(args.around) if args.around else base
    try:
        space = SearchSpace(c, o, args.structure, fixed=parse_fix(args.fix))
        if args.around:
            space = space.around(space.from_gains(first_gains), args.span)
    except ValueError as exc:
        print(f"offboard tune: {exc}", file=sys.stderr)
        return 2
    weights = CostWeights(
        w_max=args.w_max, w_effort=args.w_effort, w_sat=args.w_sat, w_feas=args.w_feas
    )
    settings = EvalSettings(
        sensing=args.sensing,
        rate_hz=args.rate,
        inner_rate_hz=args.inner_rate,
        duration_s=args.duration,
        weights=weights,
    )
    problem = GainsProblem(
        tuple(scenarios),
        space,
        base,
        seeds=tuple(range(TUNE_SEED0, TUNE_SEED0 + args.seeds)),
        variants=args.variants,
        settings=settings,
        startup_seeds=tuple(range(STARTUP_SEED0, STARTUP_SEED0 + args.startup_seeds)),
        startup_duration_s=args.startup_duration,
    )
    warm = [
        space.from_gains(load_gains(g.strip()))
        for g in (args.enqueue or "").split(",")
        if g.strip()
    ]
    paths = _paths(args)
    study = open_study(paths["study"], _study_name(args, scenarios, c, o), args.sampler, args.seed)
    n_before = len(completed(study))
    executor = make_executor(args.workers, args.ray)
    bar = ProgressBar(f"tune {','.join(scenarios)} {c}/{o}")

    def say(msg: str) -> None:
        if not args.json:
            print(msg, file=sys.stderr)

    say(
        f"study {paths['study']} ({n_before} completed trials), {len(space.params)} gains, "
        f"{len(problem.tasks(space.from_gains(first_gains)))} simulations per trial, "
        f"{executor.describe()}"
    )
    t0 = time.monotonic()
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        res = optimise(
            problem,
            study,
            executor,
            args.trials,
            batch=args.batch,
            sampler=args.sampler,
            seed=args.seed,
            start=space.from_gains(first_gains),
            progress=lambda d, n: bar.update(d / max(n, 1)),
            constraint=(
                None
                if args.sat_limit is None and args.near_sat_limit is None
                and args.margin_limit is None
                else saturation_constraint(args.sat_limit, args.near_sat_limit,
                                           args.margin_limit)
            ),
            enqueue=warm,
            on_batch=None
            if bar.enabled
            else (
                lambda n, best: say(
                    f"trial {n}/{args.trials}: best cost {best:.5f} ({time.monotonic() - t0:.0f} s)"
                )
            ),
        )
        bar.close()
        tuned = problem.gains(res.best_params)
        header = (
            f"offboard tune {args.scenarios} --controller {c} --observer {o} --sensing "
            f"{args.sensing or 'scenario'}: best of {res.n_complete} trials, cost "
            f"{res.best_value:.5f} (trial 0 = {args.around or args.baseline}: "
            f"{completed(study)[0].value:.5f})"
        )
        detail = (
            f"search: {','.join(scenarios)}, sensing {args.sensing or 'scenario'}, rate "
            f"{args.rate or 'scenario'} Hz, {args.duration or 'full'} s, seeds {args.seeds}, "
            f"variants {args.variants}, structure {args.structure}, weights max {args.w_max:g} "
            f"effort {args.w_effort:g} sat {args.w_sat:g} feas {args.w_feas:g}"
            + (f", saturation <= {args.sat_limit:g} x trial 0" if args.sat_limit is not None
               else "")
            + (f", near saturation <= {args.near_sat_limit:g} x trial 0"
               if args.near_sat_limit is not None else "")
            + (f", rotor margin >= trial 0's {args.margin_limit:+g} N"
               if args.margin_limit is not None else "")
            + (f", start-up flights {args.startup_seeds} x {args.startup_duration:g} s"
               if args.startup_seeds else "")
            + (f", warm start {args.enqueue}" if args.enqueue else "")
            + (f", fixed {args.fix}" if args.fix else "")
            + (f", within x/{args.span:g} of {args.around}" if args.around else "")
        )
        write_gains(tuned, space.families(), paths["gains"], header + "\n" + detail)
        values = [float(t.value or 0.0) for t in completed(study)]
        progress_plot(values, paths["progress"], f"offboard tune {args.scenarios} {c}/{o}")
        summary: dict[str, Any] = {
            "gains": str(paths["gains"]),
            "study": str(paths["study"]),
            "trials": res.n_complete,
            "new_trials": res.n_new,
            "best_cost": res.best_value,
            "baseline_cost": values[0],  # trial 0's: the baseline, or the --around gains
            "trial0_gains": args.around or args.baseline,
            "best_params": res.best_params,
            "best_figures": res.best_attrs,
            "search_wall_s": time.monotonic() - t0,
            "executor": executor.describe(),
        }
        if args.report_seeds > 0:
            rsets = EvalSettings(
                sensing=args.report_sensing or args.sensing,
                rate_hz=args.rate,
                inner_rate_hz=args.inner_rate,
                duration_s=args.report_duration,
                weights=weights,
            )
            seeds = list(range(HELD_OUT_SEED0, HELD_OUT_SEED0 + args.report_seeds))
            rbar = ProgressBar("report (held-out seeds)")
            n_rep = 2 * len(scenarios) * len(seeds)
            done = [0]

            def tick(_i: int) -> None:
                done[0] += 1
                rbar.update(done[0] / n_rep)

            cmp = compare(
                scenarios,
                c,
                o,
                {args.baseline: base, "tuned": tuned},
                seeds,
                rsets,
                executor,
                on_done=tick,
            )
            rbar.close()
            md = markdown(cmp, f"offboard tune {args.scenarios} ({c}/{o})", seeds, rsets)
            paths["report_md"].write_text(md, encoding="utf-8")
            write_json({"summary": summary, "comparison": cmp}, paths["report_json"])
            summary["report"] = {
                sc: {
                    "reduction": improvement(cmp, sc, args.baseline, "tuned"),
                    **cmp["scenarios"][sc],
                }
                for sc in scenarios
            }
            if not args.json:
                print(md)
    except KeyboardInterrupt:
        bar.close()
        print(
            f"offboard tune: interrupted; {len(completed(study))} trials are stored in "
            f"{paths['study']}: run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        executor.close()
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        print(
            f"wrote {paths['gains']} (cost {res.best_value:.5f} vs trial 0, "
            f"{args.around or args.baseline}: {values[0]:.5f}), "
            f"{paths['progress']}" + (f", {paths['report_md']}" if args.report_seeds else "")
        )
    return 0
