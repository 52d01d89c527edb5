"""Real-time scheduling of a flight: the service's helper threads go real-time at the lowest
priority, so none is preempted by normal tasks while it holds the GIL the control loop waits for
(real-time threads keep theirs); one table orders the vehicle, the loop and the rest; a flight run
in-process leaves no thread real-time, and children can be started at normal scheduling."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from offboard.app.service.sched import (
    Priorities,
    normal_scheduling,
    raise_helper_threads,
    scheduling_kept,
)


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


def test_the_priority_table_orders_vehicle_loop_camera_vision_telemetry_helpers() -> None:
    p = Priorities(50)
    assert p.vehicle > p.loop > p.camera > p.vision > p.telemetry > p.helpers >= 1
    assert (p.vehicle, p.camera, p.vision, p.telemetry, p.helpers) == (60, 45, 40, 30, 1)
    assert Priorities(95).vehicle == 99 and Priorities(3).telemetry == 1
    off = Priorities(0)  # normal scheduling everywhere
    assert (off.vehicle, off.camera, off.vision, off.telemetry, off.helpers) == (0, 0, 0, 0, 0)


def test_the_demo_vehicle_runs_by_the_table_unless_told() -> None:
    from offboard.app.cmd_demo import VehicleArgs

    v = VehicleArgs(7, 5555, (0.0, 0.0), "smc", "default", 0, True)
    cmd = v.command(Path("t.jsonl"), 50, None)
    assert "--realtime-priority=60" in cmd and "--camera-priority=45" in cmd
    assert "--gust" in cmd and cmd[cmd.index("--inner-rate") + 1] == "500.0"
    assert not any(a.startswith("--realtime") for a in v.command(Path("t"), 50, 0))
    assert not any(a.startswith("--realtime") for a in v.command(Path("t"), 0, None))
    assert "--realtime-priority=20" in v.command(Path("t"), 0, 20)


@pytest.mark.skipif(not _can_fifo(), reason="SCHED_FIFO not permitted here")
def test_an_in_process_flight_leaves_every_thread_as_it_found_it() -> None:
    stop = threading.Event()
    started: list[int] = []

    def worker() -> None:
        started.append(threading.get_native_id())
        stop.wait(10)

    me = threading.get_native_id()
    interval = sys.getswitchinterval()
    late = threading.Thread(target=worker)
    try:
        with scheduling_kept():
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))  # the loop's thread
            sys.setswitchinterval(0.0005)
            late.start()  # a helper started in flight (inherits FIFO 50), then raised
            while not started:
                threading.Event().wait(0.01)
            raise_helper_threads(1)
        assert os.sched_getscheduler(me) == os.SCHED_OTHER
        assert os.sched_getscheduler(started[0]) == os.SCHED_OTHER
        assert sys.getswitchinterval() == interval
    finally:
        stop.set()
        late.join()
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@pytest.mark.skipif(not _can_fifo(), reason="SCHED_FIFO not permitted here")
def test_children_started_under_normal_scheduling_do_not_inherit_real_time() -> None:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(30))
    try:
        with normal_scheduling():
            out = subprocess.run(
                [sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
        assert int(out) == os.SCHED_OTHER
        assert os.sched_getparam(0).sched_priority == 30  # the caller's own, given back
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
