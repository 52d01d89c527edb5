"""How a restarted service knows it is a restart: a flight marker in the log directory.

The service writes ``LOG_DIR/.in-flight-<vehicle_id>.json`` just before it arms and removes it
when the flight ends with the vehicle disarmed. A service that starts and finds it is a restart
after a flight that did not end cleanly (a crash, SIGKILL, the companion's power): it must not
arm and fly the mission again on its own. The operator inspects the vehicle and removes the
file. systemd's ``NRESTARTS`` (the unit's restart count) is reported with it.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path


class FlightMarker:
    def __init__(self, log_dir: Path, vehicle_id: str, enabled: bool = True) -> None:
        self.path = Path(log_dir) / f".in-flight-{vehicle_id}.json"
        self.enabled = enabled
        self.written = False

    def found(self) -> str | None:
        """Why this start is a restart after an unfinished flight, or None."""
        if not self.enabled:
            return None
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        except OSError as exc:
            return f"flight marker {self.path} unreadable ({exc})"
        try:
            d = json.loads(text)
            who = f"pid {d.get('pid')}, log {d.get('log')}, armed at {d.get('utc')}"
        except (ValueError, AttributeError):
            who = "unreadable contents"
        restarts = os.environ.get("NRESTARTS")
        by = f"; systemd restart {restarts}" if restarts else ""
        return (
            f"restart after a flight that did not end cleanly ({who}{by}): inspect the vehicle, "
            f"then remove {self.path} to fly again"
        )

    def write(self, log: Path | None) -> None:
        """Best effort: a marker that cannot be written is said in the events, not fatal."""
        if not self.enabled:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        d = {
            "pid": os.getpid(),
            "log": str(log) if log is not None else None,
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(d))
        os.replace(tmp, self.path)
        self.written = True

    def clear(self) -> None:
        if self.written:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            self.written = False
