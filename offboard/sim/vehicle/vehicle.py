"""The simulated PX4 vehicle, without its radio: airframe (``offboard.sim.plant``), sensors,
estimator, commander, position and attitude control, disturbances and fault injection.

Time advances in inner-loop ticks (``step``); every tick runs ``plant_per_inner`` RK4 plant steps.
Lab frame (ENU, FLU) inside. What it takes from outside is checked in ``inputs`` (commands,
set-points, vision: decoded from MAVLink by ``offboard.sim.vehicle.mavlink``), failure injection
is ``failures``, each flight mode's set-point is ``modes``, its configuration ``config``.
"""

from __future__ import annotations

import math
import random
from dataclasses import replace
from typing import Any

import numpy as np

from offboard.core import frames, model
from offboard.core.geo import PX4_SITL_ORIGIN, GeoOrigin
from offboard.core.px4_mission import Mission
from offboard.core.types import ZERO3, State, Vec3, Vec4, VehicleParams
from offboard.io.px4 import EV_CTRL_HPOS, EV_CTRL_VPOS, LandedState, MavResult, Px4Mode
from offboard.sim.plant import Plant
from offboard.sim.vehicle import inputs, modes
from offboard.sim.vehicle.commander import Commander, Health
from offboard.sim.vehicle.config import (
    EV_FRESH_S,
    Counters,
    Faults,
    ImuSample,
    VehicleConfig,
)
from offboard.sim.vehicle.estimator import EvEstimator
from offboard.sim.vehicle.inner import InnerLoop, InnerSetpoint
from offboard.sim.vehicle.params import ParamStore
from offboard.sim.vehicle.position import PositionSetpoint, Px4PositionControl
from offboard.sim.vehicle.targets import AttitudeTarget, PositionTarget, VisionSample

__all__ = ["Counters", "Faults", "ImuSample", "SimVehicle", "VehicleConfig"]


