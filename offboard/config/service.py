"""Run config of ``offboard run`` (YAML -> frozen dataclasses), strict: every error names the file,
the dotted key and the rule. Paths inside the file are relative to the file.

::

    schema: offboard.service/1
    vehicle_id: s500-1
    vehicle: ../vehicles/s500.yaml
    link: {url: "udpin://0.0.0.0:14540", target_system: 1, vision_message: odometry,
           vision_rate_hz: 30, mavsdk: auto}  # mavsdk: auto | on | off (actions, parameters)
    camera: {source: synthetic, rate_hz: 30}          # synthetic | kinect | px4 | zenoh | none
    # zenoh: motion capture, {source: zenoh, key: mocap/s500-1, endpoint: "tcp/127.0.0.1:7450",
    #        listen: false, clock: synced, max_age_s: 0.2}   (docs/tools/mocap.md)
    estimator: {name: imu}                            # imu | cv
    controller: {name: bsmc}                          # offboard.core.controllers
    observer: {name: ndo}                             # offboard.core.observers
    gains: null                                       # or a gains file
    loop: {rate_hz: 100, realtime_priority: 50}       # 50..250 Hz; SCHED_FIFO 1..99, 0 off
    mission: ../missions/ch3-circle.yaml
    safety: {geofence_min_m: [-1, -1, -0.2], geofence_max_m: [1, 1, 2.5], max_tilt_deg: 35,
             thrust_min_n: 0.5, thrust_max_n: 28, hold_after_s: 0.3, land_after_s: 2.0,
             max_overrun_fraction: 0.05, max_stall_s: 0.25,  # late ticks per tick; one stall
             fence_margin_m: 0.1}  # every mission reference and the start keep this inside
    telemetry: {enabled: true, endpoint: "tcp/127.0.0.1:7447", rate_hz: 100}
    commands: {enabled: false, credentials: null}     # authenticated ground commands
    log: {dir: out/flights}
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from offboard.config.errors import ConfigError
from offboard.config.gains import load_gains
from offboard.config.links import LinkError, check_zenoh_endpoint, parse_url
from offboard.config.mission import load_mission
from offboard.config.schema import checked, config_errors, read_dataclass, read_yaml
from offboard.config.vehicle import load_vehicle
from offboard.core.controllers import CONTROLLERS
from offboard.core.gains import Gains
from offboard.core.mission import Mission, mission_fence_error
from offboard.core.observers import OBSERVERS
from offboard.core.safety import SafetyLimits
from offboard.core.spec import (
    SpecError,
    check_keys,
    get_mapping,
    get_str,
)
from offboard.core.types import VehicleParams

SCHEMA = "offboard.service/1"
VISION_MESSAGES = ("odometry", "vision_position_estimate", "none")
# link.mavsdk: MAVSDK for actions, parameters and non-critical telemetry (never the setpoints).
# auto: when mavsdk 4.x imports and finds the vehicle, else pymavlink (an event says so);
# on: required before arming (in flight a failed action still falls back to pymavlink);
# off: pymavlink only.
MAVSDK_MODES = ("auto", "on", "off")
CAMERA_SOURCES = ("synthetic", "kinect", "px4", "zenoh", "none")
MOCAP_CLOCKS = ("synced", "map")
ESTIMATORS = ("imu", "cv")


@dataclass(frozen=True)
class LinkConfig:
    url: str = "udpin://0.0.0.0:14540"
    system_id: int = checked(1, min=1, max=255)
    target_system: int = checked(1, min=1, max=255)
    vision_message: str = checked("odometry", choices=VISION_MESSAGES)
    vision_rate_hz: float = checked(30.0, min=30.0, max=50.0)
    offboard_timeout_s: float = checked(5.0, gt=0.0)  # wait this long for PX4 to confirm OFFBOARD
    mavsdk: str = "auto"  # MAVSDK_MODES


@dataclass(frozen=True)
class CameraConfig:
    source: str = checked("synthetic", choices=CAMERA_SOURCES)
    rate_hz: float = checked(30.0, gt=0.0, max=120.0)
    calibration: Path | None = None
    pos_sigma_m: float = checked(0.01, gt=0.0)
    # loopback frame transport of the simulated Kinect (vision.transport)
    frame_port: int = checked(15540, min=1, max=65535)
    # known capture-to-delivery latency beyond the transport's
    latency_s: float = checked(0.0, min=0.0, max=0.5)
    # source zenoh (a mocap bridge publishing offboard.mocap/1 fixes, offboard.io.mocap):
    key: str = ""
    endpoint: str = "tcp/127.0.0.1:7450"  # the bridge's (connect), or ours (listen: true)
    listen: bool = False
    # MOCAP_CLOCKS: UNIX time on a synced clock, or mapped (ClockMap)
    clock: str = checked("synced", choices=MOCAP_CLOCKS)
    # older fixes are dropped (the estimator replays 0.5 s at most)
    max_age_s: float = checked(0.2, gt=0.0, max=0.5)


@dataclass(frozen=True)
class TelemetryConfig:
    enabled: bool = True
    endpoint: str = "tcp/127.0.0.1:7447"
    rate_hz: float = checked(100.0, gt=0.0, max=250.0)


@dataclass(frozen=True)
class CommandsConfig:
    enabled: bool = False
    credentials: Path | None = None


@dataclass(frozen=True)
class _Loop:
    rate_hz: float = checked(100.0, min=50.0, max=250.0)
    realtime_priority: int = checked(0, min=0, max=99)


@dataclass(frozen=True)
class _Log:
    dir: Path | None = None


_D = SafetyLimits()
_AS_LIMITS = {"geofence_min_m": "geofence_min_L", "geofence_max_m": "geofence_max_L"}


@dataclass(frozen=True)
class _Safety:
    """The ``safety`` section as written (metres, degrees); ``limits()`` gives the core's."""

    geofence_min_m: tuple[float, float, float] = checked(_D.geofence_min_L, scalar=False)
    geofence_max_m: tuple[float, float, float] = checked(_D.geofence_max_L, scalar=False)
    max_tilt_deg: float = checked(35.0, gt=0.0, max=60.0)
    thrust_min_n: float = checked(_D.thrust_min_n, min=0.0)
    thrust_max_n: float = checked(_D.thrust_max_n, gt=0.0)
    hold_after_s: float = checked(_D.hold_after_s, gt=0.0)
    land_after_s: float = checked(_D.land_after_s, gt=0.0)
    landing_speed_m_s: float = checked(_D.landing_speed_m_s, gt=0.0, max=1.0)
    max_overrun_fraction: float = checked(_D.max_overrun_fraction, gt=0.0, max=1.0)
    max_stall_s: float = checked(_D.max_stall_s, gt=0.0, max=1.0)
    fence_margin_m: float = checked(_D.fence_margin_m, min=0.0, max=0.5)

    def limits(self) -> SafetyLimits:
        """The core's limits: the same names, but the fence corners (``_L``) and the tilt (rad)."""
        kw = {
            _AS_LIMITS.get(f.name, f.name): getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name != "max_tilt_deg"
        }
        try:
            return SafetyLimits(max_tilt_rad=math.radians(self.max_tilt_deg), **kw)
        except ValueError as exc:
            raise SpecError("safety", str(exc)) from None


