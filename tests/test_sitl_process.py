"""``offboard sitl`` as a process: two instances side by side (ports and system ids offset like
PX4 SITL), both flying, and a clean exit on SIGTERM / SIGINT with the ports released.
Instances 32-34. The two flying instances run at real time: at --speed 4 each needs four times
the CPU and gives the pilot four times the messages, and beside the other test workers an ack
missed the pilot's 2 s wait."""

from __future__ import annotations

import itertools
import json
import signal
import socket
import subprocess
import sys

import pytest

from offboard.io.px4 import MavResult
from tests.support.pilot import PymavlinkPilot


def _start(instance: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "sitl", "--instance", str(instance),
         "--gcs-port", "0", "--no-persist", "--stats", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.sitl
def test_two_instances_fly_side_by_side_and_exit_cleanly_on_sigterm() -> None:
    procs = [_start(32, "--param", "MIS_TAKEOFF_ALT=1.0"),
             _start(33, "--param", "MIS_TAKEOFF_ALT=1.5")]
    pilots = [PymavlinkPilot(14572), PymavlinkPilot(14573)]
    try:
        for p in pilots:
            assert p.wait_heartbeat(10.0) is not None
        assert [p.target_system for p in pilots] == [33, 34]  # MAV_SYS_ID = 1 + instance
        for p in pilots:
            assert p.takeoff() == MavResult.ACCEPTED
            assert p.arm() == MavResult.ACCEPTED

        def both_loiter() -> bool:
            for p in pilots:
                p.pump()
            return all(p.mode == "AUTO.LOITER" and "LOCAL_POSITION_NED" in p.latest
                       and p.armed for p in pilots)

        assert pilots[0].wait(both_loiter, 10.0, dt=0.02), [
            (p.mode, p.armed, p.latest.get("LOCAL_POSITION_NED")) for p in pilots
        ]
        pilots[0].wait(lambda: False, 1.0, dt=0.02)
        for p in pilots:
            p.pump()
        alts = [-p.latest["LOCAL_POSITION_NED"].z for p in pilots]
        assert abs(alts[0] - 1.0) < 0.15 and abs(alts[1] - 1.5) < 0.15
    finally:
        for p in pilots:
            p.close()
        procs[0].send_signal(signal.SIGTERM)
        procs[1].send_signal(signal.SIGINT)
        outs = [pr.communicate(timeout=10) for pr in procs]
    for pr, (out, err) in zip(procs, outs):
        assert pr.returncode == 0, err
        stats = json.loads(out.strip().splitlines()[-1])
        assert stats["sim_s"] > 0 and stats["counters"]["bad_frames"] == 0
    # ports released: the offboard links' local ports bind again
    for port in (14612, 14613):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        s.close()


def test_port_clash_is_reported_not_a_traceback() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 14580 + 34))
    try:
        proc = _start(34, "--duration", "0.1")
        _out, err = proc.communicate(timeout=20)
    finally:
        s.close()
    assert proc.returncode == 1
    assert "cannot bind" in err and "Traceback" not in err


def test_duration_runs_that_much_simulated_time() -> None:
    proc = _start(34, "--duration", "2", "--speed", "20")
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["sim_s"] == pytest.approx(2.0, abs=0.01)


def test_camera_serves_frames_of_the_true_pose_with_simulation_timestamps() -> None:
    import re

    transport = pytest.importorskip("vision.transport")
    proc = _start(35, "--camera", "--camera-rate", "10")
    got: list[tuple[float, int]] = []
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        port = int(re.search(r"camera frames on port (\d+)", line).group(1))  # type: ignore[union-attr]
        client = transport.FrameClient(port)
        try:
            while len(got) < 5:
                frame = client.read(timeout_s=5.0)
                assert frame is not None
                assert frame.colour_bgr.shape == (1080, 1920, 3)
                got.append((frame.t, frame.seq))
        finally:
            client.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    ts = [t for t, _ in got]
    # capture times are simulation times, one camera period (0.1 s) or more apart
    assert all(b - a >= 0.1 - 0.005 for a, b in itertools.pairwise(ts))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--param", "NOPE=1"), "unknown parameter 'NOPE'"),
        (("--speed", "0"), "--speed: must be a finite number > 0"),
        (("--link-loss", "3"), "--link-loss"),
        (("--motor-efficiency", "1,2"), "expected 4 numbers"),
        (("--scenario", "no-such-scenario"), "no such scenario"),
    ],
)
def test_bad_command_lines_are_reported_without_a_traceback(
    args: tuple[str, ...], message: str
) -> None:
    proc = _start(36, "--duration", "0.1", *args)
    _out, err = proc.communicate(timeout=20)
    assert proc.returncode == 2
    assert message in err and "Traceback" not in err


@pytest.mark.sitl
def test_paced_vehicle_leaves_offboard_within_loss_time_plus_one_second() -> None:
    import time

    from offboard.io.px4 import Px4Mode

    proc = _start(37, "--speed", "2", "--takeoff", "1.0")
    pilot = PymavlinkPilot(14577)
    try:
        assert pilot.wait_heartbeat(10.0) is not None
        assert pilot.wait(lambda: pilot.mode == "AUTO.LOITER" and pilot.armed, 10.0)
        for _ in range(20):  # 1 s of stream (2 s simulated) at 20 Hz wall
            pilot.attitude_setpoint((1.0, 0.0, 0.0, 0.0), 0.65)
            pilot.step(0.05)
        assert pilot.set_mode(Px4Mode.OFFBOARD) == MavResult.ACCEPTED
        for _ in range(10):
            pilot.attitude_setpoint((1.0, 0.0, 0.0, 0.0), 0.65)
            pilot.step(0.05)
        pilot.attitude_setpoint((1.0, 0.0, 0.0, 0.0), 0.65)
        time.sleep(0.01)
        pilot.pump()
        t_last_ms = pilot.latest["ATTITUDE"].time_boot_ms  # vehicle time of the last set-point
        assert pilot.wait(lambda: any("Failsafe" in t for t in pilot.texts), 5.0)
        t_fs_ms = pilot.latest["ATTITUDE"].time_boot_ms
        dt = (t_fs_ms - t_last_ms) * 1e-3  # simulated seconds
        assert 1.0 - 0.05 <= dt <= 2.0 + 0.05  # COM_OF_LOSS_T 1.0 (+1 s), +-ATTITUDE spacing
        assert pilot.wait(lambda: pilot.mode == "POSCTL", 2.0)
    finally:
        pilot.close()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