class SimVehicle:
    """One simulated PX4 vehicle. Methods named after MAVLink messages take NED/FRD values."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.vp = cfg.params
        self.params = ParamStore(
            cfg.param_file,
            cfg.param_overrides,
            {"PWM_MAIN_MIN1": self.vp.motor.pwm_min_us, "PWM_MAIN_MAX1": self.vp.motor.pwm_max_us},
        )
        self.rng = random.Random(cfg.seed)
        self._np_rng = np.random.default_rng(cfg.seed)
        self._thrust_key: tuple[float, float] = (math.nan, math.nan)
        self._thrust_vp = cfg.params
        self._pool: list[float] = []
        self._pool_i = 0
        self.plant = Plant(self.vp)
        self.inner = InnerLoop(
            self.vp,
            cfg.inner_rate_hz,
            cfg.inner,
            smc_gains=cfg.gains,
            attitude=cfg.attitude(self.vp) if cfg.attitude is not None else None,
        )
        self.pos_ctl = Px4PositionControl(self.vp)
        self.dt = 1.0 / cfg.inner_rate_hz
        self.plant_per_inner = max(1, int(round(cfg.plant_rate_hz / cfg.inner_rate_hz)))
        self.h = self.dt / self.plant_per_inner
        self.commander = Commander(self.params)
        self.est = EvEstimator()
        self.counters = Counters()
        self.faults = cfg.faults
        self.t = 0.0
        self.ticks = 0
        self.gps_origin_set = False
        self.geo_origin: GeoOrigin | None = None  # from SET_GPS_GLOBAL_ORIGIN
        self.mission = Mission()
        self.vision_failed = False  # failure injection: SENSOR_VIO OFF
        self.home_p_L: Vec3 = cfg.start_p_L
        self.hold_p_L: Vec3 = cfg.start_p_L
        self.hold_yaw_L = cfg.start_yaw_L
        self.takeoff_alt_m = 2.5
        # latest offboard set-points (lab frame), with their kind
        self.offboard_kind = "none"  # "attitude" | "rates" | "position"
        self.att_sp = InnerSetpoint(None, ZERO3, 0.0)
        self.pos_sp = PositionSetpoint()
        self.applied_sp = InnerSetpoint(None, ZERO3, 0.0)
        self._dist_t0 = 0.0
        self._dist_block: list[tuple[float, ...]] = []
        self.ev_last_t = -math.inf
        self.battery_used_mah = 0.0
        self.imu = ImuSample(0.0, (0.0, 0.0, -self.vp.gravity_m_s2), ZERO3)
        self._accel_L: Vec3 = ZERO3
        self.meas_state = State()
        self._meas_omega: Vec3 = ZERO3
        self._gt_noisy: tuple[Vec3, Vec3] = (cfg.start_p_L, ZERO3)
        self._est_err: Any = None
        if cfg.estimate_error is not None:
            from offboard.sim.vehicle.ekf_like import EkfLikeError

            self._est_err = EkfLikeError(cfg.estimate_error, cfg.seed)
        bind = getattr(cfg.disturbance, "bind", None)
        if bind is not None:
            bind(self)  # a state-dependent disturbance (a profile's drag) reads the plant
        self.reset()

    # --- setup ----------------------------------------------------------------------------------

    def reset(self) -> None:
        s = State(p_L=self.cfg.start_p_L, euler=(0.0, 0.0, self.cfg.start_yaw_L))
        self.plant.reset(s)
        self.plant.efficiency = self.faults.motor_efficiency
        self.inner.reset()
        self.pos_ctl.reset()
        self.est.reset(0.0, self.cfg.start_p_L)
        self._sense()

    def set_faults(self, faults: Faults) -> None:
        self.faults = faults
        self.plant.efficiency = faults.motor_efficiency

    def _gauss(self, mu: float, sigma: float) -> float:
        """N(mu, sigma^2) from a pre-drawn pool of standard normals (random.gauss costs a
        fifth of the vehicle's CPU at 15 draws per tick)."""
        i = self._pool_i
        if i >= len(self._pool):
            self._pool = self._np_rng.standard_normal(4096).tolist()
            i = 0
        self._pool_i = i + 1
        return mu + sigma * self._pool[i]

    @property
    def thrust_params(self) -> VehicleParams:
        """The vehicle with PWM_MAIN_MIN1/MAX1 as its PWM range: the normalised thrust of
        SET_ATTITUDE_TARGET maps through the motor curve over that range (DESIGN 5)."""
        lo, hi = self.params.get("PWM_MAIN_MIN1"), self.params.get("PWM_MAIN_MAX1")
        key = (lo, hi)
        if key != self._thrust_key:
            m = self.vp.motor
            if not lo < hi:
                lo, hi = m.pwm_min_us, m.pwm_max_us
            self._thrust_vp = replace(self.vp, motor=replace(m, pwm_min_us=lo, pwm_max_us=hi))
            self._thrust_key = key
        return self._thrust_vp

    # --- what the vehicle knows -----------------------------------------------------------------

    @property
    def true_state(self) -> State:
        return self.plant.state

    @property
    def ev_enabled(self) -> bool:
        return (self.params.get_int("EKF2_EV_CTRL") & (EV_CTRL_HPOS | EV_CTRL_VPOS)) != 0

    def health(self) -> Health:
        pos = self.offboard_kind == "position"
        mission = self.mission.valid
        if not self.ev_enabled:
            return Health(True, True, False, pos, mission)
        local = self.t - self.ev_last_t < EV_FRESH_S and self.est.initialised
        return Health(local, local and self.gps_origin_set, False, pos, mission)

    def position_estimate_L(self) -> tuple[Vec3, Vec3]:
        """The vehicle's own position and velocity (lab frame), as of the last tick."""
        if self.ev_enabled:
            return self.est.estimate()
        return self._gt_noisy

    def _ground_truth_noisy(self) -> tuple[Vec3, Vec3]:
        """Ground truth with noise (what PX4 SIH reports without external vision)."""
        x = self.plant.x
        g = self._gauss
        sp, sv = self.cfg.pos_sigma_m, self.cfg.vel_sigma_m_s
        if self._est_err is not None:  # a profile's EKF-like drift instead of white noise
            e, ev = self._est_err.step(self.dt, self.commander.armed)
            return (
                (x[0] + e[0] + g(0, sp), x[1] + e[1] + g(0, sp), x[2] + e[2] + g(0, sp)),
                (x[3] + ev[0] + g(0, sv), x[4] + ev[1] + g(0, sv), x[5] + ev[2] + g(0, sv)),
            )
        return (
            (x[0] + g(0, sp), x[1] + g(0, sp), x[2] + g(0, sp)),
            (x[3] + g(0, sv), x[4] + g(0, sv), x[5] + g(0, sv)),
        )

    def attitude_estimate(self) -> tuple[Vec3, Vec3]:
        """(euler lab, body rates FLU) as the vehicle's AHRS/gyro sees them."""
        return self.meas_state.euler, self._meas_omega

    @property
    def mode(self) -> Px4Mode:
        return self.commander.mode

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def landed_state(self) -> LandedState:
        return self.commander.landed_state()

    def drain_messages(self) -> list[tuple[int, str]]:
        m = self.commander.messages
        self.commander.messages = []
        return m

    def say(self, severity: int, text: str) -> None:
        self.commander.say(severity, text)

    def battery(self) -> tuple[float, float, int]:
        """(voltage V, current A, remaining %)."""
        frac = max(0.0, 1.0 - self.battery_used_mah / self.cfg.battery_capacity_mah)
        v_cell = 3.5 + 0.7 * frac
        current = self._current_a()
        v = self.cfg.battery_cells * v_cell - 0.01 * current
        return v, current, int(round(100 * frac))

    def _current_a(self) -> float:
        if not self.armed:
            return 0.3
        f = self.plant.forces
        return 0.5 + 1.6 * sum(math.sqrt(max(fi, 0.0)) ** 3 for fi in f)

    # --- inputs (``offboard.sim.vehicle.inputs``) -------------------------------------------------

    def command(self, cmd: int, p: tuple[float, ...]) -> MavResult:
        """COMMAND_LONG / COMMAND_INT (params 1-7; for COMMAND_INT x, y as given and z = p[6])."""
        return inputs.command(self, cmd, p)

    def set_attitude_target(self, sp: AttitudeTarget) -> str | None:
        """SET_ATTITUDE_TARGET, decoded. Returns None when taken, else why it was rejected."""
        return inputs.set_attitude_target(self, sp)

    def set_position_target(self, sp: PositionTarget) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED, decoded (NaN: ignored). None when taken."""
        return inputs.set_position_target(self, sp)

    def vision(self, sample: VisionSample) -> str | None:
        """VISION_POSITION_ESTIMATE / ODOMETRY, decoded. None when fused (or ignored)."""
        return inputs.vision(self, sample)

    def home_amsl_m(self) -> float:
        return 0.0

    @property
    def gps_present(self) -> bool:
        """PX4 SITL's GPS (the default); the indoor vehicle (external vision fused) has none."""
        return not self.ev_enabled

    def origin(self) -> GeoOrigin | None:
        """Where local NED is on the globe: the GPS's (PX4 SITL's home), or the one set."""
        if self.gps_present:
            return PX4_SITL_ORIGIN
        return self.geo_origin if self.gps_origin_set else None

    def set_gps_origin(self, origin: GeoOrigin | None = None) -> None:
        self.gps_origin_set = True
        self.geo_origin = origin or PX4_SITL_ORIGIN
        self.say(6, "GPS origin set")

    # --- simulation -----------------------------------------------------------------------------

    def _disturbance(self, k: int) -> tuple[Vec3, Vec3]:
        """Disturbance at plant half-step index k (since the block start)."""
        d = self._dist_block[k]
        return (d[0], d[1], d[2]), (d[3], d[4], d[5])

    def _refresh_disturbance(self) -> None:
        dist = self.cfg.disturbance
        if dist is None:
            return
        n = 2 * self.plant_per_inner
        ts = self.t + np.arange(n + 1) * (0.5 * self.h)
        self._dist_block = [tuple(r) for r in np.asarray(dist.sample(ts)).tolist()]

    def _sense(self) -> None:
        """IMU, AHRS and gyro as the vehicle's controllers see them."""
        x = self.plant.x
        g = self._gauss
        sa = self.cfg.att_sigma_rad
        euler = (x[6] + g(0, sa), x[7] + g(0, sa), x[8] + g(0, sa))
        omega_true = model.body_rates((x[6], x[7], x[8]), (x[9], x[10], x[11]))
        gb = self.cfg.gyro_bias_rad_s
        fb = self.faults.gyro_bias_rad_s
        sg = self.cfg.gyro_sigma_rad_s
        s = self.cfg.accel_sigma_m_s2
        sa3: Vec3 = (s, s, s)
        sg3: Vec3 = (sg, sg, sg)
        if self.cfg.imu_noise is not None:  # per FRD axis; the magnitudes are the same in FLU
            sa3, sg3 = self.cfg.imu_noise.sigmas(self.commander.armed)
        omega = (
            omega_true[0] + gb[0] + fb[0] + g(0, sg3[0]),
            omega_true[1] + gb[1] + fb[1] + g(0, sg3[1]),
            omega_true[2] + gb[2] + fb[2] + g(0, sg3[2]),
        )
        self.meas_state = State(
            (x[0], x[1], x[2]), (x[3], x[4], x[5]), euler, model.euler_rates_from_body(euler, omega)
        )
        self._meas_omega = omega
        # specific force in the body frame: R^T (a + g e_z)
        a = self._accel_L
        R = frames.rotation_from_euler((x[6], x[7], x[8]))
        gz = self.vp.gravity_m_s2
        f_L = (a[0], a[1], a[2] + gz)
        f_B = frames.apply(frames.transpose(R), f_L)
        ab = self.cfg.accel_bias_m_s2
        af = self.faults.accel_bias_m_s2
        f_meas = (
            f_B[0] + ab[0] + af[0] + g(0, sa3[0]),
            f_B[1] + ab[1] + af[1] + g(0, sa3[1]),
            f_B[2] + ab[2] + af[2] + g(0, sa3[2]),
        )
        self.imu = ImuSample(self.t, frames.flu_to_frd(f_meas), frames.flu_to_frd(omega))
        self._gt_noisy = self._ground_truth_noisy()
        if self.ev_enabled:
            # estimator input: measured specific force rotated to the lab (estimated attitude)
            Rm = frames.rotation_from_euler(euler)
            fL = frames.apply(Rm, f_meas)
            self.est.predict(self.t, (fL[0], fL[1], fL[2] - gz))
        else:  # keep the filter at the truth, ready for EKF2_EV_CTRL to be switched on
            p, v = self._gt_noisy
            self.est.t = self.t
            self.est.x = [(p[i], v[i], 0.01, 0.0, 0.01) for i in range(3)]

    def _on_ground(self) -> bool:
        x = self.plant.x
        if not self.armed:
            return x[2] <= 0.05
        u1 = self.inner.thrust_n
        return x[2] <= 0.02 and abs(x[5]) < 0.3 and u1 < 1.02 * self.vp.hover_thrust_n

    def step(self) -> None:
        """Advance by one inner-loop period."""
        c = self.commander
        n_modes = c.mode_changes
        c.update(self.t, self._on_ground(), self.health())
        if c.mode_changes != n_modes:  # a failsafe switched: hold or land where it is now
            modes.enter_mode(self)
        sp = modes.setpoint(self)
        if sp is None:
            f_cmd: Vec4 = (0.0, 0.0, 0.0, 0.0)
            self.inner.reset()
            self.applied_sp = InnerSetpoint(None, ZERO3, 0.0)
        else:
            self.applied_sp = sp
            u1, tau, wr = self.plant.wrench()
            f_cmd = self.inner.step(
                sp, self.meas_state, self._meas_omega, wr, c.landed, (u1, tau)
            )
        self._refresh_disturbance()
        # a resting vehicle is held by friction: disturbances act once it is off the floor
        airborne = self.plant.x[2] > 0.005 or not c.landed
        h = self.h
        for k in range(self.plant_per_inner):
            if self._dist_block and airborne:
                dp, de = self._disturbance(2 * k)
                dpm, dem = self._disturbance(2 * k + 1)
                dpe, dee = self._disturbance(2 * k + 2)
                self.plant.step(h, f_cmd, dp, de, dpm, dem, dpe, dee)
            else:
                self.plant.step(h, f_cmd)
        self.t += self.dt
        self.ticks += 1
        x = self.plant.x
        if not all(math.isfinite(v) for v in x):  # never happens; never crash the loop if it does
            self.say(0, "Simulation diverged: reset on the ground")
            self.commander.armed = False
            self.reset()
        # the accelerometer feels the disturbance force too (a gust pushes the airframe)
        d_end = self._disturbance(2 * self.plant_per_inner)[0] if self._dist_block else ZERO3
        self._accel_L = self.plant.accel(d_end)
        self._sense()
        self.battery_used_mah += self._current_a() * self.dt / 3.6
