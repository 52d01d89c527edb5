"""Chapters 4-5: position law (chapter-3 form by default, or eq. 5.79 with ``form: ch5``),
virtual attitude (5.87-5.88), thrust from the reference angles (5.92), attitude SMC (5.81)."""

from __future__ import annotations

from offboard.core.controllers.bsmc import BSMC


class SMC(BSMC):
    name = "smc"
    thrust_measured = False
    attitude_form = "ch5"
