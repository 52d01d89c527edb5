"""Imports flow one way (core <- config <- io <- app; sim and vision may use core).

offboard.core is pure maths: it imports no other layer and nothing that does I/O.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# layer -> the offboard/vision layers it may import
ALLOWED: dict[str, set[str]] = {
    "offboard.core": {"offboard.core"},
    "offboard.children": {"offboard.children"},  # child processes: standard library only
    "offboard.config": {"offboard.core", "offboard.config"},
    "offboard.io": {"offboard.core", "offboard.config", "offboard.io"},
    "vision": {"offboard.core", "offboard.config", "vision"},
    "offboard.sim": {"offboard.core", "offboard.config", "offboard.io", "offboard.sim", "vision"},
    "offboard.tune": {"offboard.core", "offboard.config", "offboard.sim", "offboard.tune",
                      "offboard.children"},
    "offboard.app": {"offboard", "vision"},
}
# third-party or stdlib modules that pure maths must not touch
IMPURE = {"asyncio", "socket", "mavsdk", "pymavlink", "zenoh", "cv2", "threading", "subprocess",
          "multiprocessing", "logging", "time", "os", "sys", "yaml", "matplotlib", "filterpy"}
# the only layer allowed to import the link libraries
LINK_LIBS = {"mavsdk", "pymavlink", "zenoh"}
# and pymavlink in the simulated vehicle's MAVLink server: the vehicle's side of the same wire
SIM_MAVLINK = "offboard.sim.vehicle.mavlink"


def _layer(module: str) -> str | None:
    for layer in sorted(ALLOWED, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
    return out


def _modules() -> list[tuple[str, Path]]:
    mods = []
    for base in ("offboard", "vision"):
        for p in sorted((ROOT / base).rglob("*.py")):
            rel = p.relative_to(ROOT).with_suffix("")
            mods.append((".".join(rel.parts), p))
    return mods


@pytest.mark.parametrize(("module", "path"), _modules(), ids=lambda v: str(v))
def test_imports_flow_one_way(module: str, path: Path) -> None:
    layer = _layer(module)
    if layer is None:
        return
    for imp in _imports(path):
        top = imp.split(".")[0]
        if top in ("offboard", "vision"):
            target = _layer(imp) or imp
            ok = any(target == a or target.startswith(a + ".") for a in ALLOWED[layer])
            assert ok, f"{module} imports {imp}: {layer} may only use {sorted(ALLOWED[layer])}"
        if layer == "offboard.core":
            assert top not in IMPURE, f"{module} (pure core) imports {imp}"
        if top in LINK_LIBS:
            sim_server = top == "pymavlink" and (
                module == SIM_MAVLINK or module.startswith(SIM_MAVLINK + ".")
            )
            assert layer == "offboard.io" or sim_server, (
                f"{module} imports {imp}: only offboard.io (and pymavlink in {SIM_MAVLINK}) may"
            )
