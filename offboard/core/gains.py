"""Gains of the controllers and observers (Table 3.2; Table 4.1 as corrected in
docs/design/control.md).

One frozen value per family; ``offboard tune`` writes them, every other part reads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from offboard.core.types import Vec3


@dataclass(frozen=True, slots=True)
class PositionGains:
    """Backstepping/SMC position law gains (Table 3.2: K1 - K2 = 2, critically damped in the
    chapter-3 form). ``form`` picks the chapter-3 law (docs/design/control.md, default) or eq.
    5.79."""

    k1: Vec3 = (2.0313, 2.0313, 2.216)
    k2: Vec3 = (0.0313, 0.0313, 0.216)
    form: Literal["ch3", "ch5"] = "ch3"
    max_tilt_rad: float = math.radians(35.0)
    u_zd_min_m_s2: float = 0.5  # Remark 4.6: U_zd must stay > 0; below this it is clamped


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """Attitude SMC gains (Table 3.2: K1 = 12.861, K2 = 10.861, A = 0.7) and the boundary
    layer varsigma of eq. 3.75; the command filter (docs/design/control.md) gives Theta_r' and
    Theta_r''.

    ff_acc weighs the filter's Theta_r'' (roll, pitch) in the law: 1 is eq. 3.74 as printed. The
    filter differentiates a virtual attitude made of noisy estimates twice; with Kinect sensing
    that term, not the feedback, is what drives the rotors into saturation (the third tuning
    pass's gains, Kinect seeds 10000-10004: 6 saturated ticks at 1, none at 0), so the tuner
    may weigh it down."""

    k1: Vec3 = (12.861, 12.861, 12.861)
    k2: Vec3 = (10.861, 10.861, 10.861)
    a: Vec3 = (0.7, 0.7, 0.7)
    varsigma: float = 0.05
    filter_rad_s: float = 40.0
    ff_acc: float = 1.0


@dataclass(frozen=True, slots=True)
class PIDGains:
    """PX4-style cascade: P position, PID velocity, P attitude, PID rates (PX4 defaults scaled
    to SI: accelerations in m/s^2 per m/s, angular accelerations in rad/s^2 per rad/s)."""

    pos_p: Vec3 = (0.95, 0.95, 1.0)
    vel_p: Vec3 = (1.8, 1.8, 4.0)
    vel_i: Vec3 = (0.4, 0.4, 2.0)
    vel_d: Vec3 = (0.2, 0.2, 0.0)
    att_p: Vec3 = (6.5, 6.5, 2.8)
    rate_p: Vec3 = (40.0, 40.0, 20.0)
    rate_i: Vec3 = (20.0, 20.0, 10.0)
    rate_d: Vec3 = (0.5, 0.5, 0.0)
    vel_i_limit_m_s2: float = 3.0


@dataclass(frozen=True, slots=True)
class InnerLagGains:
    """The inner loop's lag as the position law compensates it (controllers.lag,
    docs/design/control.md): the attitude loop's dead time and time constant (s) and the
    observer's time constant 1/L_p (s) to lead by; all 0 (the default) is the thesis' law.
    ``filter_rad_s``: the bandwidth of the derivatives the lead is made of. ``hold_tau_s``:
    the time constant of the estimate's slow part, fed forward while the observer holds its
    estimate across missed ticks."""

    delay_s: float = 0.0
    tau_s: float = 0.0
    observer_s: float = 0.0
    filter_rad_s: float = 30.0
    hold_tau_s: float = 1.0


@dataclass(frozen=True, slots=True)
class ControllerGains:
    position: PositionGains = field(default_factory=PositionGains)
    attitude: AttitudeGains = field(default_factory=AttitudeGains)
    pid: PIDGains = field(default_factory=PIDGains)
    inner_lag: InnerLagGains = field(default_factory=InnerLagGains)


@dataclass(frozen=True, slots=True)
class NDOGains:
    """Eq. 3.6 / 5.19: L_p = 15, L_Theta = 20 (Table 3.2)."""

    l_p: float = 15.0
    l_theta: float = 20.0


@dataclass(frozen=True, slots=True)
class STOGains:
    """Eq. 4.11-4.14 / 5.20-5.23 (Table 4.1 as corrected: lambda_p = 15, lambda_Theta = 20,
    alpha = 15)."""

    lambda_p: float = 15.0
    lambda_theta: float = 20.0
    alpha_p: float = 15.0
    alpha_theta: float = 15.0


@dataclass(frozen=True, slots=True)
class KDOGains:
    """Kernel observer (docs/design/kdo.md): window, knots, regularisation towards alpha = 0,
    evaluation
    point in the window (1.0 = causal end point), fall-back threshold on cond(P)."""

    window_s: float = 0.1
    n_knots: int = 20
    rho: float = 1e-5
    eval_point: float = 1.0
    cond_max: float = 1e10
    order: int = 4  # n of the surrogate y^(n) + ... + a_0 y = 0 (eq. 5.9)
    min_samples: int = 21  # a window always holds at least this many samples (longer if needed)
    noise_pos_m: float = 0.0  # position measurement noise sigma: ridge lam_i = sigma^2/prior_i^2
    noise_att_rad: float = 0.0  # attitude measurement noise sigma (rad)
    prior_rad_s: float = 20.0  # prior size of the surrogate's roots (alpha_i ~ (w T)^(n-i))
    root_max: float = 20.0  # fits with roots beyond root_max / T fall back to alpha = 0
    max_gap_frac: float = 0.25  # a window with a gap above this fraction of T is not used
    input_compensation: bool = True  # fit y - (double integral of the model); False: thesis form
    fit_gain_min: float = 0.9  # keep alpha only if it removes this share of the alpha=0 residual
    remove_mean: bool = False  # fit the window minus its mean (measured: worse noise-free)


@dataclass(frozen=True, slots=True)
class ObserverGains:
    ndo: NDOGains = field(default_factory=NDOGains)
    sto: STOGains = field(default_factory=STOGains)
    kdo: KDOGains = field(default_factory=KDOGains)
    d0: float = 0.0  # initial estimate in every component (the tables use 0.45)
    saturation_m_s2: float = 20.0  # observer-estimate saturation (docs/operations/safety.md)


@dataclass(frozen=True, slots=True)
class Gains:
    controller: ControllerGains = field(default_factory=ControllerGains)
    observer: ObserverGains = field(default_factory=ObserverGains)
