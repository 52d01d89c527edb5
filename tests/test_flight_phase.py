"""The flight-phase machine (offboard/core/flight_phase.py), property-tested: whatever the
events, it stays in a defined phase, the end is absorbing, a kill never lets a setpoint out
again, every row of the table can happen, and the docs carry the table the code has."""

from __future__ import annotations

from collections import deque
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.core.flight_phase import (
    MODE_OF,
    STREAMING,
    TABLE,
    Effect,
    Event,
    FlightPhaseMachine,
    Mode,
    Phase,
    render_table,
)

ROOT = Path(__file__).resolve().parents[1]
events = st.lists(st.sampled_from(list(Event)), max_size=60)


def reachable() -> set[Phase]:
    seen = {Phase.WAITING}
    todo = deque(seen)
    while todo:
        p = todo.popleft()
        for (src, _ev), row in TABLE.items():
            if src == p and row.to not in seen:
                seen.add(row.to)
                todo.append(row.to)
    return seen


@given(events)
@settings(max_examples=400)
def test_no_event_sequence_leaves_the_defined_phases(seq: list[Event]) -> None:
    m = FlightPhaseMachine()
    for ev in seq:
        before = m.phase
        out = m.update(ev)
        assert out.phase in Phase and out.mode == MODE_OF[out.phase] == m.mode
        row = TABLE.get((before, ev))
        # a phase changes, and effects are asked for, only through a row of the table
        assert out.phase == (row.to if row is not None else before)
        assert out.effects == (row.effects if row is not None else ())


@given(events)
def test_done_is_absorbing(seq: list[Event]) -> None:
    m = FlightPhaseMachine()
    m.phase = Phase.DONE
    for ev in seq:
        out = m.update(ev)
        assert out.phase == Phase.DONE and out.mode == Mode.DONE
        assert set(out.effects) <= {Effect.KILL_MOTORS, Effect.EXIT}


@given(events, events)
@settings(max_examples=400)
def test_after_a_kill_no_setpoint_is_ever_streamed_and_the_motors_are_stopped(
    before: list[Event], after: list[Event]
) -> None:
    m = FlightPhaseMachine()
    for ev in before:
        m.update(ev)
    out = m.update(Event.KILL)
    assert out.mode == Mode.DONE  # not one more setpoint, from the moment of the kill
    assert out.phase in (Phase.KILLING, Phase.DONE)
    assert Effect.KILL_MOTORS in out.effects or out.phase == Phase.KILLING
    for ev in after:
        assert m.update(ev).mode not in STREAMING
    # the kill ends: motors off (done) or PX4 lands on its own, then done
    m.update(Event.KILLED)
    m.update(Event.DISARMED)
    assert m.phase == Phase.DONE


def test_every_phase_and_every_row_of_the_table_can_happen() -> None:
    seen = reachable()
    assert seen == set(Phase)
    for src, _ev in TABLE:
        assert src in seen


def test_undefined_pairs_change_nothing() -> None:
    for p in Phase:
        for ev in Event:
            if (p, ev) in TABLE:
                continue
            m = FlightPhaseMachine()
            m.phase = p
            out = m.update(ev)
            assert (out.phase, out.effects, out.changed) == (p, (), False)


def test_a_nominal_flight_and_a_landing_from_the_companion() -> None:
    m = FlightPhaseMachine()
    modes = [m.update(ev).mode for ev in (Event.ARM, Event.ARMED, Event.MISSION_DONE)]
    assert modes == [Mode.IDLE, Mode.FLYING, Mode.TOUCHDOWN]
    assert m.update(Event.DISARMED).phase == Phase.DONE
    m = FlightPhaseMachine()
    for ev in (Event.ARM, Event.ARMED):
        m.update(ev)
    assert m.update(Event.LAND).effects == (Effect.NAV_LAND,)
    assert m.update(Event.TOUCHDOWN).mode == Mode.TOUCHDOWN


def test_architecture_doc_carries_the_table_of_the_code() -> None:
    doc = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    assert render_table() in doc
