"""Scenario files (``schema: offboard.scenario/1``) -> :class:`Scenario`, strictly.

::

    schema: offboard.scenario/1
    description: "..."
    vehicle: {file: s500, layout: plus}     # or just `vehicle: s500`; any VehicleParams field
    trajectory: {type: ch3_circle}          # any offboard.core.trajectory spec
    disturbance: {type: gust}               # any offboard.core.disturbances spec (default zero)
    duration_s: 80                          # default: the trajectory's, when finite
    initial_state: {p_L: [0, 0.5, 1]}       # default: the reference at t = 0, at rest
    start_hover: true                       # default: true when starting above the floor
    floor: true                             # ground contact at z = 0 (false: none, as the thesis)
    rate_hz: 1000                           # outer (position) loop; default 100
    inner_rate_hz: 1000                     # inner (attitude) loop; default 250
    plant_rate_hz: 1000                     # default max(1000, inner_rate_hz)
    sensing: {kind: ideal}                  # any SensingSpec field
    model_error: {mass_scale: 1.0}          # any ModelError field
    controller: bsmc                        # backstepping | bsmc | smc | pid
    observer: ndo                           # none | ndo | sto | kdo
    gains: thesis                           # a gains file, or {file: thesis, controller: ...}
    observer_d0: 0.45                       # initial estimate in every component
    seed: 1
    metrics_from_s: 5.0

Every error names the file, the dotted key and the rule.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from offboard.config.gains import gains_from_mapping, load_gains
from offboard.config.paths import list_names, resolve
from offboard.config.schema import (
    as_mapping,
    check_keys,
    config_errors,
    get_bool,
    get_float,
    get_int,
    get_mapping,
    get_str,
    join,
    read_dataclass,
    read_yaml,
)
from offboard.config.vehicle import check_vehicle, load_vehicle
from offboard.core.controllers import CONTROLLERS
from offboard.core.disturbances import Disturbance, make_disturbance
from offboard.core.gains import Gains
from offboard.core.observers import OBSERVERS
from offboard.core.spec import SpecError
from offboard.core.trajectory import Trajectory, make_trajectory
from offboard.core.types import ModelError, SensingSpec, State, VehicleParams

SCHEMA = "offboard.scenario/1"
KEYS = (
    "schema",
    "name",
    "description",
    "vehicle",
    "trajectory",
    "disturbance",
    "duration_s",
    "initial_state",
    "start_hover",
    "floor",
    "rate_hz",
    "inner_rate_hz",
    "plant_rate_hz",
    "sensing",
    "model_error",
    "controller",
    "observer",
    "gains",
    "observer_d0",
    "seed",
    "metrics_from_s",
)
DEFAULT_VEHICLE = "s500"
MAX_RATE_HZ = 100_000.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: everything ``offboard sim`` needs besides command-line overrides.

    ``vehicle`` is what the controller believes (the vehicle file plus overrides); the
    simulated airframe differs from it by ``model_error``. ``disturbance_spec`` is the parsed
    mapping; :meth:`build_disturbance` makes the model over [0, duration_s].
    """

    name: str
    path: Path
    description: str
    vehicle: VehicleParams
    trajectory: Trajectory
    disturbance_spec: Mapping[str, Any]
    duration_s: float
    initial_state: State
    start_hover: bool
    rate_hz: float
    inner_rate_hz: float
    plant_rate_hz: float
    sensing: SensingSpec = field(default_factory=SensingSpec)
    model_error: ModelError = field(default_factory=ModelError)
    controller: str = "bsmc"
    observer: str = "ndo"
    gains: Gains = field(default_factory=Gains)
    observer_d0: float = 0.0
    seed: int = 0
    metrics_from_s: float = 5.0
    #: the floor z = 0 (ground contact, take-off from rest); the thesis' simulations have none
    floor: bool = True

    def build_disturbance(self, seed: int | None = None) -> Disturbance:
        """The disturbance over [0, duration_s]; ``seed`` (default the scenario's) seeds
        turbulence without a seed of its own. The gust's forces are divided by the simulated
        airframe's mass (vehicle mass times ``model_error.mass_scale``)."""
        mass = self.vehicle.mass_kg * self.model_error.mass_scale
        return make_disturbance(
            self.disturbance_spec,
            mass,
            self.duration_s,
            self.seed if seed is None else seed,
            where="disturbance",
        )


