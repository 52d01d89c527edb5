"""Service parts without a vehicle: the fixed-rate ticker (fake clock), systemd notify (a real
unix socket), the control core and bit-for-bit replay of a flight log. The pre-flight settle of
the estimate is in tests/test_service_fake_link.py."""

from __future__ import annotations

import asyncio
import itertools
import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.app.cmd_replay import replay
from offboard.app.service.control import ControlCore, cmd_record, ref_record, state_record
from offboard.app.service.sdnotify import Notifier, watchdog_period_s
from offboard.app.service.timing import Ticker
from offboard.config.gains import gains_to_dict
from offboard.core import model
from offboard.core.gains import Gains
from offboard.core.safety import SafetyLimits
from offboard.core.trajectory import Ch3Circle
from offboard.core.types import State, VehicleParams
from offboard.io.flightlog import FlightLogWriter, read_flight_log

ROOT = Path(__file__).resolve().parents[1]


class FakeClock:
    """Advances a little on every read, so the ticker's final spin terminates."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        self.t += 1e-5
        return self.t


def test_ticker_keeps_absolute_deadlines_and_skips_overruns_without_a_burst() -> None:
    clock = FakeClock()
    ticker = Ticker(100.0, clock=clock)

    async def go() -> list[tuple[int, float]]:
        out = []
        for i in range(30):
            out.append(await ticker.wait_next())
            if i == 10:
                clock.t += 0.055  # a 55 ms stall in tick 10
            else:
                clock.t += 0.002  # 2 ms of work
        return out

    ticks = asyncio.run(go())
    ks = [k for k, _ in ticks]
    t0 = ticks[0][1]
    for k, due in ticks:  # every deadline is t0 + k * period: no drift
        assert due == pytest.approx(t0 + k * 0.01, abs=1e-12)
    # after the stall (deadlines 11-14 missed by more than a period) the ticker jumps to
    # deadline 15, which is only 5 ms late: 4 ticks skipped, none bunched up
    assert ks[11] - ks[10] == 5 and ticker.overruns == 4
    assert all(b - a == 1 for a, b in itertools.pairwise(ks[11:]))
    assert ticker.overruns_recent() == 4
    # one stall is one late tick (it started 45 ms past deadline 11), however many it missed
    assert ticker.late_ticks_recent() == 1
    assert ticker.longest_stall_recent_s() == pytest.approx(0.045, abs=1e-4)
    st = ticker.stats()
    assert st.ticks == 30 and st.overruns == 4
    assert st.jitter_max_s == pytest.approx(0.005, abs=1e-3)  # the late tick 15


def test_a_130_ms_stall_misses_11_or_12_ticks_by_its_phase() -> None:
    # 130 ms covers 13 deadlines. A stall that starts while the ticker sleeps towards
    # deadline k lets tick k run late (it was already waited for) and tick k + 12 run within a
    # period of its deadline: 11 missed. One that starts in a tick misses k+1 to k+12.
    def run(during_the_wait: bool) -> int:
        clock = FakeClock()
        ticker = Ticker(100.0, clock=clock)

        async def go() -> None:
            stall_at: list[float] = []
            armed = asyncio.Event()

            async def stall() -> None:  # runs while the ticker sleeps towards its deadline
                await armed.wait()
                if during_the_wait:
                    clock.t = stall_at[0] + 0.13

            task = asyncio.ensure_future(stall())
            for i in range(20):
                _k, due = await ticker.wait_next()
                clock.t += 0.001
                if i == 5 and during_the_wait:
                    stall_at.append(due + ticker.period - 0.003)  # 3 ms before the next one
                elif i == 5:
                    clock.t += 0.13  # in tick 5
                if i == 5:
                    armed.set()
            await task

        asyncio.run(go())
        return ticker.overruns

    assert run(during_the_wait=True) == 11
    assert run(during_the_wait=False) == 12


def test_a_late_tick_still_yields_to_the_event_loop() -> None:
    # every tick takes 25 ms at 100 Hz, so every tick starts late (no sleep is due): the
    # other tasks on the loop (the MAVLink reader, the guard) must still run between ticks
    clock = FakeClock()
    ticker = Ticker(100.0, clock=clock)
    ran_between: list[int] = []

    async def go() -> None:
        seen = [0]

        async def other() -> None:
            while True:
                seen[0] += 1
                await asyncio.sleep(0)

        task = asyncio.ensure_future(other())
        await asyncio.sleep(0)
        for _ in range(20):
            before = seen[0]
            await ticker.wait_next()
            ran_between.append(seen[0] - before)
            clock.t += 0.025
        task.cancel()

    asyncio.run(go())
    assert ticker.late_ticks_recent() >= 18
    assert all(n >= 1 for n in ran_between), ran_between


def test_ticker_refuses_rates_out_of_range() -> None:
    with pytest.raises(ValueError, match="out of range"):
        Ticker(0.0)


def test_sd_notify_sends_ready_and_watchdog_datagrams(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    try:
        n = Notifier(path)
        assert n.enabled
        assert n.ready("flying") and n.watchdog() and n.stopping()
        got = [sock.recv(256).decode() for _ in range(3)]
        n.close()
    finally:
        sock.close()
    assert got == ["READY=1\nSTATUS=flying", "WATCHDOG=1", "STOPPING=1"]


def test_sd_notify_is_a_no_op_outside_systemd(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    assert not Notifier().ready()
    assert watchdog_period_s() is None
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert watchdog_period_s() == 1.0


def test_control_core_never_raises_on_a_nan_estimate() -> None:
    params = VehicleParams()
    core = ControlCore(params, "bsmc", "ndo", Gains(), SafetyLimits())
    core.reset()
    bad = State(p_L=(math.nan, 0.0, 1.0))
    out = core.step(0.0, 0.01, bad, Ch3Circle().at(0.0))
    assert all(math.isfinite(c) for c in out.limited.cmd.euler_r)
    assert 0.0 <= out.thrust_norm <= 1.0


def write_flight(path: Path, n: int = 400) -> None:
    """A service-format log: a crude closed loop (point mass following the command) with the
    core's outputs, written with the same record helpers as the service."""
    params = VehicleParams()
    limits = SafetyLimits()
    gains = Gains()
    core = ControlCore(params, "bsmc", "ndo", gains, limits)
    traj = Ch3Circle()
    import dataclasses

    meta = {
        "source": "service",
        "vehicle": dataclasses.asdict(params),
        "controller": "bsmc",
        "observer": "ndo",
        "gains": gains_to_dict(gains),
        "safety": dataclasses.asdict(limits),
        "rate_hz": 100.0,
    }
    with FlightLogWriter(path, meta) as w:
        core.reset()
        w.write(
            {
                "type": "event",
                "t": 0.0,
                "name": "core-reset",
                "detail": "",
                "thrust_n": core.last_thrust_n,
            }
        )
        p, v = [0.02, 0.45, 0.98], [0.0, 0.0, 0.0]
        for k in range(n):
            t = k * 0.01
            s = State((p[0], p[1], p[2]), (v[0], v[1], v[2]))
            ref = traj.at(t)
            out = core.step(t, 0.01, s, ref)
            w.write(
                {
                    "type": "tick",
                    "t": t,
                    "k": k,
                    "dt": 0.01,
                    "mode": "flying",
                    "ctl": True,
                    "state": state_record(s),
                    "ref": ref_record(ref),
                    "cmd": cmd_record(out.limited.cmd),
                    "raw_cmd": cmd_record(out.raw),
                    "thrust_norm": out.thrust_norm,
                    "d_hat_p": out.d_hat_p,
                }
            )
            a = model.thrust_direction(out.limited.cmd.euler_r)
            acc = [a[i] * out.limited.cmd.thrust_n / params.mass_kg for i in range(3)]
            acc[2] -= params.gravity_m_s2
            for i in range(3):
                v[i] += acc[i] * 0.01
                p[i] += v[i] * 0.01


