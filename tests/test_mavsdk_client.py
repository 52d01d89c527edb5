"""MAVSDK sharing the service's pymavlink link (``offboard.io.mavsdk_client``), over real UDP on
loopback: a scripted PX4 peer for the COMMAND_ACK routing, the simulated vehicle (in-process,
paced at real time, instance 35) for MAVSDK itself: discovery, parameters, actions from its own
component, its setpoints and stream-rate changes stopped at the link, and the fall-back to
pymavlink when MAVSDK stops hearing the vehicle."""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from offboard.app.service.actions import MavsdkRequired, VehicleActions
from offboard.io.mavlink_link import CommandError, MavlinkLink
from offboard.io.mavsdk_client import (
    MAVSDK_COMPONENT_ID,
    NOT_FORWARDED,
    MavsdkClient,
    MavsdkFailed,
    mavsdk_import_error,
)
from offboard.sim.vehicle import VehicleConfig, start_vehicle
from offboard.sim.vehicle.mavlink import EndpointConfig

INSTANCE = 35
SYSID = 1 + INSTANCE
needs_mavsdk = pytest.mark.skipif(mavsdk_import_error() is not None, reason="no mavsdk 4.x")


# --- the link's side: ACK routing, frame taps (a scripted PX4 peer) -----------------------------


def test_an_ack_for_another_component_never_completes_the_links_command() -> None:
    """MAVSDK's ACCEPTED for its own ARM_DISARM must not pass for the link's (DENIED) one."""
    px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.bind(("127.0.0.1", 0))
    px4.setblocking(False)
    port = px4.getsockname()[1]
    enc = mav.MAVLink(None, srcSystem=7, srcComponent=1)

    async def go() -> tuple[Any, Any]:
        link = MavlinkLink(f"udpout://127.0.0.1:{port}", target_system=7)
        await link.open()
        loop = asyncio.get_running_loop()
        try:
            task = asyncio.ensure_future(link.command(400, (1.0,), timeout_s=2.0, retries=1))
            data, addr = await loop.sock_recvfrom(px4, 1024)
            (cmd,) = mav.MAVLink(None).parse_buffer(data)
            assert cmd.get_type() == "COMMAND_LONG" and cmd.command == 400
            for comp, result in ((MAVSDK_COMPONENT_ID, 0), (191, mav.MAV_RESULT_DENIED)):
                px4.sendto(enc.command_ack_encode(400, result, 0, 0, 1, comp).pack(enc), addr)
            with pytest.raises(CommandError, match="DENIED"):
                await task
            # an ACK without a target (MAVLink 1 style) is still taken
            task = asyncio.ensure_future(link.command(21, (), timeout_s=2.0, retries=1))
            _data, addr = await loop.sock_recvfrom(px4, 1024)
            px4.sendto(enc.command_ack_encode(21, 0, 0, 0, 0, 0).pack(enc), addr)
            return await task, link.rx_errors
        finally:
            link.close()

    try:
        result, rx_errors = asyncio.run(go())
    finally:
        px4.close()
    assert result == 0 and rx_errors == 0


@asynccontextmanager
async def sim_link() -> AsyncIterator[tuple[MavlinkLink, Any]]:
    """The simulated vehicle (its own thread, real time) and the companion's link to it."""
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=INSTANCE, gcs_port=0))
    link = MavlinkLink(f"udpin://127.0.0.1:{14540 + INSTANCE}", target_system=SYSID)
    await link.open()
    beat = asyncio.ensure_future(_heartbeats(link))
    try:
        await _until(lambda: link.connected, 5.0)
        yield link, h
    finally:
        beat.cancel()
        link.close()
        h.stop()


async def _heartbeats(link: MavlinkLink) -> None:
    while True:
        link.send_heartbeat()
        await asyncio.sleep(0.5)


async def _until(pred: Callable[[], bool], timeout_s: float) -> None:
    t_end = asyncio.get_running_loop().time() + timeout_s
    while not pred():
        if asyncio.get_running_loop().time() > t_end:
            raise TimeoutError("condition not met")
        await asyncio.sleep(0.02)


def _requests(h: Any, kind: str = "command") -> list[tuple[Any, tuple[int, int], Any]]:
    return [(what, src, det) for _t, k, what, src, det in h.runner.endpoint.requests if k == kind]


