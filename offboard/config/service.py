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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from offboard.config.errors import ConfigError
from offboard.config.gains import load_gains
from offboard.config.links import LinkError, check_zenoh_endpoint, parse_url
from offboard.config.mission import load_mission
from offboard.config.schema import config_errors, read_yaml
from offboard.config.vehicle import load_vehicle
from offboard.core.controllers import CONTROLLERS
from offboard.core.gains import Gains
from offboard.core.mission import Mission, mission_fence_error
from offboard.core.observers import OBSERVERS
from offboard.core.safety import SafetyLimits
from offboard.core.spec import (
    SpecError,
    check_keys,
    get_bool,
    get_float,
    get_int,
    get_mapping,
    get_str,
    get_vec3,
    join,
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
    system_id: int = 1
    target_system: int = 1
    vision_message: str = "odometry"
    vision_rate_hz: float = 30.0
    offboard_timeout_s: float = 5.0  # wait this long for PX4 to confirm OFFBOARD
    mavsdk: str = "auto"  # MAVSDK_MODES


@dataclass(frozen=True)
class CameraConfig:
    source: str = "synthetic"
    rate_hz: float = 30.0
    calibration: Path | None = None
    pos_sigma_m: float = 0.01
    frame_port: int = 15540  # loopback frame transport of the simulated Kinect (vision.transport)
    latency_s: float = 0.0  # known capture-to-delivery latency beyond the transport's
    # source zenoh (a mocap bridge publishing offboard.mocap/1 fixes, offboard.io.mocap):
    key: str = ""
    endpoint: str = "tcp/127.0.0.1:7450"  # the bridge's (connect), or ours (listen: true)
    listen: bool = False
    clock: str = "synced"  # MOCAP_CLOCKS: UNIX time on a synced clock, or mapped (ClockMap)
    max_age_s: float = 0.2  # older fixes are dropped (the estimator replays 0.5 s at most)


@dataclass(frozen=True)
class TelemetryConfig:
    enabled: bool = True
    endpoint: str = "tcp/127.0.0.1:7447"
    rate_hz: float = 100.0


@dataclass(frozen=True)
class CommandsConfig:
    enabled: bool = False
    credentials: Path | None = None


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


def _path(
    base: Path, m: Mapping[str, object], key: str, where: str, must_exist: bool
) -> Path | None:
    if key not in m or m[key] is None:
        return None
    raw = get_str(m, key, where)
    p = Path(raw)
    if not p.is_absolute():
        p = base / p
    if must_exist and not p.exists():
        raise SpecError(join(where, key), f"file not found: {p}")
    return p


def _mavsdk_mode(lk: Mapping[str, object]) -> str:
    raw = lk.get("mavsdk", "auto")
    if isinstance(raw, bool):  # YAML reads a bare on/off as a boolean
        raw = "on" if raw else "off"
    if not isinstance(raw, str) or raw not in MAVSDK_MODES:
        raise SpecError("link.mavsdk", f"must be one of {', '.join(MAVSDK_MODES)}, got {raw!r}")
    return raw


def _section(m: Mapping[str, object], key: str, allowed: tuple[str, ...]) -> Mapping[str, object]:
    sec = get_mapping(m, key, "", default={})
    check_keys(sec, allowed, key)
    return sec


def _with_mocap(camera: CameraConfig, cam: Mapping[str, object]) -> CameraConfig:
    """camera.key/endpoint/listen/clock/max_age_s: required and checked for source zenoh only."""
    source = cam.get("source", "synthetic")
    mocap_keys = ("key", "endpoint", "listen", "clock", "max_age_s")
    if source != "zenoh":
        extra = [k for k in mocap_keys if k in cam]
        if extra:
            raise SpecError(f"camera.{extra[0]}", "only with source: zenoh")
        return camera
    if "key" not in cam:
        raise SpecError("camera.key", "required with source: zenoh (the mocap bridge's key)")
    key = get_str(cam, "key", "camera")
    if not key or any(c in key for c in "*$?#") or key.startswith("/") or key.endswith("/"):
        raise SpecError("camera.key", f"{key!r}: a plain Zenoh key, e.g. mocap/s500-1")
    endpoint = get_str(cam, "endpoint", "camera", default="tcp/127.0.0.1:7450")
    try:
        check_zenoh_endpoint(endpoint, "connect endpoint")
    except LinkError as exc:
        raise SpecError("camera.endpoint", str(exc)) from None
    return dataclasses.replace(
        camera,
        key=key,
        endpoint=endpoint,
        listen=get_bool(cam, "listen", "camera", default=False),
        clock=get_str(cam, "clock", "camera", default="synced", choices=MOCAP_CLOCKS),
        max_age_s=get_float(cam, "max_age_s", "camera", default=0.2, gt=0.0, max=0.5),
    )


def service_from_mapping(m: Mapping[str, object], path: Path) -> ServiceConfig:
    base = path.parent
    check_keys(
        m,
        (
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
        ),
        "",
        required=("schema", "mission"),
    )
    schema = get_str(m, "schema", "")
    if schema != SCHEMA:
        raise SpecError("schema", f"expected {SCHEMA!r}, got {schema!r}")
    vehicle_id = get_str(m, "vehicle_id", "", default="s500-1")
    if not vehicle_id or not all(c.isalnum() or c in "-_" for c in vehicle_id):
        raise SpecError("vehicle_id", "letters, digits, '-' and '_' only (a Zenoh key chunk)")

    lk = _section(
        m,
        "link",
        (
            "url",
            "system_id",
            "target_system",
            "vision_message",
            "vision_rate_hz",
            "offboard_timeout_s",
            "mavsdk",
        ),
    )
    url = get_str(lk, "url", "link", default="udpin://0.0.0.0:14540")
    try:
        parse_url(url)
    except LinkError as exc:
        raise SpecError("link.url", str(exc)) from None
    link = LinkConfig(
        url=url,
        system_id=int(get_int(lk, "system_id", "link", default=1, min=1, max=255) or 1),
        target_system=int(get_int(lk, "target_system", "link", default=1, min=1, max=255) or 1),
        vision_message=get_str(
            lk, "vision_message", "link", default="odometry", choices=VISION_MESSAGES
        ),
        vision_rate_hz=get_float(lk, "vision_rate_hz", "link", default=30.0, min=30.0, max=50.0),
        offboard_timeout_s=get_float(lk, "offboard_timeout_s", "link", default=5.0, gt=0.0),
        mavsdk=_mavsdk_mode(lk),
    )
    cam = _section(
        m,
        "camera",
        (
            "source",
            "rate_hz",
            "calibration",
            "pos_sigma_m",
            "frame_port",
            "latency_s",
            "key",
            "endpoint",
            "listen",
            "clock",
            "max_age_s",
        ),
    )
    camera = CameraConfig(
        source=get_str(cam, "source", "camera", default="synthetic", choices=CAMERA_SOURCES),
        rate_hz=get_float(cam, "rate_hz", "camera", default=30.0, gt=0.0, max=120.0),
        calibration=_path(base, cam, "calibration", "camera", must_exist=True),
        pos_sigma_m=get_float(cam, "pos_sigma_m", "camera", default=0.01, gt=0.0),
        frame_port=int(
            get_int(cam, "frame_port", "camera", default=15540, min=1, max=65535) or 15540
        ),
        latency_s=get_float(cam, "latency_s", "camera", default=0.0, min=0.0, max=0.5),
    )
    camera = _with_mocap(camera, cam)
    est = _section(m, "estimator", ("name",))
    ctl = _section(m, "controller", ("name",))
    obs = _section(m, "observer", ("name",))
    loop = _section(m, "loop", ("rate_hz", "realtime_priority"))
    sf = _section(
        m,
        "safety",
        (
            "geofence_min_m",
            "geofence_max_m",
            "max_tilt_deg",
            "thrust_min_n",
            "thrust_max_n",
            "hold_after_s",
            "land_after_s",
            "landing_speed_m_s",
            "max_overrun_fraction",
            "max_stall_s",
            "fence_margin_m",
        ),
    )
    d = SafetyLimits()
    try:
        safety = SafetyLimits(
            geofence_min_L=get_vec3(sf, "geofence_min_m", "safety", default=d.geofence_min_L),
            geofence_max_L=get_vec3(sf, "geofence_max_m", "safety", default=d.geofence_max_L),
            fence_margin_m=get_float(
                sf, "fence_margin_m", "safety", default=d.fence_margin_m, min=0.0, max=0.5
            ),
            max_tilt_rad=math.radians(
                get_float(sf, "max_tilt_deg", "safety", default=35.0, gt=0.0, max=60.0)
            ),
            thrust_min_n=get_float(sf, "thrust_min_n", "safety", default=d.thrust_min_n, min=0.0),
            thrust_max_n=get_float(sf, "thrust_max_n", "safety", default=d.thrust_max_n, gt=0.0),
            hold_after_s=get_float(sf, "hold_after_s", "safety", default=d.hold_after_s, gt=0.0),
            land_after_s=get_float(sf, "land_after_s", "safety", default=d.land_after_s, gt=0.0),
            landing_speed_m_s=get_float(
                sf, "landing_speed_m_s", "safety", default=d.landing_speed_m_s, gt=0.0, max=1.0
            ),
            max_overrun_fraction=get_float(
                sf,
                "max_overrun_fraction",
                "safety",
                default=d.max_overrun_fraction,
                gt=0.0,
                max=1.0,
            ),
            max_stall_s=get_float(
                sf, "max_stall_s", "safety", default=d.max_stall_s, gt=0.0, max=1.0
            ),
        )
    except SpecError:
        raise
    except ValueError as exc:
        raise SpecError("safety", str(exc)) from None
    tel = _section(m, "telemetry", ("enabled", "endpoint", "rate_hz"))
    cmd = _section(m, "commands", ("enabled", "credentials"))
    commands = CommandsConfig(
        enabled=get_bool(cmd, "enabled", "commands", default=False),
        credentials=_path(base, cmd, "credentials", "commands", must_exist=True),
    )
    if commands.enabled and commands.credentials is None:
        raise SpecError(
            "commands.credentials",
            "required when commands are enabled (no command path is open without authentication)",
        )
    lg = _section(m, "log", ("dir",))
    mission_path = _path(base, m, "mission", "", must_exist=True)
    assert mission_path is not None
    try:
        mission = load_mission(mission_path)
    except ConfigError as exc:
        raise SpecError("mission", str(exc)) from None
    out = mission_fence_error(mission, safety)
    if out is not None:
        raise SpecError("mission", f"{mission_path}: {out}")
    log_dir = _path(base, lg, "dir", "log", must_exist=False) or Path("out/flights")
    vehicle_path = _path(base, m, "vehicle", "", must_exist=True)
    gains_path = _path(base, m, "gains", "", must_exist=True)
    vehicle, gains = VehicleParams(), Gains()
    try:
        if vehicle_path is not None:
            vehicle = load_vehicle(vehicle_path)
    except ConfigError as exc:
        raise SpecError("vehicle", str(exc)) from None
    try:
        if gains_path is not None:
            gains = load_gains(gains_path)
    except ConfigError as exc:
        raise SpecError("gains", str(exc)) from None
    return ServiceConfig(
        path=path,
        mission=mission,
        mission_path=mission_path,
        vehicle_path=vehicle_path,
        gains_path=gains_path,
        vehicle=vehicle,
        gains=gains,
        vehicle_id=vehicle_id,
        link=link,
        camera=camera,
        estimator=get_str(est, "name", "estimator", default="imu", choices=ESTIMATORS),
        controller=get_str(ctl, "name", "controller", default="bsmc", choices=list(CONTROLLERS)),
        observer=get_str(obs, "name", "observer", default="ndo", choices=list(OBSERVERS)),
        rate_hz=get_float(loop, "rate_hz", "loop", default=100.0, min=50.0, max=250.0),
        realtime_priority=int(
            get_int(loop, "realtime_priority", "loop", default=0, min=0, max=99) or 0
        ),
        safety=safety,
        telemetry=TelemetryConfig(
            enabled=get_bool(tel, "enabled", "telemetry", default=True),
            endpoint=get_str(tel, "endpoint", "telemetry", default="tcp/127.0.0.1:7447"),
            rate_hz=get_float(tel, "rate_hz", "telemetry", default=100.0, gt=0.0, max=250.0),
        ),
        commands=commands,
        log_dir=log_dir,
    )


def load_service_config(path: str | Path) -> ServiceConfig:
    """Read and validate a run config; ConfigError names the file, the key and the rule."""
    p = Path(path)
    m = read_yaml(p)
    with config_errors(p):
        return service_from_mapping(m, p)
    raise AssertionError("unreachable")  # pragma: no cover
