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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.app import args as checks
from offboard.app.progress import ProgressBar
from offboard.app.tune_args import add_arguments, out_paths, parse_fix, study_name
from offboard.config.gains import load_gains
from offboard.config.scenario import load_scenario
from offboard.core.gains import Gains
from offboard.tune.cost import CostWeights
from offboard.tune.evaluate import HELD_OUT_SEED0, STARTUP_SEED0, TUNE_SEED0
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
from offboard.tune.study import completed, open_study, optimise

__all__ = ["add_arguments", "parse_fix", "run"]


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@dataclass
class _Setup:
    """What a search needs, from the command line (checked before anything runs)."""

    scenarios: list[str]
    controller: str
    observer: str
    base: Gains
    first_gains: Gains  # trial 0: the baseline, or the gains of --around
    space: SearchSpace
    weights: CostWeights
    problem: GainsProblem
    warm: list[dict[str, float]]


def _setup(args: argparse.Namespace) -> _Setup | str:
    """The search to run, or the one-line reason the command line is refused."""
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    if not scenarios:
        return "no scenario given"
    for s in scenarios:  # fail early on a bad name, or rates/duration a scenario refuses
        bad = checks.sim_overrides(args.rate, args.inner_rate, args.duration, load_scenario(s))
        if bad is not None:
            raise checks.OptionError(f"{bad} ({s})")
    first = load_scenario(scenarios[0])
    c = args.controller or first.controller
    o = args.observer or first.observer
    if args.seeds < 1:
        return "--seeds must be >= 1"
    if args.startup_seeds < 0 or not args.startup_duration > 0.0:
        return "--startup-seeds must be >= 0 and --startup-duration > 0"
    base = load_gains(args.baseline)
    # the saturation limits compare every trial with trial 0
    first_gains = load_gains(args.around) if args.around else base
    try:
        space = SearchSpace(c, o, args.structure, fixed=parse_fix(args.fix))
        if args.around:
            space = space.around(space.from_gains(first_gains), args.span)
    except ValueError as exc:
        return str(exc)
    weights = CostWeights(
        w_max=args.w_max, w_effort=args.w_effort, w_sat=args.w_sat, w_feas=args.w_feas
    )
    problem = GainsProblem(
        tuple(scenarios),
        space,
        base,
        seeds=tuple(range(TUNE_SEED0, TUNE_SEED0 + args.seeds)),
        variants=args.variants,
        settings=_settings(args, args.sensing, args.duration, weights),
        startup_seeds=tuple(range(STARTUP_SEED0, STARTUP_SEED0 + args.startup_seeds)),
        startup_duration_s=args.startup_duration,
    )
    warm = [
        space.from_gains(load_gains(g.strip()))
        for g in (args.enqueue or "").split(",")
        if g.strip()
    ]
    return _Setup(scenarios, c, o, base, first_gains, space, weights, problem, warm)


def _settings(
    args: argparse.Namespace, sensing: str | None, duration: float | None, w: CostWeights
) -> EvalSettings:
    return EvalSettings(
        sensing=sensing,
        rate_hz=args.rate,
        inner_rate_hz=args.inner_rate,
        duration_s=duration,
        weights=w,
    )


def _constraint(args: argparse.Namespace) -> Any:
    if args.sat_limit is None and args.near_sat_limit is None and args.margin_limit is None:
        return None
    return saturation_constraint(args.sat_limit, args.near_sat_limit, args.margin_limit)


def _header(args: argparse.Namespace, su: _Setup, res: Any, trial0: float) -> str:
    """The gains file's header: the command, the result and how the search was run."""
    sensing = args.sensing or "scenario"
    head = (
        f"offboard tune {args.scenarios} --controller {su.controller} --observer "
        f"{su.observer} --sensing {sensing}: best of {res.n_complete} trials, cost "
        f"{res.best_value:.5f} (trial 0 = {args.around or args.baseline}: {trial0:.5f})"
    )
    detail = (
        f"search: {','.join(su.scenarios)}, sensing {sensing}, rate "
        f"{args.rate or 'scenario'} Hz, {args.duration or 'full'} s, seeds {args.seeds}, "
        f"variants {args.variants}, structure {args.structure}, weights max {args.w_max:g} "
        f"effort {args.w_effort:g} sat {args.w_sat:g} feas {args.w_feas:g}"
    )
    if args.sat_limit is not None:
        detail += f", saturation <= {args.sat_limit:g} x trial 0"
    if args.near_sat_limit is not None:
        detail += f", near saturation <= {args.near_sat_limit:g} x trial 0"
    if args.margin_limit is not None:
        detail += f", rotor margin >= trial 0's {args.margin_limit:+g} N"
    if args.startup_seeds:
        detail += f", start-up flights {args.startup_seeds} x {args.startup_duration:g} s"
    if args.enqueue:
        detail += f", warm start {args.enqueue}"
    if args.fix:
        detail += f", fixed {args.fix}"
    if args.around:
        detail += f", within x/{args.span:g} of {args.around}"
    return head + "\n" + detail


