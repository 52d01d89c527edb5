"""What the NDO and STO share: the known part of each subsystem's acceleration.

Position (eq. 5.5, 5.7): p'' = G + U_p + d_p with U_p = R(Theta) e_z U1 / m.
Attitude (eq. 5.6, 5.8): Theta'' = Phi(Theta, Theta') + U_Theta + d_Theta, U_Theta = Psi T_prop.
"""

from __future__ import annotations

from offboard.core import model
from offboard.core.observers.base import Subsystem
from offboard.core.types import AppliedInput, State, Vec3, VehicleParams


def known_accel(
    params: VehicleParams, subsystem: Subsystem, state: State, applied: AppliedInput
) -> Vec3:
    """The model acceleration without disturbance, for the subsystem's channels."""
    if subsystem == "position":
        ez = model.thrust_direction(state.euler)
        a = applied.thrust_n / params.mass_kg
        return (ez[0] * a, ez[1] * a, ez[2] * a - params.gravity_m_s2)
    phi = model.phi_term(params, state.euler, state.euler_rate, applied.rotor_speed_sum)
    u = model.psi_apply(params, state.euler, applied.torque_b)
    return (phi[0] + u[0], phi[1] + u[1], phi[2] + u[2])


def rate_of(subsystem: Subsystem, state: State) -> Vec3:
    """The measured first derivative of the subsystem's output: p' or Theta'."""
    return state.v_L if subsystem == "position" else state.euler_rate


def clamp3(v: Vec3, limit: float) -> Vec3:
    """Observer-estimate saturation (DESIGN 7)."""
    a, b, c = v
    if -limit <= a <= limit and -limit <= b <= limit and -limit <= c <= limit:
        return v
    return (
        min(max(a, -limit), limit),
        min(max(b, -limit), limit),
        min(max(c, -limit), limit),
    )
