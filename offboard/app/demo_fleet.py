"""``offboard demo --vehicles N``: N simulated vehicles and N flight services on loopback, and ONE
ground station that shows them all and records them to MCAP.

Each vehicle ``uav1 .. uavN`` is the single-vehicle demo (:func:`offboard.app.cmd_demo.demo_flight`)
in its own worker process (``python -m offboard.app.demo_fleet --config ...``, which starts its
own simulated vehicle process), so the N control loops never share a GIL. Vehicle ``k``
(k = 0..N-1) gets MAVLink instance ``instance0 + k`` (ports 14540/14580 + instance), Zenoh
listen endpoint ``tcp/127.0.0.1:<zenoh_port0 + k>``, and its own pad in the 2 m x 2 m lab:
``N`` pads on a ring of radius 0.55 m, each vehicle taking off from its pad to 1 m, flying one
turn of a 0.2 m circle around it (10 s period, 2 s spin-up) and landing back on it.

CPU: on a 2-core machine 2N flight processes cannot all run the virtual Kinect and its vision
pipeline; the fleet's services take their position from PX4's estimate over MAVLink
(``camera: {source: px4}``, as in the SITL tests) and the vehicles render no camera frames.
The 2N processes share two cores, so the simulated vehicles run at a SCHED_FIFO priority above
the services' (each stands for a Pixhawk, which has a CPU of its own): starved by the services'
real-time loops they fell behind real time, which is a delay in the loop that real hardware
does not have. Everything else is the single demo's: the thesis' attitude SMC at 500 Hz as the
inner loop (``--inner px4``: PX4's cascade at 250 Hz), the chapter-3 gust, bsmc + NDO at 100 Hz.

The ground station (:class:`offboard.app.ground.station.GroundStation`, ``vehicle="all"``)
connects to every service's endpoint; ``offboard ground --connect ...`` (printed by the demo)
shows the same live picture from another terminal. Afterwards ``offboard plot`` turns the
recording into figures (written to ``<out>/plots``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from offboard import children

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "mission_configs"

INSTANCE0 = 7  # the single-vehicle demo's instance: uav1 flies where `offboard demo` flies
ZENOH_PORT0 = 7457
MAX_VEHICLES = 4  # pads on a 0.55 m ring in the 2 m lab; more do not fit two cores anyway
RING_M = 0.55
CIRCLE_M = 0.2


def pads(n: int) -> list[tuple[float, float]]:
    """Start pads (lab x, y in m) of ``n`` vehicles on a ring, the first due North."""
    if n == 1:
        return [(0.0, 0.0)]
    out = []
    for k in range(n):
        a = math.pi / 2 + 2 * math.pi * k / n
        out.append((round(RING_M * math.cos(a), 3), round(RING_M * math.sin(a), 3)))
    return out


def write_mission(path: Path, name: str, pad: tuple[float, float], period_s: float) -> Path:
    """Take off from ``pad`` to 1 m, one turn of a small circle around it, land on it."""
    cx, cy = pad
    path.write_text(
        f"""# offboard demo --vehicles: {name}'s flight around its pad ({cx:g}, {cy:g})
schema: offboard.mission/1
name: fleet-{name}
takeoff: {{altitude_m: 1.0, duration_s: 4.0}}
landing: {{duration_s: 4.0}}
tolerances: {{tracking_m: 0.35, end_m: 0.12, settle_timeout_s: 5.0}}
segments:
  - name: circle
    trajectory: {{type: circle, center: [{cx}, {cy}, 1.0], radius_m: {CIRCLE_M},
                 period_s: {period_s}, cycles: 1, ramp_s: 2.0, yaw: 1.5707963}}
    scored: true
"""
    )
    return path


def write_config(
    path: Path, vehicle_id: str, instance: int, zenoh_port: int, mission: Path, log_dir: Path
) -> Path:
    """A run config of vehicle ``vehicle_id`` (the demo's, with PX4's position as the fix)."""
    path.write_text(
        f"""# offboard demo --vehicles: {vehicle_id}
schema: offboard.service/1
vehicle_id: {vehicle_id}
vehicle: {CONFIGS / "vehicles" / "s500.yaml"}
gains: {CONFIGS / "gains" / "thesis.yaml"}
link: {{url: "udpin://127.0.0.1:{14540 + instance}", target_system: {instance + 1},
        vision_message: none}}
