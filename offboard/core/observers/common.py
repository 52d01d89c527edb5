"""What the NDO and STO share: the known part of each subsystem's acceleration, and their
set-up and reset (:class:`SubsystemObserver`).

Position (eq. 5.5, 5.7): p'' = G + U_p + d_p with U_p = R(Theta) e_z U1 / m.
Attitude (eq. 5.6, 5.8): Theta'' = Phi(Theta, Theta') + U_Theta + d_Theta, U_Theta = Psi T_prop.
"""

from __future__ import annotations

import math

from offboard.core import model
from offboard.core.gains import ObserverGains
from offboard.core.observers.base import Subsystem
from offboard.core.types import AppliedInput, State, Vec3, VehicleParams


class SubsystemObserver:
    """An observer of one subsystem driven by its known acceleration: the gains' saturation and
    d0, the model constants, the previous measurement; :meth:`_forget` clears the estimator's
    own state (on construction and on every reset)."""

    name: str

    def __init__(self, params: VehicleParams, gains: ObserverGains, subsystem: Subsystem) -> None:
        self.params = params
        self.subsystem: Subsystem = subsystem
        self.limit = gains.saturation_m_s2
        self.d0 = gains.d0
        self._prev: State | None = None
        self._c = model.constants(params)
        self._position = subsystem == "position"
        self._known = known_accel_position if self._position else known_accel_attitude
        self._forget()

    def _forget(self) -> None:
        """Clear the estimator's state: the next update initialises from d0."""

    def reset(self, d0: float | None = None) -> None:
        if d0 is not None:
            self.d0 = d0
        self._prev = None
        self._forget()


def known_accel(
    params: VehicleParams, subsystem: Subsystem, state: State, applied: AppliedInput
) -> Vec3:
    """The model acceleration without disturbance, for the subsystem's channels."""
    return known_accel_c(model.constants(params), subsystem == "position", state, applied)


def known_accel_c(
    c: model.Constants, position: bool, state: State, applied: AppliedInput
) -> Vec3:
    """:func:`known_accel` with the constants pre-extracted (the observers' hot path)."""
    if position:
        return known_accel_position(c, state, applied)
    return known_accel_attitude(c, state, applied)


def known_accel_position(c: model.Constants, state: State, applied: AppliedInput) -> Vec3:
    """G + U_p = R(Theta) e_z U1 / m - g e_z (eq. 5.5, 5.7)."""
    ph, th, ps = state.euler
    cph, sph, cth, sth = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    return model.thrust_accel(c, cph, sph, cth, sth, ps, applied.thrust_n)


def known_accel_attitude(c: model.Constants, state: State, applied: AppliedInput) -> Vec3:
    """Phi + U_Theta = Phi(Theta, Theta') + Psi T_prop (eq. 5.6, 5.8)."""
    return model.euler_accel_c(
        c, state.euler, state.euler_rate, applied.torque_b, applied.rotor_speed_sum
    )


def rate_of(subsystem: Subsystem, state: State) -> Vec3:
    """The measured first derivative of the subsystem's output: p' or Theta'."""
    return state.v_L if subsystem == "position" else state.euler_rate


def clamp3(v: Vec3, limit: float) -> Vec3:
    """Observer-estimate saturation (docs/operations/safety.md)."""
    a, b, c = v
    if -limit <= a <= limit and -limit <= b <= limit and -limit <= c <= limit:
        return v
    return (
        min(max(a, -limit), limit),
        min(max(b, -limit), limit),
        min(max(c, -limit), limit),
    )
