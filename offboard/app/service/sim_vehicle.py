"""The simulated vehicle in its own process for ``offboard demo`` and the SITL tests (so its
plant never competes with the service for the GIL), with a truth trace in simulated time::

    python -m offboard.app.service.sim_vehicle --instance 40 --speed 2 --trace out.jsonl [--gust]
        [--camera-port P] [--start X,Y]

The trace has one JSON line per change of mode/armed and one every 20 ms of simulated time:
``{"t", "p_L", "v_L", "mode", "armed", "landed", "t_sp"}`` (``t_sp``: simulated time of the last
offboard setpoint the vehicle took); with ``--log-requests`` also one line per command or
parameter request with its sender: ``{"t", "req": "command"|"param-read"|"param-set", "what",
"src": [sys, comp], "detail"}``. ``--gust`` applies the chapter-3 gust (section 3.8) from
the moment the vehicle climbs above 0.8 m (near the end of its take-off; with ``--profile px4-sih``
above 0.5 m, as on the recorded PX4 SIH flights). Prints ``ready`` once
its sockets are open; exits cleanly on SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

import numpy as np


class AirborneOnly:
    """A disturbance that acts once the vehicle has climbed above ``z_on_m`` (no wind on the
    floor: the thesis' runs start hovering), in the disturbance's own time from that moment."""

    def __init__(self, inner: Any, z_on_m: float = 0.8) -> None:
        self.inner = inner
        self.z_on_m = z_on_m
        self.t_on: float | None = None
        self.vehicle: Any = None

    def sample(self, ts: Any) -> Any:
        ts = np.asarray(ts, dtype=float)
        v = self.vehicle
        if self.t_on is None and v is not None and v.true_state.p_L[2] > self.z_on_m:
            self.t_on = float(ts[0])
        if self.t_on is None:
            return np.zeros((len(ts), 6))
        return np.asarray(self.inner.sample(ts - self.t_on))


class Tracer:
    """Plugs into the runner's per-tick camera hook; forwards to a real camera if given."""

    def __init__(
        self,
        out: IO[str],
        vehicle: Any,
        camera: Any = None,
        period_s: float = 0.02,
        endpoint: Any = None,
    ) -> None:
        self.out = out
        self.vehicle = vehicle
        self.endpoint = endpoint
        self.camera = camera
        self.period = period_s  # 50 Hz of simulated time
        self.next_t = 0.0
        self.last: tuple[str, bool] | None = None

    def maybe_render(self, t: float, state: Any) -> None:
        if self.camera is not None:
            self.camera.maybe_render(t, state)
        v = self.vehicle
        reqs = self.endpoint.requests if self.endpoint is not None else None
        while reqs:
            t_r, kind, what, src, detail = reqs.popleft()
            self.out.write(
                json.dumps(
                    {"t": t_r, "req": kind, "what": what, "src": list(src), "detail": detail}
                )
                + "\n"
            )
        key = (v.mode.name, bool(v.armed))
        if key != self.last or t >= self.next_t:
            self.last = key
            self.next_t = t + self.period
            self.out.write(
                json.dumps(
                    {
                        "t": t,
                        "p_L": list(state.p_L),
                        "v_L": list(state.v_L),
                        "mode": key[0],
                        "armed": key[1],
                        "landed": int(v.landed_state),
                        "t_sp": v.commander.t_last_setpoint,
                    }
                )
                + "\n"
            )

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
        self.out.flush()


def parser() -> argparse.ArgumentParser:
    """The vehicle's options, every number checked as the ``offboard`` command's are."""
    from offboard.app import args as checks
    from offboard.app.cmd_sitl import MAX_INSTANCE

    prio = checks.integer(ge=0, le=99)
    p = checks.Parser(prog="python -m offboard.app.service.sim_vehicle")
    p.add_argument("--instance", type=checks.integer(ge=0, le=MAX_INSTANCE), required=True)
    p.add_argument("--speed", type=checks.real(gt=0.0, le=1000.0), default=1.0)
    p.add_argument("--trace", required=True)
    p.add_argument("--gust", action="store_true")
    p.add_argument("--camera-port", type=checks.port(), default=0,
                   help="serve the virtual Kinect here")
    p.add_argument("--seed", type=checks.seed(), default=0)
    p.add_argument("--truth-port", type=checks.port(), default=0,
                   help="send the true pose here (UDP, for mocap replay)")
    p.add_argument("--inner", choices=("px4", "smc"), default="px4", help="attitude inner loop")
    p.add_argument("--gcs-port", type=checks.port(), default=0,
                   help="ground-station port (0: none)")
    p.add_argument("--inner-rate", type=checks.rate_hz(), default=250.0,
                   help="inner loop rate (Hz)")
    p.add_argument("--profile", choices=("default", "px4-sih"), default="default",
                   help="realism profile (px4-sih: PX4 SIH's airframe, IMU, EKF-like estimate, PX4"
                   " factory attitude cascade; the gust from 0.5 m above the take-off height)")
    p.add_argument("--log-requests", action="store_true",
                   help="trace every command and parameter request with its sender (system, "
                   "component)")
    p.add_argument("--start", default="0,0", metavar="X,Y",
                   help="start pad in the lab frame (m, on the floor)")
    p.add_argument("--realtime-priority", type=prio, default=0, metavar="N",
                   help="SCHED_FIFO priority 1..99 of the vehicle (0: normal scheduling)")
    p.add_argument("--camera-priority", type=prio, default=0, metavar="N",
                   help="SCHED_FIFO priority 1..99 of the virtual Kinect's renderer (0: normal "
                   "scheduling)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a PX4 parameter before start (e.g. COM_DISARM_LAND=-1); repeatable")
    return p


def _parse(
    p: argparse.ArgumentParser, argv: list[str] | None
) -> tuple[argparse.Namespace, list[tuple[str, float]], tuple[float, float]]:
    """(options, the --param pairs, the start pad X, Y)."""
    a = p.parse_args(argv)
    params: list[tuple[str, float]] = []
    for item in a.param:
        name, _, value = item.partition("=")
        try:
            v = float(value)
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            p.error(f"--param {item!r}: expected NAME=VALUE, e.g. COM_DISARM_LAND=-1")
        params.append((name.strip(), v))
    try:
        sx, sy = (float(v) for v in a.start.split(","))
    except ValueError:
        p.error(f"--start {a.start!r}: expected X,Y in metres, e.g. 0.5,-0.4")
    if not (math.isfinite(sx) and math.isfinite(sy)):
        p.error(f"--start {a.start!r}: expected finite X,Y in metres")
    return a, params, (sx, sy)


def _gust(a: argparse.Namespace) -> AirborneOnly | None:
    if not a.gust:
        return None
    from offboard.config.vehicle import load_vehicle
    from offboard.core.disturbances import Gust
    from offboard.sim.vehicle.profiles import sih_vehicle

    if a.profile == "px4-sih":  # as on the recorded flights: 0.5 m above take-off height
        return AirborneOnly(Gust(sih_vehicle().mass_kg), z_on_m=0.5)
    return AirborneOnly(Gust(load_vehicle("s500").mass_kg))


def _runner(
    p: argparse.ArgumentParser, a: argparse.Namespace, params: list[tuple[str, float]],
    start: tuple[float, float],
) -> Any:
    from offboard.sim.vehicle.mavlink import EndpointConfig
    from offboard.sim.vehicle.profiles import apply_profile
    from offboard.sim.vehicle.runner import SitlRunner
    from offboard.sim.vehicle.vehicle import VehicleConfig

    dist = _gust(a)
    cfg = VehicleConfig(
        disturbance=dist,
        seed=a.seed,
        inner=a.inner,
        inner_rate_hz=a.inner_rate,
        start_p_L=(start[0], start[1], 0.0),
    )
    cfg = apply_profile(cfg, a.profile)
    runner = SitlRunner(cfg, EndpointConfig(instance=a.instance, gcs_port=a.gcs_port), a.speed)
    if dist is not None:
        dist.vehicle = runner.vehicle
    for name, value in params:
        try:
            runner.vehicle.params.set(name, value, persist=False)
        except ValueError as exc:
            p.error(f"--param {name}: {exc}")
    return runner


def _camera(a: argparse.Namespace) -> Any:
    """The virtual Kinect (--camera-port), behind a truth sender (--truth-port), or None."""
    camera: Any = None
    if a.camera_port:
        from offboard.sim.vehicle.camera import VehicleCamera

        speed = a.speed
        camera = VehicleCamera(
            port=a.camera_port,
            seed=a.seed,
            host_clock=lambda: time.monotonic() * speed,  # the service's clock runs at speed x
            priority=a.camera_priority,
        )
    if a.truth_port:
        from offboard.sim.vehicle.truth import TruthSender

        camera = TruthSender(a.truth_port, inner=camera)
    return camera


def _realtime(priority: int) -> None:
    """The vehicle stands for the Pixhawk, which has a CPU of its own: a flight service with a
    real-time priority on the same cores must not starve the physics it is tested on."""
    if not priority:
        return
    # the physics waits for the GIL at most this long behind the camera's renderer
    sys.setswitchinterval(0.0005)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        print(f"sim_vehicle: SCHED_FIFO {priority} refused ({exc})", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    p = parser()
    a, params, start = _parse(p, argv)
    runner = _runner(p, a, params, start)
    camera = _camera(a)
    Path(a.trace).parent.mkdir(parents=True, exist_ok=True)  # a fresh clone has no out/ yet
    out = open(a.trace, "w", encoding="utf-8")  # noqa: SIM115 (closed in finally)
    runner.camera = Tracer(
        out, runner.vehicle, camera, endpoint=runner.endpoint if a.log_requests else None
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    _realtime(a.realtime_priority)
    print("ready", flush=True)
    try:
        stats = runner.run(stop)
    finally:
        runner.close()
        out.close()
    # the demo reads this line: a vehicle that fell behind real time is reported, not hidden
    line = json.loads(stats.as_json())
    kinect = getattr(camera, "inner", camera)  # the Kinect behind a truth sender
    if kinect is not None and hasattr(kinect, "rendered"):
        line["camera"] = {"rendered": kinect.rendered, "dropped": kinect.skipped}
    print(f"stats: {json.dumps(line)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
