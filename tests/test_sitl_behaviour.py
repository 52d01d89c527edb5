"""The simulated vehicle behaves toward a plain pymavlink client as PX4 v1.16.0 SITL does
(issue 5, DESIGN 5): one test per measured behaviour, over real UDP on loopback, the vehicle in
lockstep (simulated time advances only while the client waits, so no test depends on the
machine's speed). Instances 20-29 (ports 14560-14569 / 14600-14609)."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.core import frames
from offboard.io.px4 import (
    MAV_AUTOPILOT_PX4,
    MAV_TYPE_QUADROTOR,
    LandedState,
    MavCmd,
    MavResult,
    Px4Mode,
    decode_custom_mode,
)
from offboard.sim.vehicle import VehicleConfig
from tests.support.lockstep import LEVEL_NORTH, Sitl


def test_heartbeat_is_a_px4_quadrotor_booting_disarmed_in_auto_loiter_on_ground(sitl: Sitl) -> None:
    p = sitl.pilot
    assert p.wait(lambda: "EXTENDED_SYS_STATE" in p.latest, 1.0)
    hb = p.latest["HEARTBEAT"]
    assert hb.type == MAV_TYPE_QUADROTOR and hb.autopilot == MAV_AUTOPILOT_PX4
    assert decode_custom_mode(hb.custom_mode) == (4, 3)  # AUTO main mode, LOITER sub mode
    assert p.mode == "AUTO.LOITER" and not p.armed
    assert hb.base_mode & 1  # custom mode enabled
    assert p.landed_state == LandedState.ON_GROUND
    assert hb.get_srcSystem() == 21  # MAV_SYS_ID = 1 + instance


def test_takeoff_goes_auto_takeoff_then_loiter_at_the_takeoff_altitude(sitl: Sitl) -> None:
    p = sitl.pilot
    sitl.v.params.set("MIS_TAKEOFF_ALT", 1.0, persist=False)
    assert p.takeoff() == MavResult.ACCEPTED
    assert p.arm() == MavResult.ACCEPTED
    modes: list[str] = []
    landed: list[int] = []

    def record() -> bool:
        if not modes or modes[-1] != p.mode:
            modes.append(p.mode)
        if not landed or landed[-1] != p.landed_state:
            landed.append(p.landed_state)
        return p.mode == "AUTO.LOITER" and p.landed_state == LandedState.IN_AIR

    assert p.wait(record, 10.0)
    assert modes[0] == "AUTO.TAKEOFF" and modes[-1] == "AUTO.LOITER"
    assert LandedState.TAKEOFF in landed and landed[-1] == LandedState.IN_AIR
    p.wait(lambda: False, 2.0)
    z = p.latest["LOCAL_POSITION_NED"].z
    assert abs(-z - 1.0) < 0.1


@pytest.mark.parametrize("sitl", [21], indirect=True)
def test_offboard_accepted_when_disarmed_without_setpoints_but_arming_is_rejected(
    sitl: Sitl,
) -> None:
    p = sitl.pilot
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    assert p.wait(lambda: p.mode == "OFFBOARD", 0.5)
    assert p.arm() == MavResult.TEMPORARILY_REJECTED
    assert not p.armed


@pytest.mark.parametrize("sitl", [22], indirect=True)
def test_offboard_refused_when_armed_without_a_stream_and_the_mode_stays(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.TEMPORARILY_REJECTED
    p.wait(lambda: False, 0.2)
    assert p.mode == "AUTO.LOITER"


@pytest.mark.parametrize("sitl", [23], indirect=True)
def test_offboard_accepted_after_a_second_of_stream(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    sitl.stream(1.0)
    p = sitl.pilot
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    sitl.stream(0.3)
    assert p.mode == "OFFBOARD"


@pytest.mark.parametrize(("action", "expected"), [(0, "POSCTL"), (4, "AUTO.LAND")])
def test_stream_stop_triggers_the_failsafe_within_loss_time_plus_one_second(
    action: int, expected: str
) -> None:
    with Sitl(24 + action // 4) as s:
        s.v.params.set("COM_OBL_RC_ACT", action, persist=False)
        s.fly_to_loiter()
        s.stream(1.0)
        p = s.pilot
        assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        s.stream(1.0)
        t_last = s.v.t - 0.02  # the last set-point went out one stream period (50 Hz) ago
        assert p.wait(lambda: any("Failsafe" in t for t in p.texts), 5.0, dt=0.004)
        dt = s.v.t - t_last
        loss_t = s.v.params.get("COM_OF_LOSS_T")
        assert loss_t <= dt <= loss_t + 1.0  # PX4: newest set-point older than COM_OF_LOSS_T
        assert p.wait(lambda: p.mode != "OFFBOARD", 1.1)  # the next 1 Hz HEARTBEAT shows it
        assert p.mode == expected
        p.wait(lambda: False, 1.0)
        assert p.armed and p.landed_state in (LandedState.IN_AIR, LandedState.LANDING)


@pytest.mark.parametrize("sitl", [26], indirect=True)
def test_land_goes_landing_then_on_ground_and_disarms_after_com_disarm_land(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    assert p.land() == MavResult.ACCEPTED
    assert p.wait(lambda: p.mode == "AUTO.LAND", 0.5)
    assert p.wait(lambda: p.landed_state == LandedState.LANDING, 0.5)
    assert p.wait(lambda: p.landed_state == LandedState.ON_GROUND, 10.0, dt=0.02)
    t_down = sitl.v.t  # EXTENDED_SYS_STATE comes at 5 Hz: up to 0.2 s late
    assert p.armed
    assert p.wait(lambda: any("Disarmed" in t for t in p.texts), 5.0, dt=0.02)
    assert -0.3 < (sitl.v.t - t_down) - sitl.v.params.get("COM_DISARM_LAND") < 0.1
    assert p.wait(lambda: not p.armed, 1.1)


@pytest.mark.parametrize("sitl", [27], indirect=True)
def test_armed_on_the_ground_without_takeoff_disarms_after_com_disarm_prflt(sitl: Sitl) -> None:
    p = sitl.pilot
    assert p.arm() == MavResult.ACCEPTED
    t_arm = sitl.v.t
    assert p.wait(lambda: p.armed, 0.2)
    assert p.wait(lambda: any("preflight" in t for t in p.texts), 15.0, dt=0.02)
    assert abs((sitl.v.t - t_arm) - sitl.v.params.get("COM_DISARM_PRFLT")) < 0.1
    assert p.wait(lambda: not p.armed, 1.1)


@pytest.mark.parametrize("sitl", [28], indirect=True)
def test_disarm_in_air_is_refused_unless_forced(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    assert p.disarm() == MavResult.TEMPORARILY_REJECTED
    assert p.armed
    assert p.disarm(force=True) == MavResult.ACCEPTED
    assert p.wait(lambda: not p.armed, 0.2)


def test_vision_only_arming_needs_a_position_then_offboard_or_a_gps_origin() -> None:
    with Sitl(29) as s:
        p = s.pilot
        v = s.v
        assert p.set_param("EKF2_EV_CTRL", 15, is_int=True) == 15
        # no vision yet: no local position -> arming refused
        assert p.arm() == MavResult.TEMPORARILY_REJECTED

        def vision(seconds: float) -> None:
            for _ in range(int(seconds * 30)):
                pn = frames.lab_to_ned(v.true_state.p_L)
                p.conn.mav.vision_position_estimate_send(
                    int(v.t * 1e6), pn[0], pn[1], pn[2], 0.0, 0.0, 0.0, [0.0001] + [0.0] * 20
                )
                p.attitude_setpoint(LEVEL_NORTH, 0.0)
                p.step(1.0 / 30.0)

        vision(1.0)
        assert p.latest["LOCAL_POSITION_NED"] is not None
        # local position now, but AUTO.LOITER needs a global one
        assert p.arm() == MavResult.TEMPORARILY_REJECTED
        assert any("global" in t for t in p.texts)
        # OFFBOARD with the stream needs no global position
        assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        vision(0.2)
        assert p.arm() == MavResult.ACCEPTED
        assert p.disarm() == MavResult.ACCEPTED
        # or: a GPS origin makes the global position valid
        assert p.set_mode(Px4Mode.AUTO_LOITER) == MavResult.ACCEPTED
        p.conn.mav.set_gps_global_origin_send(p.target_system, 473977420, 85455940, 488000)
        vision(0.2)
        assert p.arm() == MavResult.ACCEPTED


def test_vision_is_fused_into_the_reported_position_when_ekf2_ev_ctrl_asks() -> None:
    with Sitl(20) as s:
        p, v = s.pilot, s.v
        v.params.set("EKF2_EV_CTRL", 15, persist=False)
        offset_ned = (0.5, -0.3, 0.0)  # the vision frame differs from the truth: EKF follows it
        for _ in range(60):
            pn = frames.lab_to_ned(v.true_state.p_L)
            p.conn.mav.vision_position_estimate_send(
                0, pn[0] + offset_ned[0], pn[1] + offset_ned[1], pn[2], 0, 0, 0, [0.0001] + [0] * 20
            )
            p.step(1.0 / 30.0)
        lp = p.latest["LOCAL_POSITION_NED"]
        assert abs(lp.x - 0.5) < 0.02 and abs(lp.y + 0.3) < 0.02
        v.params.set("EKF2_EV_CTRL", 0, persist=False)
        p.wait(lambda: False, 0.2)
        lp = p.latest["LOCAL_POSITION_NED"]
        assert abs(lp.x) < 0.02 and abs(lp.y) < 0.02  # ground truth with noise again


@pytest.mark.parametrize("sitl", [21], indirect=True)
def test_message_interval_and_request_message(sitl: Sitl) -> None:
    p = sitl.pilot
    att = 30  # ATTITUDE
    assert p.command(MavCmd.SET_MESSAGE_INTERVAL, att, 4000) == MavResult.ACCEPTED  # 250 Hz
    p.wait(lambda: False, 0.1)
    n0 = p.counts.get("ATTITUDE", 0)
    p.wait(lambda: False, 1.0, dt=0.02)
    n = p.counts.get("ATTITUDE", 0) - n0
    assert 235 <= n <= 255
    assert p.command(MavCmd.SET_MESSAGE_INTERVAL, att, -1) == MavResult.ACCEPTED
    p.wait(lambda: False, 0.1)
    n0 = p.counts.get("ATTITUDE", 0)
    p.wait(lambda: False, 0.5)
    assert p.counts.get("ATTITUDE", 0) == n0
    assert p.command(MavCmd.SET_MESSAGE_INTERVAL, att, 0) == MavResult.ACCEPTED  # default 100 Hz
    assert p.command(MavCmd.SET_MESSAGE_INTERVAL, 99999, 1000) == MavResult.DENIED
    # on request: AUTOPILOT_VERSION and PROTOCOL_VERSION
    assert p.command(MavCmd.REQUEST_MESSAGE, 148) == MavResult.ACCEPTED
    assert p.wait(lambda: "AUTOPILOT_VERSION" in p.latest, 0.2)
    av = p.latest["AUTOPILOT_VERSION"]
    assert av.capabilities & 16 and av.capabilities & 8192  # bytewise params, MAVLink 2
    assert av.flight_sw_version >> 8 == 0x011000  # v1.16.0
    assert p.command(MavCmd.REQUEST_MESSAGE, 300) == MavResult.ACCEPTED
    assert p.wait(lambda: "UNKNOWN_300" in p.latest, 0.2)  # not in pymavlink's dialect
    raw = bytes(p.latest["UNKNOWN_300"].data)
    assert int.from_bytes(raw[10:12], "little") == 200  # MAVLink 2
    assert p.command(MavCmd.REQUEST_MESSAGE, 12345) == MavResult.DENIED


def test_parameters_are_typed_and_persisted_per_instance(tmp_path: Path) -> None:
    cfg = VehicleConfig(param_file=tmp_path / "25" / "params.json")
    with Sitl(25, cfg) as s:
        p = s.pilot
        assert p.get_param("COM_OF_LOSS_T") == pytest.approx(1.0)
        assert p.get_param("COM_OBL_RC_ACT") == 0
        assert p.get_param("EKF2_EV_CTRL") == 0
        assert p.set_param("COM_OBL_RC_ACT", 4, is_int=True) == 4
        assert p.set_param("EKF2_EV_DELAY", 35.0, is_int=False) == pytest.approx(35.0)
        # type mismatch (REAL32 for an INT32 parameter) is refused, the old value echoed
        assert p.set_param("COM_OBL_RC_ACT", 2.0, is_int=False) == 4
        assert s.v.counters.rejected_params == 1
        p.conn.mav.param_request_list_send(p.target_system, 1)
        p.wait(lambda: False, 0.1)
        assert p.counts["PARAM_VALUE"] >= len(s.v.params)
    with Sitl(25, cfg) as s:  # the same instance boots with its stored parameters
        assert s.pilot.get_param("COM_OBL_RC_ACT") == 4
        assert s.pilot.get_param("EKF2_EV_DELAY") == pytest.approx(35.0)
