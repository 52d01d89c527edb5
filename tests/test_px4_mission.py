"""The pure pieces behind the simulated vehicle's global position and missions: PX4's local <->
global projection and the mission executor (what AUTO.MISSION flies for each item)."""

from __future__ import annotations

import pytest

from offboard.core.geo import GeoOrigin, to_global, to_local
from offboard.core.px4_mission import NAV_WAYPOINT, STATE_ACTIVE, STATE_COMPLETE, Item, Mission


def test_projection_round_trips_and_matches_a_degree_of_latitude() -> None:
    o = GeoOrigin(47.397742, 8.545594, 488.0)
    lat, lon, alt = to_global(o, 111.195, 0.0, -2.0)
    assert lat - o.lat_deg == pytest.approx(0.001, rel=1e-3) and lon == pytest.approx(o.lon_deg)
    assert alt == pytest.approx(490.0)
    for ned in [(3.0, -4.0, 1.0), (-250.0, 120.0, -30.0), (0.0, 0.0, 0.0)]:
        back = to_local(o, *to_global(o, *ned))
        assert back == pytest.approx(ned, abs=1e-6)


def test_mission_executor_climbs_first_goes_through_the_items_and_completes() -> None:
    o = GeoOrigin(47.0, 8.0, 400.0)
    la, lo, _a = to_global(o, 5.0, 0.0, 0.0)  # 5 m north: lab (0, 5)
    m = Mission()
    m.set_items([Item(0, 6, NAV_WAYPOINT, 0.0, 1.0, x=round(la * 1e7), y=round(lo * 1e7),
                      z=2.0)])
    m.start(landed=True)
    assert m.state == STATE_ACTIVE
    tg = m.target(0.0, (0.0, 0.0, 0.0), o, (0.0, 0.0, 0.0), 5.0)
    assert tg.p == pytest.approx((0.0, 0.0, 2.0))  # vertical take-off to the item's height
    tg = m.target(1.0, (0.0, 0.0, 2.0), o, (0.0, 0.0, 0.0), 5.0)
    assert tg.p == pytest.approx((0.0, 5.0, 2.0), abs=0.02) and tg.action == "goto"  # 1e-7 deg
    tg = m.target(2.0, (0.0, 4.5, 2.0), o, (0.0, 0.0, 0.0), 5.0)  # inside the 1 m radius
    assert m.state == STATE_COMPLETE and m.drain_reached() == [0] and tg.action == "hold"
