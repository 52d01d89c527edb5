"""How many pytest-xdist workers ``make test`` runs, and how many of them fly at once.

A flight (the service's loop and the simulated vehicle at real-time priority, about half a
core on this 2-core machine) preempts every CPU-bound test; four at once would take both
cores and overrun their own loops. A flight therefore holds one of ``FLIGHT_SLOTS`` lock
files for its duration (``flock``: released by the kernel however the worker ends), and a
worker that finds them all taken waits for one before it starts its flight.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

WORKERS = 4
FLIGHT_SLOTS = 3


def _slot_file(group: str, k: int | str) -> Path:
    return Path(tempfile.gettempdir()) / f"offboard-flight-{group}-{k}.lock"


@contextlib.contextmanager
def flight_slot(slots: int = FLIGHT_SLOTS, group: str | None = None) -> Iterator[int]:
    """Hold one of ``slots`` lock files shared by the workers of this session (``group``:
    the session's id, by default the workers' common parent); yield its index."""
    group = group or str(os.getppid())
    while True:
        for k in range(slots):
            f = open(_slot_file(group, k), "w")  # noqa: SIM115
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                f.close()
                continue
            try:
                yield k
            finally:
                f.close()  # closing releases the lock
            return
        time.sleep(0.1)  # every slot taken: wait for a flight to end


def remove_slots(group: str) -> None:
    """Delete the lock files of the session ``group`` (after its workers ended)."""
    pattern = _slot_file(group, "*")
    for f in pattern.parent.glob(pattern.name):
        f.unlink(missing_ok=True)
