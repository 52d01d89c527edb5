"""A flight run in-process at a real-time loop priority leaves the calling thread, and every
thread the flight raised, at the scheduling they had (a test session goes on at normal
scheduling, and so do the processes it starts)."""

from __future__ import annotations

import dataclasses
import os
import threading
from pathlib import Path

import pytest

from tests.test_sched import _can_fifo
from tests.test_service_fake_link import config, fly, service


@pytest.mark.skipif(not _can_fifo(), reason="SCHED_FIFO not permitted here")
def test_an_in_process_real_time_flight_gives_the_thread_its_scheduling_back(
    tmp_path: Path,
) -> None:
    svc, _link = service(tmp_path)
    svc.cfg = dataclasses.replace(config(tmp_path), realtime_priority=50)
    me = threading.get_native_id()
    assert os.sched_getscheduler(me) == os.SCHED_OTHER
    res = fly(svc)
    assert res.ok, res.reason
    assert any(n == "scheduling" and "SCHED_FIFO priority 50" in d for _t, n, d in res.events)
    assert os.sched_getscheduler(me) == os.SCHED_OTHER