def test_the_frame_tap_gets_the_vehicles_frames_without_the_high_rate_streams() -> None:
    got: list[bytes] = []

    async def go() -> None:
        async with sim_link() as (link, _h):
            link.add_frame_tap(got.append, NOT_FORWARDED)
            await asyncio.sleep(1.2)
            link.remove_frame_tap(got.append)
            n = len(got)
            await asyncio.sleep(0.3)
            assert len(got) == n  # removed: no more frames

    asyncio.run(go())
    parser = mav.MAVLink(None)
    msgs = [m for chunk in got for m in parser.parse_buffer(chunk) or []]
    kinds = {m.get_type() for m in msgs}
    assert "HEARTBEAT" in kinds and "EXTENDED_SYS_STATE" in kinds  # what MAVSDK needs
    assert not any(m.get_msgId() in NOT_FORWARDED for m in msgs)
    assert "ATTITUDE_QUATERNION" not in kinds and "HIGHRES_IMU" not in kinds


# --- MAVSDK on the shared link ------------------------------------------------------------------


@needs_mavsdk
def test_mavsdk_on_the_shared_link_reads_sets_arms_and_never_streams_setpoints() -> None:
    async def go() -> dict[str, Any]:
        out: dict[str, Any] = {}
        async with sim_link() as (link, h):
            sdk = MavsdkClient(link, target_system=SYSID, protected_streams=frozenset({245}))
            await sdk.start()
            try:
                assert await sdk.wait_autopilot(5.0)
                out["loss_t"] = await sdk.get_param("COM_OF_LOSS_T")
                out["ev_ctrl"] = await sdk.get_param("EKF2_EV_CTRL", is_int=True)
                out["obl"] = await sdk.get_param("COM_OBL_RC_ACT")  # int, without the hint
                with pytest.raises(MavsdkFailed, match="NO_SUCH_PARAM"):  # PX4 stays silent
                    await sdk.get_param("NO_SUCH_PARAM", timeout_s=1.0)
                await sdk.set_param("COM_OBL_RC_ACT", 4, is_int=True)
                out["obl_vehicle"] = h.vehicle.params.get("COM_OBL_RC_ACT")
                await _until(lambda: link.params.get("COM_OBL_RC_ACT") == 4.0, 2.0)
                # MAVSDK's offboard plugin streams setpoints on its own: none may reach PX4
                from mavsdk.plugins.offboard import Attitude, Offboard

                off = Offboard(sdk._system)
                off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.3))
                with contextlib.suppress(Exception):
                    await asyncio.get_running_loop().run_in_executor(None, off.start)
                await asyncio.sleep(0.5)
                out["blocked_setpoints"] = sdk.blocked_setpoints
                out["t_last_setpoint"] = h.vehicle.commander.t_last_setpoint
                with contextlib.suppress(Exception):
                    await asyncio.get_running_loop().run_in_executor(None, off.stop)
                await sdk.action("arm")
                await _until(lambda: h.vehicle.armed, 2.0)
                st = await sdk.status()
                out["status"] = st
                await sdk.action("disarm")
                await _until(lambda: not h.vehicle.armed, 2.0)
                out["blocked_intervals"] = sdk.blocked_intervals
                out["fed"] = sdk.fed
            finally:
                sdk.close()
            out["requests"] = _requests(h)
            out["reads"] = _requests(h, "param-read")
        return out

    out = asyncio.run(go())
    assert out["loss_t"] == 1.0 and out["ev_ctrl"] == 0.0 and out["obl"] == 0.0
    assert out["obl_vehicle"] == 4.0
    assert out["blocked_setpoints"] > 0 and out["t_last_setpoint"] == float("-inf")
    st = out["status"]
    assert st.armed and st.landed_state == "ON_GROUND" and st.battery_v > 10.0
    me = (1, MAVSDK_COMPONENT_ID)
    arm = [(d[0], d[2]) for what, src, d in out["requests"] if what == 400 and src == me]
    assert arm == [(1.0, 0), (0.0, 0)]  # arm then disarm, both accepted, both MAVSDK's
    # MAVSDK asked for EXTENDED_SYS_STATE at its own rate: answered at the link, not sent on
    assert out["blocked_intervals"] >= 1
    assert not any(what == 511 and int(d[0]) == 245 for what, _s, d in out["requests"])
    assert {n for n, src, _ in out["reads"] if src == me} >= {"COM_OF_LOSS_T", "EKF2_EV_CTRL"}
    assert out["fed"] > 0


