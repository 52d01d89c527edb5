"""The simulated vehicle under offboard set-points, faults and failure injection, toward a plain
pymavlink client as PX4 v1.16.0 SITL behaves (the same lockstep vehicle as
tests/test_sitl_behaviour.py). Instances 20-29 (ports 14560-14569 / 14600-14609)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from offboard.core import frames, model
from offboard.io.px4 import (
    LandedState,
    MavCmd,
    MavResult,
    Px4Mode,
)
from offboard.sim.vehicle import Faults, VehicleConfig, start_vehicle
from offboard.sim.vehicle.mavlink import EndpointConfig
from tests.support.lockstep import LEVEL_NORTH, Sitl
from tests.support.pilot import PymavlinkPilot


@pytest.mark.parametrize("sitl", [22], indirect=True)
def test_offboard_attitude_setpoints_are_followed_through_the_inverse_motor_curve(
    sitl: Sitl,
) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    sitl.stream(1.0)
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    q_roll = frames.quat_from_euler((math.radians(10.0), 0.0, 0.0))
    sitl.stream(1.0, q_roll)
    att = p.latest["ATTITUDE"]
    assert abs(math.degrees(att.roll) - 10.0) < 1.0
    tgt = p.latest["ATTITUDE_TARGET"]
    assert tgt.thrust == pytest.approx(sitl.hover, abs=1e-4)
    # the vehicle turned the normalised thrust into U1 with the inverse motor curve
    assert sitl.v.att_sp.thrust_n == pytest.approx(
        model.force_from_thrust_norm(sitl.v.vp, sitl.hover)
    )
    # level again, hover thrust: vertical speed stays small (hover near 0.65 on the S500)
    sitl.stream(1.0)
    assert 0.6 < sitl.hover < 0.7
    assert abs(p.latest["LOCAL_POSITION_NED"].vz) < 0.3


@pytest.mark.parametrize("sitl", [23], indirect=True)
def test_offboard_body_rate_setpoints_are_followed(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    sitl.stream(1.0)
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    for _ in range(75):  # yaw at 0.5 rad/s for 1.5 s, attitude ignored (yaw is slow: tau 0.4 s)
        p.conn.mav.set_attitude_target_send(0, p.target_system, 1, 128, [1, 0, 0, 0], 0, 0,
                                            0.5, sitl.hover)
        p.step(0.02)
    assert abs(p.latest["ATTITUDE"].yawspeed - 0.5) < 0.1


@pytest.mark.parametrize("sitl", [24], indirect=True)
def test_offboard_position_setpoints_use_the_px4_position_controller(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    target = (0.5, -0.3, -1.2)
    for _ in range(50):
        p.position_setpoint(target)
        p.step(0.02)
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    for _ in range(300):
        p.position_setpoint(target)
        p.step(0.02)
    lp = p.latest["LOCAL_POSITION_NED"]
    assert math.dist((lp.x, lp.y, lp.z), target) < 0.05


@pytest.mark.parametrize("sitl", [25], indirect=True)
def test_bad_setpoints_and_commands_are_rejected_counted_and_announced(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p, v = sitl.pilot, sitl.v
    sitl.stream(1.0)
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    bad = [
        ((math.nan, 0.0, 0.0, 0.0), sitl.hover),
        (LEVEL_NORTH, 1.5),
        (LEVEL_NORTH, math.nan),
        ((0.0, 0.0, 0.0, 0.0), sitl.hover),
        (LEVEL_NORTH, -0.2),
    ]
    for q, th in bad:
        p.attitude_setpoint(q, th)
        p.step(0.02)
    assert v.counters.rejected_setpoints == len(bad)
    assert any("rejected" in t for t in p.texts)
    # bad set-points do not keep the stream alive: only they arrive -> failsafe
    for _ in range(100):
        p.attitude_setpoint((math.nan, 0.0, 0.0, 0.0), sitl.hover)
        p.step(0.03)
    assert p.mode != "OFFBOARD"
    # commands in the wrong state or unknown
    assert p.command(MavCmd.COMPONENT_ARM_DISARM, 5.0) == MavResult.UNSUPPORTED
    assert p.command(31999) == MavResult.UNSUPPORTED
    assert p.command(MavCmd.DO_SET_MODE, 1, 4, 42) == MavResult.TEMPORARILY_REJECTED
    assert p.command(MavCmd.DO_SET_MODE, math.nan, math.nan, 0) == MavResult.TEMPORARILY_REJECTED
    assert v.counters.unsupported_commands == 2 and v.counters.rejected_commands >= 2
    assert p.armed  # still flying


@pytest.mark.parametrize("sitl", [26], indirect=True)
def test_command_int_works_like_command_long(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    assert p.command(MavCmd.NAV_LAND, use_int=True) == MavResult.ACCEPTED
    assert p.wait(lambda: p.mode == "AUTO.LAND", 0.5)


def test_motor_efficiency_fault_is_flown_through_and_link_delay_delays_acks() -> None:
    cfg = VehicleConfig(faults=Faults(motor_efficiency=(0.8, 1.0, 1.0, 1.0), link_delay_s=0.05))
    with Sitl(27, cfg) as s:
        p = s.pilot
        t0 = s.v.t
        assert p.command(MavCmd.REQUEST_MESSAGE, 148) == MavResult.ACCEPTED
        assert s.v.t - t0 >= 0.1 - 1e-6  # 50 ms each way
        s.fly_to_loiter()
        p.wait(lambda: False, 3.0, dt=0.02)
        pos = s.v.true_state.p_L
        assert math.dist(pos, (0.0, 0.0, 1.0)) < 0.1


def test_link_loss_keeps_the_vehicle_alive_and_is_counted() -> None:
    with Sitl(28, VehicleConfig(faults=Faults(link_loss=0.3))) as s:
        p = s.pilot
        p.wait(lambda: False, 5.0, dt=0.05)
        n_hb = len(p.heartbeats)
        assert 1 <= n_hb <= 5
        assert sum(link.dropped for link in s.handle.runner.endpoint.links) > 0


def test_smc_inner_loop_takes_off_and_holds() -> None:
    with Sitl(29, VehicleConfig(inner="smc")) as s:
        s.fly_to_loiter()
        s.pilot.wait(lambda: False, 2.0, dt=0.02)
        assert math.dist(s.v.true_state.p_L, (0.0, 0.0, 1.0)) < 0.1


def test_scenario_disturbance_is_applied() -> None:
    from offboard.config.scenario import load_scenario

    sc = load_scenario("ch3-circle-gust")
    dist = sc.build_disturbance(0)
    cfg = replace(VehicleConfig(), disturbance=dist)
    with Sitl(20, cfg) as s:
        s.fly_to_loiter()
        s.pilot.wait(lambda: False, 3.0, dt=0.02)
        # the gust pushes the vehicle off its hold point (undisturbed: < 1 cm); PX4's position
        # controller keeps it near and in the air
        err = math.dist(s.v.true_state.p_L, (0.0, 0.0, 1.0))
        assert 0.05 < err < 1.0
        assert s.pilot.armed and s.pilot.landed_state == LandedState.IN_AIR


@pytest.mark.parametrize("sitl", [20], indirect=True)
def test_inject_failure_needs_sys_failure_en_then_drives_the_faults(sitl: Sitl) -> None:
    p, v = sitl.pilot, sitl.v
    inject = MavCmd.INJECT_FAILURE
    assert p.command(inject, 101, 1, 2) == MavResult.DENIED  # SYS_FAILURE_EN 0
    assert p.set_param("SYS_FAILURE_EN", 1, is_int=True) == 1
    assert p.command(inject, 101, 1, 2) == MavResult.ACCEPTED  # motor 2 off
    assert v.plant.efficiency == (1.0, 0.0, 1.0, 1.0)
    assert p.command(inject, 101, 0, 0) == MavResult.ACCEPTED  # all motors OK again
    assert v.plant.efficiency == (1.0, 1.0, 1.0, 1.0)
    assert p.command(inject, 0, 4, 0) == MavResult.ACCEPTED  # gyro wrong: biased
    p.wait(lambda: False, 0.5)
    assert abs(p.latest["HIGHRES_IMU"].xgyro - 0.05) < 0.03
    assert p.command(inject, 105, 6, 0) == MavResult.ACCEPTED  # MAVLink signal delayed
    p.wait(lambda: False, 0.1)
    assert all(link.delay_s == pytest.approx(0.2) for link in sitl.handle.runner.endpoint.links)
    t0 = v.t
    assert p.command(inject, 105, 0, 0, timeout_s=3.0) == MavResult.ACCEPTED
    assert v.t - t0 >= 0.4 - 1e-6  # the request and its ACK both waited 0.2 s
    assert p.command(inject, 8, 1, 0) == MavResult.UNSUPPORTED  # airspeed: not simulated


@pytest.mark.parametrize("sitl", [21], indirect=True)
def test_velocity_setpoints_in_local_and_body_ned(sitl: Sitl) -> None:
    sitl.fly_to_loiter()
    p = sitl.pilot
    only_vel = 0b1001_1100_0111  # ignore position, acceleration, yaw rate (bits 0-2, 6-8, 11)

    def send(frame: int, vel: tuple[float, float, float], yaw: float = 0.0) -> None:
        p.conn.mav.set_position_target_local_ned_send(0, p.target_system, 1, frame, only_vel,
                                                      0, 0, 0, *vel, 0, 0, 0, yaw, 0)

    for _ in range(30):
        send(1, (0.0, 0.0, 0.0))
        p.step(0.02)
    assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
    for _ in range(100):  # 0.4 m/s North in LOCAL_NED
        send(1, (0.4, 0.0, 0.0))
        p.step(0.02)
    lp = p.latest["LOCAL_POSITION_NED"]
    assert abs(lp.vx - 0.4) < 0.08 and abs(lp.vy) < 0.08
    for _ in range(100):  # nose East (yaw 90 deg), then 0.4 m/s forward in BODY_NED = East
        send(1, (0.0, 0.0, 0.0), math.pi / 2)
        p.step(0.02)
    for _ in range(100):
        send(8, (0.4, 0.0, 0.0), math.pi / 2)
        p.step(0.02)
    lp = p.latest["LOCAL_POSITION_NED"]
    assert abs(lp.vy - 0.4) < 0.08 and abs(lp.vx) < 0.08


def test_the_ground_station_link_streams_and_takes_commands_too() -> None:
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=22, gcs_port=14599), lockstep=True)
    v = h.vehicle
    api = PymavlinkPilot(14562, advance=h.advance, clock=lambda: v.t)
    gcs = PymavlinkPilot(14599, advance=h.advance, clock=lambda: v.t)
    try:
        assert gcs.wait_heartbeat(2.0) is not None and api.wait_heartbeat(2.0) is not None
        assert h.ports == {"offboard": 14602, "gcs": 18592}
        def both() -> bool:
            api.pump()  # read the other link as time passes (its socket buffer is finite)
            return False

        gcs.wait(both, 1.0)
        # "normal" stream set on the GCS link: no HIGHRES_IMU, ATTITUDE at 20 Hz
        assert "HIGHRES_IMU" not in gcs.counts and "HIGHRES_IMU" in api.counts
        assert gcs.counts["ATTITUDE"] < api.counts["ATTITUDE"] / 3
        assert gcs.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        api.wait(lambda: api.mode == "OFFBOARD", 1.1)
        assert api.mode == "OFFBOARD"  # both links see the vehicle's state
    finally:
        api.close()
        gcs.close()
        h.stop()


def test_vision_loss_in_offboard_position_control_makes_px4_descend() -> None:
    with Sitl(23) as s:
        p, v = s.pilot, s.v
        v.params.set("EKF2_EV_CTRL", 15, persist=False)
        target = (0.0, 0.0, -1.0)

        def tick(vision: bool) -> None:
            if vision:
                pn = frames.lab_to_ned(v.true_state.p_L)
                p.conn.mav.vision_position_estimate_send(
                    int(v.t * 1e6), pn[0], pn[1], pn[2], 0, 0, 0, [0.0001] + [0.0] * 20
                )
            p.position_setpoint(target)
            p.step(0.032)

        for _ in range(40):
            tick(True)
        assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        assert p.arm() == MavResult.ACCEPTED
        for _ in range(250):  # 8 s: climbs to 1 m on vision
            tick(True)
        assert abs(v.true_state.p_L[2] - 1.0) < 0.1 and p.mode == "OFFBOARD"
        t_lost = v.t

        def announced() -> bool:
            tick(False)  # set-points keep coming, vision does not
            return any("no local position" in t for t in p.texts)

        assert p.wait(announced, 3.0, dt=0.0)
        assert v.t - t_lost <= 1.0 + 0.1  # the local position times out after 1 s
        assert p.wait(lambda: p.mode == "AUTO.LAND", 1.1)  # HEARTBEAT at 1 Hz
        assert p.wait(lambda: p.landed_state == LandedState.ON_GROUND, 10.0, dt=0.05)
        assert math.hypot(*v.true_state.p_L[:2]) < 0.5  # it came down near where it was
