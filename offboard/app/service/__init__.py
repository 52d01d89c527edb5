"""The flight service (``offboard run``): one asyncio TaskGroup on the companion computer.

Modules: :mod:`timing` (fixed-rate ticker with absolute deadlines, overruns, jitter),
:mod:`control` (one deterministic control step, shared with ``offboard replay``),
:mod:`sources` (position fixes: vision worker bridge or PX4's estimate), :mod:`sdnotify`
(systemd READY/WATCHDOG), :mod:`service` (the wiring).
"""
