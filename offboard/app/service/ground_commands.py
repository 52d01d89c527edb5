"""What the flight service does with the ground station's commands (``offboard/io/commands.py``
carries them, authenticated and acknowledged):

- ``land``: land now (latched; PX4's NAV_LAND when it accepts, else the companion descends);
- ``abort-mission``: the same as ``land`` (the mission is abandoned and the vehicle lands where
  it is; there is no "abort and hover": that is ``hold``);
- ``hold``: freeze the reference at the present position (at rest) and stop the mission clock,
  until ``start-mission NAME`` or ``land``. Accepted while flying a mission in the air
  (0.3 m or more above the take-off point), not while landing or after a kill;
- ``start-mission NAME``: load ``NAME.yaml`` from the directory of the run config's mission file
  (``mission_configs/missions/`` for the shipped configs) and fly it from where the vehicle is:
  no take-off, a minimum-jerk transfer from the present position (the hold point while holding)
  to the mission's first segment, its segments, its landing. Accepted while flying or holding in
  the air; refused for an unknown name, a name with a path in it, an invalid file (the config
  error text), a mission that leaves the geofence, on the ground, landing, killed;
- ``kill``: the emergency motor stop, acknowledged once the motors are off (or not).

The handler runs in the service's ``operator`` task, never inside a control tick: the mission file
is read, validated and planned in a worker thread, and the new runner is handed to the loop in
one assignment (:meth:`offboard.app.service.operator.Operator.start_mission`), re-checking the
flight state first.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from pathlib import Path

from offboard.app.service.service import FlightService
from offboard.config.mission import load_mission
from offboard.core.mission import Mission, Phase, fence_violation, plan
from offboard.core.safety import SafetyLimits
from offboard.core.types import Vec3
from offboard.io.commands import Command, Verdict


def mission_file(directory: Path, name: str) -> Path:
    """``directory/NAME.yaml``; ValueError for a name with a path in it or no such file."""
    if not name or "/" in name or "\\" in name or name.startswith(".") or Path(name).name != name:
        raise ValueError(f"mission name {name!r}: a plain name, no path (e.g. hover)")
    path = directory / f"{name}.yaml"
    if path.resolve().parent != directory.resolve():
        raise ValueError(f"mission name {name!r}: outside {directory}")
    if not path.is_file():
        known = sorted(p.stem for p in directory.glob("*.yaml"))
        raise ValueError(f"unknown mission {name!r}: no {path} (known: {', '.join(known)})")
    return path


def load_named_mission(directory: Path, name: str) -> Mission:
    """Read and validate mission NAME (ConfigError naming the file, key and rule)."""
    return load_mission(mission_file(directory, name))


def leaves_geofence(phases: tuple[Phase, ...], limits: SafetyLimits) -> str | None:
    """Where the planned reference first leaves the geofence, or None."""
    return fence_violation(phases, limits)


def plan_in_air(
    mission: Mission, start: Vec3, yaw: float, limits: SafetyLimits, z_ground: float = 0.0
) -> tuple[Phase, ...]:
    """The phases of ``mission`` flown from ``start`` in the air, landing on ``z_ground`` (the
    estimate's z where the vehicle took off); ValueError when it cannot."""
    phases = plan(mission, start, yaw, airborne=True, z_ground=z_ground)
    out = fence_violation(phases, limits, z_ground)
    if out is not None:
        raise ValueError(f"mission {mission.name!r} leaves the geofence ({out})")
    return phases


def command_handler(
    svc: FlightService, missions_dir: Path
) -> Callable[[Command], Awaitable[Verdict]]:
    """The CommandServer handler for ``svc`` (coroutine on the service's loop): each command
    runs in the service's ``operator`` task, inside its TaskGroup."""

    async def on_command(cmd: Command) -> Verdict:
        return await svc.operator.submit(lambda: handle(svc, missions_dir, cmd))

    return on_command


async def handle(svc: FlightService, missions_dir: Path, cmd: Command) -> Verdict:
    who = f"from {cmd.sender}"
    if cmd.name in ("land", "abort-mission"):
        svc.request_land(f"ground station: {cmd.name}")
        return Verdict(True, "landing")
    if cmd.name == "kill":  # acknowledged once the motors are off (or not)
        ok, how = await svc.kill(f"ground station: kill {who}")
        return Verdict(ok, how)
    if cmd.name == "hold":
        ok, how = svc.operator.hold_here(who)
        return Verdict(ok, how if ok else f"hold refused: {how}")
    if cmd.name == "start-mission":
        return await start_mission(svc, missions_dir, cmd.arg, who)
    return Verdict(False, f"{cmd.name} not supported in flight")


async def start_mission(svc: FlightService, missions_dir: Path, name: str, who: str) -> Verdict:
    def refused(why: str) -> Verdict:
        return Verdict(False, f"start-mission {name} refused: {why}")

    try:  # the file is read in a worker thread: the loop ticks on
        mission = await asyncio.to_thread(load_named_mission, missions_dir, name)
    except ValueError as exc:  # ConfigError is one
        return refused(str(exc))
    start = svc.operator.mission_start_point()
    if isinstance(start, str):
        return refused(start)
    p, yaw, gen = start
    try:
        phases = await asyncio.to_thread(plan_in_air, mission, p, yaw, svc.cfg.safety, svc.z_ground)
    except ValueError as exc:
        return refused(str(exc))
    ok, how = svc.operator.start_mission(mission, phases, p, gen, who)
    return Verdict(True, how) if ok else refused(how)