@needs_mavsdk
def test_actions_fall_back_to_pymavlink_when_mavsdk_stops_hearing_the_vehicle() -> None:
    """MAVSDK cut off from PX4's replies: each kill times out in MAVSDK, goes out through
    pymavlink (forced disarm from component 191), an event says so, and after three failures
    MAVSDK is dropped. The event loop keeps running throughout."""
    events: list[tuple[str, str, str]] = []

    async def go() -> dict[str, Any]:
        out: dict[str, Any] = {}
        async with sim_link() as (link, h):
            acts = VehicleActions(link, "on", lambda *e: events.append(e), target_system=SYSID)
            await acts.start()
            try:
                await acts.wait_ready(5.0)
                out["via_before"] = acts.via
                sdk = acts.sdk
                assert sdk is not None and sdk._feeder is not None
                link.remove_frame_tap(sdk._feeder.put)  # MAVSDK hears nothing more
                ticks = 0

                async def count() -> None:
                    nonlocal ticks
                    while True:
                        await asyncio.sleep(0.01)
                        ticks += 1

                counter = asyncio.ensure_future(count())
                out["vias"] = [await acts.kill() for _ in range(3)]
                counter.cancel()
                out["ticks"] = ticks
                out["via_after"] = acts.via
                out["params"], out["params_via"] = await acts.get_params(("COM_OF_LOSS_T",))
            finally:
                acts.close()
            out["requests"] = _requests(h)
        return out

    out = asyncio.run(go())
    assert out["via_before"] == "mavsdk" and out["vias"] == ["pymavlink"] * 3
    assert out["via_after"] == "pymavlink"
    assert out["params"] == {"COM_OF_LOSS_T": 1.0} and out["params_via"] == "pymavlink"
    forced = [src for what, src, d in out["requests"] if what == 400 and d[1] == 21196.0]
    assert forced.count((1, 191)) == 3  # MAV_CMD_COMPONENT_ARM_DISARM 0, 21196 from pymavlink
    text = [d for n, d, _lvl in events if n == "mavsdk"]
    assert sum("kill failed through MAVSDK" in d for d in text) == 3
    assert any("3 MAVSDK failures in a row" in d for d in text)
    assert out["ticks"] > 10  # the loop was never blocked while MAVSDK timed out


@needs_mavsdk
def test_a_hung_mavsdk_costs_only_its_timeout_and_its_queued_calls_never_run_late() -> None:
    """Every MAVSDK worker stuck (a call that never returns): arm and kill go out through
    pymavlink after their timeouts, and when MAVSDK comes back the calls that waited in its
    queue are dropped: no late arm re-arms the killed vehicle."""
    events: list[tuple[str, str, str]] = []

    async def go() -> dict[str, Any]:
        out: dict[str, Any] = {}
        loop = asyncio.get_running_loop()
        async with sim_link() as (link, h):
            acts = VehicleActions(link, "on", lambda *e: events.append(e), target_system=SYSID)
            await acts.start()
            gate = threading.Event()
            try:
                await acts.wait_ready(5.0)
                assert acts.sdk is not None and acts.sdk._workers is not None
                workers = acts.sdk._workers
                for _ in range(3):  # each worker now sits in a call that does not return
                    workers._q.put((gate.wait, (), loop, loop.create_future(), math.inf))
                out["arm_via"] = await acts.arm()
                await _until(lambda: h.vehicle.armed, 2.0)
                out["kill_via"] = await acts.kill()
                await _until(lambda: not h.vehicle.armed, 2.0)
                gate.set()  # MAVSDK is back
                await asyncio.sleep(0.5)
                out["expired"] = workers.expired
                out["armed_after"] = h.vehicle.armed
            finally:
                gate.set()
                acts.close()
            out["requests"] = _requests(h)
        return out

    out = asyncio.run(go())
    assert out["arm_via"] == "pymavlink" and out["kill_via"] == "pymavlink"
    assert out["expired"] == 2 and not out["armed_after"]
    srcs = [(src, d[0], d[1]) for what, src, d in out["requests"] if what == 400]
    assert srcs == [((1, 191), 1.0, 0.0), ((1, 191), 0.0, 21196.0)]  # nothing from MAVSDK
    assert [d for n, d, _ in events if "failed through MAVSDK" in d] == [
        "arm failed through MAVSDK (arm: no answer within 3 s); pymavlink instead",
        "kill failed through MAVSDK (kill: no answer within 1 s); pymavlink instead",
    ]


def test_mavsdk_on_without_a_vehicle_is_refused_and_auto_falls_back() -> None:
    events: list[tuple[str, str, str]] = []

    async def go(mode: str) -> str:
        link = MavlinkLink(f"udpin://127.0.0.1:{14540 + INSTANCE + 1}", target_system=SYSID)
        await link.open()
        acts = VehicleActions(link, mode, lambda *e: events.append(e), target_system=SYSID)
        try:
            await acts.start()
            await acts.wait_ready(0.5)
            return acts.via
        finally:
            acts.close()
            link.close()

    if mavsdk_import_error() is None:
        with pytest.raises(MavsdkRequired, match="did not discover system 36"):
            asyncio.run(go("on"))
    assert asyncio.run(go("auto")) == "pymavlink"
    assert asyncio.run(go("off")) == "pymavlink"
    assert any(n == "mavsdk" and lvl == "warning" for n, _d, lvl in events)
    assert any(n == "mavsdk" and "link.mavsdk: off" in d for n, d, _ in events)
