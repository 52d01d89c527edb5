"""Frames and the frame-source interface shared by synthetic, recorded and live Kinects."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Self

import numpy as np


class Closing:
    """``with`` support for a class with ``close()``."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FrameError(ValueError):
    """A frame that cannot be used (empty, wrong size or type): the message says which part."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One RGB-D capture.

    t: capture time (s, the source's clock: the host clock or the sim time for synthetic
    frames).
    seq: frame counter of the source.
    colour_bgr: (H, W, 3) uint8, BGR as OpenCV.
    depth_mm: (h, w) uint16 optical z in mm, 0 = no reading. In the depth camera's image
    (512x424 on a Kinect v2) unless ``registered``: then it is aligned to the colour image.
    """

    t: float
    seq: int
    colour_bgr: np.ndarray
    depth_mm: np.ndarray
    registered: bool = False


def check_frame(
    frame: Frame, colour_shape: tuple[int, int], depth_shape: tuple[int, int]
) -> None:
    """Raise FrameError unless the frame has the expected (height, width) shapes and types."""
    c, d = frame.colour_bgr, frame.depth_mm
    if not isinstance(c, np.ndarray) or c.size == 0:
        raise FrameError(f"frame {frame.seq}: empty colour image")
    if not isinstance(d, np.ndarray) or d.size == 0:
        raise FrameError(f"frame {frame.seq}: empty depth image")
    if c.ndim != 3 or c.shape[2] != 3 or c.dtype != np.uint8:
        raise FrameError(
            f"frame {frame.seq}: colour must be HxWx3 uint8, got {c.shape} {c.dtype}"
        )
    if c.shape[:2] != colour_shape:
        raise FrameError(f"frame {frame.seq}: colour is {c.shape[:2]}, expected {colour_shape}")
    want_d = colour_shape if frame.registered else depth_shape
    if d.ndim != 2 or d.shape != want_d:
        raise FrameError(f"frame {frame.seq}: depth is {d.shape}, expected {want_d}")
    if d.dtype != np.uint16:
        raise FrameError(f"frame {frame.seq}: depth must be uint16 mm, got {d.dtype}")
    if not np.isfinite(frame.t):
        raise FrameError(f"frame {frame.seq}: non-finite capture time")


class FrameSource(Protocol):
    """Anything that yields frames. ``read`` returns None at the end (recordings) or on timeout."""

    def read(self, timeout_s: float = 1.0) -> Frame | None: ...

    def close(self) -> None: ...
