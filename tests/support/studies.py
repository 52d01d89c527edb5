"""Reading an offboard tune study file back (its optuna study name), for the tune tests."""

from __future__ import annotations

from pathlib import Path


def optuna_study_name(path: Path) -> str:
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(path)))
    (summary,) = optuna.get_all_study_summaries(storage)
    return summary.study_name