def _search(
    args: argparse.Namespace, su: _Setup, study: Any, executor: Any, bar: ProgressBar, t0: float
) -> Any:
    def say_batch(n: int, best: float) -> None:
        _say(args, f"trial {n}/{args.trials}: best cost {best:.5f} ({time.monotonic() - t0:.0f} s)")

    return optimise(
        su.problem,
        study,
        executor,
        args.trials,
        batch=args.batch,
        sampler=args.sampler,
        seed=args.seed,
        start=su.space.from_gains(su.first_gains),
        progress=lambda d, n: bar.update(d / max(n, 1)),
        constraint=_constraint(args),
        enqueue=su.warm,
        on_batch=None if bar.enabled else say_batch,
    )


def _report(
    args: argparse.Namespace,
    su: _Setup,
    tuned: Gains,
    executor: Any,
    paths: dict[str, Path],
    summary: dict[str, Any],
) -> None:
    """Baseline vs tuned on the held-out seeds: the report files and ``summary["report"]``."""
    rsets = _settings(args, args.report_sensing or args.sensing, args.report_duration, su.weights)
    seeds = list(range(HELD_OUT_SEED0, HELD_OUT_SEED0 + args.report_seeds))
    rbar = ProgressBar("report (held-out seeds)")
    n_rep = 2 * len(su.scenarios) * len(seeds)
    done = [0]

    def tick(_i: int) -> None:
        done[0] += 1
        rbar.update(done[0] / n_rep)

    gains = {args.baseline: su.base, "tuned": tuned}
    cmp = compare(
        su.scenarios, su.controller, su.observer, gains, seeds, rsets, executor, on_done=tick
    )
    rbar.close()
    title = f"offboard tune {args.scenarios} ({su.controller}/{su.observer})"
    md = markdown(cmp, title, seeds, rsets)
    paths["report_md"].write_text(md, encoding="utf-8")
    write_json({"summary": summary, "comparison": cmp}, paths["report_json"])
    summary["report"] = {
        sc: {"reduction": improvement(cmp, sc, args.baseline, "tuned"), **cmp["scenarios"][sc]}
        for sc in su.scenarios
    }
    if not args.json:
        print(md)


def _say(args: argparse.Namespace, msg: str) -> None:
    if not args.json:
        print(msg, file=sys.stderr)


def _finish(
    args: argparse.Namespace,
    su: _Setup,
    res: Any,
    study: Any,
    executor: Any,
    paths: dict[str, Path],
    t0: float,
) -> dict[str, Any]:
    """Write the gains, the progress plot and the report; the summary of the run."""
    tuned = su.problem.gains(res.best_params)
    values = [float(t.value or 0.0) for t in completed(study)]
    write_gains(tuned, su.space.families(), paths["gains"], _header(args, su, res, values[0]))
    title = f"offboard tune {args.scenarios} {su.controller}/{su.observer}"
    progress_plot(values, paths["progress"], title)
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
        _report(args, su, tuned, executor, paths, summary)
    return summary


def run(args: argparse.Namespace) -> int:
    su = _setup(args)
    if isinstance(su, str):
        print(f"offboard tune: {su}", file=sys.stderr)
        return 2
    paths = out_paths(args)
    name = study_name(args, su.scenarios, su.controller, su.observer)
    study = open_study(paths["study"], name, args.sampler, args.seed)
    n_before = len(completed(study))
    executor = make_executor(args.workers, args.ray)
    bar = ProgressBar(f"tune {','.join(su.scenarios)} {su.controller}/{su.observer}")
    n_sims = len(su.problem.tasks(su.space.from_gains(su.first_gains)))
    _say(
        args,
        f"study {paths['study']} ({n_before} completed trials), {len(su.space.params)} gains, "
        f"{n_sims} simulations per trial, {executor.describe()}",
    )
    t0 = time.monotonic()
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        res = _search(args, su, study, executor, bar, t0)
        bar.close()
        summary = _finish(args, su, res, study, executor, paths, t0)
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
            f"{args.around or args.baseline}: {summary['baseline_cost']:.5f}), "
            f"{paths['progress']}" + (f", {paths['report_md']}" if args.report_seeds else "")
        )
    return 0
