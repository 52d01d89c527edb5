"""The virtual Kinect of the simulated vehicle (``--camera``): renders what the synthetic Kinect
(``vision.synthetic``) sees of the marker at the vehicle's TRUE pose and serves the frames
through the loopback frame transport (``vision.transport``).

Capture time: with ``host_clock`` the frame is stamped on the host's clock at the instant the
physics reached the pose (the exposure), as a real camera driver stamps frames on the
companion's clock; without it, with the simulation time. A simulation starved of CPU falls
behind the wall clock (and re-bases its clock when far behind): sim-time stamps then read as
ever older frames on the service's clock, and fresh frames are rejected as stale. Host stamps
make load show as it does with a real camera: late frames and dropped frames.

Rendering runs in a worker thread fed with the newest pose only, so a slow render never slows
the vehicle's loop: frames that cannot be rendered in time are dropped (``skipped`` counts
them). ``priority`` > 0 runs the worker under SCHED_FIFO (below the physics): a camera is its
own hardware, and a browser or a compiler beside the demo must not silence it.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from typing import Any

from offboard.core.types import State


class VehicleCamera:
    def __init__(
        self,
        rate_hz: float = 30.0,
        port: int = 0,
        seed: int = 0,
        host_clock: Callable[[], float] | None = None,
        priority: int = 0,
    ) -> None:
        import numpy as np

        from vision.synthetic import SyntheticKinect
        from vision.transport import FrameServer

        self._np = np
        self.kinect: Any = SyntheticKinect(seed=seed)
        self.server: Any = FrameServer(port=port)
        self.port: int = int(self.server.port)
        self.period = 1.0 / rate_hz
        self.host_clock = host_clock
        self.priority = priority
        self.next_t = 0.0
        self.rendered = 0
        self.skipped = 0
        self._job: tuple[float, float, Any, Any] | None = None
        self._cv = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._work, name="sitl-camera", daemon=True)
        self._thread.start()

    def maybe_render(self, t: float, state: State) -> None:
        poll = getattr(self.server, "poll", None)  # older transports served requests here
        if poll is not None:
            poll()
        if t + 1e-9 < self.next_t:
            return
        self.next_t = max(self.next_t + self.period, t)
        stamp = self.host_clock() if self.host_clock is not None else t
        with self._cv:
            if self._job is not None:
                self.skipped += 1
            self._job = (t, stamp, self._np.array(state.p_L), self._np.array(state.v_L))
            self._cv.notify()

    def _work(self) -> None:
        if self.priority > 0:
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        while True:
            with self._cv:
                while self._job is None and not self._stop:
                    self._cv.wait(0.5)
                if self._stop:
                    return
                job = self._job
                self._job = None
            assert job is not None
            t, stamp, p, v = job
            try:
                frame = self.kinect.render(t, p, v)
                if stamp != t:
                    frame = type(frame)(
                        stamp, frame.seq, frame.colour_bgr, frame.depth_mm, frame.registered
                    )
                self.server.publish(frame)
                self.rendered += 1
            except Exception:  # never take the vehicle down with the camera
                self.skipped += 1

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=2.0)
        self.server.close()
