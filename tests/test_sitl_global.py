"""The simulated vehicle's global position as PX4's: the default (PX4 SITL, GPS) boots with a
global position and a home at PX4 SITL's origin; the indoor vehicle (external vision fused, no
GPS) has a local position once vision arrives and a global one only after
SET_GPS_GLOBAL_ORIGIN, with SYS_STATUS saying so (what MAVSDK's health reads). The mission
protocol. Lockstep over real UDP;
instances 43-44."""

from __future__ import annotations

import math

import pytest

from offboard.core import frames
from offboard.core.geo import PX4_SITL_ORIGIN
from offboard.io.px4 import SENSOR_PREARM_CHECK, MavCmd, MavResult
from offboard.sim.vehicle import VehicleConfig, start_vehicle
from offboard.sim.vehicle.mavlink import EndpointConfig
from offboard.sim.vehicle.mavlink.global_position import SENSOR_GPS, SENSOR_VISION_POSITION
from tests.support.pilot import PymavlinkPilot

MSG_HOME_POSITION = 242


def _mavsdk_health(sys_status: object) -> dict[str, bool]:
    """MAVSDK's reading of SYS_STATUS (telemetry_impl.cpp, process_sys_status)."""
    present = int(sys_status.onboard_control_sensors_present)  # type: ignore[attr-defined]
    health = int(sys_status.onboard_control_sensors_health)  # type: ignore[attr-defined]
    gps = bool(present & SENSOR_GPS and health & SENSOR_GPS)
    vision = bool(present & SENSOR_VISION_POSITION and health & SENSOR_VISION_POSITION)
    return {"global": gps, "local": gps or vision, "armable": bool(health & SENSOR_PREARM_CHECK)}


def test_default_vehicle_boots_like_px4_sitl_with_a_gps_a_global_position_and_a_home() -> None:
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=43, gcs_port=0), lockstep=True)
    v = h.vehicle
    p = PymavlinkPilot(14583, advance=h.advance, clock=lambda: v.t)
    try:
        assert p.wait(lambda: {"SYS_STATUS", "GLOBAL_POSITION_INT", "GPS_RAW_INT",
                               "HOME_POSITION"} <= set(p.latest), 3.0)
        assert _mavsdk_health(p.latest["SYS_STATUS"]) == {
            "global": True, "local": True, "armable": True}
        g = p.latest["GLOBAL_POSITION_INT"]
        assert g.lat * 1e-7 == pytest.approx(PX4_SITL_ORIGIN.lat_deg, abs=1e-6)
        assert g.lon * 1e-7 == pytest.approx(PX4_SITL_ORIGIN.lon_deg, abs=1e-6)
        assert abs(g.relative_alt) < 50  # mm: on the ground at home
        hp = p.latest["HOME_POSITION"]
        assert hp.latitude * 1e-7 == pytest.approx(PX4_SITL_ORIGIN.lat_deg, abs=1e-6)
        assert p.latest["GPS_RAW_INT"].fix_type == 3
    finally:
        p.close()
        h.stop()


