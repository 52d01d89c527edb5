"""Test tiers, by directory and marker, so a change can run the tier it touches first.

- ``unit``: pure code (maths, config, codecs, in-process simulation): no socket, no child
  process. ``pytest -m unit`` (``make test-unit``) runs in well under two minutes.
- ``integration``: real sockets, processes, Zenoh sessions or MAVLink on loopback.
- ``sitl`` (``sitl_tests/`` and marked tests): flights of the service or of MAVSDK against the
  simulated vehicle. ``browser``: headless Chromium.

A module's tier follows from what it imports (a test module that opens a socket or starts a
process imports the module that does), unless it is marked by hand.

``pytest -n auto`` (``make test``) runs the tests in pytest-xdist workers, each on a private
loopback of its own (tests/support/netns.py), where this machine lets a process enter one.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from tests.support import netns, workers

if TYPE_CHECKING:
    from tests.support.lockstep import Sitl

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
    if os.environ.get("PYTEST_XDIST_WORKER"):
        items[:] = _spread(items)


def _spread(items: list[pytest.Item]) -> list[pytest.Item]:
    """The flights and browser tests spread evenly through the run: xdist hands each worker
    runs of neighbouring tests, and a run of flights on one worker while another has only
    CPU-bound tests leaves real time unused on one and a core short on the other."""
    long = [i for i in items if i.get_closest_marker("sitl") or i.get_closest_marker("browser")]
    if not long:
        return items
    is_long = set(long)
    short = [i for i in items if i not in is_long]
    out: list[pytest.Item] = []
    every = len(short) / len(long)
    for k, item in enumerate(long):  # a flight, then its share of the short tests
        out.append(item)
        out += short[round(k * every) : round((k + 1) * every)]
    return out


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: workers only where each can have a loopback of its own, and never against a
    real PX4 (it listens on the host's network)."""
    if os.environ.get("OFFBOARD_PX4_SITL_URL") or not netns.available():
        return 0
    return int(os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS", workers.WORKERS))


def pytest_configure(config: pytest.Config) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER"):
        netns.enter_private_loopback()  # before collection: no socket or thread exists yet


@pytest.fixture(autouse=True)
def _flight_slot(request: pytest.FixtureRequest) -> Iterator[None]:
    """In a worker, a flight waits for one of the flight slots (tests/support/workers.py)."""
    if not os.environ.get("PYTEST_XDIST_WORKER") or not request.node.get_closest_marker("sitl"):
        yield
        return
    with workers.flight_slot():
        yield


@pytest.fixture
def sitl(request: pytest.FixtureRequest) -> Iterator[Sitl]:
    """A lockstep simulated vehicle and its pilot (tests/support/lockstep.py) on instance 20,
    or on the instance the ``indirect`` parameter names."""
    from tests.support.lockstep import Sitl

    with Sitl(getattr(request, "param", 20)) as s:
        yield s


def pytest_sessionfinish(session: pytest.Session) -> None:
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller: its workers' lock files
        workers.remove_slots(str(os.getpid()))
