"""The virtual Kinect of the simulated vehicle (``--camera``): renders what the synthetic Kinect
(``vision.synthetic``) sees of the marker at the vehicle's TRUE pose and serves the frames, with
their capture time (simulation time), through the loopback frame transport (``vision.transport``).

Rendering runs in a worker thread fed with the newest pose only, so a slow render never slows
the vehicle's loop: frames that cannot be rendered in time are skipped (``skipped`` counts them).
"""

from __future__ import annotations

import threading
from typing import Any

from offboard.core.types import State


class VehicleCamera:
    def __init__(self, rate_hz: float = 30.0, port: int = 0, seed: int = 0) -> None:
        import numpy as np

        from vision.synthetic import SyntheticKinect
        from vision.transport import FrameServer

        self._np = np
        self.kinect: Any = SyntheticKinect(seed=seed)
        self.server: Any = FrameServer(port=port)
        self.port: int = int(self.server.port)
        self.period = 1.0 / rate_hz
        self.next_t = 0.0
        self.rendered = 0
        self.skipped = 0
        self._job: tuple[float, Any, Any] | None = None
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
        with self._cv:
            if self._job is not None:
                self.skipped += 1
            self._job = (t, self._np.array(state.p_L), self._np.array(state.v_L))
            self._cv.notify()

    def _work(self) -> None:
        while True:
            with self._cv:
                while self._job is None and not self._stop:
                    self._cv.wait(0.5)
                if self._stop:
                    return
                job = self._job
                self._job = None
            assert job is not None
            t, p, v = job
            try:
                frame = self.kinect.render(t, p, v)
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
