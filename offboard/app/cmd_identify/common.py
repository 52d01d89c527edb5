"""Shared by the ``offboard identify`` subcommands: vehicle files, output, YAML checks."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from offboard.config.errors import ConfigError
from offboard.config.paths import resolve
from offboard.config.schema import (
    SpecError,
    as_mapping,
    check_keys,
    get_float,
    join,
    read_yaml,
)
from offboard.config.vehicle import dump_vehicle, load_vehicle, load_vehicle_provenance
from offboard.core.ident import flight as fl
from offboard.core.types import VehicleParams


def load_vehicle_file(name_or_path: str) -> tuple[VehicleParams, dict[str, str], Path]:
    path = resolve("vehicles", name_or_path)
    return load_vehicle(path), dict(load_vehicle_provenance(path)), path


HEADER = (
    "{name} vehicle parameters. Every number carries its provenance;\n"
    "`offboard identify ...` rewrites this file from bench or flight data\n"
    "(README section identify)."
)


def dump_vehicle_file(params: VehicleParams, prov: dict[str, str], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    dump_vehicle(params, prov, path, header_comment=HEADER.format(name=params.name))


def maybe_write(
    args: argparse.Namespace, params: VehicleParams, prov: dict[str, str], report: dict[str, Any]
) -> None:
    if args.write:
        dump_vehicle_file(params, prov, Path(args.write))
        report["written"] = args.write


def emit(args: argparse.Namespace, report: dict[str, Any], text: list[str]) -> None:
    if args.json:
        print(json.dumps(report, indent=1, default=json_default))
    else:
        print("\n".join(text))
        if report.get("written"):
            print(f"wrote {report['written']}")


def json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.floating | np.integer):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_bench_file(path: Path, schema: str) -> Mapping[str, object]:
    """A bench YAML file read by the one strict loader (duplicate keys are errors), its
    ``schema`` checked."""
    doc = read_yaml(path)
    if doc.get("schema") != schema:
        raise ConfigError(path, "schema", f"expected {schema}")
    return doc


def num(node: Mapping[str, object], key: str, where: str, default: float | None = None) -> float:
    """``node[key]`` as a finite number; absent or null gives ``default`` (required if None)."""
    if node.get(key) is None:
        if default is None:
            raise SpecError(join(where, key), "required key missing")
        return default
    return get_float(node, key, where)


def opt_num(node: Mapping[str, object], key: str, where: str) -> float | None:
    """``node[key]`` as a finite number, or None when absent or null."""
    return None if node.get(key) is None else get_float(node, key, where)


def section(node: object, allowed: Iterable[str], where: str) -> Mapping[str, object]:
    """``node`` as a mapping holding only ``allowed`` keys (SpecError naming the key)."""
    m = as_mapping(node, where)
    check_keys(m, allowed, where)
    return m


def estimate_json(e: fl.Estimate) -> dict[str, float]:
    return {
        "value": e.value,
        "ci95_low": e.ci_low,
        "ci95_high": e.ci_high,
        "n": e.n,
        "blocks": e.blocks,
    }

