"""PX4-style position control (``mc_pos_control`` / ``PositionControl``) for the simulated
vehicle: P position -> velocity set-point (+ feed-forward, limited by MPC_XY_VEL_MAX and
MPC_Z_VEL_MAX_UP/DN) -> PID velocity -> acceleration (+ feed-forward) -> thrust vector with the
tilt limit MPC_TILTMAX_AIR -> attitude set-point + collective thrust. NaN means "not set", as in
PX4. Lab frame (z up) inside: the MAVLink side converts NED set-points first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.core.types import Vec3, Vec4, VehicleParams
from offboard.sim.vehicle.inner import quat_between, quat_mul

NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """Lab-frame set-point; NaN components are not controlled (PX4 convention)."""

    p: Vec3 = NAN3
    v: Vec3 = NAN3
    a: Vec3 = NAN3
    yaw: float = math.nan  # lab yaw (rad)
    yaw_rate: float = math.nan


@dataclass(frozen=True, slots=True)
class PositionGains:
    """PX4 v1.16 defaults: MPC_XY_P, MPC_Z_P, MPC_XY_VEL_{P,I,D}_ACC, MPC_Z_VEL_{P,I,D}_ACC."""

    pos_p: Vec3 = (0.95, 0.95, 1.0)
    vel_p: Vec3 = (1.8, 1.8, 4.0)
    vel_i: Vec3 = (0.4, 0.4, 2.0)
    vel_d: Vec3 = (0.2, 0.2, 0.0)
    vel_i_limit: float = 4.0  # m/s^2


class Px4PositionControl:
    """Runs at ``rate_hz`` (PX4's ``mc_pos_control`` runs on each local-position estimate, about
    100 Hz) and holds its output between runs, whatever the inner loop's rate. The D term acts on
    the measured acceleration (the velocity's derivative, low-passed at ``vel_dot_lp_hz``), as
    PX4's ``PositionControl`` does, not on the error's derivative: differencing the noisy
    velocity at the inner loop's 500-1000 Hz fed the attitude loop tilt noise that the thesis'
    SMC inner loop tracked until it lost the vehicle under the chapter-3 gust."""

    def __init__(
        self,
        params: VehicleParams,
        gains: PositionGains | None = None,
        rate_hz: float = 100.0,
        vel_dot_lp_hz: float = 5.0,
    ) -> None:
        if not rate_hz > 0.0 or not vel_dot_lp_hz > 0.0:
            raise ValueError(f"rate_hz, vel_dot_lp_hz: must be > 0, got {rate_hz}, {vel_dot_lp_hz}")
        self.params = params
        self.g = gains or PositionGains()
        self.period_s = 1.0 / rate_hz
        self.vel_dot_lp_hz = vel_dot_lp_hz
        self.xy_vel_max = 12.0
        self.z_vel_max_up = 3.0
        self.z_vel_max_dn = 1.5
        self.tilt_max = math.radians(45.0)
        self.reset()

    def reset(self) -> None:
        self._i = [0.0, 0.0, 0.0]
        self._v_prev: Vec3 | None = None
        self._vel_dot = [0.0, 0.0, 0.0]
        self._since_s = math.inf  # time since the last run: the first call runs
        self._out: tuple[Vec4, float, float] | None = None

    def update(
        self, dt: float, p: Vec3, v: Vec3, yaw: float, sp: PositionSetpoint
    ) -> tuple[Vec4, float, float]:
        """-> (q_sp lab/FLU, thrust U1 in N, yaw-rate feed-forward rad/s); ``dt`` is the
        caller's period: the controller runs when ``period_s`` has passed since its last run."""
        self._since_s += dt
        if self._out is not None and self._since_s < self.period_s - 1e-9:
            return self._out
        step = self.period_s if not math.isfinite(self._since_s) else self._since_s
        self._since_s = 0.0
        self._out = self._run(step, p, v, yaw, sp)
        return self._out

    def _run(
        self, dt: float, p: Vec3, v: Vec3, yaw: float, sp: PositionSetpoint
    ) -> tuple[Vec4, float, float]:
        g = self.g
        vel_sp = [0.0, 0.0, 0.0]
        for i in range(3):
            vi = 0.0
            if math.isfinite(sp.p[i]):
                vi += g.pos_p[i] * (sp.p[i] - p[i])
            if math.isfinite(sp.v[i]):
                vi += sp.v[i]
            vel_sp[i] = vi
        # velocity limits (PX4: horizontal norm, vertical up/down)
        h = math.hypot(vel_sp[0], vel_sp[1])
        if h > self.xy_vel_max:
            vel_sp[0] *= self.xy_vel_max / h
            vel_sp[1] *= self.xy_vel_max / h
        vel_sp[2] = max(-self.z_vel_max_dn, min(self.z_vel_max_up, vel_sp[2]))
        e = [vel_sp[i] - v[i] for i in range(3)]
        prev = self._v_prev if self._v_prev is not None else v
        a_lp = 1.0 - math.exp(-2.0 * math.pi * self.vel_dot_lp_hz * dt)
        acc = [0.0, 0.0, 0.0]
        lim = g.vel_i_limit
        for i in range(3):
            self._i[i] = max(-lim, min(lim, self._i[i] + g.vel_i[i] * e[i] * dt))
            raw = (v[i] - prev[i]) / dt if dt > 0.0 else 0.0
            self._vel_dot[i] += a_lp * (raw - self._vel_dot[i])
            acc[i] = g.vel_p[i] * e[i] + self._i[i] - g.vel_d[i] * self._vel_dot[i]
            if math.isfinite(sp.a[i]):
                acc[i] += sp.a[i]
        self._v_prev = v
        gz = self.params.gravity_m_s2
        fz = acc[2] + gz
        fz = max(fz, 0.1 * gz)  # never ask for a downward thrust
        fx, fy = acc[0], acc[1]
        # tilt limit
        hmax = fz * math.tan(self.tilt_max)
        hn = math.hypot(fx, fy)
        if hn > hmax:
            fx *= hmax / hn
            fy *= hmax / hn
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        body_z = (fx / n, fy / n, fz / n)
        thrust = self.params.mass_kg * n
        yaw_sp = sp.yaw if math.isfinite(sp.yaw) else yaw
        q_yaw = (math.cos(0.5 * yaw_sp), 0.0, 0.0, math.sin(0.5 * yaw_sp))
        q_sp = quat_mul(quat_between((0.0, 0.0, 1.0), body_z), q_yaw)
        yaw_ff = sp.yaw_rate if math.isfinite(sp.yaw_rate) else 0.0
        return q_sp, thrust, yaw_ff
