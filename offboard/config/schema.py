"""Reading typed fields from parsed YAML, strictly, for every config file.

The field readers (``get_float(m, key, path, min=, max=)``, ``get_vec3``, ``get_str(choices=)``,
``get_bool``, ``get_int``, ``get_mapping``, ``get_list``, ``check_keys(m, allowed, path)``) are
those of :mod:`offboard.core.spec`: they raise ``SpecError(key, rule)`` with the dotted key.
:func:`config_errors` turns those into :class:`ConfigError` naming the file. :func:`read_yaml`
parses a file strictly (duplicate keys are errors; ``1e-3`` is a number as in YAML 1.2), and
:func:`read_dataclass` fills any frozen dataclass of typed fields (floats, ints, bools, strs,
Literals, paths, 3-vectors, nested dataclasses) from a mapping on top of a base value; a field
declared with :func:`checked` also carries its bounds or choices.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from collections.abc import Collection, Hashable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import yaml

from offboard.config.errors import ConfigError
from offboard.core.spec import (
    MISSING,
    SpecError,
    as_mapping,
    check_keys,
    describe,
    get_bool,
    get_float,
    get_floats,
    get_int,
    get_list,
    get_mapping,
    get_str,
    get_vec3,
    join,
    to_float,
    to_floats,
)

__all__ = [
    "MISSING",
    "ConfigError",
    "SpecError",
    "as_mapping",
    "check_keys",
    "checked",
    "config_errors",
    "get_bool",
    "get_float",
    "get_floats",
    "get_int",
    "get_list",
    "get_mapping",
    "get_str",
    "get_vec3",
    "join",
    "read_dataclass",
    "read_yaml",
    "to_float",
    "to_floats",
]

T = TypeVar("T")


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and reads 1e-3 / 1e3 as floats (YAML 1.2). It
    keeps the key path of the node being built, so a duplicate is named by its dotted path."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.key_path: list[str | int] = []


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, where: str, key: object, line: int, first_line: int) -> None:
        super().__init__(f"{where}: duplicate key {key!r}")
        self.where, self.key, self.line, self.first_line = where, key, line, first_line


def _dotted(parts: list[str | int]) -> str:
    out = ""
    for part in parts:
        out = join(out, part)
    return out


def _construct_child(loader: _StrictLoader, node: yaml.Node, step: str | int) -> object:
    loader.key_path.append(step)
    try:
        return loader.construct_object(node, deep=True)
    finally:
        loader.key_path.pop()


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: dict[Any, Any] = {}
    first: dict[Any, int] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, Hashable):
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark, "found unhashable key",
                key_node.start_mark,
            )
        line = key_node.start_mark.line + 1
        if key in seen:
            where = _dotted([*loader.key_path, str(key)])
            raise _DuplicateKey(where, key, line, first[key])
        first[key] = line
        seen[key] = _construct_child(loader, value_node, str(key))
    return seen


def _construct_sequence(loader: _StrictLoader, node: yaml.SequenceNode) -> list[object]:
    return [_construct_child(loader, child, i) for i, child in enumerate(node.value)]


_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,
)
_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG,
    _construct_sequence,
)
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_yaml(path: str | Path) -> Mapping[str, object]:
    """Parse a YAML file whose top level is a mapping; ConfigError (with the line for syntax
    errors) otherwise."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(p, "", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        at = exc.object[: exc.start].count(b"\n") + 1
        bad = f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x})"
        raise ConfigError(p, f"line {at}", bad, line=at) from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)
    except _DuplicateKey as exc:
        rule = f"duplicate key {exc.key!r} at line {exc.line} (first at line {exc.first_line})"
        raise ConfigError(p, exc.where, rule, line=exc.line) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        col = mark.column + 1 if mark is not None else None
        problem = exc.problem or exc.context or "syntax error"
        where = f"line {line}" + (f", column {col}" if col is not None else "")
        raise ConfigError(p, where, f"YAML syntax error: {problem}", line=line) from None
    except yaml.YAMLError as exc:
        raise ConfigError(p, "", f"YAML error: {exc}") from None
    if data is None:
        raise ConfigError(p, "", "empty file; expected a mapping")
    if not isinstance(data, Mapping):
        raise ConfigError(p, "", f"expected a mapping at the top level, got {describe(data)}")
    try:
        return as_mapping(data, "")
    except SpecError as exc:
        raise ConfigError(p, exc.key, exc.rule) from None


@contextmanager
def config_errors(file: str | Path, prefix: str = "") -> Iterator[None]:
    """Turn SpecError (and the ValueError of a core constructor) raised inside into a
    ConfigError naming ``file``; ``prefix`` is prepended to the key."""
    try:
        yield
    except ConfigError:
        raise
    except SpecError as exc:
        key = join(prefix, exc.key) if prefix and exc.key else (prefix or exc.key)
        raise ConfigError(file, key, exc.rule) from None
    except ValueError as exc:
        raise ConfigError(file, prefix, str(exc)) from None


