"""The SITL harness on the px4-sih realism profile: the service flies PX4's drifting EKF-like
estimate on SIH's vehicle, as on the recorded PX4 SIH flights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl_tests.harness import REAL_PX4, fly, make_service, run_config, vehicle
from sitl_tests.test_flights import tracking

pytestmark = pytest.mark.sitl
needs_sim = pytest.mark.skipif(REAL_PX4 is not None, reason="needs the simulated vehicle's truth")


@needs_sim
def test_hover_on_the_px4_sih_profile_tracks_its_own_drifting_estimate(tmp_path: Path) -> None:
    # the recorded flights' fence: the estimate wanders up to a metre from the truth
    cfg = run_config(
        tmp_path, "hover", 42, geofence_min_m=[-3.0, -3.0, -1.0], geofence_max_m=[3.0, 3.0, 3.0]
    )
    with vehicle(42, tmp_path, profile="px4-sih") as h:
        res = fly(make_service(cfg, tmp_path))
    assert h is not None
    assert res.ok and res.mission_completed and res.landed, res.reason
    rms, _mx = tracking(tmp_path / "hover.jsonl", "hover")
    assert rms < 0.2  # the service holds its own estimate (about 0.03 m on an idle machine)
    truth = h.trace()
    assert not truth[-1]["armed"] and abs(truth[-1]["p_L"][2]) < 0.05
    # and that estimate is not the truth: the profile's drift is there
    from offboard.io.flightlog import read_flight_log

    _meta, recs = read_flight_log(tmp_path / "hover.jsonl")
    est = [(r["t_px4"], r["state"]["p_L"]) for r in recs
           if r["type"] == "tick" and r.get("ctl") and "t_px4" in r]
    tt = np.array([t for t, _ in est])
    ez = np.array([p[2] for _, p in est])
    tz = np.interp(tt, [s["t"] for s in truth], [s["p_L"][2] for s in truth])
    assert float(np.sqrt(np.mean((ez - tz) ** 2))) > 0.05


@needs_sim
def test_hover_on_the_px4_sih_profile_flies_within_the_lab_fence(tmp_path: Path) -> None:
    # PX4's local z on the floor reads 0.2-0.3 m off after boot (baro, EKF2), as far as the lab
    # fence's floor is below it; the floor is judged against the ground the vehicle took off
    # from, so the hover flies inside the default (lab) fence on the drifting estimate
    cfg = run_config(tmp_path, "hover", 43)
    assert cfg.safety.geofence_min_L == (-1.0, -1.0, -0.2)  # the lab fence, not widened
    with vehicle(43, tmp_path, profile="px4-sih") as h:
        res = fly(make_service(cfg, tmp_path))
    assert h is not None
    assert res.ok and res.mission_completed and res.landed, res.reason
    truth = h.trace()
    assert not truth[-1]["armed"] and abs(truth[-1]["p_L"][2]) < 0.05
