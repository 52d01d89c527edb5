"""The simulated airframe: RK4 on the full rigid body (docs/design/model.md) with motor lag, rotor
saturation and ground contact. Shared by ``offboard sim`` and the simulated PX4 vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from offboard.core import model
from offboard.core.model import State12
from offboard.core.types import ZERO3, State, Vec3, Vec4, VehicleParams


def state12(s: State) -> State12:
    return (*s.p_L, *s.v_L, *s.euler, *s.euler_rate)


def state_of(x: State12) -> State:
    return State((x[0], x[1], x[2]), (x[3], x[4], x[5]), (x[6], x[7], x[8]), (x[9], x[10], x[11]))


@dataclass(slots=True)
class Plant:
    """One airframe. ``step`` advances by dt with rotor-force commands held (zero-order hold).

    Rotor forces follow their commands through a first-order lag (exact exponential per step,
    evaluated at the RK4 stages), clamped to [0, f_max]. The floor is z = 0: a vehicle resting
    on it cannot sink and takes off once its thrust exceeds its weight.
    """

    params: VehicleParams
    x: State12 = (0.0,) * 12
    forces: Vec4 = (0.0, 0.0, 0.0, 0.0)
    t: float = 0.0
    motor_lag: bool = True
    ground: bool = True
    efficiency: Vec4 = (1.0, 1.0, 1.0, 1.0)  # fault injection: per-motor efficiency
    f_max: float = field(init=False)
    _decay_cache: tuple[float, float, float] = (0.0, 1.0, 1.0)
    _wrench_cache: tuple[Vec4, tuple[float, Vec3, float]] | None = None
    mean_forces: Vec4 = (0.0, 0.0, 0.0, 0.0)

    _mix: tuple[Vec4, Vec4, Vec4, Vec4] = field(init=False)
    _inv_b: float = field(init=False)
    _consts: model.Constants = field(init=False)

    def __post_init__(self) -> None:
        self.f_max = model.max_rotor_force(self.params)
        self._mix = model.mixer(self.params)
        self._inv_b = 1.0 / self.params.thrust_factor
        self._consts = model.constants(self.params)

    def reset(self, state: State, t: float = 0.0, hover: bool = False) -> None:
        self.x = state12(state)
        self.t = t
        f = self.params.hover_thrust_n / 4.0 if hover else 0.0
        self.forces = (f, f, f, f)
        self.mean_forces = self.forces

    @property
    def state(self) -> State:
        return state_of(self.x)

    def wrench(self, forces: Vec4 | None = None) -> tuple[float, Vec3, float]:
        """(U1, torque_b, omega_r) produced by the current (or given) rotor forces."""
        if forces is None:
            c = self._wrench_cache
            if c is not None and c[0] is self.forces:
                return c[1]
            forces = self.forces
        return self._wrench4(forces[0], forces[1], forces[2], forces[3])

    def thrust_torque(self, a: float, b: float, c: float, d: float) -> tuple[float, Vec3]:
        """(U1, torque_b) of the rotor forces (a, b, c, d): :meth:`wrench` without omega_r."""
        u1, tau, _ = self._wrench4(a, b, c, d)
        return u1, tau

    def _wrench4(self, a: float, b: float, c: float, d: float) -> tuple[float, Vec3, float]:
        """(U1, torque_b, omega_r) of the rotor forces (a, b, c, d): the mixer on the forces
        scaled by the motors' efficiency, omega_r from w_i = sqrt(f_i / b)."""
        e = self.efficiency
        f0, f1, f2, f3 = a * e[0], b * e[1], c * e[2], d * e[3]
        r1, r2, r3 = self._mix[1], self._mix[2], self._mix[3]
        inv_b = self._inv_b
        sqrt = math.sqrt
        return (
            f0 + f1 + f2 + f3,
            (
                r1[0] * f0 + r1[1] * f1 + r1[2] * f2 + r1[3] * f3,
                r2[0] * f0 + r2[1] * f1 + r2[2] * f2 + r2[3] * f3,
                r3[0] * f0 + r3[1] * f1 + r3[2] * f2 + r3[3] * f3,
            ),
            sqrt((a if a > 0.0 else 0.0) * inv_b)
            - sqrt((b if b > 0.0 else 0.0) * inv_b)
            + sqrt((c if c > 0.0 else 0.0) * inv_b)
            - sqrt((d if d > 0.0 else 0.0) * inv_b),
        )

    def accel(self, d_p: Vec3 = ZERO3) -> Vec3:
        """Current translational acceleration (L), for the IMU model."""
        u1, tau, wr = self.wrench()
        dx = model.derivative_c(self._consts, self.x, u1, tau, wr, d_p, ZERO3)
        if self.ground and self.x[2] <= 0.0 and dx[5] < 0.0:
            return (0.0, 0.0, 0.0)
        return (dx[3], dx[4], dx[5])

    def _decays(self, dt: float) -> tuple[float, float]:
        c = self._decay_cache
        if c[0] != dt:
            tau = self.params.motor_time_constant_s
            if not self.motor_lag or tau <= 0.0:
                self._decay_cache = (dt, 0.0, 0.0)
            else:
                self._decay_cache = (dt, math.exp(-0.5 * dt / tau), math.exp(-dt / tau))
        return self._decay_cache[1], self._decay_cache[2]

    def step(
        self,
        dt: float,
        f_cmd: Vec4,
        d_p: Vec3 = ZERO3,
        d_euler: Vec3 = ZERO3,
        d_p_mid: Vec3 | None = None,
        d_euler_mid: Vec3 | None = None,
        d_p_end: Vec3 | None = None,
        d_euler_end: Vec3 | None = None,
    ) -> None:
        """Advance by dt. Disturbances at t, t + dt/2 and t + dt may be given for RK4 accuracy."""
        fm = self.f_max
        a, b, c, d = f_cmd
        f_sat: Vec4 = (
            0.0 if a < 0.0 else fm if a > fm else a,
            0.0 if b < 0.0 else fm if b > fm else b,
            0.0 if c < 0.0 else fm if c > fm else c,
            0.0 if d < 0.0 else fm if d > fm else d,
        )
        dc = self._decay_cache
        dec_half, dec_full = (dc[1], dc[2]) if dc[0] == dt else self._decays(dt)
        f0 = self.forces
        # exact first-order motor lag to the stage times t + dt/2 and t + dt
        f_mid = model.motor_lag_step(f0, f_sat, dec_half)
        f_end = model.motor_lag_step(f0, f_sat, dec_full)
        dpm = d_p if d_p_mid is None else d_p_mid
        dem = d_euler if d_euler_mid is None else d_euler_mid
        w_start = self._wrench_cache
        u0, t0, w0 = self.wrench(f0) if w_start is None or w_start[0] is not f0 else w_start[1]
        um, tm, wm = self._wrench4(*f_mid)
        ue, te, we = self._wrench4(*f_end)
        self._wrench_cache = (f_end, (ue, te, we))
        xn = model.rk4_step(
            self._consts,
            self.x,
            dt,
            (u0, t0[0], t0[1], t0[2], w0, d_p, d_euler),
            (um, tm[0], tm[1], tm[2], wm, dpm, dem),
            (ue, te[0], te[1], te[2], we, dpm if d_p_end is None else d_p_end,
             dem if d_euler_end is None else d_euler_end),
        )
        self.x = _on_floor(xn) if self.ground and xn[2] <= 0.0 else xn
        self.forces = f_end
        # mean rotor forces over the step (Simpson on the exponential lag: exact to ~1e-7)
        self.mean_forces = (
            (f0[0] + 4.0 * f_mid[0] + f_end[0]) / 6.0,
            (f0[1] + 4.0 * f_mid[1] + f_end[1]) / 6.0,
            (f0[2] + 4.0 * f_mid[2] + f_end[2]) / 6.0,
            (f0[3] + 4.0 * f_mid[3] + f_end[3]) / 6.0,
        )
        self.t += dt


def _on_floor(x: State12) -> State12:
    """Floor contact: no penetration, no sliding, no tipping while resting."""
    xl = list(x)
    xl[2] = 0.0
    if xl[5] < 0.0:
        xl[3] = xl[4] = xl[5] = 0.0
        xl[6] = xl[7] = 0.0
        xl[9] = xl[10] = xl[11] = 0.0
    return tuple(xl)
