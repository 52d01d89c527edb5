"""The px4-sih profile's acceptance flights: ``offboard demo --profile px4-sih --json`` under the
gust (from 0.5 m above the take-off height) on seeds 1-5, three ways:

- ``kinect``: the demo's own pipeline (virtual Kinect -> detection -> IMU Kalman -> NDO +
  backstepping/SMC), scored on the truth against the reference;
- ``px4``: ``camera: px4`` (PX4's drifting EKF-like estimate is the service's position), scored
  on the service's own estimate against the reference;
- ``pid``: the same as ``px4`` with the PX4-style position controller (``pid``, no observer).

Flights run one after the other (each is a real-time flight with its own processes; run the
script under ``nice``), the simulated vehicle at SCHED_FIFO 60 so that a loaded machine does not
starve the stand-in for the Pixhawk's own CPU.
``python -m benchmarks.bench_px4sih_flights [--seeds 1,2,3,4,5] [--which kinect,px4,pid]
[--out out/px4sih]`` flies and prints the side-by-side table; results are kept per flight in
OUT/<which>-<seed>.json, so ``--report`` prints the table from what was flown.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {
    "kinect": ROOT / "mission_configs" / "flight" / "demo-px4sih.yaml",
    "px4": ROOT / "mission_configs" / "flight" / "demo-px4sih-px4.yaml",
    "pid": ROOT / "mission_configs" / "flight" / "demo-px4sih-px4-pid.yaml",
}
SEEDS = (1, 2, 3, 4, 5)
OUT = ROOT / "out" / "px4sih"
# the vehicle stands for the Pixhawk's own CPU: above the service's loop (50), as the fleet demo
VEHICLE_PRIORITY = 60


def fly(which: str, seed: int, out: Path) -> dict[str, Any]:
    cmd = [
        sys.executable, "-m", "offboard.app.cli", "demo", "--profile", "px4-sih", "--json",
        "--no-plot", "--seed", str(seed), "--config", str(CONFIGS[which]),
        "--out", str(out / f"{which}-{seed}"), "--vehicle-priority", str(VEHICLE_PRIORITY),
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    res: dict[str, Any] = json.loads(lines[-1]) if lines else {"error": p.stderr[-500:]}
    (out / f"{which}-{seed}.json").write_text(json.dumps(res))
    return res


def _norm(d: Any) -> float:
    return float(d["norm"]) if isinstance(d, dict) and d.get("norm") is not None else math.nan


def gap_ticks(out: Path, which: str, seed: int) -> int:
    """Control ticks of the flight that followed missed ones (the loaded machine stalled the
    service): across those the observer holds its estimate while the gust goes on."""
    from offboard.io.flightlog import read_flight_log

    f = out / f"{which}-{seed}" / "flight.jsonl"
    if not f.exists():
        return -1
    _meta, recs = read_flight_log(f)
    return sum(1 for r in recs if r.get("type") == "tick" and r.get("ctl") and r.get("gap"))


def load(out: Path, which: str, seeds: tuple[int, ...]) -> list[dict[str, Any] | None]:
    res: list[dict[str, Any] | None] = []
    for s in seeds:
        f = out / f"{which}-{s}.json"
        res.append(json.loads(f.read_text()) if f.exists() else None)
    return res


def report(out: Path, seeds: tuple[int, ...]) -> list[dict[str, Any]]:
    """Print the side-by-side table; return the benchmark rows."""
    data = {w: load(out, w, seeds) for w in CONFIGS}
    print(f"{'seed':>4} | {'kinect: landed done rms max':>30} | {'px4: done own-rms':>20} | "
          f"{'pid: done own-rms':>20} | pid/px4 | gap ticks k/px4/pid")
    for i, s in enumerate(seeds):
        k, p, q = data["kinect"][i], data["px4"][i], data["pid"][i]

        def ks(r: dict[str, Any] | None) -> str:
            if r is None:
                return "-"
            return (f"{r.get('landed')!s:>6} {r.get('mission_completed')!s:>5} "
                    f"{_norm(r.get('pos_rms_m')):6.3f} {_norm(r.get('pos_max_m')):6.3f}")

        def ps(r: dict[str, Any] | None) -> str:
            if r is None:
                return "-"
            own = r.get("own_pos_rms_m")
            return f"{r.get('mission_completed')!s:>5} {own if own is not None else math.nan:8.3f}"

        ratio = math.nan
        if p and q and p.get("own_pos_rms_m") and q.get("own_pos_rms_m"):
            ratio = q["own_pos_rms_m"] / p["own_pos_rms_m"]
        gaps = "/".join(str(gap_ticks(out, w, s)) for w in CONFIGS)
        print(f"{s:>4} | {ks(k):>30} | {ps(p):>20} | {ps(q):>20} | {ratio:7.2f} | {gaps}")
    rows: list[dict[str, Any]] = []
    ks_ = [r for r in data["kinect"] if r]
    if ks_:
        ok = sum(bool(r.get("landed") and r.get("mission_completed")) for r in ks_)
        rows += [
            {"name": f"px4-sih kinect + gust: landed and completed (of {len(ks_)})",
             "value": float(ok), "unit": "flights", "budget": f"{len(ks_)} of {len(ks_)}"},
            {"name": "px4-sih kinect + gust: worst truth-vs-reference circle RMS",
             "value": max(_norm(r.get("pos_rms_m")) for r in ks_), "unit": "m",
             "budget": "<= 0.10"},
            {"name": "px4-sih kinect + gust: worst truth-vs-reference circle max",
             "value": max(_norm(r.get("pos_max_m")) for r in ks_), "unit": "m",
             "budget": "<= 0.25"},
        ]
    for w, label in (("px4", "bsmc + ndo"), ("pid", "pid")):
        rs = [r for r in data[w] if r]
        if rs:
            own = [r["own_pos_rms_m"] for r in rs if r.get("own_pos_rms_m") is not None]
            done = sum(bool(r.get("mission_completed")) for r in rs)
            rows += [
                {"name": f"px4-sih camera px4 + gust, {label}: completed (of {len(rs)})",
                 "value": float(done), "unit": "flights"},
                {"name": f"px4-sih camera px4 + gust, {label}: worst own-estimate circle RMS",
                 "value": max(own) if own else math.nan, "unit": "m",
                 "budget": "<= 0.10" if w == "px4" else ">= 3x bsmc's"},
            ]
    flown = [(w, s) for w in CONFIGS for i, s in enumerate(seeds) if data[w][i]]
    rows.append({"name": "px4-sih flights with missed control ticks (of all flown)",
                 "value": float(sum(gap_ticks(out, w, s) > 0 for w, s in flown)),
                 "unit": "flights", "budget": f"of {len(flown)}"})
    for r in rows:
        r["command"] = "python -m benchmarks.bench_px4sih_flights"
    return rows


def run() -> list[dict[str, Any]]:
    """``python -m benchmarks px4sih_flights``: fly everything, then report. With
    ``PX4SIH_FLIGHTS_DIR`` set, report the flights already flown there instead."""
    done = os.environ.get("PX4SIH_FLIGHTS_DIR")
    if done:
        return report(Path(done), SEEDS)
    OUT.mkdir(parents=True, exist_ok=True)
    for w in CONFIGS:
        for s in SEEDS:
            fly(w, s, OUT)
    return report(OUT, SEEDS)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_px4sih_flights")
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    ap.add_argument("--which", default=",".join(CONFIGS))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--report", action="store_true", help="only print the table of what flew")
    a = ap.parse_args(argv)
    seeds = tuple(int(s) for s in a.seeds.split(","))
    which = [w for w in a.which.split(",") if w]
    bad = [w for w in which if w not in CONFIGS]
    if bad:
        print(f"--which: unknown {bad} (choose from {', '.join(CONFIGS)})", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.report:
        for w in which:
            for s in seeds:
                r = fly(w, s, a.out)
                print(f"flew {w} seed {s}: completed {r.get('mission_completed')} "
                      f"({r.get('reason')})", flush=True)
    for r in report(a.out, seeds):
        print(f"  {r['name']}: {r['value']:.4g} {r['unit']}  (budget {r.get('budget', '-')})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
