"""The demo's service CPU alone: ``offboard demo`` (Kinect 30 Hz through the vision pipeline,
loop 100 Hz, Zenoh telemetry, the flight log, MAVSDK beside pymavlink) with nothing else of
ours running. Rows: the service process's CPU over the flight as the demo reports it
(utime + stime of all its threads over the flight's wall time, ``service_cpu_percent``), the
same split by thread (read from ``/proc/<pid>/task`` between the first record of the flight
log and the end of the flight), the flight's outcome, and the machine's load average before
and after: the machine is shared, so the figures are for the machine as it was. CPU time, not
wall time, is what is measured, so load slows the flight more than it moves the figure.

Run inside ``/work/bin/isolated`` or any private network namespace (the demo's Zenoh port is
fixed)."""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

CMD = "python -m benchmarks service_cpu"
ROOT = Path(__file__).resolve().parents[1]
RUNS = 3
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def thread_ticks(pid: int) -> dict[tuple[int, str], int]:
    """utime + stime (clock ticks) of every thread of ``pid``, keyed by (tid, name)."""
    out: dict[tuple[int, str], int] = {}
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            stat = (task / "stat").read_text()
            name = (task / "comm").read_text().strip()
        except OSError:  # the thread ended between the listing and the read
            continue
        fields = stat.rsplit(")", 1)[1].split()
        out[(int(task.name), name)] = int(fields[11]) + int(fields[12])
    return out


def _group(tid: int, pid: int, name: str) -> str:
    """Threads folded into parts: the main thread (the event loop: MAVLink, control, estimator,
    the safety guard), Zenoh's runtime (named by Rust), and the Python threads (OS-named
    ``python``: the vision bridge, the telemetry publisher, the flight-log writer, MAVSDK's
    feeder and workers)."""
    if tid == pid:
        return "main thread (event loop)"
    if name.split("-")[0] in ("rx", "tx", "net", "acc", "app") or name.startswith("pyo3"):
        return "Zenoh runtime threads"
    if name == "python":
        return "other Python threads (vision, telemetry, log, MAVSDK feeder)"
    return f"other threads ({name})"


def one_flight(out_dir: Path) -> dict[str, Any]:
    """One demo; its JSON figures plus ``threads_percent`` (part -> % of a core)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    log = out_dir / "flight.jsonl"
    p = subprocess.Popen(
        [sys.executable, "-m", "offboard.app.cli", "demo", "--json", "--no-plot",
         "--out", str(out_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=ROOT,
    )
    first: dict[tuple[int, str], int] = {}
    last: dict[tuple[int, str], int] = {}
    t_first = t_last = math.nan
    while p.poll() is None:
        snap = thread_ticks(p.pid)
        now = time.monotonic()
        if not first and log.exists() and log.stat().st_size > 0:
            first, t_first = snap, now
        if first and snap:
            last, t_last = {**last, **snap}, now  # an ended thread keeps its last reading
        time.sleep(0.5)
    out, _ = p.communicate()
    res: dict[str, Any] = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    parts: dict[str, float] = defaultdict(float)
    wall = t_last - t_first
    for key, ticks in last.items():
        share = 100.0 * (ticks - first.get(key, 0)) / TICKS_PER_S / wall
        parts[_group(key[0], p.pid, key[1])] += share
    res["threads_percent"] = dict(parts)
    return res


def run() -> list[dict[str, Any]]:
    load0 = os.getloadavg()[0]
    cpu: list[float] = []
    parts: dict[str, list[float]] = defaultdict(list)
    done = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(RUNS):
            r = one_flight(Path(tmp) / f"run{i}")
            cpu.append(float(r.get("service_cpu_percent", math.nan)))
            done += bool(r.get("mission_completed"))
            for k, v in r["threads_percent"].items():
                parts[k].append(v)
            split = ", ".join(f"{k} {v:.1f}" for k, v in sorted(r["threads_percent"].items()))
            print(f"   run {i}: {r.get('reason')}, cpu {cpu[-1]:.1f} % ({split})", flush=True)
    load1 = os.getloadavg()[0]
    rows: list[dict[str, Any]] = [
        {"name": "demo alone (Kinect 30 Hz + vision, loop 100 Hz, telemetry, log, MAVSDK): "
                 f"service process CPU (all threads), median of {RUNS}",
         "value": statistics.median(cpu), "unit": "% of a core", "budget": "<= 10 %",
         "command": CMD},
        {"name": "service process CPU, worst run", "value": max(cpu), "unit": "% of a core",
         "command": CMD},
        {"name": f"missions completed, of {RUNS}", "value": float(done), "unit": "runs",
         "command": CMD},
    ]
    for k in sorted(parts):
        rows.append({"name": f"  of which {k} (median)", "value": statistics.median(parts[k]),
                     "unit": "% of a core", "command": CMD})
    rows.append({"name": "load average (1 min) before / after", "value": load0,
                 "unit": f"/ {load1:.2f}", "command": CMD})
    return rows
