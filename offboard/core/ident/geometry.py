"""Inertia from a simple geometric model (thesis 2.6.2, eq. 2.35-2.36, Table 2.2).

The body is a central cylinder (m_base, r_base, h_base), arms as rods (m_arm, l_arm) and motors
as cylinders (m_motor, r_motor, h_motor) at distance l (= h, the arm length of the model) from
the centre. Eq. 2.35-2.36 as printed:

    I_zz = n_mot (m_mot r_mot^2 / 2 + m_mot l^2) + m_base r_base^2 / 2
           + n_arm (m_arm l_arm^2 / 3 + m_arm l_arm^2)                                (2.35)
    I_xx = I_yy = n_mot (m_mot (3 r_mot^2 + h_mot^2) / 12 + m_mot l^2 / 2)
           + m_base (3 r_base^2 + h_base^2) / 12 + n_arm (m_arm l_arm^2 / 6 + m_arm l_arm^2 / 2)
                                                                                       (2.36)

The thesis prints the factor 4 on the motor terms only: the arm terms appear once
(``n_arms = 1``), although the frame has four arms (Table 2.2's masses add up to 1.354 kg only
with four arms and four motors). Both counts are explicit parameters here.

The printed arm term, m l_arm^2 / 3 + m l_arm^2, adds a parallel-axis shift of l_arm to a rod
already taken about its end. ``arm_model="offset-rod"`` uses instead a rod of length l_arm
ending at the motor, centred at d = l - l_arm / 2: m_arm (l_arm^2 / 12 + d^2) about z and half
of it about x and y (four arms, evenly spaced: the sum of sin^2 of their angles is n / 2, the
same rule the printed motor terms follow).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True, slots=True)
class GeometryModel:
    m_base_kg: float
    r_base_m: float
    h_base_m: float
    m_arm_kg: float
    l_arm_m: float
    m_motor_kg: float
    r_motor_m: float
    h_motor_m: float
    l_m: float  # centre-to-motor distance
    n_arms: int = 1  # as printed in eq. 2.35-2.36
    n_motors: int = 4
    arm_model: Literal["printed", "offset-rod"] = "printed"

    def __post_init__(self) -> None:
        for name in ("m_base_kg", "r_base_m", "h_base_m", "m_arm_kg", "l_arm_m", "m_motor_kg",
                     "r_motor_m", "h_motor_m", "l_m"):
            v = getattr(self, name)
            if not v >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {v}")
        if self.n_arms < 0 or self.n_motors < 0:
            raise ValueError("n_arms and n_motors must be >= 0")
        if self.arm_model not in ("printed", "offset-rod"):
            raise ValueError(f"arm_model must be 'printed' or 'offset-rod', got {self.arm_model!r}")
        if self.arm_model == "offset-rod" and self.l_arm_m > self.l_m:
            raise ValueError("offset-rod arms: l_arm_m must not exceed l_m")

    @property
    def total_mass_kg(self) -> float:
        return self.m_base_kg + self.n_arms * self.m_arm_kg + self.n_motors * self.m_motor_kg


@dataclass(frozen=True, slots=True)
class GeometryInertia:
    ixx_kg_m2: float
    iyy_kg_m2: float
    izz_kg_m2: float
    parts_zz: dict[str, float]  # contribution of motors, base, arms to I_zz
    parts_xx: dict[str, float]


def geometry_inertia(g: GeometryModel) -> GeometryInertia:
    """I_xx = I_yy (eq. 2.36) and I_zz (eq. 2.35), arm and motor counts explicit."""
    mm, rm, hm, l = g.m_motor_kg, g.r_motor_m, g.h_motor_m, g.l_m
    mb, rb, hb = g.m_base_kg, g.r_base_m, g.h_base_m
    ma, la = g.m_arm_kg, g.l_arm_m
    if g.arm_model == "printed":
        arm_zz = g.n_arms * (ma * la**2 / 3.0 + ma * la**2)  # eq. 2.35
        arm_xx = g.n_arms * (ma * la**2 / 6.0 + ma * la**2 / 2.0)  # eq. 2.36
    else:
        d = l - la / 2.0
        arm_zz = g.n_arms * ma * (la**2 / 12.0 + d**2)
        arm_xx = arm_zz / 2.0
    zz = {
        "motors": g.n_motors * (mm * rm**2 / 2.0 + mm * l**2),  # eq. 2.35
        "base": mb * rb**2 / 2.0,
        "arms": arm_zz,
    }
    xx = {
        "motors": g.n_motors * (mm * (3.0 * rm**2 + hm**2) / 12.0 + mm * l**2 / 2.0),  # eq. 2.36
        "base": mb * (3.0 * rb**2 + hb**2) / 12.0,
        "arms": arm_xx,
    }
    ixx = sum(xx.values())
    return GeometryInertia(ixx, ixx, sum(zz.values()), zz, xx)
