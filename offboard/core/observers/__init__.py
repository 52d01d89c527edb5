"""Observers chosen by name: ``none``, ``ndo`` (eq. 3.6/5.19), ``sto`` (eq. 4.11-4.14/5.20-5.23),
``kdo`` (eq. 5.9-5.18, docs/design/kdo.md)."""

from __future__ import annotations

import importlib

from offboard.core.gains import ObserverGains
from offboard.core.observers.base import Observer, Subsystem
from offboard.core.types import VehicleParams

# name -> "module:Class"; every class is built as Class(params, gains, subsystem)
OBSERVERS: dict[str, str] = {
    "none": "offboard.core.observers.none:NoObserver",
    "ndo": "offboard.core.observers.ndo:NDO",
    "sto": "offboard.core.observers.sto:STO",
    "kdo": "offboard.core.observers.kdo:KDO",
}


def make_observer(
    name: str, params: VehicleParams, gains: ObserverGains, subsystem: Subsystem
) -> Observer:
    """Build the observer ``name`` for one subsystem; unknown names raise ValueError."""
    try:
        target = OBSERVERS[name]
    except KeyError:
        choices = ", ".join(OBSERVERS)
        raise ValueError(f"unknown observer {name!r} (choose from {choices})") from None
    module, cls = target.split(":")
    obs: Observer = getattr(importlib.import_module(module), cls)(params, gains, subsystem)
    return obs


__all__ = ["OBSERVERS", "Observer", "Subsystem", "make_observer"]
