"""Safety: pure checks -> verdicts, and the fallback setpoints they call for (DESIGN 7).

Nothing here reads a clock or a socket: every function takes the times and values it judges, so
the flight service, the replay and the tests share the same decisions.

The supervisor's ladder follows PX4's flight tasks (STYLE: PX4-Autopilot): on trouble keep the
last valid setpoint while it is fresh, then *hold* (freeze the reference where the vehicle is,
fly on the estimator's IMU prediction), then *land*. Transitions only go up the ladder
(``OK < HOLD < LAND < KILL``) until ``reset``; every transition is reported once as an
:class:`Event` so the service can log and publish it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum

from offboard.core.types import AttitudeCommand, State, TrajectoryPoint, Vec3, is_finite3


class Action(IntEnum):
    """What the supervisor asks for, ordered by severity."""

    OK = 0
    HOLD = 1  # freeze the reference at the current position (estimate predicted on the IMU)
    LAND = 2  # descend at the landing rate, then disarm
    KILL = 3  # stop the motors now (ground-station kill only)


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Limits of one flight (config ``safety:``).

    geofence_min_L/max_L: the lab box (m, L frame; DESIGN 7: 2 m x 2 m x 2.5 m by default). The
    floor bound is judged against the ground the vehicle took off from (``z_ground``): a real
    PX4's estimate reads -0.18 to -0.25 m on the ground after boot, and going 0.2 m below
    where it stood is the breach.
    fence_margin_m: every mission reference and the start position keep this far inside the
    walls and the ceiling (checked at load and before arming).
    max_tilt_rad: the largest commanded roll or pitch (rad).
    thrust_min_n/thrust_max_n: collective thrust bounds (N).
    hold_after_s: estimate age (no camera fix fused) beyond which the reference is frozen.
    land_after_s: estimate age beyond which the vehicle lands.
    max_overrun_fraction: late ticks (ticks that started after missing a deadline) per tick,
        over ``overrun_window``, that mean the loop is sick: too slow for its rate, again and
        again. One stall is one late tick, however many deadlines it missed.
    max_stall_s: the longest single stall tolerated (s past a deadline): PX4 flew the last
        attitude setpoint that long. Below PX4's own offboard-loss time (COM_OF_LOSS_T, 1 s).
    u_zd_land_after_s: how long U_zd <= 0 (Remark 4.6) is tolerated before landing.
    landing_speed_m_s: descent rate of the companion-side landing.
    """

    geofence_min_L: Vec3 = (-1.0, -1.0, -0.2)  # z: the floor, with room for estimate noise
    geofence_max_L: Vec3 = (1.0, 1.0, 2.5)
    fence_margin_m: float = 0.1
    max_tilt_rad: float = math.radians(35.0)
    thrust_min_n: float = 0.5
    thrust_max_n: float = 28.0
    hold_after_s: float = 0.3
    land_after_s: float = 2.0
    max_overrun_fraction: float = 0.05
    overrun_window: int = 100
    max_stall_s: float = 0.25
    u_zd_land_after_s: float = 0.5
    landing_speed_m_s: float = 0.3

    def __post_init__(self) -> None:
        for i in range(3):
            if not self.geofence_min_L[i] < self.geofence_max_L[i]:
                raise ValueError(
                    f"geofence: min {self.geofence_min_L} must be below max "
                    f"{self.geofence_max_L} on every axis"
                )
        half = min((self.geofence_max_L[i] - self.geofence_min_L[i]) / 2.0 for i in range(2))
        if not 0.0 <= self.fence_margin_m < half:
            raise ValueError(f"fence_margin_m must be in [0, {half:g}) m (half the fence's width)")
        if not 0.0 < self.max_tilt_rad < math.pi / 2.0:
            raise ValueError("max_tilt_rad must be in (0, pi/2)")
        if not 0.0 <= self.thrust_min_n < self.thrust_max_n:
            raise ValueError("thrust limits: need 0 <= thrust_min_n < thrust_max_n")
        if not 0.0 < self.hold_after_s <= self.land_after_s:
            raise ValueError("staleness: need 0 < hold_after_s <= land_after_s")
        if self.landing_speed_m_s <= 0.0:
            raise ValueError("landing_speed_m_s must be > 0")
        if not 0.0 < self.max_stall_s <= 1.0:
            raise ValueError("max_stall_s must be in (0, 1] s (PX4's offboard loss is 1 s)")

    @property
    def max_late_ticks(self) -> float:
        """More late ticks than this in ``overrun_window`` ticks: the loop is sick."""
        return self.max_overrun_fraction * self.overrun_window


