"""``offboard demo --vehicles 3``: three simulated vehicles and three flight services on loopback
(real MAVLink on UDP, real Zenoh sessions), ONE ground station with ``vehicle="all"`` that sees
all three and records them, and ``offboard plot`` turning the recording into figures.

Instances 61-63 (MAVLink ports 14601-14603, 14641-14643), Zenoh ports 7601-7603.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sitl_tests.harness import REAL_PX4, ROOT

pytestmark = [
    pytest.mark.sitl,
    # In `make soak`, not `make test`: on a 2-core machine of this kind, three vehicles, three
    # services at 100 Hz and the ground station at real time overrun the cores, and the
    # late-tick rule lands the vehicles (3 runs of 3 alone, the same before the service split).
    # It comes back when the service's CPU fits (docs/results/benchmarks.md).
    pytest.mark.slow,
    pytest.mark.skipif(REAL_PX4 is not None, reason="three simulated vehicles"),
    pytest.mark.skipif(os.environ.get("OFFBOARD_SKIP_ZENOH") == "1", reason="zenoh disabled"),
]


def test_three_vehicles_one_ground_station(tmp_path: Path) -> None:
    from offboard.app.demo_fleet import fly_fleet
    from offboard.app.ground.recorder import read_recording

    m = fly_fleet(3, tmp_path, instance0=61, zenoh_port0=7601, plot=False, period_s=6.0)

    ids = ["uav1", "uav2", "uav3"]
    assert m["vehicles"] == ids
    assert len(set(m["endpoints"])) == 3 and len(set(m["instances"])) == 3
    # the ONE ground station saw state from each of the three vehicles, none lost
    assert m["ground_vehicles"] == ids
    for vid in ids:
        seen = m["ground_seen"][vid]
        assert seen["received"].get("state", 0) > 300, (vid, seen)  # > 3 s of 100 Hz state
        assert seen["received"].get("setpoint", 0) > 0 and seen["received"].get("events", 0) > 0
    # every vehicle flew its own circle around its own pad and landed
    pads = m["pads"]
    for vid in ids:
        r = m["flights"][vid]
        assert r is not None, vid
        why = (vid, r.get("reason"), r.get("vehicle_stats"), r.get("overruns"))
        assert r["landed"] and r["mission_completed"], why
        assert r["pos_max_m"]["norm"] < 0.35, (vid, r["pos_max_m"])
    dists = [
        ((pads[i][0] - pads[j][0]) ** 2 + (pads[i][1] - pads[j][1]) ** 2) ** 0.5
        for i in range(3)
        for j in range(i + 1, 3)
    ]
    assert min(dists) > 0.8

    # the recording holds the three vehicles' streams ...
    rec = Path(m["recording"])
    vids = {rec_msg.message.vehicle_id for rec_msg in read_recording(rec)}
    assert vids == set(ids)
    # ... and `offboard plot` makes the figures of each
    out = tmp_path / "plots"
    proc = subprocess.run(
        [sys.executable, "-m", "offboard.app.cli", "plot", str(rec), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    pngs = sorted(p.name for p in out.glob("*.png"))
    for vid in ids:
        assert f"{vid}-track3d.png" in pngs and f"{vid}-errors.png" in pngs, pngs
    assert all(p.stat().st_size > 5000 for p in out.glob("*.png"))
