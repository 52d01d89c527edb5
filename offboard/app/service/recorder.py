"""The flight's record: its events (kept for the result, written to the flight log, published
as telemetry) and the flight log's records, queued to a writer thread (nothing blocking on the
loop's thread)."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from offboard.config.service import ServiceConfig
from offboard.io.flightlog import QueuedFlightLog

log = logging.getLogger("offboard.service")


class Recorder:
    """``event`` and ``write`` from the loop; ``open`` before the flight, ``close`` after."""

    def __init__(self, clock: Callable[[], float], telemetry: Any = None) -> None:
        self.clock = clock
        self.telemetry = telemetry
        self.events: list[tuple[float, str, str]] = []
        self.writer: QueuedFlightLog | None = None

    @property
    def logging(self) -> bool:
        """A flight log is open (records are worth building)."""
        return self.writer is not None

    def event(self, name: str, detail: str = "", level: str = "info") -> None:
        t = self.clock()
        self.events.append((t, name, detail))
        log.info("event %s: %s", name, detail)
        # flushed: an event survives a crash, and whoever watches the log sees it at once
        self.write({"type": "event", "t": t, "name": name, "detail": detail}, True)
        if self.telemetry is not None:
            with contextlib.suppress(Exception):
                self.telemetry.event(name, detail, level=level)

    def write(self, rec: Mapping[str, Any], flush: bool = False) -> None:
        if self.writer is not None:
            self.writer.write(rec, flush)

    def open(self, path: Path | None, cfg: ServiceConfig) -> None:
        """The flight log at ``path`` (None: no log), its header describing ``cfg``."""
        if path is None:
            return
        from offboard.config.gains import gains_to_dict

        # encoding and writing on a thread of its own: nothing blocking on the loop's thread
        self.writer = QueuedFlightLog(
            path,
            {
                "source": "service",
                "vehicle": dataclasses.asdict(cfg.vehicle),
                "controller": cfg.controller,
                "observer": cfg.observer,
                "gains": gains_to_dict(cfg.gains),
                "safety": dataclasses.asdict(cfg.safety),
                "rate_hz": cfg.rate_hz,
                "mission": cfg.mission.name,
                "config": str(cfg.path),
                "link": cfg.link.url,
            },
            priority=max(cfg.realtime_priority - 20, 1) if cfg.realtime_priority > 0 else 0,
        )

    def close(self) -> None:
        """Close the log (fixes still queued are not logged); a dropped record is an event."""
        if self.writer is None:
            return
        writer, self.writer = self.writer, None
        writer.close()
        if writer.dropped:
            self.event("log-dropped", f"{writer.dropped} flight-log records dropped", "warning")
