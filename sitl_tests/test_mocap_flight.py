"""A flight on motion capture: the simulated vehicle's true pose -> ``offboard mocap replay
sitl:PORT`` (5 mm noise, 20 ms latency) -> Zenoh -> ``camera: {source: zenoh}`` -> the service's
latency-compensated estimator; its estimate is compared with the truth the bridge saw."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offboard.app.cmd_run import source_factory
from offboard.app.service.service import FlightService
from offboard.config.service import load_service_config
from offboard.io.flightlog import read_flight_log
from sitl_tests.harness import REAL_PX4, ROOT, fly, names, run_config, vehicle

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(REAL_PX4 is not None, reason="needs the simulated vehicle's truth"),
]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def figure(png: Path, t: np.ndarray, est: np.ndarray, truth: np.ndarray, ref: np.ndarray) -> None:
    """Top view of the flight (truth, estimate, reference) and |estimate - truth| over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [1, 1.6]})
    a.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
    a.plot(truth[:, 0], truth[:, 1], lw=2, label="truth (simulated vehicle)")
    a.plot(est[:, 0], est[:, 1], lw=1, label="service estimate (mocap fixes)")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.set_aspect("equal")
    a.legend(fontsize=8, loc="lower left")
    a.set_title("ch3 circle flown on Zenoh mocap fixes")
    e = np.linalg.norm(est - truth, axis=1) * 1e3
    b.plot(t - t[0], e, lw=0.8)
    b.set_xlabel("t (s)")
    b.set_ylabel("|estimate - truth| (mm)")
    rms = float(np.sqrt(np.mean(e**2)))
    b.set_title(f"own-estimate error: RMS {rms:.1f} mm (5 mm noise, 20 ms latency, 100 Hz)")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def test_the_circle_flown_on_mocap_fixes_tracks_the_truth(tmp_path: Path) -> None:
    instance = 47
    truth_port, zenoh_port = free_port(socket.SOCK_DGRAM), free_port()
    base = run_config(tmp_path, "ch3-circle", instance)
    text = base.path.read_text().replace(
        "camera: {source: px4}",
        f'camera: {{source: zenoh, key: mocap/sitl-{instance}, '
        f'endpoint: "tcp/127.0.0.1:{zenoh_port}", pos_sigma_m: 0.01}}',
    ).replace("vision_message: none", "vision_message: odometry")
    cfg_path = tmp_path / "mocap.yaml"
    cfg_path.write_text(text)
    cfg = load_service_config(cfg_path)
    assert cfg.camera.source == "zenoh"
    bridge_log = tmp_path / "bridge.jsonl"
    cmd = [sys.executable, "-m", "offboard.app.cli", "mocap", "replay", f"sitl:{truth_port}"]
    cmd += ["--key", f"mocap/sitl-{instance}", "--listen", f"tcp/127.0.0.1:{zenoh_port}"]
    cmd += ["--noise-m", "0.005", "--latency-s", "0.02", "--rate-hz", "100", "--json"]
    cmd += ["--log", str(bridge_log), "--idle-exit-s", "3", "--realtime-priority", "40"]
    # real time: the truth is aligned with the service's log on the shared monotonic clock
    with vehicle(
        instance,
        tmp_path,
        speed=1.0,
        inner="smc",
        inner_rate_hz=500.0,
        truth_port=truth_port,
        realtime_priority=45,  # the vehicle and the bridge stand for hardware of their own
    ) as h:
        bridge = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
        )
        try:
            assert bridge.stdout is not None
            first = bridge.stdout.readline()
            assert "mocap/sitl-47" in first, (first, bridge.stderr.read() if bridge.stderr else "")
            svc = FlightService(
                cfg,
                source_factory=source_factory(cfg),
                time_scale=1.0,
                log_path=tmp_path / "flight.jsonl",
            )
            res = fly(svc)
        finally:
            if h is not None:
                h.stop()  # the truth stops: the bridge exits after --idle-exit-s
            out, err = bridge.communicate(timeout=30)
    assert res.ok and res.mission_completed and res.landed, (res.reason, res.events[-8:])
    assert bridge.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["published"] > 2000
    assert "mocap" in names(res)
    src = svc.source
    print(f"mocap fixes {src.fixes}, dropped {src.dropped}")
    assert src.fixes > 4000
    # on a loaded machine a fix can arrive late: it is dropped as old, never fused; nothing the
    # replay sends is malformed
    assert {k for k, n in src.dropped.items() if n} <= {"old"}

    truth = [json.loads(line) for line in bridge_log.read_text().splitlines()]
    t_truth = np.array([r["t_mono"] for r in truth])
    p_truth = np.array([r["p_true"] for r in truth])
    noise = np.array([r["p_sent"] for r in truth]) - p_truth
    assert 0.004 < float(np.std(noise)) < 0.006  # the bridge did add the 5 mm noise
    _meta, recs = read_flight_log(tmp_path / "flight.jsonl")
    ticks = [r for r in recs if r["type"] == "tick" and r.get("ctl")]
    assert len(ticks) > 4000
    t = np.array([r["t"] for r in ticks])
    est = np.array([r["state"]["p_L"] for r in ticks])
    inside = (t > t_truth[0]) & (t < t_truth[-1])
    ref = np.column_stack([np.interp(t[inside], t_truth, p_truth[:, k]) for k in range(3)])
    err = np.linalg.norm(est[inside] - ref, axis=1)
    rms = float(np.sqrt(np.mean(err**2)))
    print(f"own-estimate RMS vs truth on mocap fixes: {rms * 1e3:.1f} mm (max {err.max():.3f} m)")
    assert rms <= 0.03
    out = os.environ.get("OFFBOARD_MOCAP_FIGURE")  # the docs' figure
    if out:
        refp = np.array([r["ref"]["p"] for r in ticks])[inside]
        figure(Path(out), t[inside], est[inside], ref, refp)
