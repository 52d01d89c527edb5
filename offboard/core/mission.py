"""Mission sequencing, pure: take-off, trajectory segments, landing, with per-segment tolerances.

A :class:`Mission` (from ``offboard.config.mission``) is planned against the vehicle's start
position into :class:`Phase` s, each a trajectory in its own local time: the take-off climb
(``Takeoff``), a minimum-jerk transfer wherever one segment does not start where the previous
ended, the segments, and the landing descent (``Landing``). :class:`MissionRunner` steps through
them with the estimate the controller uses:

- the reference of the current phase at its local time (frozen while the safety supervisor
  holds: a short vision dropout pauses the mission instead of skipping part of it);
- a phase ends once its time is up *and* the vehicle is within ``end_tolerance_m`` of its end
  point; it aborts when it cannot get there within ``settle_timeout_s`` or when the tracking
  error *diverges*: above ``tolerance_m``, still growing after ``divergence_s``, with the
  vehicle not closing on its reference over that time.

A large error alone is no reason to abort: a gust's onset throws the vehicle off its reference
and the observer brings it back within a fraction of a second. What is unsafe is an error that
keeps growing (the loop has lost the vehicle) and a vehicle near the fence (the safety
supervisor's geofence lands it, and :func:`fence_violations` keeps every reference a margin
inside the fence).

No clock: time advances by the ``dt`` the caller passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from offboard.core.safety import SafetyLimits, fence_bounds, geofence_reason
from offboard.core.trajectory import Landing, MinJerk, Takeoff, Trajectory, TrajectorySamples
from offboard.core.types import TrajectoryPoint, Vec3


@dataclass(frozen=True)
class Shifted:
    """A trajectory moved by ``offset_L`` (m, lab frame): the chapter-5 path, which starts on
    the floor, flown from a hover height instead."""

    inner: Trajectory
    offset_L: Vec3

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s

    def at(self, t: float) -> TrajectoryPoint:
        r = self.inner.at(t)
        o = self.offset_L
        return TrajectoryPoint(
            (r.p[0] + o[0], r.p[1] + o[1], r.p[2] + o[2]), r.v, r.a, r.yaw, r.yaw_rate, r.yaw_acc
        )

    def sample(self, t: npt.ArrayLike) -> TrajectorySamples:
        s = self.inner.sample(t)
        return replace(s, p=s.p + np.asarray(self.offset_L))


@dataclass(frozen=True)
class Segment:
    """One mission segment: a trajectory flown for ``duration_s`` (its own duration when None).

    tolerance_m: tracking error above which the runner watches for divergence (an error above
        it that still grows after the runner's ``divergence_s`` aborts and lands);
    end_tolerance_m: distance to the end point at which the next segment may start;
    settle_timeout_s: how long after the segment's end the vehicle may take to get there;
    scored: the segment counts for the flight's tracking figures (pos_rms_m, pos_max_m).
    """

    name: str
    trajectory: Trajectory
    duration_s: float | None = None
    tolerance_m: float = 0.5
    end_tolerance_m: float = 0.15
    settle_timeout_s: float = 5.0
    scored: bool = True

    def __post_init__(self) -> None:
        d = self.length_s
        if not (math.isfinite(d) and d > 0.0):
            raise ValueError(
                f"segment {self.name!r}: its trajectory lasts forever; give duration_s"
            )
        if not (self.tolerance_m > 0.0 and self.end_tolerance_m > 0.0):
            raise ValueError(f"segment {self.name!r}: tolerances must be > 0")
        if not self.settle_timeout_s >= 0.0:
            raise ValueError(f"segment {self.name!r}: settle_timeout_s must be >= 0")

    @property
    def length_s(self) -> float:
        return float(self.duration_s if self.duration_s is not None else self.trajectory.duration_s)


@dataclass(frozen=True)
class Mission:
    """Take-off to ``takeoff_altitude_m`` in ``takeoff_s``, the segments, landing in
    ``landing_s``. ``transfer_speed_m_s`` sets the duration of the inserted transfers (at least
    ``min_transfer_s``). ``yaw`` is the heading held during take-off, transfers and landing."""

    name: str
    segments: tuple[Segment, ...]
    takeoff_altitude_m: float | None = 1.0  # None: the first segment takes off itself (ch5 path)
    takeoff_s: float = 4.0
    landing_s: float = 4.0
    transfer_speed_m_s: float = 0.25
    min_transfer_s: float = 2.0
    yaw: float = 0.0
    takeoff_tolerance_m: float = 0.5
    end_tolerance_m: float = 0.15
    settle_timeout_s: float = 5.0


AIRBORNE_MIN_Z_M = 0.2  # a mission started in the air must not begin lower than this


@dataclass(frozen=True)
class Phase:
    name: str
    trajectory: Trajectory
    duration_s: float
    tolerance_m: float
    end_tolerance_m: float
    settle_timeout_s: float
    kind: str  # "takeoff" | "transfer" | "segment" | "landing"
    scored: bool = False


def _transfer(name: str, p0: Vec3, p1: Vec3, mission: Mission, yaw0: float, yaw1: float) -> Phase:
    d = math.dist(p0, p1)
    dur = max(mission.min_transfer_s, 1.875 * d / mission.transfer_speed_m_s)  # peak v of MinJerk
    return Phase(
        name,
        MinJerk(p0, p1, dur, yaw0, yaw1),
        dur,
        max(0.3, d + 0.2),
        mission.end_tolerance_m,
        mission.settle_timeout_s,
        "transfer",
    )


def plan(
    mission: Mission,
    p_start_L: Vec3,
    yaw_start: float | None = None,
    airborne: bool = False,
    z_ground: float = 0.0,
) -> tuple[Phase, ...]:
    """The phases of ``mission`` flown from ``p_start_L`` (the vehicle on the floor). The
    take-off holds ``yaw_start`` (default ``mission.yaw``); transfers turn to each segment's
    heading on the same minimum-jerk profile.

    ``airborne``: the vehicle is already in the air at ``p_start_L`` (a ``start-mission``
    in flight): no take-off; the first phase is a minimum-jerk transfer from ``p_start_L``
    (at rest) to the first segment's start, which must not be on the floor; the landing ends
    at ``z_ground`` (the ground it took off from). On the floor the landing ends at the start's
    height."""
    yaw = mission.yaw if yaw_start is None else yaw_start
    phases: list[Phase] = []
    here = p_start_L
    alt = mission.takeoff_altitude_m
    if airborne:
        _check_airborne(mission, p_start_L)
    elif alt is not None:
        phases.append(_takeoff(mission, p_start_L, alt, yaw))
        here = (p_start_L[0], p_start_L[1], alt)
    for seg in mission.segments:
        start = seg.trajectory.at(0.0)
        if math.dist(here, start.p) > 1e-3 or abs(yaw - start.yaw) > 1e-6:
            phases.append(_transfer(f"to {seg.name}", here, start.p, mission, yaw, start.yaw))
        phases.append(
            Phase(
                seg.name,
                seg.trajectory,
                seg.length_s,
                seg.tolerance_m,
                seg.end_tolerance_m,
                seg.settle_timeout_s,
                "segment",
                seg.scored,
            )
        )
        end = seg.trajectory.at(seg.length_s)
        here, yaw = end.p, end.yaw
    # down to the ground the vehicle stood on (its estimate's z there, not z = 0): a real
    # PX4's estimate reads -0.2 m or so on the ground
    phases.append(_landing(mission, here, yaw, z_ground if airborne else p_start_L[2]))
    return tuple(phases)


def _check_airborne(mission: Mission, p_start_L: Vec3) -> None:
    first = mission.segments[0].trajectory.at(0.0).p
    if first[2] < AIRBORNE_MIN_Z_M:
        raise ValueError(
            f"mission {mission.name!r} starts on the floor (z = {first[2]:.2f} m): "
            "it cannot be started in the air"
        )
    if not p_start_L[2] > 0.05:
        raise ValueError(f"start height {p_start_L[2]:g} m: not in the air")


def _takeoff(mission: Mission, p_start_L: Vec3, alt: float, yaw: float) -> Phase:
    z0 = p_start_L[2]
    if not alt > z0 + 0.1:
        raise ValueError(f"take-off altitude {alt:g} m must be above the start height {z0:g} m")
    return Phase(
        "takeoff",
        Takeoff(p_start_L, alt, mission.takeoff_s, yaw),
        mission.takeoff_s,
        mission.takeoff_tolerance_m,
        mission.end_tolerance_m,
        mission.settle_timeout_s,
        "takeoff",
    )


def _landing(mission: Mission, here: Vec3, yaw: float, zg: float) -> Phase:
    """Down from ``here`` to the ground at height ``zg``."""
    if not here[2] > zg + 0.05:
        raise ValueError(f"the last segment ends at z = {here[2]:g} m: nothing left to land")
    landing: Trajectory = Landing(here, mission.landing_s, yaw)
    if zg != 0.0:
        landing = Shifted(
            Landing((here[0], here[1], here[2] - zg), mission.landing_s, yaw), (0.0, 0.0, zg)
        )
    return Phase(
        "landing",
        landing,
        mission.landing_s,
        mission.takeoff_tolerance_m,
        1.0,
        0.0,
        "landing",
    )


FENCE_SAMPLE_S = 0.02  # the references are checked against the fence this often (s)


def fence_violation(
    phases: tuple[Phase, ...], limits: SafetyLimits, z_ground: float = 0.0, margin_m: float = 0.0
) -> str | None:
    """Where the planned reference first leaves the fence (walls and ceiling moved in by
    ``margin_m``; the floor judged from ``z_ground``), sampled every ``FENCE_SAMPLE_S`` and at
    each phase's end: ``"NAME at T s (KIND), (x, y, z) m: geofence: ..."``; None when inside."""
    for ph in phases:
        n = max(1, math.ceil(ph.duration_s / FENCE_SAMPLE_S))
        t = np.linspace(0.0, ph.duration_s, n + 1)
        pts = np.asarray(ph.trajectory.sample(t).p, dtype=float)
        lo, hi = fence_bounds(limits, z_ground, margin_m)
        eps = 1e-3  # within a millimetre of a bound is on it: the point named is clearly out
        bad = np.flatnonzero(
            ~np.all((pts >= np.array(lo) - eps) & (pts <= np.array(hi) + eps), axis=1)
        )
        if bad.size:
            i = int(bad[0])
            p = (float(pts[i, 0]), float(pts[i, 1]), float(pts[i, 2]))
            where = "(" + ", ".join(f"{c:.2f}" for c in p) + ") m"
            why = geofence_reason(p, limits, z_ground, margin_m)
            return f"{ph.name} at {t[i]:.2f} s ({ph.kind}), {where}: {why}"
    return None


def mission_fence_error(mission: Mission, limits: SafetyLimits) -> str | None:
    """The mission flown from the lab origin against the fence less ``limits.fence_margin_m``
    (the floor: the ground). The take-off and landing columns stand on the start, which the
    pre-flight check keeps the margin inside; transfers are straight lines between points
    checked here, inside the (convex) box."""
    try:
        phases = plan(mission, (0.0, 0.0, 0.0), mission.yaw)
    except ValueError as exc:
        return str(exc)
    return fence_violation(phases, limits, 0.0, limits.fence_margin_m)


def _closing(p_L: Vec3, v_L: Vec3 | None, ref: TrajectoryPoint) -> float:
    """How fast the vehicle moves towards its reference point (m/s; 0 when unknown)."""
    if v_L is None:
        return 0.0
    e = (ref.p[0] - p_L[0], ref.p[1] - p_L[1], ref.p[2] - p_L[2])
    n = math.hypot(*e)
    c = (v_L[0] * e[0] + v_L[1] * e[1] + v_L[2] * e[2]) / n if n > 0.0 else 0.0
    return c if math.isfinite(c) else 0.0


@dataclass(frozen=True, slots=True)
class MissionStep:
    """The reference for this tick and what happened: ``event`` names a phase change,
    ``abort`` the broken tolerance (the service then lands), ``done`` once landing is flown."""

    ref: TrajectoryPoint
    phase: str
    index: int
    t_phase: float
    done: bool = False
    event: str | None = None
    abort: str | None = None
    scored: bool = False


# An error above the phase's tolerance that has grown over this long is divergence, not a
# transient: a gust's onset is recovered by the observer well within it.
DIVERGENCE_S = 1.0


@dataclass
class MissionRunner:
    """Steps the phases. ``divergence_s``: how long the tracking error must stay above the
    phase's tolerance, and be larger at the end of that time than at its start, to abort."""

    phases: tuple[Phase, ...]
    index: int = 0
    t_phase: float = 0.0
    finished: bool = False
    aborted: str | None = None
    divergence_s: float = DIVERGENCE_S
    _started: bool = field(default=False, repr=False)
    _t_run: float = field(default=0.0, repr=False)  # flown time (the runner's own clock, s)
    _over: list[tuple[float, float, float]] = field(default_factory=list, repr=False)

    def _diverging(self, err: float, tol: float, closing: float) -> bool:
        """Record ``err`` and the speed at which the vehicle closes on its reference at the
        runner's time; True when the error has been above ``tol`` for ``divergence_s``, grew
        over that time, and the vehicle was not closing on the reference (mean closing speed
        <= 0): a vehicle lagging a climbing reference is on its way, one moving away is lost."""
        if not err > tol:
            self._over.clear()
            return False
        t = self._t_run
        over = self._over
        over.append((t, err, closing))
        t_from = t - self.divergence_s
        if over[0][0] > t_from:  # above the tolerance for less than divergence_s
            return False
        while len(over) > 1 and over[1][0] <= t_from:  # keep the sample at t - divergence_s
            over.pop(0)
        mean_closing = sum(c for _t, _e, c in over) / len(over)
        return err > over[0][1] and not mean_closing > 0.0

    @property
    def phase(self) -> Phase:
        return self.phases[min(self.index, len(self.phases) - 1)]

    def step(
        self,
        dt: float,
        p_L: Vec3,
        hold: bool = False,
        v_L: Vec3 | None = None,
        on_ground: bool = False,
    ) -> MissionStep:
        """Advance by ``dt`` (not while holding) and judge the tolerances at ``p_L``, moving at
        ``v_L`` (None: unknown, the error's growth alone judges divergence). ``on_ground``:
        the autopilot's land detector says the vehicle stands on the ground; in the landing
        phase that ends the landing, wherever a drifting estimate puts the vehicle."""
        ph = self.phase
        event = None
        if not self._started:
            self._started = True
            event = f"start {ph.name}"
        if self.finished or self.aborted:
            ref = ph.trajectory.at(ph.duration_s)
            return MissionStep(
                ref, ph.name, self.index, self.t_phase, self.finished, None, None, False
            )
        if not hold:
            self.t_phase += dt
            self._t_run += dt
        t = min(self.t_phase, ph.duration_s)
        ref = ph.trajectory.at(t)
        if ph.kind == "landing" and on_ground and not hold:
            self.finished = True
            return MissionStep(
                ref, ph.name, self.index, t, True, "landing flown: on the ground", None, False
            )
        if hold:
            ref = TrajectoryPoint(p=ref.p, yaw=ref.yaw)
            self._over.clear()  # the safety supervisor's hold: its own rules apply
        err = math.dist(p_L, ref.p) if all(math.isfinite(c) for c in p_L) else math.inf
        if not hold and self._diverging(err, ph.tolerance_m, _closing(p_L, v_L, ref)):
            t_over = self._t_run - self._over[0][0]
            self.aborted = (
                f"{ph.name}: tracking error diverging ({self._over[0][1]:.3f} -> {err:.3f} m "
                f"over {t_over:.1f} s above tolerance {ph.tolerance_m} m)"
            )
            return MissionStep(ref, ph.name, self.index, t, False, event, self.aborted, ph.scored)
        if self.t_phase >= ph.duration_s:
            late = self.t_phase - ph.duration_s
            if ph.kind == "landing":
                self.finished = True
                return MissionStep(ref, ph.name, self.index, t, True, "landing flown", None, False)
            if err <= ph.end_tolerance_m:
                self.index += 1
                self.t_phase = 0.0
                event = f"{ph.name} done; start {self.phase.name}"
            elif late > ph.settle_timeout_s:
                self.aborted = (
                    f"{ph.name}: {err:.3f} m from its end point after {late:.1f} s "
                    f"(end tolerance {ph.end_tolerance_m} m)"
                )
                return MissionStep(ref, ph.name, self.index, t, False, event, self.aborted, False)
        return MissionStep(
            ref,
            ph.name,
            self.index,
            t,
            False,
            event,
            None,
            ph.scored and self.t_phase <= ph.duration_s,
        )
