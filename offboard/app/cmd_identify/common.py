"""Shared by the ``offboard identify`` subcommands: vehicle files, output, YAML checks."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from offboard.config.errors import ConfigError
from offboard.config.paths import resolve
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


def read_yaml(path: Path, schema: str) -> dict[str, Any]:
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "", f"cannot read: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise ConfigError(
            path, "", f"bad YAML: {exc}", line=mark.line + 1 if mark is not None else None
        ) from exc
    if not isinstance(doc, dict) or doc.get("schema") != schema:
        raise ConfigError(path, "schema", f"expected {schema}")
    return doc


def num(
    path: Path,
    node: dict[str, Any],
    key: str,
    where: str,
    default: float | None = None,
    allow_none: bool = False,
) -> Any:
    full = f"{where}.{key}" if where else key
    if key not in node or node[key] is None:
        if default is not None or allow_none:
            return default
        raise ConfigError(path, full, "required")
    v = node[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise ConfigError(path, full, f"must be a finite number, got {v!r}")
    return float(v)


def check_keys(path: Path, node: Any, allowed: set[str], where: str) -> dict[str, Any]:
    if not isinstance(node, dict):
        raise ConfigError(path, where, "expected a mapping")
    for k in node:
        if k not in allowed:
            raise ConfigError(
                path,
                f"{where}.{k}" if where else str(k),
                f"unknown key (allowed: {', '.join(sorted(allowed))})",
            )
    return node



def estimate_json(e: fl.Estimate) -> dict[str, float]:
    return {
        "value": e.value,
        "ci95_low": e.ci_low,
        "ci95_high": e.ci_high,
        "n": e.n,
        "blocks": e.blocks,
    }