@dataclass(frozen=True, slots=True)
class Event:
    """One transition of the supervisor: ``name`` (e.g. ``"hold"``), ``reason``, time ``t``."""

    t: float
    name: str
    reason: str


@dataclass(frozen=True, slots=True)
class Verdict:
    action: Action
    reasons: tuple[str, ...] = ()


# --- single checks (pure) ------------------------------------------------------------------------


def state_is_finite(state: State) -> bool:
    """NaN/inf guard on every component of a state."""
    return (
        is_finite3(state.p_L)
        and is_finite3(state.v_L)
        and is_finite3(state.euler)
        and is_finite3(state.euler_rate)
    )


def command_is_finite(cmd: AttitudeCommand) -> bool:
    return is_finite3(cmd.euler_r) and math.isfinite(cmd.thrust_n) and math.isfinite(cmd.u_zd)


def fence_bounds(
    limits: SafetyLimits, z_ground: float = 0.0, margin_m: float = 0.0
) -> tuple[Vec3, Vec3]:
    """(lo, hi) of the fence in the estimate's L frame: the floor below ``z_ground`` (the
    ground the vehicle took off from, as its estimate reads it), walls and ceiling moved in by
    ``margin_m``."""
    lo, hi = limits.geofence_min_L, limits.geofence_max_L
    m = margin_m
    return (lo[0] + m, lo[1] + m, z_ground + lo[2]), (hi[0] - m, hi[1] - m, hi[2] - m)


def inside_geofence(
    p_L: Vec3, limits: SafetyLimits, z_ground: float = 0.0, margin_m: float = 0.0
) -> bool:
    lo, hi = fence_bounds(limits, z_ground, margin_m)
    return all(lo[i] <= p_L[i] <= hi[i] for i in range(3))


def geofence_reason(
    p_L: Vec3, limits: SafetyLimits, z_ground: float = 0.0, margin_m: float = 0.0
) -> str:
    """Which axis left the box, for the event text."""
    lo, hi = fence_bounds(limits, z_ground, margin_m)
    for i, axis in enumerate("xyz"):
        if p_L[i] < lo[i]:
            return f"geofence: {axis} = {p_L[i]:.3f} m < {lo[i]:.3f} m"
        if p_L[i] > hi[i]:
            return f"geofence: {axis} = {p_L[i]:.3f} m > {hi[i]:.3f} m"
    return "geofence: inside"


def staleness_action(age_s: float, limits: SafetyLimits) -> Action:
    """Estimate age (s since the last fused camera fix) -> OK, HOLD (on prediction), LAND."""
    if not math.isfinite(age_s) or age_s >= limits.land_after_s:
        return Action.LAND
    if age_s >= limits.hold_after_s:
        return Action.HOLD
    return Action.OK


# --- command limiting ----------------------------------------------------------------------------


def hover_command(mass_kg: float, gravity_m_s2: float, yaw: float) -> AttitudeCommand:
    """Level attitude at hover thrust: the fallback when a command is not finite."""
    yaw = yaw if math.isfinite(yaw) else 0.0
    return AttitudeCommand(
        euler_r=(0.0, 0.0, yaw), thrust_n=mass_kg * gravity_m_s2, u_zd=gravity_m_s2, feasible=False
    )


