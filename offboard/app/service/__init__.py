"""The flight service (``offboard run``): one asyncio TaskGroup on the companion computer.

Modules: :mod:`service` (the wiring: ``FlightService``), :mod:`control_loop` (the tick),
:mod:`control` (one deterministic control step, shared with ``offboard replay``),
:mod:`estimator_feed` (IMU and fixes into the estimator, vision to PX4), :mod:`preflight`,
:mod:`flight` (the flight task), :mod:`effects` (kill, NAV_LAND, disarm-then-exit),
:mod:`operator` (the ground's commands), :mod:`recorder` (events and flight log),
:mod:`tasks` (heartbeat, guard, notify, status), :mod:`timing` (fixed-rate ticker),
:mod:`sources` (position fixes), :mod:`sdnotify` (systemd READY/WATCHDOG), :mod:`link` (the
link protocol) and :mod:`fake_link` (the simulated vehicle in-process). The flight's phases are
``offboard.core.flight_phase``'s.
"""