camera: {{source: px4}}
controller: {{name: bsmc}}
observer: {{name: ndo}}
loop: {{rate_hz: 100, realtime_priority: 50}}
mission: {mission}
safety: {{hold_after_s: 0.3, land_after_s: 2.0}}
telemetry: {{enabled: true, endpoint: "tcp/127.0.0.1:{zenoh_port}", rate_hz: 100}}
commands: {{enabled: false}}
log: {{dir: {log_dir}}}
"""
    )
    return path


class Worker:
    """One vehicle's worker process; its stdout lines are read on a thread."""

    def __init__(self, vehicle_id: str, cmd: list[str], err_path: Path) -> None:
        self.vehicle_id = vehicle_id
        self.listening = threading.Event()
        self.result: dict[str, Any] | None = None
        self.notes: list[str] = []
        self._err = open(err_path, "w", encoding="utf-8")  # noqa: SIM115 (closed in wait)
        self.err_path = err_path
        # its own process group: the worker and its simulated vehicle are stopped together
        self.proc = children.popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=self._err,
            text=True,
            cwd=REPO,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            if line.startswith("result: "):
                self.result = json.loads(line[len("result: ") :])
            elif line.startswith("note: "):
                self.notes.append(line[len("note: ") :])
                if "flying" in line:
                    self.listening.set()  # telemetry opened: its endpoint listens
        self.listening.set()  # exited (early or not): nobody waits forever

    def wait(self, timeout_s: float) -> int:
        try:
            rc = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            rc = self.proc.wait()
        self._reader.join(timeout=5)
        self._err.close()
        return rc

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()


def _status(snap: dict[str, Any]) -> str:
    parts = []
    for vid, d in snap["vehicles"].items():
        st = d.get("state") or {}
        p = st.get("p_L") or [math.nan] * 3
        err = d.get("error") or []
        e = math.sqrt(sum(x * x for x in err if x is not None)) if err else math.nan
        parts.append(
            f"{vid} {st.get('mode', '?'):>9} {'armed' if st.get('armed') else 'disarmed':8} "
            f"p ({p[0]:+.2f},{p[1]:+.2f},{p[2]:.2f}) |e| {e:.3f} m {d['state_rate_hz']:5.1f} Hz"
        )
    return " | ".join(parts) if parts else "(no vehicle yet)"


def _worker(
    vid: str, pad: tuple[float, float], instance: int, zenoh_port: int, vdir: Path,
    inner: str, gust: bool, period_s: float,
) -> Worker:
    """The service of one vehicle in its own process, with its mission and config in ``vdir``."""
    vdir.mkdir(parents=True, exist_ok=True)
    mission = write_mission(vdir / "mission.yaml", vid, pad, period_s)
    cfg = write_config(vdir / "run.yaml", vid, instance, zenoh_port, mission, vdir)
    cmd = [
        sys.executable,
        "-m",
        "offboard.app.demo_fleet",
        "--config",
        str(cfg),
        "--out",
        str(vdir),
        f"--start={pad[0]},{pad[1]}",  # '=': a pad may start with '-'
        "--inner",
        inner,
    ]
    if not gust:
        cmd.append("--no-gust")
    return Worker(vid, cmd, vdir / "worker.log")


def _watch(
    workers: list[Worker], gs: Any, wall0: float, timeout_s: float, status_every_s: float,
    note: Callable[[str], None],
) -> dict[str, Any]:
    """Wait for every worker to end, with a status line now and then; the last snapshot."""
    next_status = time.monotonic() + status_every_s
    while any(w.proc.poll() is None for w in workers):
        if time.monotonic() - wall0 > timeout_s:
            raise RuntimeError(f"offboard demo: the fleet did not land within {timeout_s} s")
        time.sleep(0.2)
        if time.monotonic() >= next_status:
            next_status += status_every_s
            note(f"  t {time.monotonic() - wall0:5.1f} s  " + _status(gs.snapshot()))
    time.sleep(0.3)  # the last samples in flight
    snap: dict[str, Any] = gs.snapshot()
    return snap


def _fleet_figures(
    snap: dict[str, Any], workers: list[Worker], ids: list[str], endpoints: list[str],
    instance0: int, inner: str, record: Path, wall0: float,
) -> dict[str, Any]:
    seen = {
        vid: {
            "received": d["received"],
            "lost": d["lost"],
            "last_mode": (d.get("state") or {}).get("mode"),
        }
        for vid, d in snap["vehicles"].items()
    }
    results = {w.vehicle_id: w.result for w in workers}
    n = len(ids)
    return {
        "vehicles": ids,
        "endpoints": endpoints,
        "instances": [instance0 + k for k in range(n)],
        "pads": pads(n),
        "inner": inner,
        "sensing": "px4",
        "flights": results,
        "ground_seen": seen,
        "ground_vehicles": sorted(seen),
        "recording": str(record),
        "wall_s": time.monotonic() - wall0,
        "all_landed": all(r is not None and r.get("landed") for r in results.values()),
    }


