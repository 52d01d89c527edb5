"""Reports of ``offboard tune``: baseline vs tuned gains on held-out seeds, and the optimiser's
progress plot (PNG, matplotlib Agg)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from offboard.core.gains import Gains
from offboard.sim.closed_loop import NEAR_SATURATION_N
from offboard.tune.evaluate import SimTask, run_task
from offboard.tune.figures import pyplot, save
from offboard.tune.problem import EvalSettings, make_tasks

REPORT_FIGURES = ("pos_rms_norm", "pos_max_norm", "saturation_ticks", "near_saturation_ticks",
                  "feasibility_violations", "diverged", "cost")


def compare(scenarios: Sequence[str], controller: str, observer: str,
            gain_sets: Mapping[str, Gains], seeds: Sequence[int], settings: EvalSettings,
            executor: Any, on_done: Any = None) -> dict[str, Any]:
    """Every gain set on every scenario and seed (nominal disturbance). Returns
    ``{"scenarios": {sc: {label: summary}}, "runs": [...]}``; a summary holds the mean, std and
    max of pos_rms_norm, the max of pos_max_norm, total saturation ticks and feasibility
    violations, diverged count and the mean cost."""
    tasks: list[SimTask] = []
    labels: list[str] = []
    for label, g in gain_sets.items():
        ts = make_tasks(scenarios, controller, observer, g, seeds, 1, settings)
        tasks += ts
        labels += [label] * len(ts)
    results = executor.map(run_task, tasks, on_done=on_done)
    out: dict[str, dict[str, Any]] = {}
    runs = []
    for label, r in zip(labels, results):
        runs.append({"label": label, "scenario": r["scenario"], "seed": r["seed"],
                     **{k: r[k] for k in REPORT_FIGURES}})
    for sc in scenarios:
        out[sc] = {}
        for label in gain_sets:
            rs = [r for r in runs if r["scenario"] == sc and r["label"] == label]
            rms = np.array([r["pos_rms_norm"] if r["pos_rms_norm"] is not None else math.inf
                            for r in rs])
            out[sc][label] = {
                "n": len(rs),
                "pos_rms_norm_mean": float(np.mean(rms)),
                "pos_rms_norm_std": float(np.std(rms)),
                "pos_rms_norm_max": float(np.max(rms)),
                "pos_max_norm_max": float(max(r["pos_max_norm"] or math.inf for r in rs)),
                "saturation_ticks": int(sum(r["saturation_ticks"] for r in rs)),
                "near_saturation_ticks": int(sum(r.get("near_saturation_ticks", 0) for r in rs)),
                "feasibility_violations": int(sum(r["feasibility_violations"] for r in rs)),
                "diverged": int(sum(bool(r["diverged"]) for r in rs)),
                "cost_mean": float(np.mean([r["cost"] for r in rs])),
            }
    return {"scenarios": out, "runs": runs}


def improvement(cmp: Mapping[str, Any], scenario: str, base: str, new: str) -> float:
    """Relative reduction of the mean pos_rms_norm: 1 - new / base."""
    s = cmp["scenarios"][scenario]
    return 1.0 - float(s[new]["pos_rms_norm_mean"]) / float(s[base]["pos_rms_norm_mean"])


def markdown(cmp: Mapping[str, Any], title: str, seeds: Sequence[int],
             settings: EvalSettings) -> str:
    labels = list(next(iter(cmp["scenarios"].values())).keys())
    sens = settings.sensing or "scenario's"
    lines = [
        f"## {title}",
        "",
        f"Held-out noise seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}), sensing {sens}, "
        f"outer rate {settings.rate_hz or 'the scenario'} Hz, "
        + (f"{settings.duration_s:g} s" if settings.duration_s else "the scenario's duration")
        + "; figures over t >= 5 s.",
        "",
        "| scenario | gains | pos RMS norm mean (m) | std | worst RMS | max error (m) | "
        f"saturation ticks (near: within {NEAR_SATURATION_N:g} N) | feasibility viol. | "
        "diverged | cost |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sc, by_label in cmp["scenarios"].items():
        for label in labels:
            s = by_label[label]
            lines.append(
                f"| {sc} | {label} | {s['pos_rms_norm_mean']:.4f} | {s['pos_rms_norm_std']:.4f} "
                f"| {s['pos_rms_norm_max']:.4f} | {s['pos_max_norm_max']:.4f} | "
                f"{s['saturation_ticks']} ({s['near_saturation_ticks']} near) | "
                f"{s['feasibility_violations']} | {s['diverged']}/"
                f"{s['n']} | {s['cost_mean']:.4f} |")
        if len(labels) >= 2:
            imp = improvement(cmp, sc, labels[0], labels[1])
            lines.append(f"| {sc} | **{labels[1]} vs {labels[0]}** | **{100 * imp:+.1f} % "
                         f"reduction** | | | | | | | |")
    return "\n".join(lines) + "\n"


def progress_plot(values: Sequence[float], path: str | Path, title: str) -> Path:
    """Cost of every completed trial (dots) and the best so far (line), log scale."""
    plt = pyplot()
    v = np.asarray(values, dtype=float)
    best = np.minimum.accumulate(v) if len(v) else v
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(np.arange(len(v)), v, ".", color="tab:blue", alpha=0.6, label="trial cost")
    ax.semilogy(np.arange(len(v)), best, "-", color="tab:red", label="best so far")
    if len(v):
        ax.axhline(v[0], color="gray", ls="--", lw=1, label="trial 0 (baseline gains)")
    ax.set_xlabel("trial")
    ax.set_ylabel("cost J (mean over seeds, variants, scenarios)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return save(fig, path, 110)


def write_gains(g: Gains, families: Sequence[str], path: str | Path, header: str) -> Path:
    """A gains file (``offboard.gains/1``) holding only ``families`` (dotted paths such as
    ``controller.position``): the gains the search moved; every other gain keeps its default
    when the file is read, so the file survives new fields elsewhere."""
    import yaml

    from offboard.config.gains import SCHEMA, gains_to_dict

    full = gains_to_dict(g)
    body: dict[str, Any] = {"schema": SCHEMA, "description": header.splitlines()[0][:200]}
    for fam in families:
        top, sub = fam.split(".")
        body.setdefault(top, {})[sub] = full[top][sub]
    text = "".join(f"# {line}\n" for line in header.splitlines())
    text += yaml.safe_dump(body, sort_keys=False, default_flow_style=None, width=100)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(p)
    return p


def write_json(obj: Any, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(obj, indent=1, default=float) + "\n", encoding="utf-8")
    return p


__all__ = ["compare", "improvement", "markdown", "progress_plot", "write_gains", "write_json"]
