"""Strict readers for plain mappings (parsed YAML) used by the core builders.

``make_trajectory`` and ``make_disturbance`` read their specs with these; a bad spec raises
:class:`SpecError` (a ``ValueError``) naming the dotted key and the rule broken. The config
layer (``offboard.config``) wraps it into a ``ConfigError`` that also names the file.
Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Final


class SpecError(ValueError):
    """A spec value breaks a rule. ``key`` is a dotted path (``trajectory.radius_m``)."""

    def __init__(self, key: str, rule: str) -> None:
        super().__init__(f"{key}: {rule}" if key else rule)
        self.key = key
        self.rule = rule


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING: Final = _Missing()


def join(path: str, key: str | int) -> str:
    """Dotted path of ``key`` below ``path`` (list indices as ``[i]``)."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def describe(value: object) -> str:
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{type(value).__name__} {text}"


def as_mapping(value: object, path: str) -> Mapping[str, object]:
    """``value`` as a mapping with string keys, or SpecError at ``path``."""
    if not isinstance(value, Mapping):
        raise SpecError(path, f"expected a mapping, got {describe(value)}")
    for k in value:
        if not isinstance(k, str):
            raise SpecError(path, f"keys must be strings, got {describe(k)}")
    return value


def check_keys(
    m: Mapping[str, object],
    allowed: Iterable[str],
    path: str,
    required: Iterable[str] = (),
) -> None:
    """Unknown keys and missing required keys are errors."""
    allowed_list = list(allowed)
    for k in m:
        if k not in allowed_list:
            raise SpecError(join(path, k), f"unknown key; allowed: {', '.join(allowed_list)}")
    for k in required:
        if k not in m:
            raise SpecError(join(path, k), "required key missing")


def _lookup(m: Mapping[str, object], key: str, path: str, default: object) -> object:
    if key in m:
        return m[key]
    if default is MISSING:
        raise SpecError(join(path, key), "required key missing")
    return default


def to_float(
    value: object,
    where: str,
    *,
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
    allow_inf: bool = False,
) -> float:
    """A finite number (int or float, not bool) within the bounds; ``.inf`` only if allowed."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(where, f"expected a number, got {describe(value)}")
    x = float(value)
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise SpecError(where, f"must be finite, got {x}")
    if gt is not None and not x > gt:
        raise SpecError(where, f"must be > {gt:g}, got {x:g}")
    _check_range(where, x, min, max, "g")
    return x


def _check_range(
    where: str, x: float, lo: float | None, hi: float | None, fmt: str
) -> None:
    """lo <= x <= hi where given; the message formats the numbers with ``fmt``."""
    if lo is not None and x < lo:
        raise SpecError(where, f"must be >= {lo:{fmt}}, got {x:{fmt}}")
    if hi is not None and x > hi:
        raise SpecError(where, f"must be <= {hi:{fmt}}, got {x:{fmt}}")


def get_float(
    m: Mapping[str, object],
    key: str,
    path: str,
    *,
    default: float | _Missing = MISSING,
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
    allow_inf: bool = False,
) -> float:
    """``m[key]`` as a float; the default (if any) is returned unchecked when the key is absent."""
    value = _lookup(m, key, path, default)
    if key not in m:
        return float(value)  # type: ignore[arg-type]
    return to_float(value, join(path, key), min=min, max=max, gt=gt, allow_inf=allow_inf)


def get_int(
    m: Mapping[str, object],
    key: str,
    path: str,
    *,
    default: int | _Missing | None = MISSING,
    min: int | None = None,
    max: int | None = None,
) -> int | None:
    """``m[key]`` as an int (a bool or a float is an error). Returns the default when absent."""
    value = _lookup(m, key, path, default)
    if key not in m:
        return value  # type: ignore[return-value]
    where = join(path, key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(where, f"expected an integer, got {describe(value)}")
    _check_range(where, value, min, max, "")
    return value


def get_bool(
    m: Mapping[str, object], key: str, path: str, *, default: bool | _Missing = MISSING
) -> bool:
    value = _lookup(m, key, path, default)
    if not isinstance(value, bool):
        raise SpecError(join(path, key), f"expected true or false, got {describe(value)}")
    return value


def get_str(
    m: Mapping[str, object],
    key: str,
    path: str,
    *,
    default: str | _Missing = MISSING,
    choices: Sequence[str] | None = None,
) -> str:
    value = _lookup(m, key, path, default)
    where = join(path, key)
    if not isinstance(value, str):
        raise SpecError(where, f"expected a string, got {describe(value)}")
    if choices is not None and value not in choices:
        raise SpecError(where, f"expected one of: {', '.join(choices)}; got {value!r}")
    return value


def to_floats(
    value: object,
    where: str,
    n: int,
    *,
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
    allow_scalar: bool = False,
) -> tuple[float, ...]:
    """A list of exactly ``n`` finite numbers (or one number broadcast, if allowed)."""
    if allow_scalar and isinstance(value, int | float) and not isinstance(value, bool):
        return (to_float(value, where, min=min, max=max, gt=gt),) * n
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise SpecError(where, f"expected a list of {n} numbers, got {describe(value)}")
    if len(value) != n:
        raise SpecError(where, f"expected a list of {n} numbers, got {len(value)} items")
    return tuple(
        to_float(v, join(where, i), min=min, max=max, gt=gt) for i, v in enumerate(value)
    )


def get_floats(
    m: Mapping[str, object],
    key: str,
    path: str,
    n: int,
    *,
    default: tuple[float, ...] | _Missing = MISSING,
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
    allow_scalar: bool = False,
) -> tuple[float, ...]:
    value = _lookup(m, key, path, default)
    if key not in m:
        return tuple(value)  # type: ignore[arg-type]
    return to_floats(
        value, join(path, key), n, min=min, max=max, gt=gt, allow_scalar=allow_scalar
    )


def get_vec3(
    m: Mapping[str, object],
    key: str,
    path: str,
    *,
    default: tuple[float, float, float] | _Missing = MISSING,
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
    allow_scalar: bool = False,
) -> tuple[float, float, float]:
    out = get_floats(
        m, key, path, 3, default=default, min=min, max=max, gt=gt, allow_scalar=allow_scalar
    )
    return (out[0], out[1], out[2])


def get_mapping(
    m: Mapping[str, object],
    key: str,
    path: str,
    *,
    default: Mapping[str, object] | _Missing = MISSING,
) -> Mapping[str, object]:
    value = _lookup(m, key, path, default)
    return as_mapping(value, join(path, key))


def get_list(
    m: Mapping[str, object],
    key: str,
    path: str,
    *,
    default: Sequence[object] | _Missing = MISSING,
    min_len: int = 0,
) -> Sequence[object]:
    value = _lookup(m, key, path, default)
    where = join(path, key)
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise SpecError(where, f"expected a list, got {describe(value)}")
    if len(value) < min_len:
        raise SpecError(where, f"expected at least {min_len} items, got {len(value)}")
    return value
