"""Position fixes for the estimator, off the control loop's critical path.

A fix is ``(t_capture, p_L, t_received)`` on the service's monotonic clock (``t_received``:
when the frame reached the companion, the start of the camera-to-setpoint latency). Sources:

- :class:`VisionBridge`: a worker thread reads frames from a ``vision.frames.FrameSource``,
  runs the colour-blob tracker (OpenCV releases the GIL), maps the frame's capture time to the
  service clock, and hops the fix back to the event loop with ``call_soon_threadsafe``;
- :class:`Px4PositionSource`: PX4's own LOCAL_POSITION_NED as the fix (a motion-capture style
  setup, or a vehicle whose estimator already fuses the camera). It forwards nothing.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from offboard.core import frames
from offboard.core.clock import ClockMap
from offboard.core.types import Vec3

FixCallback = Callable[[float, Vec3, float], None]  # (t_capture, p_L, t_received)


class VisionBridge:
    """Frames -> detector -> fixes, in a daemon worker thread. ``start(loop, on_fix)``,
    ``stop()``. ``frame_age`` stats feed the camera-to-setpoint latency figure."""

    def __init__(
        self,
        source: Any,
        tracker: Any,
        clock: Callable[[], float] = time.monotonic,
        latency_s: float = 0.0,
        predict: Callable[[float], Vec3 | None] | None = None,
        rt_priority: int = 0,
    ) -> None:
        self.source = source
        self.tracker = tracker
        self.clock = clock
        self.map = ClockMap(latency_s)
        self.predict = predict
        self.rt_priority = rt_priority  # SCHED_FIFO for the worker (below the loop's), 0: off
        self.frames = 0
        self.detections = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, loop: asyncio.AbstractEventLoop, on_fix: FixCallback) -> None:
        def work() -> None:
            import os

            import numpy as np

            if self.rt_priority > 0:
                with contextlib.suppress(OSError, AttributeError):
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))

            while not self._stop.is_set():
                try:
                    frame = self.source.read(0.2)
                except Exception:
                    self.errors += 1
                    continue
                if frame is None:
                    continue
                t_rx = self.clock()
                self.frames += 1
                t_cap = self.map.to_local(float(frame.t), t_rx)
                pred = self.predict(t_cap) if self.predict is not None else None
                try:
                    det = self.tracker.process(frame, None if pred is None else np.asarray(pred))
                except Exception:  # a corrupt frame is skipped, never a crash
                    self.errors += 1
                    continue
                if det.ok and det.p_L is not None:
                    self.detections += 1
                    p = (float(det.p_L[0]), float(det.p_L[1]), float(det.p_L[2]))
                    try:
                        loop.call_soon_threadsafe(on_fix, t_cap, p, t_rx)
                    except RuntimeError:  # the loop is closed: shutting down
                        return

        self._thread = threading.Thread(target=work, name="vision-bridge", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        close = getattr(self.source, "close", None)
        if close is not None:
            close()


class Px4PositionSource:
    """LOCAL_POSITION_NED from the link as position fixes (captured at receive time)."""

    def __init__(self, link: Any) -> None:
        self.link = link
        self._on_fix: FixCallback | None = None
        self.fixes = 0

    def start(self, loop: asyncio.AbstractEventLoop, on_fix: FixCallback) -> None:
        self._on_fix = on_fix
        self.link.add_listener(self._on_msg)

    def _on_msg(self, msg: Any, t: float) -> None:
        if self._on_fix is not None and msg.get_type() == "LOCAL_POSITION_NED":
            p = frames.ned_to_lab((msg.x, msg.y, msg.z))
            if all(math.isfinite(c) for c in p):
                self.fixes += 1
                self._on_fix(t, p, t)

    def stop(self) -> None:
        self._on_fix = None
