"""Real-time scheduling of the flight service's helper threads.

The control loop's thread runs SCHED_FIFO, but it shares the GIL with every other Python thread
of the process (telemetry, flight log, vision worker, MAVSDK's callers, Zenoh's callbacks). A
helper at normal scheduling that is preempted by an unrelated task while it holds the GIL
stalls the loop until the kernel runs that helper again: on a loaded two-core machine that is
tens of milliseconds, the loop misses deadlines and the guard lands. Under SCHED_FIFO, even at
priority 1, a helper is preempted only by real-time work, so it gives the GIL back promptly.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def raise_helper_threads(priority: int) -> list[int]:
    """SCHED_FIFO ``priority`` for every thread of this process still at normal scheduling (the
    threads already real-time keep theirs); returns the thread ids raised."""
    raised: list[int] = []
    try:
        tids = [int(p.name) for p in Path("/proc/self/task").iterdir()]
    except (OSError, ValueError):
        return raised
    for tid in tids:
        with contextlib.suppress(OSError, AttributeError):
            if os.sched_getscheduler(tid) in (os.SCHED_OTHER, os.SCHED_BATCH):
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
                raised.append(tid)
    return raised
