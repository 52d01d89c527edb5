"""Where the simulated vehicle departed from PX4 v1.16: the offboard-loss failsafe holds the
present position, parameters keep PX4's ranges, and a datagram flood does not stop the physics.
Real UDP on loopback; instances 40-44 (ports 14580-14584 / 14620-14624)."""

from __future__ import annotations

import itertools
import json
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from offboard.io.px4 import MavResult, Px4Mode
from offboard.sim.vehicle import VehicleConfig, start_vehicle
from offboard.sim.vehicle.mavlink import EndpointConfig
from offboard.sim.vehicle.params import ParamError, ParamStore
from tests.support.pilot import PymavlinkPilot


def test_offboard_loss_failsafe_holds_the_present_position_not_the_offboard_entry_point() -> None:
    # OFFBOARD entered on the ground, climbed to 1 m on position set-points, then the stream stops
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=40, gcs_port=0), lockstep=True)
    v = h.vehicle
    p = PymavlinkPilot(14580, advance=h.advance, clock=lambda: v.t)
    try:
        assert p.wait_heartbeat(2.0) is not None
        v.params.set("COM_OBL_RC_ACT", 5, persist=False)  # Hold

        def stream(seconds: float) -> None:
            for _ in range(int(seconds * 50)):
                p.position_setpoint((0.0, 0.0, -1.0))
                p.step(0.02)

        stream(1.0)
        assert p.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        assert p.arm() == MavResult.ACCEPTED
        stream(6.0)
        z_before = v.true_state.p_L[2]
        assert abs(z_before - 1.0) < 0.1
        assert p.wait(lambda: any("Failsafe" in t for t in p.texts), 5.0)
        p.wait(lambda: False, 4.0)
        assert p.mode == "AUTO.LOITER" and p.armed
        z_after = v.true_state.p_L[2]
        assert abs(z_after - z_before) < 0.15, (z_before, z_after)
        assert math.hypot(*v.true_state.p_L[:2]) < 0.15
    finally:
        p.close()
        h.stop()


FLOODER = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as m
port, seconds, max_n = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
frame = bytes(m.MAVLink(None, srcSystem=200, srcComponent=1).heartbeat_encode(
    6, 8, 0, 0, 0, 3).pack(m.MAVLink(None, srcSystem=200, srcComponent=1)))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setblocking(False)
n, t_end = 0, time.monotonic() + seconds
while n < max_n and time.monotonic() < t_end:
    for _ in range(256):
        try:
            s.sendto(frame, ("127.0.0.1", port))
        except (BlockingIOError, OSError):
            pass
        n += 1
