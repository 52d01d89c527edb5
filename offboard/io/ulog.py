"""PX4 ULogs (``*.ulg``, or ``*.ulg.xz``) read with pyulog into plain numpy arrays.

The adapter only reads: each topic becomes a :class:`Topic` (field name -> array, times in
seconds of PX4's boot clock, the clock of ``timestamp``), plus the parameters and the logged text
messages. Frames are PX4's (local NED, body FRD); the conversion to the lab frame belongs to the
callers through ``offboard.core.frames``.
"""

from __future__ import annotations

import io
import lzma
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class UlogError(ValueError):
    """A ULog that cannot be read, or lacks a topic or field a command needs (names which)."""


@dataclass(frozen=True, slots=True)
class Topic:
    """One logged topic (one multi-instance): ``t`` (s, PX4 boot clock) and its fields."""

    name: str
    t: FloatArray
    fields: dict[str, FloatArray]

    def get(self, key: str) -> FloatArray:
        if key not in self.fields:
            raise UlogError(f"topic {self.name} has no field {key!r}")
        return self.fields[key]

    def vec(self, fmt: str, n: int) -> FloatArray:
        """Columns ``fmt.format(i)`` for i < n as an (len, n) array, e.g. ``'xyz[{}]'``."""
        return np.column_stack([self.get(fmt.format(i)) for i in range(n)])

    def t_sample(self) -> FloatArray:
        """``timestamp_sample`` (when the data was measured) if logged, else ``timestamp``."""
        ts = self.fields.get("timestamp_sample")
        return ts * 1e-6 if ts is not None else self.t


@dataclass(frozen=True, slots=True)
class Ulog:
    path: Path
    topics: dict[str, Topic]
    parameters: dict[str, float]
    messages: list[tuple[float, str]] = field(default_factory=list)  # (t s, text)

    def topic(self, name: str) -> Topic:
        if name not in self.topics:
            raise UlogError(f"{self.path}: topic {name} is not in the log")
        return self.topics[name]

    def has(self, name: str) -> bool:
        return name in self.topics

    def param(self, name: str) -> float:
        if name not in self.parameters:
            raise UlogError(f"{self.path}: parameter {name} is not in the log")
        return self.parameters[name]


def is_ulog_path(path: str | Path) -> bool:
    name = str(path).lower()
    return name.endswith(".ulg") or name.endswith(".ulg.xz")


def read_ulog(path: str | Path, topics: Iterable[str] | None = None) -> Ulog:
    """Parse a ULog (``.ulg`` or xz-compressed ``.ulg.xz``), keeping only ``topics`` if given.

    Raises UlogError naming the file on an unreadable or corrupt log.
    """
    from pyulog import ULog  # imported here: only the ULog commands need pyulog

    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise UlogError(f"{p}: cannot open: {exc.strerror}") from exc
    if p.name.lower().endswith(".xz"):
        try:
            raw = lzma.decompress(raw)
        except lzma.LZMAError as exc:
            raise UlogError(f"{p}: not an xz file ({exc})") from exc
    try:
        u = ULog(io.BytesIO(raw), list(topics) if topics is not None else None)
    except Exception as exc:  # pyulog raises bare exceptions of several kinds on bad input
        raise UlogError(f"{p}: not a readable ULog ({type(exc).__name__}: {exc})") from exc
    out: dict[str, Topic] = {}
    for d in u.data_list:
        if d.multi_id != 0 or "timestamp" not in d.data:
            continue
        t = np.asarray(d.data["timestamp"], dtype=np.float64) * 1e-6
        fields = {k: np.asarray(v, dtype=np.float64) for k, v in d.data.items() if k != "timestamp"}
        order = np.argsort(t, kind="stable")
        out[d.name] = Topic(d.name, t[order], {k: v[order] for k, v in fields.items()})
    params = {k: float(v) for k, v in u.initial_parameters.items()}
    msgs = [(m.timestamp * 1e-6, str(m.message)) for m in u.logged_messages]
    return Ulog(p, out, params, msgs)