@dataclass(frozen=True, slots=True)
class LimitedCommand:
    """A command after :func:`limit_command`, with what had to be changed."""

    cmd: AttitudeCommand
    tilt_limited: bool = False
    thrust_limited: bool = False
    replaced_nonfinite: bool = False
    infeasible: bool = False  # U_zd <= 0 (Remark 4.6)


def limit_command(
    cmd: AttitudeCommand, limits: SafetyLimits, mass_kg: float, gravity_m_s2: float, yaw_hold: float
) -> LimitedCommand:
    """Clamp roll/pitch to the tilt limit and U1 to the thrust range; a non-finite command is
    replaced by :func:`hover_command` at ``yaw_hold``. Never raises."""
    if not command_is_finite(cmd):
        return LimitedCommand(
            hover_command(mass_kg, gravity_m_s2, yaw_hold), replaced_nonfinite=True, infeasible=True
        )
    ph, th, ps = cmd.euler_r
    t = limits.max_tilt_rad
    ph_c, th_c = min(max(ph, -t), t), min(max(th, -t), t)
    # Combined tilt: cos(tilt) = cos(phi) cos(theta) for ZYX angles; scale both when too large.
    c = math.cos(ph_c) * math.cos(th_c)
    tilt_limited = ph_c != ph or th_c != th
    if c < math.cos(t):
        # Keep the direction of the horizontal thrust component, shrink its size to sin(t):
        # R e_z in the yaw frame is (s_th c_ph, -s_ph, c_ph c_th) (eq. 3.1).
        x, y = math.sin(th_c) * math.cos(ph_c), -math.sin(ph_c)
        h = math.hypot(x, y)
        x, y, z = x / h * math.sin(t), y / h * math.sin(t), math.cos(t)
        ph_c, th_c = math.asin(-y), math.atan2(x, z)
        tilt_limited = True
    u1 = min(max(cmd.thrust_n, limits.thrust_min_n), limits.thrust_max_n)
    out = replace(cmd, euler_r=(ph_c, th_c, ps), thrust_n=u1)
    if tilt_limited or u1 != cmd.thrust_n:
        out = replace(out, feasible=False)
    return LimitedCommand(
        out,
        tilt_limited=tilt_limited,
        thrust_limited=u1 != cmd.thrust_n,
        infeasible=cmd.u_zd <= 0.0,
    )


# --- fallback references -------------------------------------------------------------------------


def hold_reference(p_L: Vec3, yaw: float, limits: SafetyLimits) -> TrajectoryPoint:
    """Hold where the vehicle is, pulled inside the geofence, at rest."""
    lo, hi = limits.geofence_min_L, limits.geofence_max_L
    p = tuple(min(max(p_L[i], lo[i]), hi[i]) for i in range(3))
    return TrajectoryPoint(p=(p[0], p[1], p[2]), yaw=yaw if math.isfinite(yaw) else 0.0)


def landing_reference(
    p_start_L: Vec3,
    yaw: float,
    t_start: float,
    t: float,
    limits: SafetyLimits,
    z_ground: float = 0.0,
) -> TrajectoryPoint:
    """Straight descent from ``p_start_L`` at ``landing_speed_m_s`` down to ``z_ground`` (then a
    little below it, so the vehicle settles and PX4's land detector fires)."""
    ref = hold_reference(p_start_L, yaw, limits)
    vz = limits.landing_speed_m_s
    z_end = z_ground - 0.1
    z = ref.p[2] - vz * max(t - t_start, 0.0)
    if z <= z_end:
        return replace(ref, p=(ref.p[0], ref.p[1], z_end))
    return replace(ref, p=(ref.p[0], ref.p[1], z), v=(0.0, 0.0, -vz))


