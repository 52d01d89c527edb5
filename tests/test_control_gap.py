"""ControlCore after a stall: while the restarted estimate settles (every tick flagged ``gap``),
the disturbance observer holds the estimate it had before the stall."""

from __future__ import annotations

import math

from offboard.app.service.control import ControlCore
from offboard.config.vehicle import load_vehicle
from offboard.core.gains import Gains
from offboard.core.safety import SafetyLimits
from offboard.core.types import State, TrajectoryPoint

REF = TrajectoryPoint(p=(0.0, 0.0, 1.0))
HOVER = State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def _core_after_hover() -> ControlCore:
    c = ControlCore(load_vehicle("s500"), "bsmc", "ndo", Gains(), SafetyLimits())
    c.reset()
    for k in range(300):
        c.step(k * 0.01, 0.01, HOVER, REF)
    return c


def test_the_observer_holds_through_a_settle_of_many_gap_ticks() -> None:
    core = _core_after_hover()
    d_before = core.last_d_hat
    # the settle after a stall: 0.5 s of ticks flagged gap while PX4 flies a tilted setpoint
    # (the vehicle accelerates sideways); the velocity it measures keeps changing
    outs = []
    for k in range(50):
        s = State(
            (0.1 + 0.002 * k, 0.0, 1.0),
            (0.3 + 0.02 * k, 0.0, 0.0),
            (0.0, 0.2, 0.0),
            HOVER.euler_rate,
        )
        outs.append(core.step(10.0 + 0.01 * k, 0.01, s, REF, gap=True))
    drift = max(math.dist(o.d_hat_p, d_before) for o in outs)
    assert drift < 1e-9, drift
    # after the settle the observer runs again from the held estimate: no kick
    s = State((0.2, 0.0, 1.0), (1.3, 0.0, 0.0), (0.0, 0.2, 0.0), HOVER.euler_rate)
    nxt = core.step(10.5, 0.01, s, REF)
    assert math.dist(nxt.d_hat_p, d_before) < 0.5, (nxt.d_hat_p, d_before)