def _vehicle(m: Mapping[str, object], file: Path) -> VehicleParams:
    raw = m.get("vehicle", DEFAULT_VEHICLE)
    if isinstance(raw, str):
        return load_vehicle(_sibling(file, "vehicles", raw))
    spec = as_mapping(raw, "vehicle")
    name = get_str(spec, "file", "vehicle", default=DEFAULT_VEHICLE)
    base = load_vehicle(_sibling(file, "vehicles", name))
    overrides = {k: v for k, v in spec.items() if k != "file"}
    params = read_dataclass(
        VehicleParams,
        overrides,
        "vehicle",
        base=base,
        nonneg=True,
        signed=("a2", "a1", "a0"),
        skip=("name",),
    )
    check_vehicle(params, "vehicle")
    return params


def _sibling(file: Path, kind: str, name: str) -> str | Path:
    """A short name is looked up in the config dir; a relative path is taken relative to the
    scenario file."""
    if "/" in name or name.endswith((".yaml", ".yml")):
        p = Path(name)
        return p if p.is_absolute() else file.parent / p
    return name


def _gains(m: Mapping[str, object], file: Path) -> Gains:
    if "gains" not in m:
        return Gains()
    raw = m["gains"]
    if isinstance(raw, str):
        return load_gains(_sibling(file, "gains", raw))
    spec = as_mapping(raw, "gains")
    base = Gains()
    if "file" in spec:
        base = load_gains(_sibling(file, "gains", get_str(spec, "file", "gains")))
    body = {k: v for k, v in spec.items() if k != "file"}
    return gains_from_mapping(body, "gains", base, file=False)


def _rates(m: Mapping[str, object]) -> tuple[float, float, float]:
    outer = get_float(m, "rate_hz", "", default=100.0, gt=0.0, max=MAX_RATE_HZ)
    inner = get_float(m, "inner_rate_hz", "", default=250.0, gt=0.0, max=MAX_RATE_HZ)
    if inner < outer:
        raise SpecError("inner_rate_hz", f"must be >= rate_hz ({outer:g}), got {inner:g}")
    plant = get_float(
        m, "plant_rate_hz", "", default=max(1000.0, inner), gt=0.0, max=MAX_RATE_HZ
    )
    if plant < inner:
        raise SpecError("plant_rate_hz", f"must be >= inner_rate_hz ({inner:g}), got {plant:g}")
    return outer, inner, plant


def _initial_state(m: Mapping[str, object], traj: Trajectory) -> State:
    ref = traj.at(0.0)
    p = ref.p if ref.p[2] > 0.0 else (ref.p[0], ref.p[1], 0.0)  # on the floor if z <= 0
    default = State(p_L=p, euler=(0.0, 0.0, ref.yaw))
    if "initial_state" not in m:
        return default
    spec = get_mapping(m, "initial_state", "")
    state = read_dataclass(State, spec, "initial_state", base=default)
    if state.p_L[2] < 0.0:
        raise SpecError(
            "initial_state.p_L", f"must not be below the floor, got z = {state.p_L[2]:g}"
        )
    return state


def _sensing(m: Mapping[str, object]) -> SensingSpec:
    if "sensing" not in m:
        return SensingSpec()
    spec = get_mapping(m, "sensing", "")
    s = read_dataclass(
        SensingSpec, spec, "sensing", nonneg=True, signed=("accel_bias_m_s2",)
    )
    for name in ("camera_rate_hz", "imu_rate_hz"):
        if not getattr(s, name) > 0.0:
            raise SpecError(join("sensing", name), f"must be > 0, got {getattr(s, name):g}")
    if s.dropout_prob > 1.0:
        raise SpecError("sensing.dropout_prob", f"must be <= 1, got {s.dropout_prob:g}")
    return s