def test_replay_reproduces_every_output_bit_for_bit(tmp_path: Path) -> None:
    log = tmp_path / "flight.jsonl"
    write_flight(log)
    meta, recs = read_flight_log(log)
    res = replay(meta, recs)
    assert res.ticks == 400 and res.identical == 400 and res.first_mismatch_t is None


def test_replay_with_another_controller_differs(tmp_path: Path) -> None:
    log = tmp_path / "flight.jsonl"
    write_flight(log, 100)
    meta, recs = read_flight_log(log)
    res = replay(meta, recs, controller="backstepping", observer="none")
    assert res.ticks == 100 and res.identical < 100 and res.max_abs_diff > 0.0


def test_offboard_replay_command_exits_0_on_an_identical_replay(tmp_path: Path) -> None:
    log = tmp_path / "flight.jsonl"
    write_flight(log, 50)
    r = subprocess.run(
        [sys.executable, "-m", "offboard.app.cli", "replay", str(log), "--json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert '"bit_for_bit": true' in r.stdout


def test_offboard_run_with_a_malformed_config_names_it_and_starts_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "run.yaml"
    bad.write_text("schema: offboard.service/1\nmission: nowhere.yaml\nloop: {rate_hz: 1000}\n")
    r = subprocess.run(
        [sys.executable, "-m", "offboard.app.cli", "run", "--config", str(bad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 2
    assert f"{bad}: mission: file not found" in r.stderr
    assert r.stdout == ""


def test_vision_bridge_turns_transported_kinect_frames_into_lab_fixes() -> None:
    """Synthetic Kinect -> shared-memory transport -> bridge worker (blob detection) -> fixes
    on the event loop, with the capture time mapped onto the service clock."""
    import time as _time

    from offboard.app.service.sources import VisionBridge
    from vision.camera import load_extrinsic, load_rig
    from vision.detect import MarkerTracker
    from vision.synthetic import SyntheticKinect
    from vision.transport import FrameClient, FrameServer

    kinect = SyntheticKinect(seed=3)
    p_true = (0.2, 0.3, 1.0)
    server = FrameServer(port=0)
    client = FrameClient(server.port)
    fixes: list[tuple[float, tuple[float, float, float], float]] = []

    async def go() -> None:
        loop = asyncio.get_running_loop()
        bridge = VisionBridge(client, MarkerTracker(load_rig(), load_extrinsic().T_LC))
        bridge.start(loop, lambda t, p, t_rx: fixes.append((t, p, t_rx)))
        try:
            for i in range(6):
                server.publish(kinect.render(10.0 + i / 30.0, np.asarray(p_true)))
                await asyncio.sleep(0.1)
        finally:
            bridge.stop()
            server.close()

    import numpy as np

    t_wall = _time.monotonic()
    asyncio.run(go())
    assert len(fixes) >= 4
    for t_cap, p, t_rx in fixes:
        assert math.dist(p, p_true) < 0.03
        assert t_cap <= t_rx  # a capture is never later than its arrival
        assert abs(t_cap - t_wall) < 10.0  # mapped onto the service clock, not the sim's t = 10
    caps = [f[0] for f in fixes]
    assert caps == sorted(caps)


def test_clock_map_takes_the_least_delayed_frame_and_follows_a_slow_source_clock() -> None:
    from offboard.app.service.sources import ClockMap

    cm = ClockMap()
    assert cm.to_local(10.0, 100.05) == pytest.approx(100.05)
    assert cm.to_local(10.1, 100.13) == pytest.approx(100.13)  # less delayed: new offset 90.03
    assert cm.to_local(10.2, 100.26) == pytest.approx(100.23, abs=1e-3)  # 30 ms late: kept
    # the source clock loses 10 % against ours: the offset follows at 1 ms/s at most
    for i in range(1, 200):
        t_loc = cm.to_local(10.2 + 0.9 * i, 100.23 + i)
    assert t_loc <= 100.23 + 199
