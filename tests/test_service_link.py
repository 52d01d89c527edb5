"""offboard.io.mavlink_link against a raw pymavlink peer over real UDP on loopback."""

from __future__ import annotations

import asyncio
import math
import os
import socket
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from offboard.core import frames
from offboard.core.model import thrust_norm_from_force
from offboard.core.types import VehicleParams
from offboard.io.mavlink_link import (
    CommandError,
    LinkError,
    MavlinkLink,
    parse_url,
    upper_triangle_cov,
)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_urls_are_read_as_mavsdk_writes_them() -> None:
    assert parse_url("udpin://0.0.0.0:14540").kind == "udpin"
    u = parse_url("udpout://127.0.0.1:14580")
    assert (u.kind, u.host, u.port) == ("udpout", "127.0.0.1", 14580)
    s = parse_url("serial:///dev/ttyACM0:921600")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyACM0", 921600)


@pytest.mark.parametrize(
    ("url", "rule"),
    [
        ("udp:0.0.0.0:14540", "expected scheme://"),
        ("tcp://127.0.0.1:5760", "unknown scheme 'tcp'"),
        ("udpin://0.0.0.0:port", "'port' is not a number"),
        ("udpin://0.0.0.0:70000", "out of range"),
        ("serial:///dev/ttyACM0:12345", "unsupported baud 12345"),
        ("serial://ttyACM0:921600", "expected serial:///dev/NAME:BAUD"),
    ],
)
def test_bad_urls_name_the_url_and_the_rule(url: str, rule: str) -> None:
    with pytest.raises(LinkError, match=rule) as exc:
        parse_url(url)
    assert url in str(exc.value)


def test_a_missing_serial_device_is_a_clear_error() -> None:
    async def go() -> None:
        link = MavlinkLink("serial:///dev/does-not-exist:921600")
        await link.open()

    with pytest.raises(LinkError, match="cannot open"):
        asyncio.run(go())


