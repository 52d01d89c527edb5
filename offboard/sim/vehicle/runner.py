"""Run a simulated vehicle behind its MAVLink endpoint: real-time pacing, ``speed`` x faster, or
lockstep (time advances only when the caller says so, as PX4 SITL's lockstep with a simulator).

Real time / ``speed``: the loop ticks the inner loop on absolute deadlines ``wall0 + t / speed``
and waits for datagrams in ``select`` between ticks, so a set-point is taken within a
millisecond of its arrival (PX4: ATTITUDE_TARGET shows it 1-4 ms after sending). When the loop
falls more than ``max_lag_s`` behind it re-bases its clock (counted in ``lag_events``) instead of
bursting.
"""

from __future__ import annotations

import contextlib
import json
import select
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

from offboard.sim.vehicle.mavlink import RECEIVE_BATCH, EndpointConfig, MavlinkVehicleEndpoint
from offboard.sim.vehicle.vehicle import SimVehicle, VehicleConfig

RECEIVE_PER_TICK = 16
RECEIVE_SHARE = 0.2  # of each tick's period, the most spent reading input
POLL_SLICE = 8  # datagrams per link between two looks at the clock


@dataclass
class RunStats:
    sim_s: float = 0.0  # simulated time run
    wall_s: float = 0.0  # wall time it took
    ticks: int = 0  # inner-loop ticks
    lag_events: int = 0  # times the paced loop fell max_lag_s behind and re-based its clock
    internal_errors: int = 0  # exceptions a tick caught (the vehicle went on)
    counters: dict[str, int] = field(default_factory=dict)  # the vehicle's Counters at the end

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    def as_json(self) -> str:
        return json.dumps(
            {
                "sim_s": round(self.sim_s, 3),
                "wall_s": round(self.wall_s, 3),
                "real_time_factor": round(self.real_time_factor, 3),
                "ticks": self.ticks,
                "lag_events": self.lag_events,
                "internal_errors": self.internal_errors,
                "counters": self.counters,
            }
        )


