"""Recorded frames: a folder of colour PNGs, 16-bit depth PNGs and an index with timestamps.

Layout::

    DIR/index.csv         seq,t_s,colour,depth,registered   (one line per frame, header first)
    DIR/colour_000000.png 8-bit BGR
    DIR/depth_000000.png  16-bit depth in mm (0 = no reading)

:class:`FrameRecorder` writes it, :class:`RecordedFrames` reads it back as a frame source.
"""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

from vision.frames import Closing, Frame, FrameError

INDEX = "index.csv"
FIELDS = ["seq", "t_s", "colour", "depth", "registered"]


class FrameRecorder(Closing):
    """Writes frames to ``folder`` in the recorded format (creates it)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._index = (self.folder / INDEX).open("w", newline="")
        self._csv = csv.writer(self._index)
        self._csv.writerow(FIELDS)
        self.count = 0

    def write(self, frame: Frame) -> None:
        if frame.depth_mm.dtype != np.uint16:
            raise FrameError(f"recorder: depth must be uint16 mm, got {frame.depth_mm.dtype}")
        c_name = f"colour_{self.count:06d}.png"
        d_name = f"depth_{self.count:06d}.png"
        # fast PNG compression: recording must keep up with 30 Hz
        if not cv2.imwrite(str(self.folder / c_name), frame.colour_bgr,
                           [cv2.IMWRITE_PNG_COMPRESSION, 1]):
            raise OSError(f"recorder: cannot write {self.folder / c_name}")
        if not cv2.imwrite(str(self.folder / d_name), frame.depth_mm,
                           [cv2.IMWRITE_PNG_COMPRESSION, 1]):
            raise OSError(f"recorder: cannot write {self.folder / d_name}")
        self._csv.writerow([frame.seq, repr(float(frame.t)), c_name, d_name,
                            int(frame.registered)])
        self._index.flush()
        self.count += 1

    def close(self) -> None:
        self._index.close()


class RecordedFrames:
    """Frame source over a recorded folder; ``read`` returns None after the last frame.

    A missing or unreadable image raises :class:`FrameError` naming the file and line.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        index = self.folder / INDEX
        if not index.is_file():
            raise FrameError(f"{self.folder}: no {INDEX} (not a recorded-frames folder)")
        with index.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        self._rows = rows
        for i, row in enumerate(rows, start=2):
            missing = [k for k in FIELDS if not row.get(k)]
            if missing:
                raise FrameError(f"{index}:{i}: missing {', '.join(missing)}")
        self._i = 0

    def __len__(self) -> int:
        return len(self._rows)

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        if self._i >= len(self._rows):
            return None
        row = self._rows[self._i]
        line = self._i + 2
        self._i += 1
        c_path, d_path = self.folder / row["colour"], self.folder / row["depth"]
        colour = cv2.imread(str(c_path), cv2.IMREAD_COLOR)
        depth = cv2.imread(str(d_path), cv2.IMREAD_UNCHANGED)
        if colour is None:
            raise FrameError(f"{self.folder / INDEX}:{line}: cannot read {c_path}")
        if depth is None:
            raise FrameError(f"{self.folder / INDEX}:{line}: cannot read {d_path}")
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise FrameError(f"{d_path}: depth must be a 16-bit single-channel PNG")
        try:
            t = float(row["t_s"])
            seq = int(row["seq"])
        except ValueError as exc:
            raise FrameError(f"{self.folder / INDEX}:{line}: {exc}") from exc
        return Frame(t, seq, colour, depth, bool(int(row["registered"])))

    def close(self) -> None:
        return None
