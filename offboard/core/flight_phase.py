"""The flight's phases as a pure state machine: events in, the phase (and the stream mode it
implies) and the effects to run out. Every transition is one row of :data:`TABLE`; a pair not
in it leaves the phase as it is and asks for nothing.

The flight service (``offboard.app.service``) feeds it what it observes (pre-flight done,
armed, the supervisor asked to land, PX4 left OFFBOARD, a signal, a kill) and runs the effects
(a kill, a NAV_LAND, an exit); the control tick reads only :attr:`FlightPhaseMachine.mode`. The
machine does no I/O and keeps no clock, so every sequence of events can be checked
exhaustively (tests/test_flight_phase.py).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Mode(enum.Enum):
    """What the control loop streams (the value is the flight log's and telemetry's name)."""

    WAITING = "waiting"  # no setpoints
    IDLE = "idle"  # level, zero thrust: the stream PX4 needs before OFFBOARD/arming
    FLYING = "flying"  # mission (or hold) reference
    LANDING = "landing"  # companion-side descent
    PX4_LANDING = "px4-landing"  # PX4 flies AUTO.LAND: no setpoints
    TOUCHDOWN = "touchdown"  # idle stream until PX4 disarms
    DONE = "done"


# the modes in which the control loop sends setpoints
STREAMING = frozenset({Mode.IDLE, Mode.FLYING, Mode.LANDING, Mode.TOUCHDOWN})


class Phase(enum.Enum):
    WAITING = "waiting"  # pre-flight checks
    ARMING = "arming"  # idle stream, OFFBOARD, arm
    FLYING = "flying"
    LANDING = "landing"  # the companion descends (PX4 refused NAV_LAND, or not asked yet)
    PX4_LANDING = "px4-landing"  # PX4 lands on its own (NAV_LAND, its failsafe, a signal)
    TOUCHDOWN = "touchdown"  # on the ground, armed: idle stream, disarm
    KILLING = "killing"  # the emergency stop under way: not one more setpoint
    DONE = "done"


MODE_OF: dict[Phase, Mode] = {
    Phase.WAITING: Mode.WAITING,
    Phase.ARMING: Mode.IDLE,
    Phase.FLYING: Mode.FLYING,
    Phase.LANDING: Mode.LANDING,
    Phase.PX4_LANDING: Mode.PX4_LANDING,
    Phase.TOUCHDOWN: Mode.TOUCHDOWN,
    Phase.KILLING: Mode.DONE,
    Phase.DONE: Mode.DONE,
}


class Event(enum.Enum):
    ARM = "arm"  # pre-flight passed: stream idle, ask for OFFBOARD, arm
    ARMED = "armed"  # PX4 reports armed in OFFBOARD: fly the mission
    ABORT = "abort"  # pre-flight or arming failed, the vehicle not taken: exit
    ABORT_ARMED = "abort-armed"  # failed after this process armed it: bring it down
    MISSION_DONE = "mission-done"  # the mission's landing phase ended on the ground
    LAND = "land"  # the supervisor says LAND (a fault, the ground's land, SIGTERM)
    PX4_LANDS = "px4-lands"  # PX4 accepted NAV_LAND
    PX4_TOOK_OVER = "px4-took-over"  # PX4 left OFFBOARD on its own (failsafe, RC)
    TOUCHDOWN = "touchdown"  # the companion's descent reached the ground
    DISARMED = "disarmed"  # PX4 reports disarmed
    GIVE_UP = "give-up"  # still armed on the ground too long: exit anyway
    KILL = "kill"  # emergency motor stop requested
    KILLED = "killed"  # the motors are off
    KILL_FAILED = "kill-failed"  # PX4 still armed after the kill
    SIGNAL_AGAIN = "signal-again"  # a second SIGTERM/SIGINT in the air: PX4 lands, exit
    SIGNAL_ARMED = "signal-armed"  # a signal armed on the ground: disarm, then exit
    SIGNAL_EXIT = "signal-exit"  # a signal anywhere else: exit now


class Effect(enum.Enum):
    KILL_MOTORS = "kill-motors"  # forced disarm (MAV_CMD_COMPONENT_ARM_DISARM 21196)
    NAV_LAND = "nav-land"  # ask PX4 to land (once); refused: the companion descends
    FAILSAFE_LAND = "failsafe-land"  # PX4's failsafe may only hold: NAV_LAND (once)
    KILL_LAND = "kill-land"  # the kill failed, stream off: NAV_LAND
    LAND_THEN_EXIT = "land-then-exit"  # NAV_LAND, then the service exits
    DISARM_THEN_EXIT = "disarm-then-exit"
    EXIT = "exit"  # the service ends now


@dataclass(frozen=True, slots=True)
class Row:
    to: Phase
    effects: tuple[Effect, ...] = ()


_LIVE = tuple(p for p in Phase if p not in (Phase.KILLING, Phase.DONE))


def _table() -> dict[tuple[Phase, Event], Row]:
    P, E, F = Phase, Event, Effect
    t: dict[tuple[Phase, Event], Row] = {
        (P.WAITING, E.ARM): Row(P.ARMING),
        (P.WAITING, E.ABORT): Row(P.DONE),
        (P.ARMING, E.ARMED): Row(P.FLYING),
        (P.ARMING, E.ABORT): Row(P.DONE),
        (P.ARMING, E.ABORT_ARMED): Row(P.TOUCHDOWN),
        (P.FLYING, E.MISSION_DONE): Row(P.TOUCHDOWN),
        (P.FLYING, E.LAND): Row(P.LANDING, (F.NAV_LAND,)),
        (P.FLYING, E.PX4_TOOK_OVER): Row(P.PX4_LANDING, (F.FAILSAFE_LAND,)),
        (P.FLYING, E.DISARMED): Row(P.DONE),
        (P.LANDING, E.PX4_LANDS): Row(P.PX4_LANDING),
        (P.LANDING, E.PX4_TOOK_OVER): Row(P.PX4_LANDING, (F.FAILSAFE_LAND,)),
        (P.LANDING, E.TOUCHDOWN): Row(P.TOUCHDOWN),
        (P.TOUCHDOWN, E.DISARMED): Row(P.DONE),
        (P.TOUCHDOWN, E.GIVE_UP): Row(P.DONE),
        (P.PX4_LANDING, E.DISARMED): Row(P.DONE),
        (P.PX4_LANDING, E.GIVE_UP): Row(P.DONE),
        (P.KILLING, E.KILLED): Row(P.DONE),
        (P.KILLING, E.KILL_FAILED): Row(P.PX4_LANDING, (F.KILL_LAND,)),
        (P.KILLING, E.SIGNAL_EXIT): Row(P.DONE, (F.EXIT,)),
        # a kill after the end still stops motors PX4 left running (the flight gave up)
        (P.DONE, E.KILL): Row(P.DONE, (F.KILL_MOTORS,)),
        (P.DONE, E.SIGNAL_EXIT): Row(P.DONE, (F.EXIT,)),
    }
    for p in (P.FLYING, P.LANDING):
        t[(p, E.SIGNAL_AGAIN)] = Row(P.PX4_LANDING, (F.LAND_THEN_EXIT,))
    for p in (P.ARMING, P.TOUCHDOWN):
        t[(p, E.SIGNAL_ARMED)] = Row(P.TOUCHDOWN, (F.DISARM_THEN_EXIT,))
    for p in _LIVE:
        t[(p, E.KILL)] = Row(P.KILLING, (F.KILL_MOTORS,))
        t[(p, E.SIGNAL_EXIT)] = Row(P.DONE, (F.EXIT,))
    return t


# (phase, event) -> the next phase and the effects to run: the whole flight logic
TABLE: dict[tuple[Phase, Event], Row] = _table()


@dataclass(frozen=True, slots=True)
class Output:
    phase: Phase
    mode: Mode
    effects: tuple[Effect, ...]
    changed: bool  # the phase is a new one


class FlightPhaseMachine:
    """``update(event)`` applies one event (PX4 PositionControl's set-state / update /
    get-output, with :attr:`phase` and :attr:`mode` as the output)."""

    def __init__(self) -> None:
        self.phase = Phase.WAITING

    @property
    def mode(self) -> Mode:
        return MODE_OF[self.phase]

    def update(self, event: Event) -> Output:
        row = TABLE.get((self.phase, event))
        if row is None:  # not a transition of this phase: nothing changes
            return Output(self.phase, self.mode, (), False)
        changed = row.to != self.phase
        self.phase = row.to
        return Output(self.phase, self.mode, row.effects, changed)


def render_table() -> str:
    """The transition table as Markdown, the phases sharing a row on one line
    (docs/architecture.md carries it verbatim)."""
    grouped: dict[tuple[Event, Row], list[Phase]] = {}
    for (src, ev), row in TABLE.items():
        grouped.setdefault((ev, row), []).append(src)
    lines = ["| phase | event | next phase (mode) | effects |", "|---|---|---|---|"]
    for (ev, row), srcs in grouped.items():
        if set(srcs) == set(Phase):
            where = "any"
        elif srcs == list(_LIVE):
            where = "any but killing, done"
        else:
            where = ", ".join(p.value for p in srcs)
        eff = ", ".join(e.value for e in row.effects) or "-"
        lines.append(f"| {where} | {ev.value} | {row.to.value} ({MODE_OF[row.to].value}) | {eff} |")
    return "\n".join(lines)
