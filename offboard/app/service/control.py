"""One control step, deterministic: estimate + reference -> observer -> position law -> limits ->
the setpoint PX4 gets. The service runs it every tick; ``offboard replay`` runs the very same
code on a flight log's recorded inputs and must reproduce every output bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from offboard.core import frames
from offboard.core.controllers import make_controller
from offboard.core.gains import Gains
from offboard.core.model import thrust_norm_from_force
from offboard.core.observers import make_observer
from offboard.core.safety import LimitedCommand, SafetyLimits, limit_command
from offboard.core.types import (
    AppliedInput,
    AttitudeCommand,
    Measurement,
    State,
    TrajectoryPoint,
    Vec3,
    Vec4,
    VehicleParams,
)


@dataclass(frozen=True, slots=True)
class TickOutput:
    raw: AttitudeCommand  # the position law's output
    limited: LimitedCommand  # after tilt/thrust/NaN limits: what is sent
    d_hat_p: Vec3
    q_ned_frd: Vec4
    thrust_norm: float


class ControlCore:
    """Observer + position law + limits for one flight. ``reset`` at the start of a flight."""

    def __init__(
        self,
        params: VehicleParams,
        controller: str,
        observer: str,
        gains: Gains,
        limits: SafetyLimits,
    ) -> None:
        self.params = params
        self.gains = gains
        self.limits = limits
        self.controller_name = controller
        self.observer_name = observer
        self.ctl = make_controller(controller, params, gains.controller)
        self.obs = make_observer(observer, params, gains.observer, "position")
        self.last_thrust_n = params.hover_thrust_n
        self.last_d_hat: Vec3 = (0.0, 0.0, 0.0)
        self.steps = 0

    def reset(self, thrust_n: float | None = None) -> None:
        self.ctl.reset()
        self.obs.reset(self.gains.observer.d0)
        self.last_thrust_n = self.params.hover_thrust_n if thrust_n is None else thrust_n
        self.last_d_hat = (0.0, 0.0, 0.0)
        self.steps = 0

    def _resume(self, t: float, state: State) -> bool:
        """After a gap (the process stalled): the observer goes on from its last estimate at the
        present state (one without ``resume`` starts again from d0); nothing is integrated
        across the gap. True if it resumed (the estimate is then held for this tick)."""
        resume = getattr(self.obs, "resume", None)
        d = self.last_d_hat
        if resume is not None and all(math.isfinite(c) for c in d):
            resume(Measurement(t, state), d)
            return True
        self.obs.reset(self.gains.observer.d0)
        return False

    def step(
        self, t: float, dt: float, state: State, ref: TrajectoryPoint, gap: bool = False
    ) -> TickOutput:
        """One tick at time t (s) with period dt (s); ``gap``: ticks were missed before this one
        (dt is then one period: nothing integrates across the gap). Never raises on bad
        numbers: a non-finite command becomes level hover at the reference yaw
        (``core.safety.limit_command``)."""
        p = self.params
        try:
            if gap and self._resume(t, state):
                # held, not updated: an update from a resumed state sees no change of velocity,
                # so d_hat would relax towards minus the known acceleration at rate L and, tick
                # after tick of a settle, integrate the position law's own feedback
                d_hat = self.last_d_hat
            else:
                d_hat = self.obs.update(dt, Measurement(t, state), AppliedInput(self.last_thrust_n))
            raw = self.ctl.position(dt, state, ref, d_hat)
        except (ArithmeticError, ValueError):
            nan = float("nan")
            d_hat = (nan, nan, nan)
            raw = AttitudeCommand((nan, nan, nan), nan, nan, feasible=False)
        lim = limit_command(raw, self.limits, p.mass_kg, p.gravity_m_s2, ref.yaw)
        cmd = lim.cmd
        q = frames.quat_lab_to_ned(frames.quat_from_euler(cmd.euler_r))
        self.last_thrust_n = cmd.thrust_n
        self.last_d_hat = d_hat
        self.steps += 1
        return TickOutput(raw, lim, d_hat, q, thrust_norm_from_force(p, cmd.thrust_n))


def idle_setpoint(yaw_L: float) -> tuple[Vec4, float]:
    """Level attitude at zero thrust: what is streamed on the ground before take-off and after
    touchdown (PX4 needs the stream to accept OFFBOARD; zero thrust keeps the motors idle)."""
    return frames.quat_lab_to_ned(frames.quat_from_euler((0.0, 0.0, yaw_L))), 0.0


def state_record(s: State) -> dict[str, Any]:
    return {"p_L": s.p_L, "v_L": s.v_L, "euler": s.euler, "euler_rate": s.euler_rate}


def ref_record(r: TrajectoryPoint) -> dict[str, Any]:
    return {
        "p": r.p,
        "v": r.v,
        "a": r.a,
        "yaw": r.yaw,
        "yaw_rate": r.yaw_rate,
        "yaw_acc": r.yaw_acc,
    }


def cmd_record(c: AttitudeCommand) -> dict[str, Any]:
    return {"euler_r": c.euler_r, "thrust_n": c.thrust_n, "u_zd": c.u_zd, "feasible": c.feasible}


def _v3(x: Any) -> Vec3:
    def f(v: Any) -> float:
        if v is None:
            return float("nan")
        return float(v)

    return (f(x[0]), f(x[1]), f(x[2]))


def state_from_record(d: dict[str, Any]) -> State:
    return State(_v3(d["p_L"]), _v3(d["v_L"]), _v3(d["euler"]), _v3(d["euler_rate"]))


def ref_from_record(d: dict[str, Any]) -> TrajectoryPoint:
    p, v, a = (_v3(d[k]) for k in ("p", "v", "a"))
    return TrajectoryPoint(p, v, a, float(d["yaw"]), float(d["yaw_rate"]), float(d["yaw_acc"]))