_RULES = "offboard.config.rules"  # the dataclass field metadata key of checked()
_Rules = Mapping[str, Any]
_DEFAULT_RULES: _Rules = {"scalar": True}


def checked(
    default: object,
    *,
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
    choices: Sequence[str] | None = None,
    scalar: bool = True,
) -> Any:
    """A dataclass field whose value :func:`read_dataclass` checks: bounds for a number (or
    each item of a vector), ``choices`` for a string; ``scalar=False``: a vector needs all
    its items (no broadcast)."""
    rules = {"min": min, "max": max, "gt": gt, "choices": choices, "scalar": scalar}
    return dataclasses.field(default=default, metadata={_RULES: rules})


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _read_union(tp: Any, value: object, where: str, base: object, rules: _Rules) -> object:
    args = typing.get_args(tp)
    if value is None and type(None) in args:
        return None
    inner = [a for a in args if a is not type(None)]
    if len(inner) == 1:
        return _read_value(inner[0], value, where, base, rules)
    raise SpecError(where, f"unsupported field type {tp}")  # pragma: no cover


def _read_int(value: object, where: str, rules: _Rules) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(where, f"expected an integer, got {describe(value)}")
    lo, hi = rules.get("min"), rules.get("max")
    if lo is not None and value < lo:
        raise SpecError(where, f"must be >= {lo:g}, got {value}")
    if hi is not None and value > hi:
        raise SpecError(where, f"must be <= {hi:g}, got {value}")
    return value


def _read_choice(value: object, where: str, choices: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise SpecError(where, f"expected one of: {', '.join(choices)}; got {value!r}")
    return value


def _read_str(value: object, where: str, rules: _Rules) -> str:
    if not isinstance(value, str):
        raise SpecError(where, f"expected a string, got {describe(value)}")
    choices = rules.get("choices")
    return value if choices is None else _read_choice(value, where, choices)


def _read_value(tp: Any, value: object, where: str, base: object, rules: _Rules) -> object:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    bounds = {k: rules.get(k) for k in ("min", "max", "gt")}
    if origin is typing.Literal:
        return _read_choice(value, where, [str(a) for a in args])
    if origin in (typing.Union, types.UnionType):
        return _read_union(tp, value, where, base, rules)
    if origin is tuple:
        if not all(a is float for a in args):
            raise SpecError(where, f"unsupported field type {tp}")  # pragma: no cover
        scalar = bool(rules.get("scalar", True))
        return to_floats(value, where, len(args), allow_scalar=scalar, **bounds)
    if tp is bool:
        if not isinstance(value, bool):
            raise SpecError(where, f"expected true or false, got {describe(value)}")
        return value
    if tp is int:
        return _read_int(value, where, rules)
    if tp is float:
        return to_float(value, where, min=bounds["min"], max=bounds["max"], gt=bounds["gt"])
    if tp is str:
        return _read_str(value, where, rules)
    if tp is Path:
        return Path(_read_str(value, where, rules))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return read_dataclass(tp, as_mapping(value, where), where, base=base)
    raise SpecError(where, f"unsupported field type {tp}")  # pragma: no cover


def read_dataclass(
    cls: type[T],
    m: Mapping[str, object],
    path: str,
    *,
    base: object = None,
    signed: Collection[str] = (),
    nonneg: bool = False,
    required: Collection[str] = (),
    skip: Collection[str] = (),
) -> T:
    """``base`` (default ``cls()``) with the fields named in ``m`` replaced, each checked
    against its annotation. Unknown keys are errors. A 3-vector field also takes one number
    (broadcast). With ``nonneg`` every number must be >= 0 except the fields in ``signed``
    (dotted paths below ``path`` are not needed: names are matched at any depth)."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"{cls!r} is not a dataclass")
    fields = [f for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")]
    names = [f.name for f in fields if f.name not in skip]
    check_keys(m, names, path, required=required)
    hints = _hints(cls)
    field_rules = {f.name: f.metadata.get(_RULES, _DEFAULT_RULES) for f in fields}
    start: Any = cls() if base is None else base
    changes: dict[str, object] = {}
    for name in names:
        if name not in m:
            continue
        where = join(path, name)
        tp = hints[name]
        sub_base = getattr(start, name)
        tp_is_dc = isinstance(tp, type) and dataclasses.is_dataclass(tp)
        if tp_is_dc:
            changes[name] = read_dataclass(
                tp,
                as_mapping(m[name], where),
                where,
                base=sub_base,
                signed=signed,
                nonneg=nonneg,
            )
        else:
            rules = dict(field_rules[name])
            if nonneg and name not in signed and rules.get("min") is None:
                rules["min"] = 0.0
            changes[name] = _read_value(tp, m[name], where, sub_base, rules)
    try:
        return dataclasses.replace(start, **changes)  # type: ignore[no-any-return]
    except ValueError as exc:
        raise SpecError(path, str(exc)) from None