def _model_error(m: Mapping[str, object]) -> ModelError:
    if "model_error" not in m:
        return ModelError()
    spec = get_mapping(m, "model_error", "")
    e = read_dataclass(ModelError, spec, "model_error", nonneg=True)
    for f in dataclasses.fields(e):
        value = getattr(e, f.name)
        if isinstance(value, float) and not value > 0.0:
            raise SpecError(join("model_error", f.name), f"must be > 0, got {value:g}")
    return e


def scenario_from_mapping(m: Mapping[str, object], file: Path) -> Scenario:
    """Build a Scenario from the parsed file ``file``; SpecError (or a ConfigError from a
    referenced vehicle or gains file) on bad input."""
    check_keys(m, KEYS, "", required=("schema", "trajectory"))
    schema = get_str(m, "schema", "")
    if schema != SCHEMA:
        raise SpecError("schema", f"expected {SCHEMA!r}, got {schema!r}")
    name = get_str(m, "name", "", default=file.stem)
    description = get_str(m, "description", "", default="")
    vehicle = _vehicle(m, file)
    traj = make_trajectory(get_mapping(m, "trajectory", ""), "trajectory")
    if "duration_s" in m or not math.isfinite(traj.duration_s):
        duration = get_float(m, "duration_s", "", gt=0.0)
    else:
        duration = traj.duration_s
    dist_spec: Mapping[str, object] = get_mapping(
        m, "disturbance", "", default={"type": "zero"}
    )
    outer, inner, plant = _rates(m)
    state = _initial_state(m, traj)
    start_hover = get_bool(m, "start_hover", "", default=state.p_L[2] > 0.0)
    floor = get_bool(m, "floor", "", default=True)
    controller = get_str(m, "controller", "", default="bsmc", choices=list(CONTROLLERS))
    observer = get_str(m, "observer", "", default="ndo", choices=list(OBSERVERS))
    gains = _gains(m, file)
    if "observer_d0" in m:
        d0 = get_float(m, "observer_d0", "")
        gains = replace(gains, observer=replace(gains.observer, d0=d0))
    else:
        d0 = gains.observer.d0
    seed = get_int(m, "seed", "", default=0, min=0)
    metrics_from = get_float(m, "metrics_from_s", "", default=5.0, min=0.0)
    if metrics_from >= duration:
        raise SpecError(
            "metrics_from_s", f"must be < duration_s ({duration:g}), got {metrics_from:g}"
        )
    model_error = _model_error(m)
    sc = Scenario(
        name=name,
        path=file,
        description=description,
        vehicle=vehicle,
        trajectory=traj,
        disturbance_spec=copy.deepcopy(dict(dist_spec)),
        duration_s=duration,
        initial_state=state,
        start_hover=start_hover,
        rate_hz=outer,
        inner_rate_hz=inner,
        plant_rate_hz=plant,
        sensing=_sensing(m),
        model_error=model_error,
        controller=controller,
        observer=observer,
        gains=gains,
        observer_d0=d0,
        seed=0 if seed is None else seed,
        metrics_from_s=metrics_from,
        floor=floor,
    )
    # validate the disturbance spec now (short horizon: cheap), not at the first simulation step
    make_disturbance(dist_spec, vehicle.mass_kg * model_error.mass_scale, 1.0, sc.seed)
    return sc


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load ``mission_configs/scenarios/<name>.yaml`` (or a path). ConfigError names the file,
    the dotted key and the rule."""
    p = resolve("scenarios", name_or_path)
    data = read_yaml(p)
    with config_errors(p):
        return scenario_from_mapping(data, p)


def list_scenarios() -> list[str]:
    """Short names of the scenarios in the config dir, sorted."""
    return list_names("scenarios")


__all__ = ["SCHEMA", "Scenario", "list_scenarios", "load_scenario", "scenario_from_mapping"]
