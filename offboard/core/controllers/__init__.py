"""Controllers chosen by name: ``backstepping`` (standard baseline), ``bsmc`` (chapter 3),
``smc`` (chapters 4-5), ``pid`` (PX4-style cascade)."""

from __future__ import annotations

import importlib

from offboard.core.controllers.base import Controller
from offboard.core.gains import ControllerGains
from offboard.core.types import VehicleParams

# name -> "module:Class"; every class is built as Class(params, gains)
CONTROLLERS: dict[str, str] = {
    "backstepping": "offboard.core.controllers.backstepping:Backstepping",
    "bsmc": "offboard.core.controllers.bsmc:BSMC",
    "smc": "offboard.core.controllers.smc:SMC",
    "pid": "offboard.core.controllers.pid:PID",
}


def make_controller(name: str, params: VehicleParams, gains: ControllerGains) -> Controller:
    try:
        target = CONTROLLERS[name]
    except KeyError:
        raise ValueError(
            f"unknown controller {name!r} (choose from {', '.join(CONTROLLERS)})"
        ) from None
    module, cls = target.split(":")
    ctl: Controller = getattr(importlib.import_module(module), cls)(params, gains)
    return ctl


__all__ = ["CONTROLLERS", "Controller", "make_controller"]
