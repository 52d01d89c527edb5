"""Test tiers, by directory and marker, so a change can run the tier it touches first.

- ``unit``: pure code (maths, config, codecs, in-process simulation): no socket, no child
  process. ``pytest -m unit`` (``make test-unit``) runs in well under two minutes.
- ``integration``: real sockets, processes, Zenoh sessions or MAVLink on loopback.
- ``sitl`` (``sitl_tests/`` and marked tests): flights of the service or of MAVSDK against the
  simulated vehicle. ``browser``: headless Chromium.

A module's tier follows from what it imports (a test module that opens a socket or starts a
process imports the module that does), unless it is marked by hand.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

_IO = re.compile(
    r"^\s*(?:from|import)\s+(?:socket|subprocess|asyncio|zenoh|pymavlink|mavsdk|multiprocessing|"
    r"selenium|ray|offboard\.io|offboard\.app|offboard\.sim\.vehicle|vision\.(?:transport|live)|"
    r"sitl_tests|tests\.waiting|tests\.support\.pilot)\b",
    re.MULTILINE,
)
_TIERS = ("unit", "integration", "sitl", "browser")
_cache: dict[Path, bool] = {}


def _does_io(path: Path) -> bool:
    if path not in _cache:
        _cache[path] = bool(_IO.search(path.read_text(encoding="utf-8")))
    return _cache[path]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if any(item.get_closest_marker(t) for t in _TIERS):
            continue
        path = Path(str(item.fspath))
        if "sitl_tests" in path.parts:
            item.add_marker(pytest.mark.sitl)
        elif _does_io(path):
            item.add_marker(pytest.mark.integration)
        else:
            item.add_marker(pytest.mark.unit)