class SitlRunner:
    """One vehicle + endpoint (+ optional camera server)."""

    def __init__(
        self,
        cfg: VehicleConfig | None = None,
        endpoint: EndpointConfig | None = None,
        speed: float = 1.0,
        camera: Any = None,
        max_lag_s: float = 0.5,
    ) -> None:
        if speed <= 0.0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.vehicle = SimVehicle(cfg or VehicleConfig())
        self.endpoint = MavlinkVehicleEndpoint(self.vehicle, endpoint or EndpointConfig(),
                                               self.vehicle.cfg.seed)
        self.speed = speed
        self.camera = camera
        self.max_lag_s = max_lag_s
        self.stats = RunStats()
        # messages taken per tick at most when paced (250 Hz: 4000/s, far above any client's
        # stream): a flood costs the kernel's drops, not the physics' real time
        self.receive_per_tick = RECEIVE_PER_TICK
        self.receive_share = RECEIVE_SHARE
        self.camera_errors = 0
        self._fds = self.endpoint.filenos()

    @property
    def ports(self) -> dict[str, int]:
        return self.endpoint.ports

    def tick(self, poll_limit: int = RECEIVE_BATCH) -> None:
        self.endpoint.poll(poll_limit)
        self.vehicle.step()
        self.endpoint.after_step()
        if self.camera is not None:
            try:
                self.camera.maybe_render(self.vehicle.t, self.vehicle.true_state)
            except Exception:  # the camera is optional: it never stops the vehicle
                self.camera_errors += 1
        self.stats.ticks += 1

    def advance(self, seconds: float) -> None:
        """Lockstep: run ``seconds`` of simulated time as fast as possible."""
        n = max(1, int(round(seconds / self.vehicle.dt)))
        t0 = self.vehicle.t
        w0 = time.perf_counter()
        for _ in range(n):
            self.tick()
        self.stats.sim_s += self.vehicle.t - t0
        self.stats.wall_s += time.perf_counter() - w0

    def run(self, stop: threading.Event, duration_s: float | None = None) -> RunStats:
        """Paced loop until ``stop`` is set (or ``duration_s`` of simulated time)."""
        v = self.vehicle
        dt = v.dt
        speed = self.speed
        sim0 = v.t
        wall_start = time.monotonic()
        wall0 = wall_start
        budget = self.receive_per_tick
        share_s = self.receive_share * dt / speed  # wall time for input per tick, at most
        spent_s = 0.0
        while not stop.is_set():
            if duration_s is not None and v.t - sim0 >= duration_s - 1e-9:
                break
            deadline = wall0 + (v.t - sim0 + dt) / speed
            now = time.monotonic()
            if now < deadline:
                wait = min(deadline - now, 0.05)
                if budget <= 0 or spent_s >= share_s:  # this tick's input share is used
                    time.sleep(wait)
                    continue
                try:
                    ready, _w, _x = select.select(self._fds, [], [], wait)
                except (OSError, ValueError):
                    break
                if ready:
                    w0 = time.perf_counter()
                    budget -= max(1, self.endpoint.poll(min(budget, POLL_SLICE)))
                    spent_s += time.perf_counter() - w0
                continue
            if now - deadline > self.max_lag_s:
                self.stats.lag_events += 1
                wall0 = now - (v.t - sim0) / speed
            # a tick that read nothing yet reads one slice: a loop running behind its
            # deadlines (a loaded machine) never waits in select, and must not go deaf
            deaf = budget == self.receive_per_tick
            budget = self.receive_per_tick
            spent_s = 0.0
            try:
                self.tick(POLL_SLICE if deaf else 0)
            except Exception:  # a bug must not silence the vehicle: report once, fly on
                self.stats.internal_errors += 1
                if self.stats.internal_errors == 1:
                    traceback.print_exc(file=sys.stderr)
                with contextlib.suppress(Exception):
                    v.t += dt  # keep time moving even if a tick failed part-way
        self.stats.sim_s += v.t - sim0
        self.stats.wall_s += time.monotonic() - wall_start
        self.stats.counters = self._counters()
        return self.stats

    def _counters(self) -> dict[str, int]:
        c = self.vehicle.counters
        c.dropped_link = sum(link.dropped for link in self.endpoint.links) or c.dropped_link
        return c.as_dict()

    def close(self) -> None:
        self.stats.counters = self._counters()
        self.endpoint.close()
        if self.camera is not None:
            close = getattr(self.camera, "close", None)
            if close is not None:
                close()


class VehicleHandle:
    """A vehicle started by :func:`start_vehicle`: in a thread (paced) or in lockstep."""

    def __init__(self, runner: SitlRunner, lockstep: bool) -> None:
        self.runner = runner
        self.lockstep = lockstep
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if not lockstep:
            self._thread = threading.Thread(
                target=runner.run, args=(self._stop,), name="sitl-vehicle", daemon=True
            )
            self._thread.start()

    @property
    def vehicle(self) -> SimVehicle:
        return self.runner.vehicle

    @property
    def ports(self) -> dict[str, int]:
        return self.runner.ports

    def advance(self, seconds: float) -> None:
        if not self.lockstep:
            raise RuntimeError("advance() is for lockstep vehicles")
        self.runner.advance(seconds)

    def stop(self) -> RunStats:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.runner.close()
        return self.runner.stats

    def __enter__(self) -> VehicleHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_vehicle(
    cfg: VehicleConfig | None = None,
    endpoint: EndpointConfig | None = None,
    *,
    instance: int | None = None,
    speed: float = 1.0,
    lockstep: bool = False,
    camera: Any = None,
) -> VehicleHandle:
    """Start one simulated vehicle; ``handle.stop()`` ends it and closes its sockets.

    ``instance`` offsets the ports like PX4 SITL (14540 + N, local 14580 + N / 18570 + N)."""
    ep = endpoint or EndpointConfig()
    if instance is not None:
        ep.instance = instance
    return VehicleHandle(SitlRunner(cfg, ep, speed, camera), lockstep)