def test_indoor_vehicle_has_no_gps_a_local_position_with_vision_and_a_global_one_after_origin(
) -> None:
    cfg = VehicleConfig(param_overrides={"EKF2_EV_CTRL": 3})
    h = start_vehicle(cfg, EndpointConfig(instance=44, gcs_port=0), lockstep=True)
    v = h.vehicle
    p = PymavlinkPilot(14584, advance=h.advance, clock=lambda: v.t)
    try:
        assert p.wait(lambda: "SYS_STATUS" in p.latest, 2.0)
        p.wait(lambda: False, 1.0)
        st = p.latest["SYS_STATUS"]
        assert not st.onboard_control_sensors_present & SENSOR_GPS
        assert _mavsdk_health(st) == {"global": False, "local": False, "armable": False}
        assert "GLOBAL_POSITION_INT" not in p.latest and "GPS_RAW_INT" not in p.latest
        assert p.command(MavCmd.REQUEST_MESSAGE, MSG_HOME_POSITION) == MavResult.DENIED
        assert p.arm() == MavResult.TEMPORARILY_REJECTED

        def vision(seconds: float) -> None:
            for _ in range(int(seconds * 30)):
                pn = frames.lab_to_ned(v.true_state.p_L)
                p.conn.mav.vision_position_estimate_send(
                    int(v.t * 1e6), pn[0], pn[1], pn[2], 0.0, 0.0, 0.0, [0.0001] + [0.0] * 20
                )
                p.step(1.0 / 30.0)

        vision(1.5)
        # local position from vision; still no GPS, so MAVSDK's global position is not ok, and
        # Hold (AUTO.LOITER) needs a global position: not armable, as PX4 without GPS
        assert _mavsdk_health(p.latest["SYS_STATUS"]) == {
            "global": False, "local": True, "armable": False}
        assert p.command(MavCmd.REQUEST_MESSAGE, MSG_HOME_POSITION) == MavResult.ACCEPTED
        assert "GLOBAL_POSITION_INT" not in p.latest
        assert p.arm() == MavResult.TEMPORARILY_REJECTED
        # the origin is honoured: a global position at it, armable in Hold, still no GPS
        p.conn.mav.set_gps_global_origin_send(p.target_system, 515000000, -1000000, 35000)
        assert p.wait(lambda: "GPS_GLOBAL_ORIGIN" in p.latest, 1.0)
        vision(1.0)
        g = p.latest["GLOBAL_POSITION_INT"]
        assert g.lat == pytest.approx(515000000, abs=20) and g.lon == pytest.approx(-1000000,
                                                                                    abs=20)
        assert abs(g.alt - 35000) < 100
        assert _mavsdk_health(p.latest["SYS_STATUS"]) == {
            "global": False, "local": True, "armable": True}
        assert p.arm() == MavResult.ACCEPTED
    finally:
        p.close()
        h.stop()


def test_mission_upload_is_acknowledged_read_back_and_an_unflyable_one_refused() -> None:
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=43, gcs_port=0), lockstep=True)
    v = h.vehicle
    p = PymavlinkPilot(14583, advance=h.advance, clock=lambda: v.t)
    mav = p.conn.mav
    try:
        assert p.wait_heartbeat(2.0) is not None

        def upload(items: list[tuple[int, int, int, int, float]]) -> int:
            p.latest.pop("MISSION_ACK", None)
            mav.mission_count_send(p.target_system, 1, len(items), 0)
            sent: set[int] = set()
            while True:
                if not p.wait(lambda: "MISSION_REQUEST_INT" in p.latest or "MISSION_ACK"
                              in p.latest, 2.0):
                    return -1
                if "MISSION_ACK" in p.latest:
                    return int(p.latest["MISSION_ACK"].type)
                seq = p.latest.pop("MISSION_REQUEST_INT").seq
                cmd, frame, lat, lon, alt = items[seq]
                mav.mission_item_int_send(p.target_system, 1, seq, frame, cmd, int(seq == 0), 1,
                                          0, 1.0, 0, math.nan, lat, lon, alt, 0)
                sent.add(seq)

        lat0 = int(PX4_SITL_ORIGIN.lat_deg * 1e7)
        lon0 = int(PX4_SITL_ORIGIN.lon_deg * 1e7)
        assert upload([(16, 6, lat0 + 300, lon0, 2.0), (16, 6, lat0 + 300, lon0 + 300, 2.0)]) == 0
        assert len(v.mission.items) == 2 and v.mission.items[1].y == lon0 + 300
        p.latest.pop("MISSION_COUNT", None)
        mav.mission_request_list_send(p.target_system, 1, 0)
        assert p.wait(lambda: "MISSION_COUNT" in p.latest, 1.0)
        assert p.latest["MISSION_COUNT"].count == 2
        assert p.latest["MISSION_CURRENT"].total == 2
        # an item in a local frame is not flyable here: refused, the old mission stays
        assert upload([(16, 1, 0, 0, 2.0)]) == 1
        assert len(v.mission.items) == 2
    finally:
        p.close()
        h.stop()
