"""Real-time scheduling of a flight: who runs above whom, decided in one table.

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
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True, slots=True)
class Priorities:
    """SCHED_FIFO priorities (1..99; 0: normal scheduling) of every real-time part of a flight,
    derived from the loop's (config ``loop.realtime_priority``; 0 turns them all off).

    - ``vehicle``: the simulated vehicle's physics. It stands for the Pixhawk, which has a CPU
      of its own: above the loop, so a busy service never starves the physics it is tested on.
    - ``camera``: the virtual Kinect's renderer (the Kinect's own hardware in reality): below
      the loop, so a render never delays a tick, above the service's vision worker, so frames
      come at their rate while a browser or a build takes the rest of the machine.
    - ``vision``: the service's vision worker and MAVSDK's callers, below the loop.
    - ``telemetry``: the telemetry publisher and the flight-log writer, below the vision.
    - ``helpers``: every other thread of the service (Zenoh's, MAVSDK's own), at the lowest
      real-time priority: none is preempted by normal work while it holds the GIL.
    """

    loop: int = 0

    @property
    def vehicle(self) -> int:
        return min(self.loop + 10, 99) if self.loop else 0

    @property
    def camera(self) -> int:
        return max(self.loop - 5, 1) if self.loop else 0

    @property
    def vision(self) -> int:
        return max(self.loop - 10, 0)

    @property
    def telemetry(self) -> int:
        return max(self.loop - 20, 1) if self.loop else 0

    @property
    def helpers(self) -> int:
        return 1 if self.loop else 0


def set_fifo(priority: int, tid: int = 0) -> str | None:
    """SCHED_FIFO ``priority`` for thread ``tid`` (0: the calling thread); None when done, else
    why not (not permitted, no such thread, no SCHED_FIFO on this platform)."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return str(exc)
    return None


def _threads() -> list[int]:
    try:
        return [int(p.name) for p in Path("/proc/self/task").iterdir()]
    except (OSError, ValueError):
        return []


def raise_helper_threads(priority: int) -> list[int]:
    """SCHED_FIFO ``priority`` for every thread of this process still at normal scheduling (the
    threads already real-time keep theirs); returns the thread ids raised."""
    raised: list[int] = []
    for tid in _threads():
        with contextlib.suppress(OSError, AttributeError):
            normal = os.sched_getscheduler(tid) in (os.SCHED_OTHER, os.SCHED_BATCH)
            if normal and set_fifo(priority, tid) is None:
                raised.append(tid)
    return raised


def _policy(tid: int) -> tuple[int, int] | None:
    try:
        return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
    except (OSError, AttributeError):
        return None


def _set_policy(tid: int, policy: int, priority: int) -> None:
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(tid, policy, os.sched_param(priority))


@contextlib.contextmanager
def scheduling_kept() -> Iterator[None]:
    """Every thread of this process leaves the block with the scheduling it had on entry, and
    one started inside it at normal scheduling; the GIL's switch interval is restored too. A
    flight run in-process (a test session, a benchmark, a fleet worker) must leave nothing
    real-time behind: a thread left at the loop's priority that goes on with CPU-bound work, or
    a child process it starts (a child inherits the policy), starves every control loop at or
    below that priority on the machine."""
    before = {tid: pol for tid in _threads() if (pol := _policy(tid)) is not None}
    interval = sys.getswitchinterval()
    try:
        yield
    finally:
        sys.setswitchinterval(interval)
        for tid in _threads():
            policy, prio = before.get(tid, (os.SCHED_OTHER, 0))
            if _policy(tid) != (policy, prio):
                _set_policy(tid, policy, prio)


@contextlib.contextmanager
def normal_scheduling() -> Iterator[None]:
    """The calling thread at normal scheduling inside the block (what it had, after): processes
    started there inherit normal scheduling whatever the caller runs at."""
    saved = _policy(0)
    if saved is not None and saved[0] not in (os.SCHED_OTHER, os.SCHED_BATCH):
        _set_policy(0, os.SCHED_OTHER, 0)
    try:
        yield
    finally:
        if saved is not None and _policy(0) != saved:
            _set_policy(0, *saved)
