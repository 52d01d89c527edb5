"""The flight slots that keep the xdist workers from flying more than a few at once."""

from __future__ import annotations

import contextlib
import threading
import uuid

from tests.support.workers import flight_slot, remove_slots


def test_a_flight_waits_for_a_free_slot_and_takes_the_one_released() -> None:
    group = uuid.uuid4().hex
    got: list[int] = []
    try:
        with contextlib.ExitStack() as held:
            assert held.enter_context(flight_slot(2, group)) == 0
            second = contextlib.ExitStack()
            assert second.enter_context(flight_slot(2, group)) == 1

            def third() -> None:
                with flight_slot(2, group) as k:
                    got.append(k)

            t = threading.Thread(target=third)
            t.start()
            t.join(0.5)
            assert t.is_alive() and not got  # both slots held: it waits
            second.close()  # slot 1 is released
            t.join(10.0)
            assert got == [1]
    finally:
        remove_slots(group)
