"""The ground station's ``hold`` and ``start-mission NAME`` against the real service (``offboard
run`` in its own process), the simulated vehicle over UDP on loopback, and a real authenticated
Zenoh session with the CommandClient (instances 54-56, Zenoh ports 17454-17456):

- in flight, ``hold`` is acknowledged with the hold point and the reference freezes there (the
  mission clock stops: the mission would have moved it tens of cm), ``start-mission hop`` is
  acknowledged and flown from the hold point without a jump, and the flight lands as at any
  mission end; unknown and invalid missions are refused in the air too;
- ``land`` while holding lands (the hold gives way), and nothing restarts a landing;
- before take-off, ``hold`` and ``start-mission`` are refused (on the ground), and so are an
  unknown mission, an invalid file (the config error text) and names with a path in them.

Nothing here is timed: the tests count logged ticks and measure logged positions.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from offboard.config.mission import load_mission
from offboard.io.commands import Ack, Command, CommandClient, CommandError
from offboard.io.flightlog import read_flight_log
from sitl_tests.ground import command_config
from sitl_tests.harness import REAL_PX4, start_run, vehicle

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(os.environ.get("OFFBOARD_SKIP_ZENOH") == "1", reason="zenoh disabled"),
]

CRUISE = """schema: offboard.mission/1
name: cruise
takeoff: {altitude_m: 1.0, duration_s: 3.0}
landing: {duration_s: 3.0}
tolerances: {tracking_m: 0.3, end_m: 0.1, settle_timeout_s: 5.0}
segments:
  - name: line
    trajectory: {type: min_jerk, p0: [0.0, 0.0, 1.0], p1: [0.6, 0.0, 1.0], duration_s: 8.0}
"""
HOP = """schema: offboard.mission/1
name: hop
takeoff: {altitude_m: 1.0, duration_s: 3.0}
landing: {duration_s: 3.0}
tolerances: {tracking_m: 0.3, end_m: 0.1, settle_timeout_s: 5.0}
segments:
  - name: hop
    trajectory: {type: hover, p: [0.3, 0.2, 0.9], duration_s: 2.0}
"""
BAD = """schema: offboard.mission/1
name: bad
segments:
  - name: hover
    trajectory: {type: hover, p: [0.0, 0.0, 1.0], duration_s: -1.0}
"""
HOLD_TICKS = 250  # 2.5 s at 100 Hz


def missions(tmp: Path) -> Path:
    d = tmp / "missions"
    d.mkdir()
    for name, text in (("cruise", CRUISE), ("hop", HOP), ("bad", BAD)):
        (d / f"{name}.yaml").write_text(text)
    return d


class Ground:
    """An authenticated ground station: commands with acks, and the vehicle's events."""

    def __init__(self, endpoint: str, cred: Path, vid: str) -> None:
        from offboard.io import telemetry as tm
        from offboard.io.zenoh_link import ZenohAuth, ground_link, open_session

        self.vid = vid
        self.session = open_session(ground_link(endpoint, auth=ZenohAuth.from_file(cred)))
        self.client = CommandClient(self.session, "ground-1")
        self.client.prepare(vid)
        self.events: list[tuple[str, str]] = []

        def on_event(_key: str, payload: bytes, _enc: str) -> None:
            ev = tm.decode(payload, vid, "events").sample
            if isinstance(ev, tm.Event):
                self.events.append((ev.name, ev.detail))

        self.session.subscribe(tm.key(vid, "events"), on_event)

    def wait_connected(self) -> None:
        t_end = time.monotonic() + 30.0
        while not self.session.peers() and time.monotonic() < t_end:
            time.sleep(0.05)
        assert self.session.peers(), "the ground station never reached the vehicle"
        time.sleep(0.3)  # the ack subscription reaches the vehicle

    def send(self, name: str, arg: str = "") -> Ack:
        ack = self.client.send(self.vid, name, arg, timeout_s=5.0)
        assert ack is not None, f"no acknowledgement for {name} {arg}"
        return ack

    def close(self) -> None:
        self.session.close()


