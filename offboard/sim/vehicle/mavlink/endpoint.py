"""The simulated vehicle's MAVLink endpoint: its links, the dispatch of what comes in (to
``handlers.HANDLERS`` and the mission server) and the schedule of what goes out (through
``encoders.ENCODERS``)."""

from __future__ import annotations

import math
import random
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

from offboard.core.geo import GeoOrigin
from offboard.core.types import Vec3
from offboard.io import px4
from offboard.io.px4 import MavResult
from offboard.sim.vehicle.mavlink.encoders import ENCODERS, GCS_STREAMS, ONBOARD_STREAMS
from offboard.sim.vehicle.mavlink.handlers import ANY, BENIGN, COMPONENT, HANDLERS
from offboard.sim.vehicle.mavlink.link import RECEIVE_BATCH, LinkSpec, UdpLink
from offboard.sim.vehicle.mavlink.mission import MissionServer
from offboard.sim.vehicle.targets import AttitudeTarget, PositionTarget, VisionSample


class VehicleModel(Protocol):
    """What the endpoint needs of a vehicle (``offboard.sim.vehicle.SimVehicle`` provides it)."""

    t: float
    counters: Any
    params: Any
    faults: Any

    @property
    def mode(self) -> px4.Px4Mode: ...
    @property
    def armed(self) -> bool: ...
    @property
    def landed_state(self) -> px4.LandedState: ...

    def command(self, cmd: int, p: tuple[float, ...]) -> MavResult: ...
    def set_attitude_target(self, sp: AttitudeTarget) -> str | None: ...
    def set_position_target(self, sp: PositionTarget) -> str | None: ...
    def vision(self, sample: VisionSample) -> str | None: ...
    def set_gps_origin(self, origin: GeoOrigin | None = None) -> None: ...
    def drain_messages(self) -> list[tuple[int, str]]: ...
    def say(self, severity: int, text: str) -> None: ...
    def position_estimate_L(self) -> tuple[Vec3, Vec3]: ...
    def attitude_estimate(self) -> tuple[Vec3, Vec3]: ...
    def battery(self) -> tuple[float, float, int]: ...


@dataclass
class EndpointConfig:
    instance: int = 0
    mavlink_port: int = px4.OFFBOARD_PORT_BASE  # remote offboard port = this + instance
    gcs_port: int = px4.GCS_PORT  # 0: no ground-station link
    local_port: int | None = None  # default 14580 + instance
    gcs_local_port: int | None = None  # default 18570 + instance
    host: str = "127.0.0.1"
    system_id: int | None = None  # default 1 + instance (PX4 SITL's MAV_SYS_ID)
    onboard_streams: dict[int, float] = field(default_factory=lambda: dict(ONBOARD_STREAMS))
    gcs_streams: dict[int, float] = field(default_factory=lambda: dict(GCS_STREAMS))

    def link_specs(self) -> list[LinkSpec]:
        """The offboard API link (bound 14580 + instance) and, unless ``gcs_port`` is 0, the
        ground-station link (bound 18570 + instance)."""
        n = self.instance
        local = self.local_port if self.local_port is not None else 14580 + n
        specs = [LinkSpec("offboard", local, self.mavlink_port + n, self.onboard_streams,
                          self.host)]
        if self.gcs_port:
            gcs = self.gcs_local_port if self.gcs_local_port is not None else 18570 + n
            specs.append(LinkSpec("gcs", gcs, self.gcs_port, self.gcs_streams, self.host))
        return specs