@dataclass(frozen=True)
class ServiceConfig:
    path: Path
    mission: Mission
    mission_path: Path
    vehicle_path: Path | None
    gains_path: Path | None
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    gains: Gains = field(default_factory=Gains)
    vehicle_id: str = "s500-1"
    link: LinkConfig = field(default_factory=LinkConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    estimator: str = "imu"
    controller: str = "bsmc"
    observer: str = "ndo"
    rate_hz: float = 100.0
    realtime_priority: int = 0  # SCHED_FIFO priority of the loop thread (0: normal scheduling)
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    commands: CommandsConfig = field(default_factory=CommandsConfig)
    log_dir: Path = Path("out/flights")


_TOP_KEYS = (
    "schema",
    "vehicle_id",
    "vehicle",
    "link",
    "camera",
    "estimator",
    "controller",
    "observer",
    "gains",
    "loop",
    "mission",
    "safety",
    "telemetry",
    "commands",
    "log",
    "description",
)
_MOCAP_KEYS = ("key", "endpoint", "listen", "clock", "max_age_s")
T = TypeVar("T")


def _resolve(base: Path, p: Path | None, where: str, must_exist: bool = True) -> Path | None:
    """``p`` relative to the config file's folder; SpecError if it must exist and does not."""
    if p is None:
        return None
    if not p.is_absolute():
        p = base / p
    if must_exist and not p.exists():
        raise SpecError(where, f"file not found: {p}")
    return p


def _section(m: Mapping[str, object], key: str) -> Mapping[str, object]:
    return get_mapping(m, key, "", default={})


def _name(m: Mapping[str, object], key: str, default: str, choices: Sequence[str]) -> str:
    """The ``name`` of an ``{name: ...}`` section (estimator, controller, observer)."""
    sec = _section(m, key)
    check_keys(sec, ("name",), key)
    return get_str(sec, "name", key, default=default, choices=list(choices))


def _header(m: Mapping[str, object]) -> str:
    """Checks the top-level keys and the schema; returns the vehicle id."""
    check_keys(m, _TOP_KEYS, "", required=("schema", "mission"))
    schema = get_str(m, "schema", "")
    if schema != SCHEMA:
        raise SpecError("schema", f"expected {SCHEMA!r}, got {schema!r}")
    vehicle_id = get_str(m, "vehicle_id", "", default="s500-1")
    if not vehicle_id or not all(c.isalnum() or c in "-_" for c in vehicle_id):
        raise SpecError("vehicle_id", "letters, digits, '-' and '_' only (a Zenoh key chunk)")
    return vehicle_id


def _mavsdk_mode(lk: Mapping[str, object]) -> str:
    raw = lk.get("mavsdk", "auto")
    if isinstance(raw, bool):  # YAML reads a bare on/off as a boolean
        raw = "on" if raw else "off"
    if not isinstance(raw, str) or raw not in MAVSDK_MODES:
        raise SpecError("link.mavsdk", f"must be one of {', '.join(MAVSDK_MODES)}, got {raw!r}")
    return raw


def _link(lk: Mapping[str, object]) -> LinkConfig:
    link = read_dataclass(LinkConfig, {**lk, "mavsdk": _mavsdk_mode(lk)}, "link")
    try:
        parse_url(link.url)
    except LinkError as exc:
        raise SpecError("link.url", str(exc)) from None
    return link


def _camera(base: Path, cam: Mapping[str, object]) -> CameraConfig:
    """camera.key/endpoint/listen/clock/max_age_s: required and checked for source zenoh only."""
    plain = {k: v for k, v in cam.items() if k not in _MOCAP_KEYS}
    camera = read_dataclass(CameraConfig, plain, "camera")
    calibration = _resolve(base, camera.calibration, "camera.calibration")
    camera = dataclasses.replace(camera, calibration=calibration)
    mocap = {k: v for k, v in cam.items() if k in _MOCAP_KEYS}
    if camera.source != "zenoh":
        if mocap:
            raise SpecError(f"camera.{next(iter(mocap))}", "only with source: zenoh")
        return camera
    if "key" not in cam:
        raise SpecError("camera.key", "required with source: zenoh (the mocap bridge's key)")
    camera = read_dataclass(CameraConfig, mocap, "camera", base=camera)
    key = camera.key
    if not key or any(c in key for c in "*$?#") or key.startswith("/") or key.endswith("/"):
        raise SpecError("camera.key", f"{key!r}: a plain Zenoh key, e.g. mocap/s500-1")
    try:
        check_zenoh_endpoint(camera.endpoint, "connect endpoint")
    except LinkError as exc:
        raise SpecError("camera.endpoint", str(exc)) from None
    return camera


def _commands(base: Path, cmd: Mapping[str, object]) -> CommandsConfig:
    commands = read_dataclass(CommandsConfig, cmd, "commands")
    credentials = _resolve(base, commands.credentials, "commands.credentials")
    if commands.enabled and credentials is None:
        raise SpecError(
            "commands.credentials",
            "required when commands are enabled (no command path is open without authentication)",
        )
    return dataclasses.replace(commands, credentials=credentials)


def _included(
    base: Path, m: Mapping[str, object], key: str, load: Callable[[Path], T], default: T
) -> tuple[Path | None, T]:
    """A file named by ``key`` (vehicle, gains, mission) and what ``load`` reads from it; its
    own ConfigError becomes the rule of ``key``, so the message names both files."""
    raw = m.get(key)
    p = None if raw is None else _resolve(base, Path(get_str(m, key, "")), key)
    if p is None:
        return None, default
    try:
        return p, load(p)
    except ConfigError as exc:
        raise SpecError(key, str(exc)) from None


def service_from_mapping(m: Mapping[str, object], path: Path) -> ServiceConfig:
    base = path.parent
    vehicle_id = _header(m)
    link = _link(_section(m, "link"))
    camera = _camera(base, _section(m, "camera"))
    safety = read_dataclass(_Safety, _section(m, "safety"), "safety").limits()
    commands = _commands(base, _section(m, "commands"))
    log = read_dataclass(_Log, _section(m, "log"), "log")
    mission_path, mission = _included(base, m, "mission", load_mission, None)
    if mission_path is None or mission is None:
        raise SpecError("mission", "required: the mission file")
    out = mission_fence_error(mission, safety)
    if out is not None:
        raise SpecError("mission", f"{mission_path}: {out}")
    vehicle_path, vehicle = _included(base, m, "vehicle", load_vehicle, VehicleParams())
    gains_path, gains = _included(base, m, "gains", load_gains, Gains())
    # the loop's and telemetry's values are judged once the files they drive are known good
    loop = read_dataclass(_Loop, _section(m, "loop"), "loop")
    telemetry = read_dataclass(TelemetryConfig, _section(m, "telemetry"), "telemetry")
    log_dir = _resolve(base, log.dir, "log.dir", must_exist=False) or Path("out/flights")
    return ServiceConfig(
        path=path, mission=mission, mission_path=mission_path, vehicle_path=vehicle_path,
        gains_path=gains_path, vehicle=vehicle, gains=gains, vehicle_id=vehicle_id, link=link,
        camera=camera,
        estimator=_name(m, "estimator", "imu", ESTIMATORS),
        controller=_name(m, "controller", "bsmc", list(CONTROLLERS)),
        observer=_name(m, "observer", "ndo", list(OBSERVERS)),
        rate_hz=loop.rate_hz, realtime_priority=loop.realtime_priority, safety=safety,
        telemetry=telemetry, commands=commands, log_dir=log_dir,
    )


def load_service_config(path: str | Path) -> ServiceConfig:
    """Read and validate a run config; ConfigError names the file, the key and the rule."""
    p = Path(path)
    m = read_yaml(p)
    with config_errors(p):
        return service_from_mapping(m, p)
    raise AssertionError("unreachable")  # pragma: no cover
