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

# PX4 v1.16's declared ranges (``@min``/``@max`` of the ``PARAM_DEFINE_*`` comments and the
# ``min``/``max`` of the module YAML files; for an enum or a boolean, the span of its listed
# values). None: no bound declared (COM_DISARM_LAND < 0 disables auto-disarm, so it has none).
# PX4 itself keeps these as metadata for ground stations and takes any value over MAVLink;
# the simulated vehicle refuses what lies outside them.
PX4_RANGES: dict[str, tuple[float | None, float | None]] = {
    "COM_OF_LOSS_T": (0.0, 60.0),
    "COM_OBL_RC_ACT": (0, 7),  # values 0 Position .. 7 Disarm
    "COM_DISARM_LAND": (None, None),
    "COM_DISARM_PRFLT": (None, None),
    "COM_FAIL_ACT_T": (0.0, 25.0),
    "COM_RCL_EXCEPT": (0, 7),
    "COM_ARM_WO_GPS": (0, 2),  # values 0 deny, 1 warn, 2 disabled
    "NAV_DLL_ACT": (0, 6),
    "NAV_RCL_ACT": (1, 6),
    "EKF2_EV_CTRL": (0, 15),
    "EKF2_EV_DELAY": (0.0, 300.0),
    "EKF2_HGT_REF": (0, 3),  # values 0 baro, 1 GNSS, 2 range, 3 vision
    "EKF2_GPS_CTRL": (0, 15),
    "PWM_MAIN_MIN1": (800, 1400),
    "PWM_MAIN_MAX1": (1600, 2200),
    "MPC_XY_CRUISE": (3.0, 20.0),
    "MPC_XY_VEL_MAX": (0.0, 20.0),
    "MPC_Z_VEL_MAX_UP": (0.5, 8.0),
    "MPC_Z_VEL_MAX_DN": (0.5, 4.0),
    "MPC_TKO_SPEED": (1.0, 5.0),
    "MPC_LAND_SPEED": (0.6, None),
    "MPC_THR_HOVER": (0.1, 0.8),
    "MPC_TILTMAX_AIR": (20.0, 89.0),
    "MPC_ACC_HOR_MAX": (2.0, 15.0),
    "MIS_TAKEOFF_ALT": (0.0, None),
    "MC_ROLL_P": (0.0, 12.0),
    "MC_PITCH_P": (0.0, 12.0),
    "MC_YAW_P": (0.0, 5.0),
    "MC_ROLLRATE_P": (0.01, 0.5),
    "MC_PITCHRATE_P": (0.01, 0.6),
    "MC_YAWRATE_P": (0.0, 0.6),
    "MC_ROLLRATE_I": (0.0, None),
    "MC_PITCHRATE_I": (0.0, None),
    "MC_YAWRATE_I": (0.0, None),
    "MC_ROLLRATE_D": (0.0, 0.01),
    "MC_PITCHRATE_D": (0.0, None),
    "MAV_SYS_ID": (1, 250),
    "SYS_AUTOSTART": (0, 9999999),
    "SYS_HAS_GPS": (0, 1),
    "SYS_FAILURE_EN": (0, 1),
    "CBRK_SUPPLY_CHK": (0, 894281),
}


def check_range(name: str, value: float) -> str | None:
    """None when ``value`` lies in ``name``'s PX4 range, else why not."""
    lo, hi = PX4_RANGES.get(name, (None, None))
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        return f"parameter {name}: {value:g} outside [{lo_s}, {hi_s}]"
    return None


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
            why = check_range(k, float(v))
            if why is not None:
                raise ParamError(why)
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
                    if (
                        k in self._values
                        and isinstance(v, int | float)
                        and math.isfinite(v)
                        and check_range(k, float(v)) is None
                    ):  # a stored value out of range is dropped: the default stands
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
        """Set ``name``; ints are rounded. Raises ParamError (unknown name, non-finite value,
        a value outside PX4's range)."""
        if name not in self._values:
            raise ParamError(f"unknown parameter {name!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ParamError(f"parameter {name}: non-finite value {value!r}")
        if self._is_int[name]:
            if abs(v) > 2**31:
                raise ParamError(f"parameter {name}: {value!r} out of INT32 range")
            v = float(int(round(v)))
        why = check_range(name, v)
        if why is not None:
            raise ParamError(why)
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