# --- the supervisor (pure state machine) ---------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SafetyInputs:
    """What the guard sees at time ``t``.

    estimate_age_s: time since a camera fix was last fused (inf before the first);
    overruns_recent: deadlines missed in the last ``overrun_window`` ticks; late_ticks_recent:
    how many of those ticks started late (one per stall); longest_stall_s: the latest of them
    (s past its deadline);
    u_zd: the last commanded U_zd; land_requested/kill_requested: requests from outside the
    guard (a ground-station command, already authenticated; a mission abort; SIGTERM), with
    ``land_reason`` saying which; in_flight: False on the ground (geofence z below 0 is then
    fine); z_ground: the estimate's z where the vehicle took off (the floor is judged from it).
    """

    t: float
    state: State
    estimate_age_s: float
    overruns_recent: int = 0
    late_ticks_recent: int = 0
    longest_stall_s: float = 0.0
    u_zd: float = 1.0
    land_requested: bool = False
    kill_requested: bool = False
    in_flight: bool = True
    land_reason: str = ""
    z_ground: float = 0.0


@dataclass(slots=True)
class SafetySupervisor:
    """The ladder OK -> HOLD -> LAND -> KILL.

    LAND and KILL latch until :meth:`reset`. HOLD is the grace of a short vision dropout: it
    ends (event ``resume``) when camera fixes are fused again, so a dropout shorter than
    ``land_after_s`` rides through. Pure apart from this state; times come in with the inputs.
    """

    limits: SafetyLimits
    action: Action = Action.OK
    latched: Action = Action.OK
    events: list[Event] = field(default_factory=list)
    last_reason: str = ""
    _u_zd_bad_since: float | None = None

    def reset(self) -> None:
        self.action = Action.OK
        self.latched = Action.OK
        self.last_reason = ""
        self._u_zd_bad_since = None
        self.events.clear()

    def assess(self, inp: SafetyInputs) -> Verdict:
        lim = self.limits
        reasons: list[str] = []
        latch = Action.OK
        if inp.kill_requested:
            latch = Action.KILL
            reasons.append("kill requested by the ground station")
        if inp.land_requested:
            latch = max(latch, Action.LAND)
            reasons.append(f"land requested: {inp.land_reason or 'no reason given'}")
        if not state_is_finite(inp.state):
            latch = max(latch, Action.LAND)
            reasons.append("estimate not finite")
        elif inp.in_flight and not inside_geofence(inp.state.p_L, lim, inp.z_ground):
            latch = max(latch, Action.LAND)
            reasons.append(geofence_reason(inp.state.p_L, lim, inp.z_ground))
        transient = Action.OK
        stale = staleness_action(inp.estimate_age_s, lim)
        if stale == Action.LAND:
            latch = max(latch, Action.LAND)
        transient = stale
        if stale != Action.OK:
            reasons.append(f"vision stale for {inp.estimate_age_s:.2f} s")
        if inp.late_ticks_recent > lim.max_late_ticks:
            latch = max(latch, Action.LAND)
            reasons.append(
                f"{inp.late_ticks_recent} late ticks in {lim.overrun_window} "
                f"({inp.overruns_recent} deadlines missed)"
            )
        if inp.longest_stall_s > lim.max_stall_s:
            latch = max(latch, Action.LAND)
            reasons.append(
                f"the loop stalled {inp.longest_stall_s * 1e3:.0f} ms "
                f"(max_stall_s {lim.max_stall_s:g} s)"
            )
        if inp.u_zd <= 0.0 or not math.isfinite(inp.u_zd):
            if self._u_zd_bad_since is None:
                self._u_zd_bad_since = inp.t
            if inp.t - self._u_zd_bad_since >= lim.u_zd_land_after_s:
                latch = max(latch, Action.LAND)
                reasons.append("U_zd <= 0 (infeasible attitude, Remark 4.6)")
        else:
            self._u_zd_bad_since = None
        self.latched = max(self.latched, latch)
        new = max(self.latched, transient)
        if new != self.action:
            if new > self.action:
                self.last_reason = "; ".join(reasons)
                self.events.append(Event(inp.t, new.name.lower(), self.last_reason))
            else:
                self.events.append(Event(inp.t, "resume", "camera fixes fused again"))
            self.action = new
        return Verdict(self.action, tuple(reasons))

    def take_events(self) -> list[Event]:
        out = list(self.events)
        self.events.clear()
        return out
