"""Running the detector off the control loop: a worker thread and a latest-value holder.

::

    worker = VisionWorker(source, tracker, predictor=None)   # source: any FrameSource
    worker.start()
    fix = worker.latest.get()         # newest VisionFix or None, never blocks
    worker.stop()

The worker reads frames, detects the marker and publishes a :class:`VisionFix` (capture time,
lab position, ok flag) into ``latest`` (a :class:`Latest`), which the flight service polls each
tick and feeds to the estimator with ``update_position(fix.t_capture, fix.p_L)``. A bad frame or a
detector error counts as a miss; the thread never dies on one (it records the last error).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from vision.detect import Detection, MarkerTracker
from vision.frames import FrameError, FrameSource

T = TypeVar("T")


class Latest(Generic[T]):
    """Thread-safe holder of the newest value with a sequence number (no queue, no backlog)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._value: T | None = None
        self._seq = 0

    def put(self, value: T) -> None:
        with self._cond:
            self._value = value
            self._seq += 1
            self._cond.notify_all()

    def get(self) -> T | None:
        with self._lock:
            return self._value

    def get_with_seq(self) -> tuple[T | None, int]:
        with self._lock:
            return self._value, self._seq

    def wait_newer(self, seq: int, timeout_s: float) -> tuple[T | None, int]:
        """Block until a value newer than seq arrives (or the timeout)."""
        with self._cond:
            self._cond.wait_for(lambda: self._seq > seq, timeout_s)
            return self._value, self._seq


@dataclass(frozen=True, slots=True)
class VisionFix:
    """One processed frame. t_capture: the frame's capture time (source clock); p_L: the
    marker's lab position (m) when ok; processed_at: time.monotonic() when done."""

    t_capture: float
    seq: int
    ok: bool
    p_L: tuple[float, float, float] | None
    reason: str
    processed_at: float
    detection: Detection | None = None


class VisionWorker:
    """A daemon thread: source -> tracker -> ``latest``."""

    def __init__(
        self,
        source: FrameSource,
        tracker: MarkerTracker,
        predictor: Callable[[float], np.ndarray | None] | None = None,
        on_fix: Callable[[VisionFix], None] | None = None,
    ) -> None:
        self.source = source
        self.tracker = tracker
        self.predictor = predictor
        self.on_fix = on_fix
        self.latest: Latest[VisionFix] = Latest()
        self.frames = 0
        self.detections = 0
        self.last_error = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("VisionWorker already started")
        self._thread = threading.Thread(target=self._run, name="vision-worker", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.source.read(0.2)
            except FrameError as exc:
                self.last_error = str(exc)
                continue
            except Exception as exc:  # a broken source: record and keep the thread alive
                self.last_error = f"source: {exc}"
                time.sleep(0.05)
                continue
            if frame is None:
                continue
            self.frames += 1
            pred = None
            if self.predictor is not None:
                try:
                    pred = self.predictor(frame.t)
                except Exception as exc:
                    self.last_error = f"predictor: {exc}"
            try:
                det = self.tracker.process(frame, pred)
            except Exception as exc:
                self.last_error = f"detector: {exc}"
                det = Detection(frame.t, frame.seq, False, f"detector error: {exc}")
            if det.ok:
                self.detections += 1
            fix = VisionFix(det.t, det.seq, det.ok, det.p_L, det.reason, time.monotonic(), det)
            self.latest.put(fix)
            if self.on_fix is not None:
                try:
                    self.on_fix(fix)
                except Exception as exc:
                    self.last_error = f"on_fix: {exc}"
