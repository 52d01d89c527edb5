"""The serial link (the real drone's USB/UART to the Pixhawk) on a real pseudo-terminal pair.

The link opens the pty's slave by name, as it opens /dev/ttyACM0; the test's "PX4" is the
master side, run on threads with blocking I/O like a separate device. Checked: traffic both
ways at 250 Hz arrives whole and in order (CRC-checked by a second MAVLink parser), a reader
slower than the writer forces partial writes that are completed (frames dropped only whole),
and closing the master (an unplug) is reported as a lost device at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from offboard.io.mavlink_link import MavlinkLink

RATE_HZ = 250.0


@dataclass
class Px4End:
    """The master side of the pty: parses what the link sends, sends ATTITUDE at a rate."""

    fd: int
    rx: list[Any] = field(default_factory=list)
    bad: int = 0
    stop: threading.Event = field(default_factory=threading.Event)
    read_delay_s: float = 0.0
    chunk: int = 4096

    def __post_init__(self) -> None:
        tty.setraw(self.fd)
        self.parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser.robust_parsing = True
        self.enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)

    def read_loop(self) -> None:
        while not self.stop.is_set():
            try:
                data = os.read(self.fd, self.chunk)
            except OSError:
                return
            if not data:
                return
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    self.bad += 1
                else:
                    self.rx.append(m)
            if self.read_delay_s:
                time.sleep(self.read_delay_s)

    def write_loop(self, n: int) -> None:
        t0 = time.monotonic()
        for i in range(n):
            if self.stop.is_set():
                return
            frame = self.enc.attitude_encode(i, 0.001 * i, -0.001 * i, 0.5, 0.0, 0.0, 0.0)
            os.write(self.fd, frame.pack(self.enc))
            delay = t0 + (i + 1) / RATE_HZ - time.monotonic()
            if delay > 0:
                time.sleep(delay)


async def until(cond: Any, timeout_s: float) -> bool:
    """Poll ``cond()`` on the event loop until it holds or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:  # noqa: ASYNC110 (threads set these)
        await asyncio.sleep(0.01)
    return bool(cond())


def _pty() -> tuple[int, str]:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    os.close(slave)  # the link opens it by name, as a real device
    return master, name


async def _stream(link: MavlinkLink, n: int) -> None:
    """SET_ATTITUDE_TARGET at 250 Hz, the service's setpoint stream; thrust carries i."""
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    for i in range(n):
        link.send_attitude_target((1.0, 0.0, 0.0, 0.0), (i % 1000) / 1000.0)
        await asyncio.sleep(max(0.0, t0 + (i + 1) / RATE_HZ - loop.time()))