@contextmanager
def ground(endpoint: str, cred: Path, vid: str) -> Iterator[Ground]:
    g = Ground(endpoint, cred, vid)
    try:
        g.wait_connected()
        yield g
    finally:
        g.close()


class LogTail:
    """The flight log as the service writes it: whole lines only, read incrementally."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.pos = 0
        self.records: list[dict[str, Any]] = []

    def poll(self) -> list[dict[str, Any]]:
        if self.path.exists():
            with self.path.open("rb") as f:
                f.seek(self.pos)
                data = f.read()
            end = data.rfind(b"\n") + 1
            self.pos += end
            for line in data[:end].splitlines():
                self.records.append(json.loads(line))
        return self.records

    def wait(self, what: str, cond: Callable[[list[dict[str, Any]]], bool], proc: Any) -> None:
        t_end = time.monotonic() + 90.0
        while not cond(self.poll()):
            if proc.poll() is not None:
                raise AssertionError(f"the service exited before {what}: {proc.stderr.read()}")
            if time.monotonic() > t_end:
                raise TimeoutError(f"never saw {what}")
            time.sleep(0.05)


@dataclass
class CommandedFlight:
    """``offboard run`` flying the cruise mission against the simulated vehicle, with an
    authenticated ground station connected."""

    vehicle: Any
    proc: Any
    ground: Ground
    tail: LogTail
    log: Path
    missions: Path


@contextmanager
def commanded_flight(tmp: Path, instance: int) -> Iterator[CommandedFlight]:
    mdir = missions(tmp)
    cfg, gcred, endpoint = command_config(tmp, mdir / "cruise.yaml", instance)
    log = tmp / "flight.jsonl"
    with vehicle(instance, tmp) as h:
        proc = start_run(cfg, log)
        try:
            with ground(endpoint, gcred, f"sitl-{instance}") as g:
                yield CommandedFlight(h, proc, g, LogTail(log), log, mdir)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def ticks(recs: list[dict[str, Any]], phase: str) -> list[dict[str, Any]]:
    return [r for r in recs if r.get("type") == "tick" and r.get("phase") == phase]


def parse_point(text: str) -> tuple[float, float, float]:
    inner = text.split("(", 1)[1].split(")", 1)[0]
    x, y, z = (float(c) for c in inner.split(","))
    return x, y, z


@pytest.mark.skipif(REAL_PX4 is not None, reason="uses the simulated vehicle's truth trace")
def test_hold_freezes_the_reference_then_start_mission_flies_a_new_mission_and_lands(
    tmp_path: Path,
) -> None:
    with commanded_flight(tmp_path, 54) as f:
        g, tail, proc = f.ground, f.tail, f.proc
        # the cruise line runs 1.5 s, moving at about 0.1 m/s: hold
        tail.wait("1.5 s of the line", lambda r: len(ticks(r, "line")) >= 150, proc)
        hold = g.send("hold")
        tail.wait("the hold", lambda r: len(ticks(r, "operator-hold")) >= HOLD_TICKS, proc)
        again = g.send("hold")
        nosuch = g.send("start-mission", "nosuch")
        bad = g.send("start-mission", "bad")
        held = len(ticks(tail.poll(), "operator-hold"))
        start = g.send("start-mission", "hop")
        out, err = proc.communicate(timeout=120)
        time.sleep(0.3)  # the last events reach the ground station
        tel_events = list(g.events)
    h, log, mdir = f.vehicle, f.log, f.missions
    assert h is not None
    res = json.loads(out.strip().splitlines()[-1])
    # the acknowledgements
    assert hold.ok and hold.reason.startswith("holding at ("), hold.reason
    p_hold = parse_point(hold.reason)
    assert again.ok and again.reason == f"already holding at {hold.reason.split(' at ', 1)[1]}"
    assert not nosuch.ok and "unknown mission 'nosuch'" in nosuch.reason
    assert "known: bad, cruise, hop" in nosuch.reason
    assert not bad.ok and f"{mdir / 'bad.yaml'}: segments[0].trajectory.duration_s" in bad.reason
    assert start.ok and start.reason.startswith(f"flying hop from {hold.reason.split(' at ')[1]}")
    # the flight: mission completed, landed as at the end of any mission
    assert proc.returncode == 0, err
    assert res["ok"] and res["landed"] and res["mission_completed"], res
    assert res["reason"] == "mission completed"
    recs = list(read_flight_log(log)[1])
    evs = [(r["name"], r["detail"]) for r in recs if r["type"] == "event"]
    names = [n for n, _d in evs]
    assert names.count("operator-hold") == 1 and names.count("mission-start") == 1
    # the hold: every held tick's reference is the hold point, at rest; the vehicle stays there
    hold_ticks = ticks(recs, "operator-hold")
    assert len(hold_ticks) >= held >= HOLD_TICKS
    for r in hold_ticks:
        assert math.dist(r["ref"]["p"], p_hold) < 0.006  # the ack rounds to cm
        assert r["ref"]["v"] == [0.0, 0.0, 0.0] and r["ref"]["a"] == [0.0, 0.0, 0.0]
    dev = [math.dist(r["state"]["p_L"], hold_ticks[0]["ref"]["p"]) for r in hold_ticks]
    # it coasts on a little (the reference stops dead, the vehicle moved at about 5 cm/s), then
    # comes back: a few cm at most, about 1 cm in the last second (measured 2.7 cm, 1.2 cm)
    assert max(dev) < 0.05, max(dev)
    assert sum(dev[-100:]) / 100 < 0.02, dev[-100:]
    # ... while the mission, had its clock run on, would have taken the reference far away
    detail = next(d for n, d in evs if n == "operator-hold")
    t_paused = float(detail.split(" in line at ")[1].split("/")[0])
    line = load_mission(mdir / "cruise.yaml").segments[0].trajectory
    t_would = t_paused + sum(r["dt"] for r in hold_ticks)
    assert math.dist(line.at(t_would).p, p_hold) > 0.2
    # start-mission: from the hold point, a transfer (no jump), the new segment, its landing
    phases = [r["phase"] for r in recs if r.get("type") == "tick" and r.get("ctl")]
    order = list(dict.fromkeys(phases))
    # (the take-off holds the present heading; "to line" turns to the segment's)
    assert order == ["takeoff", "to line", "line", "operator-hold", "to hop", "hop", "landing"]
    i0 = phases.index("to hop")
    flown = [r for r in recs if r.get("type") == "tick" and r.get("ctl")]
    first = flown[i0]
    assert math.dist(first["ref"]["p"], hold_ticks[-1]["ref"]["p"]) < 1e-3
    assert math.hypot(*first["ref"]["v"]) < 0.01
    # per tick period: after a stall the next tick steps the mission over every deadline it
    # missed (dt = (k - k_prev) period). One CI-like run stalled 70 ms while landing: 2.9 cm in
    # one logged tick over 7 periods, 4.2 mm per period (the largest per period: 5.6 mm)
    steps = [math.dist(a["ref"]["p"], b["ref"]["p"]) / (b["k"] - a["k"])
             for a, b in itertools.pairwise(flown)]
    assert max(steps[i0 - 5 :]) < 0.01  # no jump from the hold on, landing included
    hop = ticks(recs, "hop")
    assert hop and max(math.dist(r["state"]["p_L"], (0.3, 0.2, 0.9)) for r in hop) < 0.1
    # the vehicle: landed and disarmed under the hop
    end = h.final()
    assert not end["armed"] and abs(end["p_L"][2]) < 0.05
    assert math.dist(end["p_L"][:2], (0.3, 0.2)) < 0.15
    # the events went to the ground station too
    tel = [n for n, _d in tel_events]
    assert "operator-hold" in tel and "mission-start" in tel


@pytest.mark.skipif(REAL_PX4 is not None, reason="uses the simulated vehicle's truth trace")
def test_land_while_holding_lands_and_no_command_restarts_the_landing(tmp_path: Path) -> None:
    with commanded_flight(tmp_path, 56) as f:
        g, tail, proc = f.ground, f.tail, f.proc
        tail.wait("1 s of the line", lambda r: len(ticks(r, "line")) >= 100, proc)
        hold = g.send("hold")
        tail.wait("the hold", lambda r: len(ticks(r, "operator-hold")) >= 100, proc)
        land = g.send("land")
        tail.wait(
            "the landing",
            lambda r: any(e.get("name") == "landing" for e in r if e["type"] == "event"),
            proc,
        )
        start = g.send("start-mission", "hop")
        hold2 = g.send("hold")
        out, err = proc.communicate(timeout=120)
    h, log = f.vehicle, f.log
    assert h is not None
    res = json.loads(out.strip().splitlines()[-1])
    assert hold.ok and land.ok and land.reason == "landing"
    assert not start.ok
    assert start.reason == "start-mission hop refused: landing (ground station: land)"
    assert not hold2.ok and hold2.reason == "hold refused: landing (ground station: land)"
    assert proc.returncode == 0, err  # landed on request: not a fault
    assert res["ok"] and res["landed"] and not res["mission_completed"]
    recs = list(read_flight_log(log)[1])
    flown = [r["phase"] for r in recs if r.get("type") == "tick" and r.get("ctl")]
    assert list(dict.fromkeys(flown))[-2:] == ["operator-hold", "landing"]
    names = [r["name"] for r in recs if r["type"] == "event"]
    assert "mission-start" not in names and names.count("operator-hold") == 1
    end = h.final()
    assert not end["armed"] and abs(end["p_L"][2]) < 0.05
    held = ticks(recs, "operator-hold")[0]["ref"]["p"]
    assert math.dist(end["p_L"][:2], held[:2]) < 0.1  # it landed where it held


def test_hold_and_start_mission_are_refused_on_the_ground(tmp_path: Path) -> None:
    """No vehicle answers on this link: the service waits in pre-flight (WAITING), on the ground,
    with its command path open."""
    instance = 55
    vid = f"sitl-{instance}"
    mdir = missions(tmp_path)
    cfg, gcred, endpoint = command_config(tmp_path, mdir / "cruise.yaml", instance)
    log = tmp_path / "ground.jsonl"
    proc = start_run(cfg, log, "--preflight-timeout", "120")
    try:
        with ground(endpoint, gcred, vid) as g:
            # the command server subscribes before the service creates its flight log
            LogTail(log).wait("the service running", lambda _r: log.exists(), proc)
            hold = g.send("hold")
            start = g.send("start-mission", "hop")
            nosuch = g.send("start-mission", "nosuch")
            bad = g.send("start-mission", "bad")
            dots = g.send("start-mission", "..")  # passes the transport's name rule
            with pytest.raises(CommandError, match="needs a mission NAME"):
                g.client.send(vid, "start-mission", "../x")  # the client refuses to send it
            # put on the wire anyway: rejected as malformed, NACKed, the reason published as
            # an event
            raw = Command("start-mission", "../x", vehicle=vid)
            slash = g.client.send_raw(vid, "start-mission", raw.to_json(), raw.id, 2.0)
            time.sleep(0.3)
            tel_events = list(g.events)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not hold.ok and hold.reason == "hold refused: on the ground (pre-flight, not armed)"
    assert not start.ok
    assert start.reason == "start-mission hop refused: on the ground (pre-flight, not armed)"
    assert not nosuch.ok and nosuch.reason.startswith(
        f"start-mission nosuch refused: unknown mission 'nosuch': no {mdir / 'nosuch.yaml'}"
    )
    assert not bad.ok and bad.reason.startswith(
        f"start-mission bad refused: {mdir / 'bad.yaml'}: segments[0].trajectory.duration_s:"
    )
    assert not dots.ok and "a plain name, no path" in dots.reason
    assert slash is not None and not slash.ok and slash.reason == "malformed"
    assert (
        "command-rejected",
        "malformed: start-mission: needs a mission NAME ([A-Za-z0-9_.-], 1-64) (from ground)",
    ) in tel_events
    refusals = [d for n, d in tel_events if n == "command"]  # the service's own record
    assert "hold  from ground: refused hold refused: on the ground (pre-flight, not armed)" in (
        refusals
    )
    recs = list(read_flight_log(log)[1])
    names = [r["name"] for r in recs if r["type"] == "event"]
    assert "armed" not in names and "operator-hold" not in names and "mission-start" not in names
    assert proc.returncode == 3, err  # nothing armed: stopped in pre-flight
