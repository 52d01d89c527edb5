"""Zenoh telemetry on loopback (issue 7 acceptance).

1. latency: the simulated vehicle's 100 Hz loop offers state (+ setpoint, observer, health) to
   a TelemetryPublisher; THREE subscriber processes decode each state and take
   recv wall clock - t_send_ns (stamped when the loop offered it): end to end through the queue,
   the worker, Zenoh and the decoder. Loss = states sent - states received, per subscriber.
2. stall: the same loop with one subscriber process that reads for 10 s, then is SIGSTOPped
   for 10 s (it stops reading; its socket fills); the loop's p99 jitter in the two windows.
   Run with normal telemetry, and with 16 kB events at 100 Hz added so that the stalled path
   really saturates (socket buffers full, Zenoh dropping); each at normal priority (at the
   mercy of whatever else the shared 2-core machine runs) and under SCHED_FIFO, as the service
   runs on the vehicle (deploy/), which isolates the effect of the stall from the machine load.
3. dashboard: the update rate the web page itself measures in headless Chromium (if present).

    python -m benchmarks zenoh
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from functools import partial
from pathlib import Path
from typing import Any

from benchmarks.rows import row
from offboard.app.ground.feeder import SimulatedFlight, feed, percentile
from offboard.io import telemetry as tm
from offboard.io.telemetry_pub import TelemetryPublisher
from offboard.io.zenoh_link import ground_link, open_session, service_link

CMD = "python -m benchmarks zenoh"
_row = partial(row, CMD)
HERE = Path(__file__).resolve().parent.parent


def subscriber(port: int, out: str, seconds: float) -> None:
    """Child process: count states of vehicle 'bench' and their latency."""
    rows: list[tuple[int, int]] = []

    def on(key: str, payload: bytes, _enc: str) -> None:
        now = time.time_ns()
        m = tm.decode(payload, "bench", "state")
        rows.append((m.seq, now - m.t_send_ns))

    with open_session(ground_link(f"tcp/127.0.0.1:{port}")) as s:
        s.subscribe("offboard/bench/state", on)
        time.sleep(seconds)
    Path(out).write_text(json.dumps(rows))


def _normal_priority() -> None:
    _set_fifo(False)


def _spawn(port: int, out: str, seconds: float) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "benchmarks.bench_zenoh", "sub", str(port), out, str(seconds)],
        cwd=HERE,
        preexec_fn=_normal_priority,  # subscribers run at normal priority
    )


def _wait_peers(session: Any, n: int, timeout_s: float = 15.0) -> None:
    end = time.monotonic() + timeout_s
    while len(session.peers()) < n:
        if time.monotonic() > end:
            raise RuntimeError(f"only {len(session.peers())} of {n} subscribers connected")
        time.sleep(0.05)
    time.sleep(0.7)  # subscriptions propagate


def latency(port: int = 7580, seconds: float = 10.0) -> list[dict[str, Any]]:
    tmp = tempfile.mkdtemp(prefix="bench-zenoh-")
    outs = [os.path.join(tmp, f"sub{i}.json") for i in range(3)]
    with open_session(service_link(f"tcp/127.0.0.1:{port}")) as srv:
        subs = [_spawn(port, o, seconds + 6.0) for o in outs]
        _wait_peers(srv, 3)
        pub = TelemetryPublisher(srv, "bench").start()
        jit = feed(pub, seconds, 100.0, SimulatedFlight())
        time.sleep(0.5)
        pub.close()
        sent = pub.stats().streams["state"].sent
        dropped = pub.stats().dropped_total
        for p in subs:
            p.wait(timeout=seconds + 30)
    lats: list[float] = []
    lost = []
    for o in outs:
        rows = json.loads(Path(o).read_text())
        lost.append(sent - len({seq for seq, _ in rows}))
        lats += [lat / 1e6 for _, lat in rows]
    rows_out = [
        {
            "name": "state 100 Hz to 3 subscribers: latency p50",
            "value": percentile(lats, 50),
            "unit": "ms",
            "command": CMD,
        },
        {
            "name": "state 100 Hz to 3 subscribers: latency p99",
            "value": percentile(lats, 99),
            "unit": "ms",
            "budget": "<= 5 ms",
            "command": CMD,
        },
        {
            "name": "state 100 Hz to 3 subscribers: latency max",
            "value": max(lats),
            "unit": "ms",
            "command": CMD,
        },
        {
            "name": f"states lost (of {sent} x 3 subscribers)",
            "value": float(sum(lost)),
            "unit": "samples",
            "budget": "0",
            "command": CMD,
        },
        {
            "name": "publisher queue drops during the latency run",
            "value": float(dropped),
            "unit": "samples",
            "budget": "0",
            "command": CMD,
        },
        {
            "name": "producer loop jitter p99 (3 subscribers)",
            "value": percentile(jit, 99) * 1e3,
            "unit": "ms",
            "command": CMD,
        },
    ]
    return rows_out


def _set_fifo(on: bool) -> bool:
    """SCHED_FIFO (priority 10) for the calling thread and the threads it creates next (the
    Zenoh runtime, the publisher's worker, the loop): how the service runs on the vehicle."""
    try:
        if on:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True
    except (PermissionError, OSError, AttributeError):
        return False


def stall(port: int, bulk: bool, window_s: float = 10.0, rt: bool = False) -> dict[str, float]:
    """A-B-A: reading for ``window_s``, SIGSTOPped for ``window_s``, reading again; the
    baseline is both reading windows (machine load drifts; the other engineers share it)."""
    if rt and not _set_fifo(True):
        return {
            k: math.nan
            for k in (
                "reading_p99_ms",
                "stalled_p99_ms",
                "delta_ms",
                "offer_reading_p99_us",
                "offer_stalled_p99_us",
                "zenoh_or_queue_drops",
                "load",
            )
        }
    try:
        return _stall(port, bulk, window_s)
    finally:
        if rt:
            _set_fifo(False)


def _stall(port: int, bulk: bool, window_s: float) -> dict[str, float]:
    tmp = tempfile.mkdtemp(prefix="bench-zenoh-")
    out = os.path.join(tmp, "sub.json")
    total = 3 * window_s + 1.0
    with open_session(service_link(f"tcp/127.0.0.1:{port}")) as srv:
        sub = _spawn(port, out, total + 12.0)
        _wait_peers(srv, 1)
        pub = TelemetryPublisher(srv, "bench").start()
        stop = threading.Event()
        blob = "x" * 16000

        def bulk_events() -> None:
            k = 0
            while not stop.wait(0.01):
                pub.event("bulk", blob, t=k * 0.01)
                k += 1

        th_bulk = threading.Thread(target=bulk_events, daemon=True)
        result: dict[str, list[float]] = {}

        def loop() -> None:
            result["offer"] = []
            result["jit"] = feed(pub, total, 100.0, SimulatedFlight(), offer_times=result["offer"])

        th = threading.Thread(target=loop, name="producer-loop")
        t0 = time.monotonic()
        th.start()
        if bulk:
            th_bulk.start()
        time.sleep(max(0.0, t0 + window_s + 0.5 - time.monotonic()))
        os.kill(sub.pid, signal.SIGSTOP)
        time.sleep(max(0.0, t0 + 2 * window_s + 0.5 - time.monotonic()))
        os.kill(sub.pid, signal.SIGCONT)
        th.join()
        stop.set()
        st = pub.stats()
        pub.close()
        sub.wait(timeout=60)
    jit = result["jit"]
    n = int(window_s * 100)
    reading = jit[100:n] + jit[2 * n + 150 : 3 * n + 50]
    stalled = jit[n + 100 : 2 * n + 50]  # from 0.5 s after the SIGSTOP to the SIGCONT
    a, b = percentile(reading, 99) * 1e3, percentile(stalled, 99) * 1e3
    off = result["offer"]
    oa = percentile(off[100:n] + off[2 * n + 150 : 3 * n + 50], 99) * 1e6
    ob = percentile(off[n + 100 : 2 * n + 50], 99) * 1e6
    return {
        "reading_p99_ms": a,
        "stalled_p99_ms": b,
        "delta_ms": b - a,
        "offer_reading_p99_us": oa,
        "offer_stalled_p99_us": ob,
        "zenoh_or_queue_drops": float(st.dropped_total),
        "load": os.getloadavg()[0],
    }


def dashboard_rate(port: int = 7590, seconds: float = 6.0) -> float | None:
    import shutil

    chromium, driver_bin = shutil.which("chromium"), shutil.which("chromedriver")
    if chromium is None or driver_bin is None:
        return None
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    from offboard.app.ground.station import GroundStation
    from offboard.app.ground.web import Dashboard

    with open_session(service_link(f"tcp/127.0.0.1:{port}")) as srv:
        gs = GroundStation(ground_link(f"tcp/127.0.0.1:{port}")).start()
        dash = Dashboard(gs.snapshot, port=0).start()
        pubs = [TelemetryPublisher(srv, v).start() for v in ("uav1", "uav2", "uav3")]
        stop = threading.Event()
        ths = [
            threading.Thread(
                target=feed, args=(p, 60.0, 100.0, SimulatedFlight(phase=i), stop), daemon=True
            )
            for i, p in enumerate(pubs)
        ]
        for t in ths:
            t.start()
        opts = webdriver.ChromeOptions()
        opts.binary_location = chromium
        user_dir = tempfile.mkdtemp(prefix="chromium-")
        for a in (
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={user_dir}",
        ):
            opts.add_argument(a)
        drv = webdriver.Chrome(service=Service(executable_path=driver_bin), options=opts)
        try:
            drv.get(dash.url)
            time.sleep(2.0)
            f0 = drv.execute_script("return window.__offboard.frames")
            t0 = time.monotonic()
            time.sleep(seconds)
            f1 = drv.execute_script("return window.__offboard.frames")
            rate = (f1 - f0) / (time.monotonic() - t0)
        finally:
            drv.quit()
            stop.set()
            for t in ths:
                t.join(timeout=5)
            dash.close()
            gs.close()
            for p in pubs:
                p.close()
    return float(rate)


def run() -> list[dict[str, Any]]:
    rows = latency()
    port = 7581
    for rt in (False, True):
        for bulk in (False, True):
            r = stall(port, bulk, rt=rt)
            port += 1
            tag = ("SCHED_FIFO, " if rt else "") + (
                "+ 1.6 MB/s bulk events" if bulk else "normal telemetry"
            )
            rows += [
                _row(f"loop jitter p99, subscriber reading ({tag})", r["reading_p99_ms"], "ms"),
                _row(
                    f"loop jitter p99, subscriber stopped 10 s ({tag})", r["stalled_p99_ms"], "ms"
                ),
                _row(
                    f"change of loop jitter p99 under the stall ({tag})",
                    r["delta_ms"],
                    "ms",
                    "< 0.2 ms",
                ),
                _row(
                    f"offer_* calls per tick p99, reading ({tag})", r["offer_reading_p99_us"], "us"
                ),
                _row(
                    f"offer_* calls per tick p99, stopped ({tag})", r["offer_stalled_p99_us"], "us"
                ),
                _row(f"publisher queue drops ({tag})", r["zenoh_or_queue_drops"], "samples"),
                _row(f"1-min load average of the machine ({tag}; 2 cores)", r["load"], ""),
            ]
    rate = dashboard_rate()
    if rate is not None:
        rows.append(
            _row(
                "web dashboard update rate (headless Chromium, 3 vehicles)", rate, "Hz", ">= 10 Hz"
            )
        )
    return rows


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "sub":
        subscriber(int(sys.argv[2]), sys.argv[3], float(sys.argv[4]))
    else:
        for r in run():
            print(r)
