"""The command line of ``offboard tune``: its options, the files it writes and the study name."""

from __future__ import annotations

import argparse
from pathlib import Path

from offboard.app import args as checks
from offboard.sim.closed_loop import NEAR_SATURATION_N
from offboard.tune.cost import CostWeights
from offboard.tune.evaluate import STARTUP_SEED0, VARIANTS
from offboard.tune.study import SAMPLERS

# the cost weights: option, CostWeights field, what it weighs
_WEIGHTS = (
    ("--w-max", "w_max", "the max error"),
    ("--w-effort", "w_effort", "the effort"),
    ("--w-sat", "w_sat", "the saturated fraction of inner ticks"),
    ("--w-feas", "w_feas", "the infeasible fraction of outer ticks"),
)
_SAT_LIMIT = (
    "constraint: saturated ticks <= REL x trial 0's (the baseline, or the --around "
    "gains; e.g. 1: no more rotor saturation than the thesis gains)"
)
_NEAR_SAT_LIMIT = (
    f"constraint: ticks with a rotor command within {NEAR_SATURATION_N:g} N of a limit "
    "<= REL x trial 0's (the saturation margin: 15-50x the events of saturation)"
)
_MARGIN_LIMIT = (
    "constraint: mean over the flights of each flight's rotor-command margin (its "
    "smallest distance of a rotor command to [0, f_max]) >= trial 0's + NEWTONS (0: no "
    "less margin than trial 0; smooth where saturated ticks are a rare count)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    _add_search(p)
    _add_study(p)
    _add_report(p)
    _add_cost(p)


def _add_search(p: argparse.ArgumentParser) -> None:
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
        type=checks.count(1, len(VARIANTS)),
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

def _add_study(p: argparse.ArgumentParser) -> None:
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
    checks.add_sim_overrides(p, "simulated seconds per trial simulation")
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

def _add_report(p: argparse.ArgumentParser) -> None:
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

def _add_cost(p: argparse.ArgumentParser) -> None:
    w = CostWeights()
    for flag, field, what in _WEIGHTS:
        weight = checks.real(ge=0.0, le=1e6)
        p.add_argument(flag, type=weight, default=getattr(w, field), help=f"weight of {what}")
    rel = checks.real(ge=0.0, le=1e6)
    p.add_argument("--sat-limit", type=rel, metavar="REL", help=_SAT_LIMIT)
    p.add_argument("--near-sat-limit", type=rel, metavar="REL", help=_NEAR_SAT_LIMIT)
    newtons = checks.real(ge=-1e3, le=1e3, unit="N")
    p.add_argument("--margin-limit", type=newtons, metavar="NEWTONS", help=_MARGIN_LIMIT)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
def out_paths(args: argparse.Namespace) -> dict[str, Path]:
    out = Path(args.out)
    stem = out.with_suffix("")
    return {
        "gains": out,
        "study": Path(args.study) if args.study else stem.with_name(stem.name + ".study.log"),
        "report_md": stem.with_name(stem.name + ".report.md"),
        "report_json": stem.with_name(stem.name + ".report.json"),
        "progress": stem.with_name(stem.name + ".progress.png"),
    }


def study_name(args: argparse.Namespace, scenarios: list[str], c: str, o: str) -> str:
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