def fly_fleet(
    n: int,
    out_dir: Path,
    instance0: int = INSTANCE0,
    zenoh_port0: int = ZENOH_PORT0,
    inner: str = "smc",
    gust: bool = True,
    plot: bool = True,
    period_s: float = 10.0,
    say: Any = None,
    status_every_s: float = 5.0,
    timeout_s: float = 180.0,
) -> dict[str, Any]:
    """Fly ``n`` vehicles at once with one ground station; return the figures of each vehicle,
    what the ground station saw of each, the recording and the plots."""
    from offboard.app.ground.station import GroundStation
    from offboard.io.zenoh_link import ground_link

    def note(text: str) -> None:
        if say is not None:
            say(text)

    if not 1 <= n <= MAX_VEHICLES:
        raise ValueError(f"--vehicles {n}: 1..{MAX_VEHICLES} (pads in the 2 m lab)")
    out_dir.mkdir(parents=True, exist_ok=True)
    ids = [f"uav{k + 1}" for k in range(n)]
    endpoints = [f"tcp/127.0.0.1:{zenoh_port0 + k}" for k in range(n)]
    workers: list[Worker] = []
    gs: GroundStation | None = None
    record = out_dir / "fleet.mcap"
    wall0 = time.monotonic()
    try:
        for k, (vid, pad) in enumerate(zip(ids, pads(n), strict=True)):
            note(
                f"offboard demo: {vid}: instance {instance0 + k} (MAVLink udp "
                f"{14540 + instance0 + k}), Zenoh {endpoints[k]}, "
                f"pad ({pad[0]:+.2f}, {pad[1]:+.2f})"
            )
            vdir = out_dir / vid
            workers.append(
                _worker(vid, pad, instance0 + k, zenoh_port0 + k, vdir, inner, gust, period_s)
            )
        for w in workers:
            if not w.listening.wait(90.0):
                raise RuntimeError(f"offboard demo: {w.vehicle_id}'s service did not start")
        gs = GroundStation(ground_link(endpoints), vehicle="all", record=record).start()
        note(
            "offboard demo: ground station on "
            + ", ".join(endpoints)
            + f", recording {record}; from another terminal: offboard ground "
            + " ".join(f"--connect {e}" for e in endpoints)
            + " --vehicle all"
        )
        snap = _watch(workers, gs, wall0, timeout_s, status_every_s, note)
    finally:
        for w in workers:
            w.kill()
        for w in workers:
            w.wait(15.0)
        if gs is not None:
            gs.close()
    out = _fleet_figures(snap, workers, ids, endpoints, instance0, inner, record, wall0)
    if plot:
        from offboard.app.ground.plots import write_figures

        out["plots"] = [str(p) for p in write_figures(record, out_dir / "plots", "all")]
    return out


def print_table(m: dict[str, Any]) -> None:
    def fmt(v: Any) -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"

    print(
        f"\noffboard demo --vehicles {len(m['vehicles'])}: bsmc + ndo, inner {m['inner']}, "
        f"sensing {m['sensing']} (PX4's estimate)"
    )
    print(
        f"{'vehicle':8}{'landed':>7}{'rms |e| m':>10}{'max |e| m':>10}{'jit p99 ms':>11}"
        f"{'overruns':>9}{'vehicle rt':>11}{'ground rx state':>16}{'lost':>6}"
    )
    for vid in m["vehicles"]:
        r = m["flights"].get(vid) or {}
        g = m["ground_seen"].get(vid, {})
        rms = (r.get("pos_rms_m") or {}).get("norm")
        mx = (r.get("pos_max_m") or {}).get("norm")
        vs = r.get("vehicle_stats") or {}
        rt = f"{vs['real_time_factor']:.3f}" if "real_time_factor" in vs else "-"
        print(
            f"{vid:8}{r.get('landed', False)!s:>7}{fmt(rms):>10}{fmt(mx):>10}"
            f"{fmt(r.get('loop_jitter_p99_ms')):>11}{r.get('overruns', '-'):>9}{rt:>11}"
            f"{g.get('received', {}).get('state', 0):>16}{sum(g.get('lost', {}).values()):>6}"
        )
    for vid in m["vehicles"]:
        if not m["flights"].get(vid):
            print(f"{vid}: no result, see {Path(m['recording']).parent / vid / 'worker.log'}")
    print(f"ground station saw: {', '.join(m['ground_vehicles']) or 'nothing'}")
    print(f"recording: {m['recording']}  (offboard plot {m['recording']})")
    for p in m.get("plots", []):
        print(f"wrote {p}")


def main(argv: list[str] | None = None) -> int:
    """The worker: one vehicle of the fleet (its simulated vehicle + its flight service)."""
    from offboard.app.cmd_demo import demo_flight
    from offboard.config.service import load_service_config

    p = argparse.ArgumentParser(prog="python -m offboard.app.demo_fleet")
    p.add_argument("--config", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--start", default="0,0", metavar="X,Y")
    p.add_argument("--inner", choices=("smc", "px4"), default="smc")
    p.add_argument("--no-gust", action="store_true")
    a = p.parse_args(argv)
    sx, sy = (float(v) for v in a.start.split(","))

    def stop(*_: object) -> None:
        raise SystemExit(1)  # unwinds demo_flight: its simulated vehicle is stopped

    signal.signal(signal.SIGTERM, stop)

    def say(text: str) -> None:
        print(f"note: {text}", flush=True)

    cfg = load_service_config(a.config)
    try:
        metrics, _ = demo_flight(
            cfg, Path(a.out), gust=not a.no_gust, inner=a.inner, plot=False, say=say,
            start_xy=(sx, sy), ground=False,
            # 2N real-time processes on two cores: the vehicles (the Pixhawks, each with a CPU
            # of its own in reality) come first, or the services' SCHED_FIFO starves them: the
            # default priority of demo_flight's vehicle (sched.Priorities)
        )
    except RuntimeError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    print("result: " + json.dumps(metrics), flush=True)
    return 0 if metrics["landed"] else 1


if __name__ == "__main__":
    sys.exit(main())
