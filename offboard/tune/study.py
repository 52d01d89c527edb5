"""The optimiser loop: an optuna study in a journal file, asked and told in fixed-size batches.

Why batches of a fixed size: the trials of a batch are evaluated together on the executor (each
trial is several simulations: scenarios x seeds x variants), and the sequence of asks and tells
does not depend on the number of workers, so 1 and N workers give the same study. The sampler is
re-seeded before each batch from (seed, number of completed trials); an interrupted run's
unfinished trials are marked failed and their points queued again, so a resumed study continues
where the interrupted one stopped, with the same points.

A :class:`Problem` turns a search point into tasks, names the worker function that runs one task
(module level: it travels to other processes), and folds the task results into the trial's cost.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import optuna
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

from offboard.tune.space import Param

ProgressFn = Callable[[int, int], None]  # (tasks done, tasks total)
# constraint(trial figures, trial-0 figures) -> value, feasible when <= 0
ConstraintFn = Callable[[dict[str, Any], dict[str, Any]], float]
CONSTRAINT_ATTR = "constraint"
# optuna >= 5 takes constraints per trial (Trial.set_constraint); older ones via the sampler
_HAS_SET_CONSTRAINT = hasattr(optuna.trial.Trial, "set_constraint")
SAMPLERS = ("tpe", "cmaes", "random")


class Problem(Protocol):
    @property
    def params(self) -> tuple[Param, ...]: ...

    def tasks(self, values: dict[str, float]) -> list[Any]: ...

    worker: Callable[..., dict[str, Any]]

    def aggregate(self, values: dict[str, float],
                  results: Sequence[dict[str, Any]]) -> tuple[float, dict[str, Any]]: ...


def _constraints(t: optuna.trial.FrozenTrial) -> list[float]:
    return [float(t.user_attrs.get(CONSTRAINT_ATTR, 0.0))]


def make_sampler(name: str, seed: int,
                 constrained: bool = False) -> optuna.samplers.BaseSampler:
    """TPE (multivariate, constant liar; with ``constrained`` it reads each trial's constraint
    value: feasible when <= 0), CMA-ES (needs the cmaes package; no constraints) or random."""
    if name == "tpe":
        return optuna.samplers.TPESampler(
            seed=seed, multivariate=True, constant_liar=True, n_startup_trials=10,
            constraints_func=_constraints if constrained and not _HAS_SET_CONSTRAINT else None)
    if constrained and name == "cmaes":
        raise ValueError("sampler cmaes: constraints are not supported (use tpe)")
    if name == "cmaes":
        try:
            import cmaes  # noqa: F401  (optuna's CmaEsSampler needs it)
        except ImportError as exc:
            raise RuntimeError("--sampler cmaes needs the 'cmaes' package") from exc
        return optuna.samplers.CmaEsSampler(seed=seed, n_startup_trials=5)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"sampler: unknown {name!r} (choose from {', '.join(SAMPLERS)})")


def open_study(path: str | Path, name: str, sampler: str = "tpe",
               seed: int = 0) -> optuna.Study:
    """Create or load the study ``name`` stored in the journal file ``path``."""
    optuna.logging.set_verbosity(logging.WARNING)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    storage = JournalStorage(JournalFileBackend(str(p)))
    return optuna.create_study(study_name=name, storage=storage, direction="minimize",
                               load_if_exists=True, sampler=make_sampler(sampler, seed))


def completed(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]


def requeue_unfinished(study: optuna.Study) -> int:
    """Mark trials left RUNNING/WAITING by an interrupted run as failed and queue their points
    again (in order). Returns how many were queued."""
    stale = [(t._trial_id, t.state, dict(t.params))
             for t in study.get_trials(deepcopy=False)
             if t.state in (TrialState.RUNNING, TrialState.WAITING)]
    storage = study._storage
    queued = 0
    for trial_id, state, params in stale:
        if state == TrialState.RUNNING:
            storage.set_trial_state_values(trial_id, TrialState.FAIL)
            if params:
                study.enqueue_trial(params, skip_if_exists=False)
                queued += 1
    return queued


def best_trial(study: optuna.Study) -> optuna.trial.FrozenTrial:
    """The completed trial of least cost among the feasible ones (constraint <= 0; trials
    without a constraint value count as feasible)."""
    done = completed(study)
    if not done:
        raise ValueError("the study has no completed trial")
    feasible = [t for t in done if float(t.user_attrs.get(CONSTRAINT_ATTR, 0.0)) <= 0.0]
    return min(feasible or done, key=lambda t: (float(t.value or 0.0), t.number))


@dataclass
class OptimiseResult:
    study: optuna.Study
    best_value: float
    best_params: dict[str, float]
    best_attrs: dict[str, Any]
    n_complete: int
    n_new: int


def optimise(
    problem: Problem,
    study: optuna.Study,
    executor: Any,
    n_trials: int,
    batch: int = 4,
    sampler: str = "tpe",
    seed: int = 0,
    start: dict[str, float] | None = None,
    progress: ProgressFn | None = None,
    constraint: ConstraintFn | None = None,
    on_batch: Callable[[int, float], None] | None = None,
    enqueue: Sequence[dict[str, float]] = (),
) -> OptimiseResult:
    """Run ``study`` until it holds ``n_trials`` completed trials. ``start`` (a point of the
    space) is evaluated first in a new study, then the points of ``enqueue`` (a warm start, e.g.
    an earlier tuning's gains), then the sampler's. ``constraint`` compares a trial's figures with
    trial 0's (the start point): the best trial is the best feasible one. ``on_batch(trials
    completed, best cost)`` is called after every batch."""
    if n_trials < 1 or batch < 1:
        raise ValueError("trials and batch must be >= 1")
    dists: dict[str, optuna.distributions.BaseDistribution] = {
        p.name: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log)
        for p in problem.params}
    requeue_unfinished(study)
    if not study.get_trials(deepcopy=False):
        for point in ([start] if start is not None else []) + list(enqueue):
            study.enqueue_trial(point)
    n_done = len(completed(study))
    remaining = max(0, n_trials - n_done)
    per_trial = len(problem.tasks(start or {p.name: p.low for p in problem.params}))
    total_tasks = remaining * per_trial
    done_tasks = 0
    n_new = 0

    def tick(_i: int) -> None:
        nonlocal done_tasks
        done_tasks += 1
        if progress is not None:
            progress(done_tasks, total_tasks)

    while n_done < n_trials:
        k = min(batch, n_trials - n_done)
        study.sampler = make_sampler(sampler, seed + n_done, constraint is not None)
        trials = [study.ask(dists) for _ in range(k)]
        points = [{name: float(t.params[name]) for name in dists} for t in trials]
        task_lists = [problem.tasks(v) for v in points]
        flat = [task for tl in task_lists for task in tl]
        results = executor.map(problem.worker, flat, on_done=tick)
        i = 0
        for trial, v, tl in zip(trials, points, task_lists):
            value, attrs = problem.aggregate(v, results[i : i + len(tl)])
            i += len(tl)
            for key, val in attrs.items():
                trial.set_user_attr(key, val)
            if constraint is not None:
                done = completed(study)
                ref = dict(done[0].user_attrs) if done else attrs
                c = float(constraint(attrs, ref))
                trial.set_user_attr(CONSTRAINT_ATTR, c)
                if _HAS_SET_CONSTRAINT:
                    trial.set_constraint(CONSTRAINT_ATTR, c)
            study.tell(trial, value)
        n_done += k
        n_new += k
        if on_batch is not None:
            on_batch(n_done, float(best_trial(study).value or 0.0))
    best = best_trial(study)
    return OptimiseResult(study, float(best.value or 0.0), dict(best.params),
                          dict(best.user_attrs), len(completed(study)), n_new)


__all__ = [
    "SAMPLERS",
    "OptimiseResult",
    "Problem",
    "best_trial",
    "completed",
    "make_sampler",
    "open_study",
    "optimise",
    "requeue_unfinished",
]
