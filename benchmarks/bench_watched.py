"""`offboard demo` watched: five flights, each with `offboard ground --web` on its telemetry, a
headless Chromium on the dashboard and a CPU-bound job pinned to one core (the test
``tests/test_demo_watched.py`` is one of them). Rows: how many completed, the truth RMS, the
dashboard's jitter p99 cells (all finite once the first health sample is shown), and the CPU of
the demo's service process (all its threads: utime + stime over the flight, with the demo's
own ground counter), plus the machine's load average: the figures are for the machine as it
was. The logs of a flight that did not complete are kept in ``out/bench-watched/runN``. Run
inside a private network namespace (fixed Zenoh port)."""

from __future__ import annotations

import math
import os
import shutil
import statistics
import tempfile
from pathlib import Path
from typing import Any

from tests.watched_demo import watched_demo

CMD = "python -m benchmarks watched"
KEEP = Path(__file__).resolve().parents[1] / "out" / "bench-watched"  # failed flights' logs
RUNS = 5


def _finite(cell: str | None) -> bool:
    try:
        return math.isfinite(float(cell or "nan"))
    except ValueError:
        return False


def run() -> list[dict[str, Any]]:
    load0 = os.getloadavg()[0]
    done, rms, cpu, gaps, jit = 0, [], [], 0, []
    with tempfile.TemporaryDirectory() as tmp:
        alone = watched_demo(Path(tmp) / "alone", hog=False, browser=False)
        cpu_alone = float(alone.get("service_cpu_percent", math.nan))
        print(f"   unwatched: {alone.get('reason')}, cpu {cpu_alone:.1f} %", flush=True)
        for i in range(RUNS):
            r = watched_demo(Path(tmp) / f"run{i}")
            ok = bool(r.get("mission_completed")) and (r.get("pos_rms_m") or {}).get(
                "norm", math.inf
            ) <= 0.06
            if not ok:  # the logs of a failed flight are kept for its diagnosis
                shutil.copytree(Path(tmp) / f"run{i}", KEEP / f"run{i}", dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("chromium-*"))
            done += ok
            rms.append((r.get("pos_rms_m") or {}).get("norm", math.nan))
            cpu.append(float(r.get("service_cpu_percent", math.nan)))
            jit.append(float(r.get("loop_jitter_p99_ms", math.nan)))
            cells = [c for _m, c in r["page"]["jitter_cells"]]
            first = next((k for k, c in enumerate(cells) if _finite(c)), len(cells))
            gaps += sum(1 for c in cells[first:] if not _finite(c)) + (first == len(cells))
            print(f"   run {i}: completed {ok}, rms {rms[-1]}, {r.get('reason')}, "
                  f"cpu {cpu[-1]:.1f} %, jitter p99 {jit[-1]:.2f} ms", flush=True)
    load1 = os.getloadavg()[0]
    flown = [x for x in rms if math.isfinite(x)] or [math.nan]  # a mission cut short has none
    return [
        {"name": f"watched demo (Chromium + ground + 1-core CPU hog): missions completed with "
                 f"truth RMS <= 0.06 m, of {RUNS}", "value": float(done), "unit": "runs",
         "budget": f"{RUNS} of {RUNS}", "command": CMD},
        {"name": f"watched demo: truth RMS, median of the {len(flown)} scored runs",
         "value": statistics.median(flown), "unit": "m", "budget": "<= 0.06 m", "command": CMD},
        {"name": "watched demo: truth RMS, worst scored run", "value": max(flown), "unit": "m",
         "command": CMD},
        {"name": "watched demo: dashboard jitter p99 cells not finite after the first",
         "value": float(gaps), "unit": "reads", "budget": "0", "command": CMD},
        {"name": "watched demo: service loop jitter p99 (whole flight), median",
         "value": statistics.median(jit), "unit": "ms", "command": CMD},
        {"name": "watched demo: service process CPU (all threads), median", "value":
         statistics.median(cpu), "unit": "% of a core", "command": CMD},
        {"name": "demo with the ground station only (no browser, no hog): service process CPU "
                 "(all threads; Kinect 30 Hz, loop 100 Hz, telemetry)", "value": cpu_alone,
         "unit": "% of a core", "budget": "<= 10 % (not met)", "command": CMD},
        {"name": "load average (1 min) before / after", "value": load0,
         "unit": f"/ {load1:.2f}", "command": CMD},
    ]
