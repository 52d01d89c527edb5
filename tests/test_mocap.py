"""Motion capture as a position source: the offboard.mocap/1 schema, the run config, the Zenoh
source (real Zenoh sessions on loopback) with malformed fixes, and ``offboard mocap replay``."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from offboard.config.errors import ConfigError
from offboard.config.service import load_service_config
from offboard.io.mocap import (
    SCHEMA,
    FixClock,
    FixError,
    MocapFix,
    ZenohMocapSource,
    decode_fix,
    encode_fix,
)
from offboard.io.zenoh_link import LinkConfig, open_session

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "mission_configs" / "missions" / "hover.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def good(t: float, **kw: Any) -> dict[str, Any]:
    return {"schema": SCHEMA, "t": t, "p": [0.1, -0.2, 1.0], **kw}


# --- the schema ----------------------------------------------------------------------------------


def test_a_fix_round_trips_with_its_optional_fields() -> None:
    f = MocapFix(12.5, (0.1, 0.2, 0.3), (1.0, 0.0, 0.0, 0.0), (1e-6,) * 9, 7, "s500-1")
    assert decode_fix(encode_fix(f)) == f
    g = decode_fix(json.dumps(good(3.0, cov=[1e-4, 2e-4, 3e-4])).encode())
    assert g.cov == (1e-4, 0.0, 0.0, 0.0, 2e-4, 0.0, 0.0, 0.0, 3e-4) and g.q_LB is None


@pytest.mark.parametrize(
    ("payload", "reason", "says"),
    [
        (b"{not json", "json", "not JSON"),
        (b"\xff\xfe", "json", "not JSON"),
        (b"[1, 2, 3]", "json", "JSON object"),
        (json.dumps({**good(1.0), "schema": "offboard.mocap/2"}).encode(), "schema", "schema"),
        (json.dumps({"t": 1.0, "p": [0, 0, 0]}).encode(), "schema", "schema"),
        (json.dumps({"schema": SCHEMA, "p": [0, 0, 0]}).encode(), "schema", "missing key 't'"),
        (json.dumps(good(1.0, p=[0, 0])).encode(), "schema", "p: expected a list of 3"),
        (json.dumps(good(1.0, p=["a", 0, 0])).encode(), "schema", "expected numbers"),
        (json.dumps(good(1.0, extra=1)).encode(), "schema", "unknown key"),
        (json.dumps(good(1.0, q=[2.0, 0, 0, 0])).encode(), "schema", "unit quaternion"),
        (json.dumps(good(1.0, cov=[1, 2, 3, 4, 5, 6, 7, 8, 9])).encode(), "schema", "symmetric"),
        (json.dumps(good(1.0, cov=[-1, 0, 0])).encode(), "schema", ">= 0"),
        (b'{"schema": "offboard.mocap/1", "t": 1.0, "p": [NaN, 0, 0]}', "non-finite", "p"),
        (b'{"schema": "offboard.mocap/1", "t": Infinity, "p": [0, 0, 0]}', "non-finite", "t"),
        (json.dumps(good(True)).encode(), "schema", "t: expected a number"),
    ],
)
def test_a_malformed_fix_is_named_with_its_reason(payload: bytes, reason: str, says: str) -> None:
    with pytest.raises(FixError) as exc:
        decode_fix(payload)
    assert exc.value.reason == reason and says in str(exc.value)


def test_the_synced_clock_measures_the_age_in_service_seconds() -> None:
    fc = FixClock("synced", clock=lambda: 100.0, time_scale=2.0, wall=lambda: 1000.0)
    t_cap, t_rx, age = fc.to_local(999.99)  # captured 10 ms ago (wall): 20 ms at 2x
    assert t_rx == 100.0 and age == pytest.approx(0.02) and t_cap == pytest.approx(99.98)
    fm = FixClock("map", clock=lambda: 50.0, latency_s=0.01)
    assert fm.to_local(7.0)[0] == pytest.approx(49.99)


# --- the run config ------------------------------------------------------------------------------


def write_config(tmp: Path, camera: str) -> Path:
    p = tmp / "run.yaml"
    p.write_text(f"schema: offboard.service/1\ncamera: {camera}\nmission: {MISSION}\n")
    return p


def test_the_run_config_reads_and_checks_a_zenoh_camera(tmp_path: Path) -> None:
    cfg = load_service_config(
        write_config(tmp_path, '{source: zenoh, key: mocap/a, endpoint: "tcp/127.0.0.1:7999"}')
    )
    cam = cfg.camera
    assert (cam.source, cam.key, cam.endpoint, cam.listen, cam.clock) == (
        "zenoh", "mocap/a", "tcp/127.0.0.1:7999", False, "synced"
    )
    bad = {
        "{source: zenoh}": "camera.key: required",
        "{source: zenoh, key: 'mocap/*'}": "camera.key",
        "{source: zenoh, key: m, endpoint: 'nowhere'}": "camera.endpoint",
        "{source: zenoh, key: m, clock: gps}": "camera.clock",
        "{source: zenoh, key: m, max_age_s: 2}": "camera.max_age_s",
        "{source: synthetic, key: m}": "camera.key: only with source: zenoh",
    }
    for camera, says in bad.items():
        with pytest.raises(ConfigError) as exc:
            load_service_config(write_config(tmp_path, camera))
        assert says in str(exc.value), (camera, str(exc.value))


# --- the Zenoh source ----------------------------------------------------------------------------


def wait_for(cond: Any, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def test_bad_fixes_are_counted_and_dropped_with_an_event_and_good_ones_flow() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    fixes: list[tuple[float, tuple[float, float, float], float]] = []
    events: list[tuple[str, str, str]] = []
    t_svc = time.monotonic

    async def go() -> None:
        loop = asyncio.get_running_loop()
        src = ZenohMocapSource(
            lambda: open_session(LinkConfig(mode="peer", connect=(ep,))),
            "mocap/v1",
            FixClock("synced", t_svc),
            max_age_s=0.2,
            on_event=lambda n, d, lvl: events.append((n, d, lvl)),
        )
        src.start(loop, lambda tc, p, tr: fixes.append((tc, p, tr)))
        bridge = open_session(LinkConfig(mode="peer", listen=(ep,)))
        try:
            # the bridge connects when it can: wait until a good fix arrives
            deadline = time.monotonic() + 30.0
            while not fixes and time.monotonic() < deadline:
                bridge.put("mocap/v1", json.dumps(good(time.time())).encode(), "application/json")
                await asyncio.sleep(0.1)
            assert fixes, "no fix through Zenoh"
            now = time.time()
            bad = [
                b"{oops",
                json.dumps({**good(now), "schema": "vicon/1"}).encode(),
                b'{"schema": "offboard.mocap/1", "t": %f, "p": [NaN, 0, 0]}' % now,
                json.dumps(good(now - 1.0)).encode(),  # one second old
                json.dumps(good(now + 1.0)).encode(),  # from the future
            ]
            for b in bad:
                bridge.put("mocap/v1", b, "application/json")
            n0 = len(fixes)
            for _k in range(5):
                bridge.put("mocap/v1", json.dumps(good(time.time())).encode(), "application/json")
                await asyncio.sleep(0.02)
            deadline = time.monotonic() + 10.0
            def pending() -> bool:
                return len(fixes) < n0 + 5 or sum(src.dropped.values()) < 5

            while pending() and time.monotonic() < deadline:  # noqa: ASYNC110 (Zenoh's thread)
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.1)  # the events hop to the loop after the counters
            assert src.dropped["json"] == 1 and src.dropped["schema"] == 1
            assert src.dropped["non-finite"] == 1 and src.dropped["old"] == 1
            assert src.dropped["future"] == 1
            assert len(fixes) == n0 + 5 and src.fixes == len(fixes)
            # an old capture time is also one not newer than the last fused
            stale = json.dumps(good(src.last.t if src.last else 0.0)).encode()
            assert not src.handle(stale) and src.dropped["out-of-order"] == 1
        finally:
            src.stop()
            bridge.close()

    asyncio.run(go())
    drops = [e for e in events if e[0] == "mocap-drop"]
    assert {d.split(" fix ")[0] for _n, d, _l in drops} >= {
        "json", "schema", "non-finite", "old", "future"
    }
    assert all(lvl == "warning" for _n, _d, lvl in drops)
    assert any("not JSON" in d for _n, d, _l in drops)
    for tc, p, tr in fixes:
        assert p == (0.1, -0.2, 1.0) and 0.0 <= tr - tc < 0.2 and math.isfinite(tc)


def test_a_storm_of_bad_fixes_says_so_once_a_second_not_per_fix() -> None:
    events: list[str] = []
    src = ZenohMocapSource(
        lambda: None, "k", FixClock("synced", time.monotonic), on_event=lambda n, d, lvl:
        events.append(d)
    )
    for _ in range(500):
        assert not src.handle(b"garbage")
    assert src.dropped["json"] == 500 and len(events) == 1 and "(1 so far)" in events[0]


# --- offboard mocap replay -----------------------------------------------------------------------


def replay_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "offboard.app.cli", "mocap", "replay", *args]


@pytest.mark.parametrize("kind", ["csv", "jsonl"])
def test_replay_publishes_a_recorded_trajectory_with_noise_and_latency(
    tmp_path: Path, kind: str
) -> None:
    n = 60
    path = tmp_path / f"traj.{kind}"
    if kind == "csv":
        rows = ["t,x,y,z,qw,qx,qy,qz"]
        rows += [f"{i * 0.01},{i * 0.001},0.5,1.0,1,0,0,0" for i in range(n)]
        path.write_text("\n".join(rows) + "\n")
    else:
        path.write_text(
            "".join(json.dumps({"schema": SCHEMA, "t": 100 + i * 0.01, "p": [i * 0.001, 0.5, 1.0]})
                    + "\n" for i in range(n))
        )
    ep = f"tcp/127.0.0.1:{free_port()}"
    got: list[tuple[float, bytes]] = []
    sub = open_session(LinkConfig(mode="peer", listen=(ep,)))
    sub.subscribe("mocap/**", lambda _k, p, _e: got.append((time.time(), p)))
    try:
        res = subprocess.run(
            replay_cmd(str(path), "--connect", ep, "--key", "mocap/t", "--noise-m", "0.005",
                       "--latency-s", "0.02", "--speed", "0.25", "--json"),
            capture_output=True, text=True, timeout=120, cwd=ROOT,
        )
    finally:
        sub.close()
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1])["published"] == n
    # the connection comes up while the first fixes go out: most of them arrive
    assert len(got) > n // 2, len(got)
    fixes = [(rx, decode_fix(p)) for rx, p in got]
    for rx, f in fixes:
        assert rx - f.t >= 0.019  # held for its latency
        assert abs(f.p_L[1] - 0.5) < 0.03 and f.cov is not None
    dev = [f.p_L[2] - 1.0 for _rx, f in fixes]
    assert 0.002 < (sum(d * d for d in dev) / len(dev)) ** 0.5 < 0.01


def test_replay_names_a_bad_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,0,0,1\n0.01,0,zero,1\n")
    res = subprocess.run(replay_cmd(str(bad)), capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and f"{bad}:3:" in res.stderr
    back = tmp_path / "back.jsonl"
    back.write_text(json.dumps(good(2.0)) + "\n" + json.dumps(good(1.0)) + "\n")
    res = subprocess.run(replay_cmd(str(back)), capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and f"{back}:2: t=1.0 not after" in res.stderr
    res = subprocess.run(replay_cmd("sitl:notaport"), capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and "sitl:PORT" in res.stderr


def test_replay_turns_offboard_sitl_truth_into_fixes(tmp_path: Path) -> None:
    """``offboard sitl --truth-port P`` + ``offboard mocap replay sitl:P``: the simulated
    vehicle's pose reaches a subscriber as fixes (the replay exits once the vehicle stops)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tcp/127.0.0.1:{free_port()}"
    got: list[bytes] = []
    sub = open_session(LinkConfig(mode="peer", listen=(ep,)))
    sub.subscribe("mocap/**", lambda _k, p, _e: got.append(p))
    replay = subprocess.Popen(
        replay_cmd(f"sitl:{port}", "--connect", ep, "--idle-exit-s", "1", "--json",
                   "--latency-s", "0.02", "--log", str(tmp_path / "bridge.jsonl")),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )
    try:
        sitl = subprocess.run(
            [sys.executable, "-m", "offboard.app.cli", "sitl", "--instance", "9",
             "--truth-port", str(port), "--duration", "4", "--gcs-port", "0"],
            capture_output=True, text=True, timeout=120, cwd=ROOT,
        )
        assert sitl.returncode == 0, sitl.stderr
        assert f"true pose to UDP port {port}" in sitl.stdout + sitl.stderr
        out, err = replay.communicate(timeout=60)
    finally:
        if replay.poll() is None:
            replay.kill()
            replay.wait()
        sub.close()
    assert replay.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["published"] > 200
    assert len(got) > 100
    f = decode_fix(got[-1])
    assert f.q_LB is not None and abs(f.p_L[2]) < 0.05  # on the ground, disarmed
    logged = (tmp_path / "bridge.jsonl").read_text().splitlines()
    assert len(logged) > 200 and {"t", "t_mono", "p_true", "p_sent"} <= set(json.loads(logged[0]))
