"""`offboard demo` with its dashboard open in a real headless Chromium, `offboard ground --web`
on the telemetry and a CPU-bound job on one core (fixed Zenoh port 7457: run isolated): the
simulated vehicle's physics and camera keep their priority, the mission completes, and the
health row shows a finite loop jitter p99 from its first health sample to the end."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from tests.watched_demo import CHROMIUM, DRIVER, watched_demo

pytestmark = [
    pytest.mark.browser,
    pytest.mark.sitl,
    pytest.mark.timeout(600),
    pytest.mark.skipif(
        CHROMIUM is None or DRIVER is None,
        reason="needs Debian's chromium and chromium-driver (make sysdeps installs them)",
    ),
]


def _finite(cell: str | None) -> bool:
    try:
        return math.isfinite(float(cell or "nan"))
    except ValueError:
        return False


def test_the_demo_completes_watched_in_a_browser_beside_a_cpu_bound_job(tmp_path: Path) -> None:
    res = watched_demo(tmp_path / "demo")
    page = res["page"]
    detail = f"{res.get('reason')}; vehicle {res.get('vehicle_stats')}"
    assert res["mission_completed"], detail
    assert res["landed"], detail
    assert res["pos_rms_m"]["norm"] <= 0.06, detail
    cells = [j for _mode, j in page["jitter_cells"]]
    first = next((i for i, c in enumerate(cells) if _finite(c)), None)
    assert first is not None, f"the page never showed a jitter p99: {cells[:20]}"
    shown = cells[first:]
    assert all(_finite(c) for c in shown), [c for c in shown if not _finite(c)][:10]
    # the page was read all through the flight: over the circle (40 s) and the landing, never
    # more than 5 s between two reads (a browser on a loaded machine answers in 0.5-3 s)
    read = page["read_s"][first:]
    assert read[-1] - read[0] >= 40.0, (read[-1] - read[0], len(read))
    gaps = [b - a for a, b in itertools.pairwise(read)]
    assert max(gaps) <= 5.0, (max(gaps), page["slow"])
    assert page["screenshot"] is not None
    assert Path(page["screenshot"]).stat().st_size > 10_000
