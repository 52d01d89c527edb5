"""Live Kinect v2 through pylibfreenect2 (optional extra: ``pip install -e '.[kinect]'``).

Frames carry the host's monotonic capture time (``time.monotonic()`` when libfreenect2 handed
them over, minus ``latency_s``, the device's typical colour pipeline delay). Depth is the raw
512x424 image in mm (not registered); pass ``register=True`` for colour-aligned depth through
libfreenect2's own registration.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from vision.frames import Frame


class KinectUnavailable(RuntimeError):
    """pylibfreenect2 is not installed, or no Kinect v2 is connected."""


def _import_freenect2() -> Any:
    try:
        import pylibfreenect2
    except ImportError as exc:
        raise KinectUnavailable(
            "LiveKinect needs pylibfreenect2 and libfreenect2 (pip install -e '.[kinect]'; "
            "libfreenect2 itself from your distribution or source). Use SyntheticKinect or "
            "RecordedFrames without the device."
        ) from exc
    return pylibfreenect2


class LiveKinect:
    """Frame source over a real Kinect v2."""

    def __init__(self, serial: str | None = None, register: bool = False,
                 latency_s: float = 0.02) -> None:
        fn2 = _import_freenect2()
        self._fn2 = fn2
        self._fn = fn2.Freenect2()
        if self._fn.enumerateDevices() == 0:
            raise KinectUnavailable("no Kinect v2 found (check USB 3 and permissions)")
        serial = serial or self._fn.getDeviceSerialNumber(0)
        try:
            pipeline = fn2.OpenGLPacketPipeline()
        except Exception:  # no OpenGL: CPU pipeline
            pipeline = fn2.CpuPacketPipeline()
        self._dev = self._fn.openDevice(serial, pipeline=pipeline)
        if self._dev is None:
            raise KinectUnavailable(f"cannot open the Kinect v2 {serial}")
        types = fn2.FrameType.Color | fn2.FrameType.Depth
        self._listener = fn2.SyncMultiFrameListener(types)
        self._dev.setColorFrameListener(self._listener)
        self._dev.setIrAndDepthFrameListener(self._listener)
        self._dev.start()
        self._register = register
        self._reg = (
            fn2.Registration(self._dev.getIrCameraParams(), self._dev.getColorCameraParams())
            if register else None
        )
        self._frames = fn2.FrameMap()
        self._latency = latency_s
        self._seq = 0

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        fn2 = self._fn2
        if not self._listener.waitForNewFrame(self._frames, int(timeout_s * 1000)):
            return None
        t = time.monotonic() - self._latency
        try:
            colour = self._frames["color"].asarray()[:, :, :3].copy()  # BGRX -> BGR
            depth_f = self._frames["depth"].asarray(np.float32)
            if self._reg is not None:
                undist = fn2.Frame(512, 424, 4)
                reg = fn2.Frame(512, 424, 4)
                big = fn2.Frame(1920, 1082, 4)
                self._reg.apply(self._frames["color"], self._frames["depth"], undist, reg,
                                bigdepth=big)
                depth_f = big.asarray(np.float32)[1:-1, :]
            depth = np.nan_to_num(depth_f, nan=0.0, posinf=0.0).clip(0, 65535).astype(np.uint16)
        finally:
            self._listener.release(self._frames)
        colour = np.ascontiguousarray(colour[:, ::-1])  # libfreenect2 images are mirrored
        depth = np.ascontiguousarray(depth[:, ::-1])
        frame = Frame(t, self._seq, colour, depth, self._register)
        self._seq += 1
        return frame

    def close(self) -> None:
        try:
            self._dev.stop()
            self._dev.close()
        except Exception:
            pass