print(n)
"""


def test_a_datagram_flood_does_not_stop_the_physics_or_the_heartbeat() -> None:
    instance = 41
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 14540 + instance))
    listener.settimeout(0.2)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "sitl", "--instance", str(instance),
         "--gcs-port", "0", "--no-persist", "--stats"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    flood: subprocess.Popen[str] | None = None
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    heartbeats: list[tuple[float, int]] = []  # (wall s, vehicle's time_boot_ms at the latest)
    boot_ms = 0

    def pump() -> None:
        nonlocal boot_ms
        try:
            data = listener.recv(65535)
        except TimeoutError:
            return
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "SYSTEM_TIME":
                boot_ms = int(msg.time_boot_ms)
            elif msg.get_type() == "HEARTBEAT":
                heartbeats.append((time.monotonic(), boot_ms))

    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    hello = bytes(gcs.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(gcs))
    try:
        t_end = time.monotonic() + 30.0
        while len(heartbeats) < 2 and time.monotonic() < t_end:
            # the client talks first, so the vehicle's streams are its (the flood's are not)
            listener.sendto(hello, ("127.0.0.1", 14580 + instance))
            pump()
        assert len(heartbeats) >= 2, "no heartbeat from the simulated vehicle"
        # the same span without a flood: a machine too loaded to keep the vehicle in real
        # time at all cannot tell what the flood costs
        t_quiet = time.monotonic() + 4.0
        n_quiet = len(heartbeats)
        while time.monotonic() < t_quiet:
            pump()
        quiet = heartbeats[n_quiet - 1:]
        quiet_gap = max([b[0] - a[0] for a, b in itertools.pairwise(quiet)]
                        + [time.monotonic() - quiet[-1][0]])
        if quiet_gap > 1.2:  # no margin left for the flooder's own CPU
            pytest.skip(f"without a flood the heartbeat gap is already {quiet_gap:.2f} s here")
        flood = subprocess.Popen(
            [sys.executable, "-c", FLOODER, str(14580 + instance), "6.0", "2000000"],
            stdout=subprocess.PIPE, text=True,
        )
        n0 = len(heartbeats)
        t_flood0 = time.monotonic()
        while flood.poll() is None and time.monotonic() < t_flood0 + 20.0:
            pump()
        t_flood1 = time.monotonic()
        out, _ = flood.communicate(timeout=10)
        sent = int(out.strip() or 0)
        during = [hb for hb in heartbeats[n0 - 1:] if hb[0] <= t_flood1]
        gaps = [b[0] - a[0] for a, b in itertools.pairwise(during)] + [t_flood1 - during[-1][0]]
        sim_s = (during[-1][1] - during[0][1]) / 1000.0
        wall_s = during[-1][0] - during[0][0]
        print(f"flood: {sent} datagrams in 6 s, heartbeat gap max {max(gaps):.2f} s, "
              f"real-time factor {sim_s / wall_s if wall_s > 0 else 0.0:.2f}")
        if sent < 6 * 4000:  # slower than the vehicle's own input cap: it would prove nothing
            pytest.skip(f"the machine sent only {sent} datagrams in 6 s: no flood")
        assert max(gaps) <= 1.5, f"heartbeat gaps {max(gaps):.2f} s under {sent} datagrams"
        assert wall_s > 0 and sim_s / wall_s > 0.8, (sim_s, wall_s)
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
            flood.wait()
        sitl.send_signal(signal.SIGTERM)
        sitl.communicate(timeout=20)
        listener.close()


def test_parameters_outside_px4_ranges_are_refused_over_mavlink_and_the_old_value_echoed(
    tmp_path: Path,
) -> None:
    h = start_vehicle(VehicleConfig(), EndpointConfig(instance=42, gcs_port=0), lockstep=True)
    v = h.vehicle
    p = PymavlinkPilot(14582, advance=h.advance, clock=lambda: v.t)
    try:
        assert p.wait_heartbeat(2.0) is not None
        for name, bad, is_int in [
            ("COM_OF_LOSS_T", 1e9, False),
            ("COM_OF_LOSS_T", -1.0, False),
            ("MIS_TAKEOFF_ALT", -5.0, False),
            ("MPC_TILTMAX_AIR", 95.0, False),
            ("MAV_SYS_ID", 0, True),
            ("COM_OBL_RC_ACT", 9, True),
        ]:
            before = v.params.get(name)
            assert p.set_param(name, bad, is_int=is_int) == before, name
            assert v.params.get(name) == before
            assert p.wait(lambda n=name: any(n in t and "range" in t for t in p.texts), 1.0)
        assert p.set_param("COM_OF_LOSS_T", 0.5, is_int=False) == 0.5  # in range: taken
        assert p.set_param("MIS_TAKEOFF_ALT", 0.0, is_int=False) == 0.0  # the bound itself
    finally:
        p.close()
        h.stop()
    # the command line and a stored file obey the same ranges
    with pytest.raises(ParamError, match="COM_OF_LOSS_T: 1e\\+09 outside \\[0, 60\\]"):
        ParamStore(overrides={"COM_OF_LOSS_T": 1e9})
    stored = tmp_path / "params.json"
    stored.write_text(json.dumps({"MIS_TAKEOFF_ALT": -5.0, "MPC_XY_CRUISE": 4.0}))
    ps = ParamStore(stored)
    assert ps.get("MIS_TAKEOFF_ALT") == 2.5 and ps.get("MPC_XY_CRUISE") == 4.0
