"""Gains files (``schema: offboard.gains/1``) <-> :class:`offboard.core.gains.Gains`.

Every field is optional and defaults to the dataclass default; 3-vectors take one number too::

    schema: offboard.gains/1
    description: "..."
    controller:
      position: {k1: [2.0313, 2.0313, 2.216], k2: [0.0313, 0.0313, 0.216], form: ch3}
      attitude: {k1: 12.861, k2: 10.861, a: 0.7}
    observer:
      ndo: {l_p: 15, l_theta: 20}
      d0: 0.45

All numbers must be >= 0 except ``observer.d0``. ``offboard tune`` writes these files with
:func:`dump_gains`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from offboard.config.paths import resolve
from offboard.config.schema import (
    check_keys,
    config_errors,
    get_str,
    join,
    read_dataclass,
    read_yaml,
)
from offboard.core.gains import Gains
from offboard.core.spec import SpecError

SCHEMA = "offboard.gains/1"
_SIGNED = ("d0",)


def gains_from_mapping(
    m: Mapping[str, object], path: str = "", base: Gains | None = None, *, file: bool = True
) -> Gains:
    """Gains from a mapping on top of ``base`` (default ``Gains()``). ``file`` requires the
    ``schema`` key and allows ``description``; inline overrides (in scenarios) have neither."""
    body = dict(m)
    if file:
        check_keys(m, ("schema", "description", "controller", "observer"), path, ("schema",))
        schema = get_str(m, "schema", path)
        if schema != SCHEMA:
            raise SpecError(join(path, "schema"), f"expected {SCHEMA!r}, got {schema!r}")
        if "description" in m:
            get_str(m, "description", path)
        body.pop("schema")
        body.pop("description", None)
    return read_dataclass(
        Gains, body, path, base=base or Gains(), nonneg=True, signed=_SIGNED
    )


def load_gains(name_or_path: str | Path) -> Gains:
    """Load ``mission_configs/gains/<name>.yaml`` (or a path); ConfigError if invalid."""
    p = resolve("gains", name_or_path)
    data = read_yaml(p)
    with config_errors(p):
        return gains_from_mapping(data)


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def gains_to_dict(g: Gains) -> dict[str, Any]:
    """Nested plain dict (lists for vectors), as written by :func:`dump_gains`."""
    out: dict[str, Any] = _plain(g)
    return out


def dump_gains(g: Gains, path: str | Path, header_comment: str | None = None) -> None:
    """Write a gains file that :func:`load_gains` reads back to ``g``."""
    lines: list[str] = []
    if header_comment:
        lines.extend(f"# {line}".rstrip() for line in header_comment.splitlines())
    body = {"schema": SCHEMA, **gains_to_dict(g)}
    text = "\n".join(lines) + ("\n" if lines else "")
    text += yaml.safe_dump(body, sort_keys=False, default_flow_style=None)
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(p)


__all__ = ["SCHEMA", "dump_gains", "gains_from_mapping", "gains_to_dict", "load_gains"]