def _check_in_order(frames: list[Any], n: int) -> None:
    thrusts = [round(f.thrust * 1000) for f in frames if f.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(thrusts) == n
    assert thrusts == [i % 1000 for i in range(n)]


def _both_ways(seconds: float) -> None:
    n = int(seconds * RATE_HZ)
    master, name = _pty()
    px4 = Px4End(master)
    got: list[int] = []

    writer = threading.Thread(target=px4.write_loop, args=(n,), daemon=True)
    reader = threading.Thread(target=px4.read_loop, daemon=True)

    async def go() -> MavlinkLink:
        link = MavlinkLink(f"serial://{name}:921600")
        await link.open()
        link.add_listener(lambda m, _t: got.append(m.time_boot_ms)
                          if m.get_type() == "ATTITUDE" else None)
        reader.start()
        writer.start()
        try:
            await _stream(link, n)
            await until(lambda: len(got) >= n and len(px4.rx) >= n, 60.0)
        finally:
            link.close()  # the master's reads end (EIO): the reader thread returns
        return link

    try:
        link = asyncio.run(go())
        assert px4.bad == 0 and link.rx_errors == 0
        _check_in_order(px4.rx, n)
        assert got == list(range(n))
        assert link.lost is None
    finally:
        px4.stop.set()
        writer.join(timeout=30)
        reader.join(timeout=30)
        os.close(master)


def test_250hz_both_ways_short() -> None:
    _both_ways(4.0)


@pytest.mark.slow
def test_250hz_both_ways_ten_minutes() -> None:
    _both_ways(600.0)


def test_a_slow_reader_forces_partial_writes_that_complete() -> None:
    """A burst far above what the pty holds, read slowly: every frame that was accepted arrives
    whole and in order; what did not fit was refused whole (send returned False)."""
    master, name = _pty()
    px4 = Px4End(master, read_delay_s=0.01, chunk=512)
    n = 3000
    accepted: list[int] = []

    async def go() -> tuple[int, int]:
        link = MavlinkLink(f"serial://{name}:921600")
        await link.open()
        serial = link._serial
        assert serial is not None
        serial.max_pending = 8 * 1024
        for i in range(n):
            if link.send_attitude_target((1.0, 0.0, 0.0, 0.0), (i % 1000) / 1000.0):
                accepted.append(i % 1000)
        partial, dropped = serial.partial_writes, serial.frames_dropped
        reader = threading.Thread(target=px4.read_loop, daemon=True)
        reader.start()
        assert await until(lambda: not serial.pending, 120.0), "the buffer never drained"
        await until(lambda: len(px4.rx) >= len(accepted), 60.0)
        link.close()
        reader.join(timeout=30)
        return partial, dropped

    try:
        partial, dropped = asyncio.run(go())
        assert partial >= 1, "the burst never filled the pty: no partial write was exercised"
        assert dropped >= 1 and len(accepted) == n - dropped
        assert px4.bad == 0
        got = [round(f.thrust * 1000) for f in px4.rx if f.get_type() == "SET_ATTITUDE_TARGET"]
        assert got == accepted
    finally:
        px4.stop.set()
        os.close(master)


def test_unplug_is_a_lost_link_event_at_once() -> None:
    master, name = _pty()
    px4 = Px4End(master)
    events: list[tuple[float, str]] = []

    async def go() -> tuple[MavlinkLink, float]:
        link = MavlinkLink(f"serial://{name}:921600")
        await link.open()
        link.add_lost_listener(lambda why: events.append((time.monotonic(), why)))
        writer = threading.Thread(target=px4.write_loop, args=(50,), daemon=True)
        writer.start()
        seen: list[Any] = []
        link.add_listener(lambda m, _t: seen.append(m))
        writer.join()
        assert await until(lambda: len(seen) >= 50, 30.0)
        t_unplug = time.monotonic()
        os.close(master)
        await until(lambda: bool(events), 10.0)
        return link, t_unplug

    link, t_unplug = asyncio.run(go())
    assert len(events) == 1, events
    t_lost, why = events[0]
    assert t_lost - t_unplug < 0.5
    assert name in why
    assert link.lost == why and not link.connected
    assert link.send_attitude_target((1.0, 0.0, 0.0, 0.0), 0.5) is False
    link.close()  # closing a lost link is fine


def test_the_service_lands_on_a_lost_serial_link(tmp_path: Path) -> None:
    """The flight service on a pty: PX4 beats, then the device goes away. The loss is an event
    of the service and latches LAND (by fault, not by the operator)."""
    import dataclasses

    from offboard.app.service.service import FlightService
    from sitl_tests.harness import run_config

    master, name = _pty()
    px4 = Px4End(master)
    cfg = run_config(tmp_path, "hover", 90)
    cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, url=f"serial://{name}:921600",
                                                            target_system=1))
    svc = FlightService(cfg, log_path=tmp_path / "flight.jsonl", preflight_timeout_s=60.0)
    beating = threading.Event()

    def heartbeats() -> None:
        enc = px4.enc
        while not px4.stop.is_set():
            try:
                os.write(master, enc.heartbeat_encode(2, 12, 1, 0, 3).pack(enc))
            except OSError:
                return
            beating.set()
            time.sleep(0.1)

    async def go() -> Any:
        beat = threading.Thread(target=heartbeats, daemon=True)
        beat.start()
        task = asyncio.create_task(svc.run())
        assert await until(lambda: svc.link.connected, 60.0)
        px4.stop.set()
        beat.join()
        os.close(master)  # the unplug
        await until(lambda: svc.land_requested is not None, 30.0)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await task
        return svc

    asyncio.run(go())
    names = [n for _t, n, _d in svc.events]
    assert "link-lost" in names
    assert svc.land_requested is not None and svc.land_requested.startswith("PX4 link lost")
    assert svc.result_reason.startswith("PX4 link lost")
