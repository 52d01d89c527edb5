"""Pre-flight check of the PX4 parameters the service's safety depends on (DESIGN 5 and 7).

- ``COM_OF_LOSS_T``: how long PX4 flies the last setpoint after the stream stops. The companion
  dying must be noticed quickly: refused above :data:`MAX_OF_LOSS_T_S`.
- ``COM_OBL_RC_ACT``: what PX4 does then. Reported; Manual (no RC in the lab), Terminate and
  Disarm (the vehicle drops) are warned about.
- ``EKF2_EV_CTRL``: with the camera feeding PX4 (vision forwarding on), EKF2 must fuse the
  position, or PX4's own failsafe has nothing to hold or land on: warned when the position bits
  are clear.
- ``COM_DISARM_LAND``: reported (the service disarms itself 1 s after touchdown otherwise).

A parameter that could not be read is a warning, never a refusal: the vehicle's answer decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "EKF2_EV_CTRL", "COM_DISARM_LAND")
INT_PARAMS = frozenset({"COM_OBL_RC_ACT", "EKF2_EV_CTRL"})  # INT32 in PX4
MAX_OF_LOSS_T_S = 2.0
OBL_NAMES = {
    0: "Position",
    1: "Altitude",
    2: "Manual",
    3: "Return",
    4: "Land",
    5: "Hold",
    6: "Terminate",
    7: "Disarm",
}
EV_CTRL_POS = 1 | 2  # horizontal and vertical position


@dataclass(frozen=True, slots=True)
class ParamCheck:
    errors: tuple[str, ...]  # refuse the flight
    warnings: tuple[str, ...]
    summary: str


def check_px4_params(values: dict[str, float | None], vision_to_px4: bool) -> ParamCheck:
    """``values``: PARAMS as read (None: not read); ``vision_to_px4``: the service forwards
    camera fixes to PX4 (EKF2 should fuse them)."""
    errors: list[str] = []
    warnings: list[str] = []
    parts: list[str] = []
    for name in PARAMS:
        if values.get(name) is None:
            warnings.append(f"{name} not read")
    loss = values.get("COM_OF_LOSS_T")
    if loss is not None:
        parts.append(f"COM_OF_LOSS_T {loss:g} s")
        if not math.isfinite(loss) or loss <= 0.0 or loss > MAX_OF_LOSS_T_S:
            errors.append(
                f"COM_OF_LOSS_T is {loss:g} s: PX4 would fly the last setpoint that long after the "
                f"companion stops; set 0 < COM_OF_LOSS_T <= {MAX_OF_LOSS_T_S:g}"
            )
    act = values.get("COM_OBL_RC_ACT")
    if act is not None:
        name = OBL_NAMES.get(int(act), f"unknown {int(act)}")
        parts.append(f"offboard loss -> {name}")
        if int(act) in (2, 6, 7):
            warnings.append(f"COM_OBL_RC_ACT {int(act)} ({name}) on offboard loss")
    ev = values.get("EKF2_EV_CTRL")
    if ev is not None:
        parts.append(f"EKF2_EV_CTRL {int(ev)}")
        if vision_to_px4 and int(ev) & EV_CTRL_POS != EV_CTRL_POS:
            warnings.append(
                f"EKF2_EV_CTRL {int(ev)}: PX4 does not fuse the forwarded vision position "
                "(bits 0 and 1), so its failsafe has no position to hold"
            )
    dl = values.get("COM_DISARM_LAND")
    if dl is not None:
        parts.append(f"COM_DISARM_LAND {dl:g} s")
    return ParamCheck(tuple(errors), tuple(warnings), ", ".join(parts))
