"""The vehicle's parameter store: PX4's names and defaults (``offboard.io.px4.PX4_PARAMS``),
typed (INT32 or REAL32 as PX4 declares them), persisted per instance like PX4 SITL's
``rootfs/<N>/parameters`` (here a JSON file in the instance's state directory)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path

from offboard.io.px4 import PX4_PARAMS


class ParamError(ValueError):
    """A parameter that does not exist or a value it cannot take."""


class ParamStore:
    """Name -> value with PX4's types. ``path`` (optional) persists every change."""

    def __init__(
        self,
        path: Path | None = None,
        overrides: dict[str, float] | None = None,
        defaults: dict[str, float] | None = None,
    ) -> None:
        """``defaults`` replace PX4's defaults (the vehicle file's PWM range, say); ``overrides``
        are set after the stored values are read (command-line ``--param``)."""
        self._defaults = {k: float(v) for k, (v, _i) in PX4_PARAMS.items()}
        for k, v in (defaults or {}).items():
            if k not in self._defaults:
                raise ParamError(f"unknown parameter {k!r} in defaults")
            self._defaults[k] = float(v)
        self._is_int = {k: i for k, (_v, i) in PX4_PARAMS.items()}
        self._names = list(PX4_PARAMS)
        self._values = dict(self._defaults)
        self.path = path
        self._listeners: list[Callable[[str, float], None]] = []
        if path is not None and path.exists():
            try:
                stored = json.loads(path.read_text())
            except (OSError, ValueError):
                stored = {}
            if isinstance(stored, dict):
                for k, v in stored.items():
                    if k in self._values and isinstance(v, int | float) and math.isfinite(v):
                        self._values[k] = float(v)
        for k, v in (overrides or {}).items():
            self.set(k, v, persist=False)

    # --- lookup ---------------------------------------------------------------------------------

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def index(self, name: str) -> int:
        return self._names.index(name)

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def is_int(self, name: str) -> bool:
        return self._is_int[name]

    def get(self, name: str) -> float:
        try:
            return self._values[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def get_int(self, name: str) -> int:
        return int(round(self.get(name)))

    # --- change ---------------------------------------------------------------------------------

    def on_change(self, fn: Callable[[str, float], None]) -> None:
        self._listeners.append(fn)

    def set(self, name: str, value: float, persist: bool = True) -> float:
        """Set ``name``; ints are rounded. Raises ParamError (unknown name, non-finite value)."""
        if name not in self._values:
            raise ParamError(f"unknown parameter {name!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ParamError(f"parameter {name}: non-finite value {value!r}")
        if self._is_int[name]:
            if abs(v) > 2**31:
                raise ParamError(f"parameter {name}: {value!r} out of INT32 range")
            v = float(int(round(v)))
        self._values[name] = v
        if persist:
            self.save()
        for fn in self._listeners:
            fn(name, v)
        return v

    def save(self) -> None:
        if self.path is None:
            return
        changed = {k: v for k, v in self._values.items() if v != self._defaults[k]}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(changed, indent=1, sort_keys=True))
        os.replace(tmp, self.path)
