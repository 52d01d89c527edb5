"""The service's helper threads go real-time at the lowest priority, so none is preempted by
normal tasks while it holds the GIL the control loop waits for; real-time threads keep theirs."""

from __future__ import annotations

import contextlib
import os
import threading

import pytest

from offboard.app.service.sched import raise_helper_threads


def _can_fifo() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.skipif(not _can_fifo(), reason="SCHED_FIFO not permitted here")
def test_normal_threads_become_fifo_1_and_real_time_threads_keep_their_priority() -> None:
    go, done = threading.Event(), threading.Event()
    tids: dict[str, int] = {}
    raised: list[int] = []

    def helper(name: str, prio: int) -> None:
        tids[name] = threading.get_native_id()
        if prio:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        go.wait(10)
        done.wait(10)

    threads = [threading.Thread(target=helper, args=a) for a in (("plain", 0), ("rt", 40))]
    for t in threads:
        t.start()
    try:
        while len(tids) < 2 or os.sched_getscheduler(tids["rt"]) != os.SCHED_FIFO:
            threading.Event().wait(0.01)
        assert os.sched_getscheduler(tids["plain"]) == os.SCHED_OTHER
        raised = raise_helper_threads(1)
        assert tids["plain"] in raised and threading.get_native_id() in raised
        assert tids["rt"] not in raised
        assert os.sched_getscheduler(tids["plain"]) == os.SCHED_FIFO
        assert os.sched_getparam(tids["plain"]).sched_priority == 1
        assert os.sched_getparam(tids["rt"]).sched_priority == 40
    finally:
        for tid in raised:  # the rest of the test session at normal scheduling again
            with contextlib.suppress(OSError):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        go.set()
        done.set()
        for t in threads:
            t.join()