def test_covariance_upper_triangle_has_the_diagonal_in_place() -> None:
    cov = upper_triangle_cov((1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
    assert len(cov) == 21
    assert [cov[i] for i in (0, 6, 11, 15, 18, 20)] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert sum(cov) == 21.0


class Peer:
    """A PX4 stand-in made of a raw pymavlink connection (udpout to the link's udpin port)."""

    def __init__(self, port: int) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1
        )
        self.got: list[Any] = []
        self.ack_result = 0

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(2, 12, 0x81, 6 << 16, 4)  # quadrotor, PX4, armed, OFFBOARD

    def pump(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() == "BAD_DATA":
                continue
            self.got.append(msg)
            if msg.get_type() == "COMMAND_LONG":
                self.conn.mav.command_ack_send(msg.command, self.ack_result)

    def of(self, kind: str) -> list[Any]:
        return [m for m in self.got if m.get_type() == kind]


async def pump_for(peer: Peer, seconds: float) -> None:
    for _ in range(int(seconds / 0.005)):
        peer.pump()
        await asyncio.sleep(0.005)


async def open_pair(port: int) -> tuple[MavlinkLink, Peer]:
    """A link on udpin ``port`` and a PX4 stand-in that has sent it one heartbeat."""
    link = MavlinkLink(f"udpin://127.0.0.1:{port}")
    await link.open()
    peer = Peer(port)
    peer.heartbeat()
    return link, peer


def test_link_receives_telemetry_and_sends_exactly_the_setpoints_it_is_asked_for() -> None:
    port = free_port()
    params = VehicleParams()

    async def go() -> tuple[MavlinkLink, Peer]:
        link, peer = await open_pair(port)
        peer.conn.mav.attitude_quaternion_send(1000, 0.9, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03)
        peer.conn.mav.highres_imu_send(
            123456, 0.1, -0.2, -9.8, 0.01, 0.02, 0.03, 0, 0, 0, 0, 0, 0, 0, 0x3F
        )
        peer.conn.mav.extended_sys_state_send(0, 2)
        await pump_for(peer, 0.1)
        q = frames.quat_lab_to_ned(frames.quat_from_euler((0.1, -0.05, 0.3)))
        link.send_attitude_target(q, thrust_norm_from_force(params, 13.28))
        await pump_for(peer, 0.3)
        link.close()
        return link, peer

    link, peer = asyncio.run(go())
    assert link.connected and link.heartbeat.value is not None and link.heartbeat.value.armed
    assert link.heartbeat.value.custom_mode == 6 << 16
    att = link.attitude.value
    assert att is not None and att.q_ned_frd == pytest.approx((0.9, 0.1, -0.2, 0.3))
    imu = link.imu.value
    assert imu is not None and imu.accel_frd == pytest.approx((0.1, -0.2, -9.8))
    assert link.landed_state.value == 2
    sps = peer.of("SET_ATTITUDE_TARGET")
    assert len(sps) == 1  # no background re-sender: one call, one setpoint
    sp = sps[0]
    assert sp.target_system == 1 and sp.type_mask == 0b111
    q_back = frames.quat_ned_to_lab(tuple(sp.q))
    assert frames.euler_from_quat(q_back) == pytest.approx((0.1, -0.05, 0.3), abs=1e-6)
    assert sp.thrust == pytest.approx(thrust_norm_from_force(params, 13.28), abs=1e-6)
    assert 0.6 < sp.thrust < 0.7  # hover near 0.65 (DESIGN 5)
    assert link.setpoints_sent == 1


def test_vision_messages_carry_capture_time_and_covariance() -> None:
    port = free_port()

    async def go() -> Peer:
        link, peer = await open_pair(port)
        await pump_for(peer, 0.05)
        link.send_vision_position(
            1_234_567, (1.0, 2.0, -0.5), (0.0, 0.0, 0.1), (1e-4, 2e-4, 3e-4), 0.01
        )
        link.send_odometry(
            1_234_999,
            (1.0, 2.0, -0.5),
            (1.0, 0.0, 0.0, 0.0),
            (0.1, 0.2, 0.3),
            (1e-4, 1e-4, 1e-4),
            (4e-3, 4e-3, 4e-3),
        )
        await pump_for(peer, 0.2)
        link.close()
        return peer

    peer = asyncio.run(go())
    (v,) = peer.of("VISION_POSITION_ESTIMATE")
    assert v.usec == 1_234_567 and (v.x, v.y, v.z) == pytest.approx((1.0, 2.0, -0.5))
    assert v.covariance[0] == pytest.approx(1e-4) and v.covariance[6] == pytest.approx(2e-4)
    (o,) = peer.of("ODOMETRY")
    assert o.time_usec == 1_234_999 and o.frame_id == 1  # MAV_FRAME_LOCAL_NED
    assert (o.vx, o.vy, o.vz) == pytest.approx((0.1, 0.2, 0.3))
    assert math.isnan(o.pose_covariance[15])  # unknown attitude: EKF2 ignores it
    assert o.velocity_covariance[0] == pytest.approx(4e-3)


def test_commands_read_their_ack_and_a_refusal_names_command_and_result() -> None:
    port = free_port()

    async def go() -> tuple[int, str]:
        link, peer = await open_pair(port)
        await pump_for(peer, 0.05)
        pumping = asyncio.ensure_future(pump_for(peer, 2.0))
        ok = await link.arm()
        peer.ack_result = 1
        try:
            await link.set_mode(6)
        except CommandError as exc:
            err = str(exc)
        else:
            err = ""
        pumping.cancel()
        link.close()
        return ok, err

    ok, err = asyncio.run(go())
    assert ok == 0
    assert err == "MAV_CMD_DO_SET_MODE: TEMPORARILY_REJECTED"


def test_an_unanswered_command_gives_up_after_its_retries() -> None:
    port = free_port()

    async def go() -> None:
        link = MavlinkLink(f"udpin://127.0.0.1:{port}")
        await link.open()
        try:
            await link.command(400, (1.0,), timeout_s=0.05, retries=2)
        finally:
            link.close()

    with pytest.raises(CommandError, match="MAV_CMD_COMPONENT_ARM_DISARM: no COMMAND_ACK after 2"):
        asyncio.run(go())
