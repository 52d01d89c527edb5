"""The standard backstepping baseline of chapter 3 (Fig. 3.8, 3.11): the same position law and
the backstepping attitude law without the sliding term A sign(s); with the ``none`` observer it
has no disturbance compensation at all."""

from __future__ import annotations

from offboard.core.controllers.bsmc import BSMC


class Backstepping(BSMC):
    name = "backstepping"
    sliding = False
