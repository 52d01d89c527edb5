"""The cascade of ``offboard sim`` at its ticks: the position observer and law at the outer
ticks, the attitude observer, law and allocation at the inner ticks, each output held until
the loop's next tick; and what the run reports of them."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from offboard.core.controllers.base import Controller
from offboard.core.observers.base import Observer
from offboard.core.types import (
    ZERO3,
    AppliedInput,
    AttitudeCommand,
    Measurement,
    State,
    TrajectoryPoint,
    Vec3,
    Vec4,
)
from offboard.sim.plant import Plant
from offboard.sim.sim_log import log_tick

# Inner ticks with a commanded rotor force within this of 0 or f_max count as near saturation
# (``rotor_near_saturation_ticks``): about 15 % of the S500's hover force per rotor. Saturation
# itself is rare (a few ticks in 10^5 with good gains), so its count says little over one
# flight; the near count measures the same margin with 15-50 times the events (ch3 gust circle,
# Kinect: the thesis gains 48 near ticks to 1, tuned ones 146 to 6 and 418 to 30).
NEAR_SATURATION_N = 0.5

Mark = tuple[float, float, float, float, float]  # running sums of rotor forces, step count
ThrustTorque = Callable[[float, float, float, float], tuple[float, Vec3]]


def mean_input(
    thrust_torque: ThrustTorque,
    sums: Mark,
    last: Mark,
    u1: float,
    tau: Vec3,
    wr: float,
    believed: float,
) -> AppliedInput:
    """The mean input over the plant steps since the mark ``last`` (the exact integral an
    observer needs over its interval); at the first tick, the input in effect.

    ``believed`` = 1 / thrust_scale maps the airframe's forces back to what the controller
    believes it commanded (the same lag and saturation, the nominal motor curve): a motor-curve
    error must reach the observer as a disturbance, as it would in flight."""
    n = sums[4] - last[4]
    if n <= 0.0:
        return AppliedInput(u1 * believed, (tau[0] * believed, tau[1] * believed,
                                            tau[2] * believed), wr)
    k = believed / n
    mu, mt = thrust_torque(
        (sums[0] - last[0]) * k,
        (sums[1] - last[1]) * k,
        (sums[2] - last[2]) * k,
        (sums[3] - last[3]) * k,
    )
    return AppliedInput(mu, mt, wr)


class Cascade:
    """Both loops' state between ticks, and their records (``t_outer``, ``cmds``, the
    observers' ticks and estimates, the feasibility and saturation counts).

    Each observer is given the mean input over its own interval: the difference of the rotor
    forces' running sums (the loop's mark) since the observer's last tick."""

    def __init__(
        self,
        plant: Plant,
        ctl: Controller,
        observers: tuple[Observer, Observer],
        allocate: Callable[[float, Vec3], Vec4],
        refs: list[TrajectoryPoint],
        periods: tuple[float, float],
        thrust_scale: float,
        writer: Any,
        cmd0: AttitudeCommand,
    ) -> None:
        self.plant, self.ctl, self.allocate, self.refs = plant, ctl, allocate, refs
        self.obs_p, self.obs_a = observers
        self.dt_o, self.dt_i = periods
        self.thrust_scale, self.believed = thrust_scale, 1.0 / thrust_scale
        self.writer = writer
        self.cmd = cmd0  # held until the first outer tick
        self.f_cmd: Vec4 = plant.forces
        self.d_hat_p: Vec3 = ZERO3
        self.d_hat_a: Vec3 = ZERO3
        self.applied = AppliedInput(0.0)
        self.mark_p: Mark = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.mark_a: Mark = self.mark_p
        self.mark_p_prev: Mark | None = None  # the outer observer's previous mark
        self.i_ref = 0
        self.t_outer: list[float] = []
        self.cmds: list[AttitudeCommand] = []
        self.t_obs_a: list[float] = []
        self.dh_p: list[Vec3] = []
        self.dh_a: list[Vec3] = []
        self.infeasible = self.saturated = self.near_saturated = 0
        # the extremes of the rotor commands: their margin to [0, f_max] is derived at the end
        self.cmd_lo, self.cmd_hi = math.inf, -math.inf
        self.near_lo, self.near_hi = NEAR_SATURATION_N, plant.f_max - NEAR_SATURATION_N

    def tick(
        self, t: float, s: State, outer: bool, inner: bool, mark: Mark, d_p_true: Vec3
    ) -> Vec4:
        """The loops due at t, on the sensed state s; the rotor commands to hold."""
        u1, tau, wr = self.plant.wrench()
        meas = Measurement(t, s)
        if outer:
            # the mean input over the observer's interval (what it integrates)
            self.applied = mean_input(
                self.plant.thrust_torque, mark, self.mark_p, u1, tau, wr, self.believed
            )
            self.mark_p_prev, self.mark_p = self.mark_p, mark
            self._outer(t, s, meas, d_p_true)
        if inner:
            if not (outer and self.mark_a == self.mark_p_prev):
                self.applied = mean_input(
                    self.plant.thrust_torque, mark, self.mark_a, u1, tau, wr, self.believed
                )
            self.mark_a = mark
            self._inner(t, s, meas, wr)
        return self.f_cmd

    def _outer(self, t: float, s: State, meas: Measurement, d_p_true: Vec3) -> None:
        d_hat_p = self.d_hat_p = self.obs_p.update(self.dt_o, meas, self.applied)
        ref_k = self.refs[self.i_ref]
        cmd = self.cmd = self.ctl.position(self.dt_o, s, ref_k, d_hat_p)
        self.i_ref += 1
        if not cmd.feasible:
            self.infeasible += 1
        self.t_outer.append(t)
        self.cmds.append(cmd)
        self.dh_p.append(d_hat_p)
        if self.writer is not None:
            log_tick(self.writer, t, s, ref_k, cmd, d_hat_p, self.d_hat_a, self.plant, d_p_true)

    def _inner(self, t: float, s: State, meas: Measurement, wr: float) -> None:
        d_hat_a = self.d_hat_a = self.obs_a.update(self.dt_i, meas, self.applied)
        tau_cmd = self.ctl.attitude(self.dt_i, s, self.cmd, d_hat_a, wr)
        f_cmd = self.allocate(self.cmd.thrust_n, tau_cmd)
        k = self.thrust_scale
        if k != 1.0:
            f_cmd = (f_cmd[0] * k, f_cmd[1] * k, f_cmd[2] * k, f_cmd[3] * k)
        self.f_cmd = f_cmd
        f_lo = min(f_cmd)
        f_hi = max(f_cmd)
        if f_lo < self.cmd_lo:
            self.cmd_lo = f_lo
        if f_hi > self.cmd_hi:
            self.cmd_hi = f_hi
        if f_lo < self.near_lo or f_hi > self.near_hi:
            self.near_saturated += 1
            if f_lo < 0.0 or f_hi > self.plant.f_max:
                self.saturated += 1
        self.t_obs_a.append(t)
        self.dh_a.append(d_hat_a)

    def margin(self) -> float:
        """The rotor commands' least distance to [0, f_max] (inf without an inner tick)."""
        return min(self.cmd_lo, self.plant.f_max - self.cmd_hi)
