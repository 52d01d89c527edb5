"""Vehicle files (``schema: offboard.vehicle/1``) <-> :class:`offboard.core.types.VehicleParams`.

Every number is plain or carries its provenance: ``mass_kg: {value: 1.354, source: "weighed"}``.
``load_vehicle_provenance`` returns the sources by dotted key (``motor.a2``); ``dump_vehicle``
writes the same format (``offboard identify`` uses it).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import fields, is_dataclass
from pathlib import Path

from offboard.config.errors import ConfigError
from offboard.config.paths import resolve
from offboard.config.schema import (
    as_mapping,
    check_keys,
    config_errors,
    get_str,
    join,
    read_dataclass,
    read_yaml,
)
from offboard.core.spec import SpecError
from offboard.core.types import VehicleParams

SCHEMA = "offboard.vehicle/1"
REQUIRED = ("schema", "mass_kg", "inertia_kg_m2", "arm_m", "layout")
# must be > 0 (the rest of the numbers must be >= 0, except the motor-curve coefficients)
_POSITIVE = ("mass_kg", "inertia_kg_m2", "arm_m", "gravity_m_s2", "thrust_factor", "drag_ratio_m")
_SIGNED = ("a2", "a1", "a0")


def _unwrap(
    m: Mapping[str, object], path: str, prov: dict[str, str]
) -> dict[str, object]:
    """Strip ``{value, source}`` wrappers, collecting the sources into ``prov``."""
    out: dict[str, object] = {}
    for key, value in m.items():
        where = join(path, key)
        if isinstance(value, Mapping) and "value" in value:
            check_keys(value, ("value", "source"), where)
            if "source" in value:
                prov[where] = get_str(value, "source", where)
            out[key] = value["value"]
        elif isinstance(value, Mapping):
            out[key] = _unwrap(as_mapping(value, where), where, prov)
        else:
            out[key] = value
    return out


def vehicle_from_mapping(
    m: Mapping[str, object], path: str = "", default_name: str = "vehicle"
) -> tuple[VehicleParams, dict[str, str]]:
    """Parse a vehicle mapping; SpecError names the dotted key."""
    check_keys(m, ("schema", *(f.name for f in fields(VehicleParams))), path, required=REQUIRED)
    schema = get_str(m, "schema", path)
    if schema != SCHEMA:
        raise SpecError(join(path, "schema"), f"expected {SCHEMA!r}, got {schema!r}")
    prov: dict[str, str] = {}
    plain = _unwrap({k: v for k, v in m.items() if k != "schema"}, path, prov)
    plain.setdefault("name", default_name)
    params = read_dataclass(
        VehicleParams, plain, path, base=VehicleParams(), nonneg=True, signed=_SIGNED
    )
    check_vehicle(params, path)
    return params, prov


def check_vehicle(params: VehicleParams, path: str = "") -> None:
    """Physical sanity: positive mass, inertia, arm, ...; PWM range ordered."""
    for name in _POSITIVE:
        value = getattr(params, name)
        values = value if isinstance(value, tuple) else (value,)
        if not all(v > 0.0 for v in values):
            raise SpecError(join(path, name), f"must be > 0, got {value}")
    if not params.motor.pwm_min_us < params.motor.pwm_max_us:
        raise SpecError(
            join(path, "motor.pwm_max_us"),
            f"must be > pwm_min_us ({params.motor.pwm_min_us:g}), got {params.motor.pwm_max_us:g}",
        )


def _load(name_or_path: str | Path) -> tuple[VehicleParams, dict[str, str]]:
    p = resolve("vehicles", name_or_path)
    data = read_yaml(p)
    with config_errors(p):
        return vehicle_from_mapping(data, "", default_name=p.stem)


def load_vehicle(name_or_path: str | Path) -> VehicleParams:
    """Load ``mission_configs/vehicles/<name>.yaml`` (or a path); ConfigError if invalid."""
    return _load(name_or_path)[0]


def load_vehicle_provenance(name_or_path: str | Path) -> dict[str, str]:
    """The ``source`` of every number that has one, by dotted key (``motor.a2``)."""
    return _load(name_or_path)[1]


def _yaml_number(x: float) -> str:
    """A float YAML reads back as the same float (always with a dot before an exponent)."""
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    text = repr(float(x))
    if "e" in text and "." not in text.split("e")[0]:
        mant, exp = text.split("e")
        text = f"{mant}.0e{exp}"
    return text


def _yaml_value(value: object) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return _yaml_number(float(value))
    return json.dumps(str(value))


def _dump_lines(obj: object, prov: Mapping[str, str], path: str, indent: str) -> list[str]:
    lines: list[str] = []
    assert is_dataclass(obj)
    for f in fields(obj):
        if f.name in ("name", "layout") and not path:
            continue
        value = getattr(obj, f.name)
        key = join(path, f.name)
        if is_dataclass(value):
            lines.append(f"{indent}{f.name}:")
            lines.extend(_dump_lines(value, prov, key, indent + "  "))
        elif key in prov:
            lines.append(
                f"{indent}{f.name}: {{value: {_yaml_value(value)}, "
                f"source: {json.dumps(prov[key])}}}"
            )
        else:
            lines.append(f"{indent}{f.name}: {_yaml_value(value)}")
    return lines


def dump_vehicle(
    params: VehicleParams,
    provenance: Mapping[str, str],
    path: str | Path,
    header_comment: str | None = None,
) -> None:
    """Write ``params`` in the vehicle-file format; numbers with a provenance entry (dotted
    key) get ``{value, source}``. ``load_vehicle`` reads back the same values."""
    with config_errors(path):
        check_vehicle(params)
    out: list[str] = []
    if header_comment:
        out.extend(f"# {line}".rstrip() for line in header_comment.splitlines())
    out.append(f"schema: {SCHEMA}")
    out.append(f"name: {json.dumps(params.name)}")
    out.append(f"layout: {params.layout}")
    out.extend(_dump_lines(params, provenance, "", ""))
    text = "\n".join(out) + "\n"
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(p)


__all__ = [
    "SCHEMA",
    "ConfigError",
    "check_vehicle",
    "dump_vehicle",
    "load_vehicle",
    "load_vehicle_provenance",
    "vehicle_from_mapping",
]