class MavlinkVehicleEndpoint:
    """PX4's MAVLink module for one simulated vehicle."""

    def __init__(self, vehicle: VehicleModel, cfg: EndpointConfig, seed: int = 0) -> None:
        self.vehicle = vehicle
        self.cfg = cfg
        n = cfg.instance
        self.system_id = cfg.system_id if cfg.system_id is not None else px4.SYSTEM_ID_BASE + n
        self.rng = random.Random(seed + 7919)
        self.links: list[UdpLink] = []
        try:
            for s in cfg.link_specs():
                self.links.append(UdpLink(s, self.system_id, self._now, self.rng))
        except OSError:
            self.close()
            raise
        self._last_reject_text = -math.inf
        self.wall0 = time.time()
        self._faults_seen: Any = None
        # who asked for what: (t, kind, what, (src system, src component), detail), kind
        # "command" (what = MAV_CMD, detail = (param1, param2, result)) or "param-read" /
        # "param-set" (what = name); drained by the truth trace of the SITL tests
        self.requests: deque[tuple[float, str, Any, tuple[int, int], Any]] = deque(maxlen=4096)
        self.missions = MissionServer(vehicle) if hasattr(vehicle, "mission") else None
        self.apply_faults()

    def _now(self) -> float:
        return self.vehicle.t

    def apply_faults(self) -> None:
        """Take the vehicle's link faults (delay, loss) into the links."""
        f = self.vehicle.faults
        self._faults_seen = f
        for link in self.links:
            link.delay_s = float(getattr(f, "link_delay_s", 0.0))
            link.loss = float(getattr(f, "link_loss", 0.0))

    def filenos(self) -> list[int]:
        return [link.fileno() for link in self.links]

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links = []

    @property
    def ports(self) -> dict[str, int]:
        return {link.spec.name: link.sock.getsockname()[1] for link in self.links}

    # --- receive --------------------------------------------------------------------------------

    def poll(self, limit: int = RECEIVE_BATCH) -> int:
        """Read and handle up to ``limit`` pending datagrams per link; returns the number of
        messages handled."""
        n = 0
        for link in self.links:
            for data in link.receive(limit):
                for msg in link.parse(data):
                    n += 1
                    try:
                        self._handle(link, msg)
                    except Exception as exc:  # a handler bug must not kill the vehicle
                        self.vehicle.counters.bad_frames += 1
                        self.reject_text(f"input error: {type(exc).__name__}")
        return n

    def reject_text(self, text: str) -> None:
        t = self.vehicle.t
        if t - self._last_reject_text >= 1.0:  # at most one STATUSTEXT a second for bad input
            self._last_reject_text = t
            self.vehicle.say(px4.MAV_SEVERITY_WARNING, text)

    def for_us(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.system_id):
            return False
        return target_component is None or target_component in (0, px4.AUTOPILOT_COMPONENT_ID)

    def _handle(self, link: UdpLink, msg: Any) -> None:
        c = self.vehicle.counters
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            c.bad_frames += 1
            return
        if mtype.startswith("UNKNOWN"):
            c.unknown_messages += 1
            return
        route = HANDLERS.get(mtype)
        if route is not None:
            handler, addressing = route
            if addressing == ANY or self.for_us(
                msg.target_system, msg.target_component if addressing == COMPONENT else None
            ):
                handler(self, link, msg)
        elif mtype in BENIGN or (self.missions is not None and self.missions.handle(link, msg)):
            return
        else:
            c.unknown_messages += 1

    # --- send -----------------------------------------------------------------------------------

    def after_step(self) -> None:
        """Status texts, due streams, delayed datagrams: call once per simulation tick."""
        v = self.vehicle
        if v.faults is not self._faults_seen:  # injected at run time (API or INJECT_FAILURE)
            self.apply_faults()
        for sev, text in v.drain_messages():
            for link in self.links:
                link.send(link.tx.statustext_encode(sev, text.encode()[:50]))
        if self.missions is not None:
            self.missions.after_step(self.links)
        t = v.t
        for link in self.links:
            for msg_id, interval in link.intervals.items():
                if interval <= 0.0:
                    continue
                due = link.next_due[msg_id]
                if t + 1e-9 >= due:
                    m = self.build(link, msg_id)
                    if m is not None:
                        link.send(m)
                    due += interval
                    if due <= t:  # fell behind (or faster than the tick): no bursts
                        due = t + interval
                    link.next_due[msg_id] = due
            link.flush()

    def send_now(self, msg_id: int) -> None:
        """``msg_id`` on every link now, out of its stream's turn."""
        for link in self.links:
            m = self.build(link, msg_id)
            if m is not None:
                link.send(m)

    def build(self, link: UdpLink, msg_id: int) -> Any:
        """The message ``msg_id`` for ``link`` now, or None (not available, or not ours)."""
        encode = ENCODERS.get(msg_id)
        return encode(self, link.tx) if encode is not None else None
