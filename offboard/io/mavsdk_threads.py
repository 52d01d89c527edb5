"""The threads under :class:`offboard.io.mavsdk_client.MavsdkClient`: the workers that make
MAVSDK's blocking calls off the event loop, and the feeder that hands it PX4's frames in
batches. Both run at a low SCHED_FIFO priority (or normal scheduling) so that they never
preempt the control loop while they hold the GIL it waits for."""

from __future__ import annotations

import asyncio
import collections
import contextlib
import os
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

FEED_PERIOD_S = 0.01  # the feeder hands MAVSDK what arrived in the last 10 ms in one call


class Workers:
    """A few daemon threads running blocking MAVSDK calls; results land on the asyncio loop.

    A call still queued when its caller gave up (timeout) is dropped, never run late: with the
    workers stuck in a hung MAVSDK, an ``arm`` must not go out seconds after the service fell
    back to pymavlink and moved on."""

    def __init__(self, n: int, rt_priority: int = 0) -> None:
        self.rt_priority = rt_priority
        self.expired = 0  # calls dropped unrun: their caller had given up
        self._q: queue.Queue[Any] = queue.Queue()
        self.threads = [
            threading.Thread(target=self._run, name=f"mavsdk-call-{i}", daemon=True)
            for i in range(n)
        ]
        for t in self.threads:
            t.start()

    def _run(self) -> None:
        thread_scheduling(self.rt_priority)
        while True:
            item = self._q.get()
            if item is None:
                return
            fn, args, loop, fut, deadline = item
            if time.monotonic() > deadline:
                self.expired += 1
                continue
            try:
                res = fn(*args)
            except BaseException as exc:  # handed to the awaiting task
                settle(loop, fut, None, exc)
            else:
                settle(loop, fut, res, None)

    async def call(self, timeout_s: float, fn: Callable[..., Any], *args: Any) -> Any:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Any] = loop.create_future()
        self._q.put((fn, args, loop, fut, time.monotonic() + timeout_s))
        return await asyncio.wait_for(fut, timeout_s)

    def stop(self) -> None:
        for _ in self.threads:
            self._q.put(None)


def settle(loop: asyncio.AbstractEventLoop, fut: asyncio.Future[Any], res: Any, exc: Any) -> None:
    def done() -> None:
        if fut.done():
            return
        if exc is not None:
            fut.set_exception(exc)
        else:
            fut.set_result(res)

    with contextlib.suppress(RuntimeError):  # the loop is closed: nobody waits any more
        loop.call_soon_threadsafe(done)


def thread_scheduling(rt_priority: int) -> None:
    """SCHED_FIFO ``rt_priority`` for this thread (below the loop's), or normal scheduling when
    0 (a thread created by a SCHED_FIFO thread would inherit its policy otherwise)."""
    try:
        if rt_priority > 0:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        elif os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


class Feeder:
    """Hands PX4's frames to MAVSDK on its own thread through a bounded drop-oldest queue."""

    def __init__(
        self, sink: Callable[[bytes], None], maxlen: int = 512, rt_priority: int = 0
    ) -> None:
        self._sink = sink
        self.rt_priority = rt_priority
        self._q: collections.deque[bytes] = collections.deque(maxlen=maxlen)
        self._ev = threading.Event()
        self._stop = False
        self.fed = 0
        self.dropped = 0
        self.errors = 0
        self.thread = threading.Thread(target=self._run, name="mavsdk-feed", daemon=True)
        self.thread.start()

    def put(self, data: bytes) -> None:  # loop thread: never blocks
        if len(self._q) == self._q.maxlen:
            self.dropped += 1
        self._q.append(data)
        self._ev.set()

    def _run(self) -> None:
        thread_scheduling(self.rt_priority)
        while not self._stop:
            if not self._ev.wait(0.5):
                continue
            time.sleep(FEED_PERIOD_S)  # gather a batch: one GIL round trip per period
            self._ev.clear()
            chunks = []
            while self._q:
                chunks.append(self._q.popleft())
            if not chunks or self._stop:
                continue
            try:
                self._sink(b"".join(chunks))
                self.fed += len(chunks)
            except Exception:
                self.errors += 1

    def stop(self) -> None:
        self._stop = True
        self._ev.set()
