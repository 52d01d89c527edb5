"""The simulated PX4 vehicle, without its radio: airframe (``offboard.sim.plant``), sensors,
estimator, commander, position and attitude control, disturbances and fault injection.

Time advances in inner-loop ticks (``step``); every tick runs ``plant_per_inner`` RK4 plant steps.
Lab frame (ENU, FLU) inside; the MAVLink endpoint converts with ``offboard.core.frames`` only.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from offboard.core import frames, model
from offboard.core.geo import PX4_SITL_ORIGIN, GeoOrigin
from offboard.core.px4_mission import STATE_COMPLETE as MISSION_COMPLETE
from offboard.core.px4_mission import Mission
from offboard.core.types import ZERO3, State, Vec3, Vec4, VehicleParams
from offboard.io.px4 import (
    EV_CTRL_HPOS,
    EV_CTRL_VEL,
    EV_CTRL_VPOS,
    FAILURE_TYPE_DELAYED,
    FAILURE_TYPE_INTERMITTENT,
    FAILURE_TYPE_OFF,
    FAILURE_TYPE_OK,
    FAILURE_TYPE_WRONG,
    FAILURE_UNIT_SENSOR_ACCEL,
    FAILURE_UNIT_SENSOR_GYRO,
    FAILURE_UNIT_SENSOR_VIO,
    FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL,
    FAILURE_UNIT_SYSTEM_MOTOR,
    LandedState,
    MavCmd,
    MavResult,
    Px4Mode,
)
from offboard.sim.plant import Plant
from offboard.sim.vehicle.commander import Commander, Health
from offboard.sim.vehicle.estimator import EvEstimator
from offboard.sim.vehicle.inner import InnerLoop, InnerSetpoint
from offboard.sim.vehicle.params import ParamStore
from offboard.sim.vehicle.position import PositionSetpoint, Px4PositionControl
from offboard.sim.vehicle.targets import AttitudeTarget, PositionTarget

EV_FRESH_S = 1.0  # local position stays valid this long after the last fused vision sample
MAX_ABS_M = 1.0e4  # anything farther is not a set-point


@dataclass(frozen=True, slots=True)
class Faults:
    """Fault injection. motor_efficiency: per motor (1 = healthy); imu biases are added to the
    nominal ones; link: one-way delay (s) and loss probability for every datagram."""

    motor_efficiency: Vec4 = (1.0, 1.0, 1.0, 1.0)
    accel_bias_m_s2: Vec3 = ZERO3
    gyro_bias_rad_s: Vec3 = ZERO3
    link_delay_s: float = 0.0
    link_loss: float = 0.0


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Everything that makes one simulated vehicle."""

    params: VehicleParams = field(default_factory=lambda: VehicleParams(layout="x"))
    inner: str = "px4"
    inner_rate_hz: float = 250.0
    gains: Any = None  # offboard.core.gains.Gains for the ``smc`` inner loop (None: Table 3.2)
    plant_rate_hz: float = 1000.0
    seed: int = 0
    disturbance: Any = None  # offboard.core.disturbances.Disturbance
    faults: Faults = field(default_factory=Faults)
    param_file: Path | None = None
    param_overrides: dict[str, float] = field(default_factory=dict)
    start_p_L: Vec3 = ZERO3
    start_yaw_L: float = math.pi / 2.0  # nose North (PX4 boots with yaw 0 NED)
    # sensor noise (1 sigma)
    pos_sigma_m: float = 0.002
    vel_sigma_m_s: float = 0.005
    att_sigma_rad: float = 0.001
    accel_sigma_m_s2: float = 0.05
    accel_bias_m_s2: Vec3 = (0.02, -0.015, 0.03)
    gyro_sigma_rad_s: float = 0.005
    gyro_bias_rad_s: Vec3 = ZERO3
    battery_cells: int = 4
    battery_capacity_mah: float = 5000.0
    # realism profile hooks (``offboard.sim.vehicle.profiles``): per-axis IMU noise (ImuNoise),
    # an EKF-like local position error (EkfLikeConfig), the inner attitude controller's factory
    imu_noise: Any = None
    estimate_error: Any = None
    attitude: Any = None


@dataclass(slots=True)
class Counters:
    """Bad or refused input, by kind (reported on exit and by the tests)."""

    bad_frames: int = 0
    unknown_messages: int = 0
    rejected_setpoints: int = 0
    rejected_commands: int = 0
    unsupported_commands: int = 0
    rejected_params: int = 0
    rejected_vision: int = 0
    dropped_link: int = 0

    def as_dict(self) -> dict[str, int]:
        return {k: int(getattr(self, k)) for k in self.__slots__}


@dataclass(slots=True)
class ImuSample:
    t: float
    accel_frd: Vec3
    gyro_frd: Vec3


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
        self._ev_last_t = -math.inf
        self.battery_used_mah = 0.0
        self.imu = ImuSample(0.0, (0.0, 0.0, -self.vp.gravity_m_s2), ZERO3)
        self._accel_L: Vec3 = ZERO3
        self._meas_state = State()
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
        local = self.t - self._ev_last_t < EV_FRESH_S and self.est.initialised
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
        return self._meas_state.euler, self._meas_omega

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

    # --- MAVLink-facing inputs ------------------------------------------------------------------

    def command(self, cmd: int, p: tuple[float, ...]) -> MavResult:
        """COMMAND_LONG / COMMAND_INT (params 1-7; for COMMAND_INT x, y as given and z = p[6])."""
        c = self.commander
        h = self.health()
        if cmd == MavCmd.COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or round(p[0]) not in (0, 1):
                self.say(2, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
                return MavResult.UNSUPPORTED  # PX4 leaves the result at UNSUPPORTED
            forced = math.isfinite(p[1]) and round(p[1]) == 21196
            if round(p[0]) == 1:
                r = c.arm(self.t, h, forced)
                if r == MavResult.ACCEPTED:
                    self.inner.reset()
                    self.pos_ctl.reset()
                    p_L, _v = self.position_estimate_L()
                    self.home_p_L = p_L
                    self._enter_mode()
                return r
            return c.disarm(self.t, forced)
        if cmd == MavCmd.DO_SET_MODE:
            from offboard.io.px4 import mode_from_set_mode

            mode = mode_from_set_mode(p[0], p[1], p[2])
            before = c.mode
            r = c.request_mode(mode, self.t, h)
            if r == MavResult.ACCEPTED and mode != before:
                self._enter_mode()
            return r
        if cmd == MavCmd.NAV_TAKEOFF:
            r = c.takeoff(self.t, h)
            if r == MavResult.ACCEPTED:
                alt = p[6]
                if math.isfinite(alt):
                    self.takeoff_alt_m = max(0.3, alt - self.home_amsl_m())
                else:
                    self.takeoff_alt_m = self.params.get("MIS_TAKEOFF_ALT")
                self._enter_mode()
            return r
        if cmd == MavCmd.NAV_LAND:
            r = c.land()
            self._enter_mode()
            return r
        if cmd == MavCmd.NAV_RETURN_TO_LAUNCH:
            r = c.request_mode(Px4Mode.AUTO_RTL, self.t, h)
            if r == MavResult.ACCEPTED:
                self._enter_mode()
            return r
        if cmd == MavCmd.DO_FLIGHTTERMINATION:
            if not (math.isfinite(p[0]) and p[0] > 0.5) or not self.armed:
                return MavResult.DENIED
            c.request_mode(Px4Mode.TERMINATION, self.t, h)
            self.say(0, "Flight termination active")
            return MavResult.ACCEPTED
        if cmd == MavCmd.INJECT_FAILURE:
            return self._inject_failure(p)
        return MavResult.UNSUPPORTED

    def _inject_failure(self, p: tuple[float, ...]) -> MavResult:
        """MAV_CMD_INJECT_FAILURE as PX4 SITL's failure injection (needs SYS_FAILURE_EN 1)."""
        if self.params.get_int("SYS_FAILURE_EN") != 1:
            self.say(4, "Failure injection disabled")
            return MavResult.DENIED
        if not all(math.isfinite(c) for c in p[:3]):
            return MavResult.DENIED
        unit, kind, inst = int(p[0]), int(p[1]), int(p[2])
        f = self.faults
        if unit == FAILURE_UNIT_SYSTEM_MOTOR and kind in (
            FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_WRONG
        ):
            eff = {FAILURE_TYPE_OK: 1.0, FAILURE_TYPE_OFF: 0.0, FAILURE_TYPE_WRONG: 0.5}[kind]
            if not 0 <= inst <= 4:
                return MavResult.DENIED
            e = list(f.motor_efficiency)
            for i in range(4):
                if inst in (0, i + 1):
                    e[i] = eff
            f = replace(f, motor_efficiency=(e[0], e[1], e[2], e[3]))
        elif unit == FAILURE_UNIT_SENSOR_GYRO and kind in (FAILURE_TYPE_OK, FAILURE_TYPE_WRONG):
            b = 0.0 if kind == FAILURE_TYPE_OK else 0.05
            f = replace(f, gyro_bias_rad_s=(b, b, b))
        elif unit == FAILURE_UNIT_SENSOR_ACCEL and kind in (FAILURE_TYPE_OK, FAILURE_TYPE_WRONG):
            b = 0.0 if kind == FAILURE_TYPE_OK else 0.5
            f = replace(f, accel_bias_m_s2=(b, b, b))
        elif unit == FAILURE_UNIT_SENSOR_VIO and kind in (FAILURE_TYPE_OK, FAILURE_TYPE_OFF):
            self.vision_failed = kind == FAILURE_TYPE_OFF
        elif unit == FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL and kind in (
            FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_INTERMITTENT, FAILURE_TYPE_DELAYED
        ):
            loss = {FAILURE_TYPE_OFF: 1.0, FAILURE_TYPE_INTERMITTENT: 0.5}.get(kind, 0.0)
            delay = 0.2 if kind == FAILURE_TYPE_DELAYED else 0.0
            f = replace(f, link_loss=loss, link_delay_s=delay)
        else:
            return MavResult.UNSUPPORTED
        self.set_faults(f)
        self.say(4, f"Failure injected: unit {unit} type {kind} instance {inst}")
        return MavResult.ACCEPTED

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

    def _enter_mode(self) -> None:
        p_L, _v = self.position_estimate_L()
        self.hold_p_L = p_L
        self.hold_yaw_L = self._meas_state.euler[2]
        if self.mode == Px4Mode.AUTO_TAKEOFF:
            self.hold_p_L = (p_L[0], p_L[1], self.home_p_L[2] + self.takeoff_alt_m)
        if self.mode == Px4Mode.AUTO_MISSION:
            self.mission.start(self.commander.landed)

    def set_attitude_target(self, sp: AttitudeTarget) -> str | None:
        """SET_ATTITUDE_TARGET, decoded. Returns None when taken, else why it was rejected."""
        if sp.thrust is None:
            thrust_n = self.att_sp.thrust_n
        else:
            if not math.isfinite(sp.thrust):
                return "thrust is NaN"
            if sp.thrust < -1e-3 or sp.thrust > 1.0 + 1e-3:
                return f"thrust {sp.thrust:.3g} outside [0, 1]"
            thrust_n = model.force_from_thrust_norm(self.thrust_params, sp.thrust)
        q_sp: Vec4 | None = None
        if sp.q_ned_frd is not None:
            if not all(math.isfinite(c) for c in sp.q_ned_frd):
                return "quaternion is not finite"
            n = math.sqrt(sum(c * c for c in sp.q_ned_frd))
            if not 0.9 < n < 1.1:
                return f"quaternion norm {n:.3g} is not 1"
            q_sp = frames.quat_ned_to_lab(sp.q_ned_frd)
        rates: Vec3 = ZERO3
        if sp.rates_frd is not None:
            if not all(math.isfinite(c) for c in sp.rates_frd):
                return "body rates are not finite"
            if max(abs(c) for c in sp.rates_frd) > 20.0:
                return "body rates out of range"
            rates = frames.frd_to_flu(sp.rates_frd)
        if q_sp is None and sp.rates_frd is None:
            return "neither attitude nor rates"
        yaw_ff = rates[2] if (q_sp is not None and sp.rates_frd is not None) else 0.0
        self.att_sp = InnerSetpoint(q_sp, rates, thrust_n, yaw_ff)
        self.offboard_kind = "attitude" if q_sp is not None else "rates"
        self.commander.t_last_setpoint = self.t
        return None

    def set_position_target(self, sp: PositionTarget) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED, decoded (NaN: ignored). None when taken."""
        p, v, a = sp.p_ned, sp.v_ned, sp.a_ned
        vals = [*p, *v, *a]
        if any(math.isinf(c) or (math.isfinite(c) and abs(c) > MAX_ABS_M) for c in vals):
            return "set-point out of range"
        if sp.body:  # MAV_FRAME_BODY_NED: velocity/acceleration in the yaw-rotated frame
            if any(math.isfinite(c) for c in p):
                return "position set-points in BODY_NED not supported"
            psi = frames.yaw_lab_to_ned(self._meas_state.euler[2])
            c, s_ = math.cos(psi), math.sin(psi)
            v = (c * v[0] - s_ * v[1], s_ * v[0] + c * v[1], v[2])
            a = (c * a[0] - s_ * a[1], s_ * a[0] + c * a[1], a[2])
        if not any(math.isfinite(c) for c in vals):
            return "no finite set-point component"
        yaw, yaw_rate = sp.yaw_ned, sp.yaw_rate_ned
        if math.isinf(yaw) or math.isinf(yaw_rate):
            return "yaw out of range"
        self.pos_sp = PositionSetpoint(
            frames.ned_to_lab(p),
            frames.ned_to_lab(v),
            frames.ned_to_lab(a),
            frames.yaw_ned_to_lab(yaw) if math.isfinite(yaw) else math.nan,
            -yaw_rate if math.isfinite(yaw_rate) else math.nan,
        )
        if self.offboard_kind != "position":
            self.pos_ctl.reset()
        self.offboard_kind = "position"
        self.commander.t_last_setpoint = self.t
        return None

    def vision(
        self,
        t_usec: int | None,
        p_ned: Vec3,
        pos_var: Vec3,
        v_ned: Vec3 | None = None,
        vel_var: Vec3 = (0.01, 0.01, 0.01),
    ) -> str | None:
        """VISION_POSITION_ESTIMATE / ODOMETRY (position NED, optional velocity NED)."""
        ev = self.params.get_int("EKF2_EV_CTRL")
        if not ev or self.vision_failed:
            return None  # not fused: ignored silently, as PX4 does
        if not all(math.isfinite(c) and abs(c) < MAX_ABS_M for c in p_ned):
            return "vision position not finite"
        t_now = self.t
        t_meas = t_now
        if t_usec is not None and t_usec > 0:
            ts = t_usec * 1e-6
            if t_now - 1.0 <= ts <= t_now:
                t_meas = ts  # in our time base (the client time-synced)
        t_meas -= self.params.get("EKF2_EV_DELAY") * 1e-3
        var = tuple(v if math.isfinite(v) and v > 0.0 else 0.0025 for v in pos_var)
        use_vel = bool(ev & EV_CTRL_VEL) and v_ned is not None
        if use_vel and v_ned is not None and not all(math.isfinite(c) for c in v_ned):
            use_vel = False
        axes = (bool(ev & EV_CTRL_HPOS), bool(ev & EV_CTRL_HPOS), bool(ev & EV_CTRL_VPOS))
        ok = self.est.fuse(
            t_meas,
            frames.ned_to_lab(p_ned),
            (var[1], var[0], var[2]),
            frames.ned_to_lab(v_ned) if use_vel and v_ned is not None else None,
            (vel_var[1], vel_var[0], vel_var[2]),
            axes,
        )
        if not ok:
            return "vision sample rejected by the innovation gate"
        self._ev_last_t = t_now
        return None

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
        self._meas_state = State(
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

    def _setpoint(self) -> InnerSetpoint | None:
        """The inner-loop set-point for the present mode; None = motors stopped."""
        c = self.commander
        if not c.armed or c.mode == Px4Mode.TERMINATION:
            return None
        idle = InnerSetpoint(None, ZERO3, 0.05 * self.vp.hover_thrust_n)
        mode = c.mode
        landed = c.landed
        p_L, v_L = self.position_estimate_L()
        yaw = self._meas_state.euler[2]
        if mode == Px4Mode.OFFBOARD:
            if self.offboard_kind in ("attitude", "rates"):
                return self.att_sp
            if self.offboard_kind == "position":
                sp = self.pos_sp
                if landed and not (math.isfinite(sp.p[2]) and sp.p[2] > p_L[2] + 0.05) and not (
                    math.isfinite(sp.v[2]) and sp.v[2] > 0.05
                ):
                    return idle
                return self._pos_control(p_L, v_L, yaw, sp)
            return idle
        if mode == Px4Mode.AUTO_MISSION:
            return self._mission_setpoint(p_L, v_L, yaw, idle)
        if mode == Px4Mode.AUTO_TAKEOFF:
            target = self.hold_p_L
            self.pos_ctl.z_vel_max_up = self.params.get("MPC_TKO_SPEED")
            if p_L[2] >= target[2] - 0.05 or (abs(p_L[2] - target[2]) < 0.1 and abs(v_L[2]) < 0.1):
                c._set_mode(Px4Mode.AUTO_LOITER)
                # already above the take-off altitude: hold where it is, as PX4 does
                self.hold_p_L = (target[0], target[1], max(target[2], p_L[2]))
                target = self.hold_p_L
                self.say(6, "Takeoff complete, holding position")
            sp = PositionSetpoint(target, yaw=self.hold_yaw_L)
            return self._pos_control(p_L, v_L, yaw, sp)
        if mode == Px4Mode.AUTO_LAND or (mode == Px4Mode.AUTO_RTL and self._rtl_home_reached()):
            if landed:
                return idle
            speed = self.params.get("MPC_LAND_SPEED")
            hp = self.hold_p_L if mode == Px4Mode.AUTO_LAND else self.home_p_L
            if self.health().local_position_valid:
                sp = PositionSetpoint(
                    (hp[0], hp[1], math.nan), (math.nan, math.nan, -speed), yaw=self.hold_yaw_L
                )
            else:  # Descend: no position to hold, level and sink on the (dead-reckoned) velocity
                sp = PositionSetpoint(v=(0.0, 0.0, -speed), yaw=self.hold_yaw_L)
            return self._pos_control(p_L, v_L, yaw, sp)
        if mode == Px4Mode.AUTO_RTL:
            hp = self.home_p_L
            sp = PositionSetpoint((hp[0], hp[1], max(self.hold_p_L[2], 1.0)), yaw=self.hold_yaw_L)
            return self._pos_control(p_L, v_L, yaw, sp)
        # AUTO.LOITER, POSCTL (sticks centred: hold), ALTCTL and the rest: hold position
        if landed:
            return idle
        sp = PositionSetpoint(self.hold_p_L, yaw=self.hold_yaw_L)
        return self._pos_control(p_L, v_L, yaw, sp)

    def _mission_setpoint(
        self, p_L: Vec3, v_L: Vec3, yaw: float, idle: InnerSetpoint
    ) -> InnerSetpoint:
        c = self.commander
        tg = self.mission.target(
            self.t, p_L, self.origin(), self.home_p_L, self.params.get("MPC_XY_CRUISE")
        )
        if tg.action == "rtl":
            c._set_mode(Px4Mode.AUTO_RTL)
            self._enter_mode()
            return self._setpoint() or idle
        if tg.action == "land":
            if c.landed:
                self.mission.state = MISSION_COMPLETE  # touched down
                return idle
            speed = self.params.get("MPC_LAND_SPEED")
            sp = PositionSetpoint((p_L[0], p_L[1], math.nan), (math.nan, math.nan, -speed),
                                  yaw=self.hold_yaw_L)
            return self._pos_control(p_L, v_L, yaw, sp)
        if c.landed and tg.action == "hold":
            return idle
        sp = PositionSetpoint(tg.p, yaw=self.hold_yaw_L)
        return self._pos_control(p_L, v_L, yaw, sp, xy_speed=tg.speed)

    def _rtl_home_reached(self) -> bool:
        p_L, _v = self.position_estimate_L()
        return math.hypot(p_L[0] - self.home_p_L[0], p_L[1] - self.home_p_L[1]) < 0.2

    def _pos_control(
        self, p: Vec3, v: Vec3, yaw: float, sp: PositionSetpoint, xy_speed: float = math.nan
    ) -> InnerSetpoint:
        pc = self.pos_ctl
        pc.xy_vel_max = self.params.get("MPC_XY_VEL_MAX")
        if self.mode in (Px4Mode.AUTO_RTL, Px4Mode.AUTO_LOITER, Px4Mode.AUTO_TAKEOFF):
            pc.xy_vel_max = min(pc.xy_vel_max, self.params.get("MPC_XY_CRUISE"))
        if math.isfinite(xy_speed) and xy_speed > 0.0:
            pc.xy_vel_max = min(pc.xy_vel_max, xy_speed)
        pc.z_vel_max_dn = self.params.get("MPC_Z_VEL_MAX_DN")
        if self.mode != Px4Mode.AUTO_TAKEOFF:
            pc.z_vel_max_up = self.params.get("MPC_Z_VEL_MAX_UP")
        pc.tilt_max = math.radians(self.params.get("MPC_TILTMAX_AIR"))
        q_sp, thrust, yaw_ff = pc.update(self.dt, p, v, yaw, sp)
        return InnerSetpoint(q_sp, ZERO3, thrust, yaw_ff)

    def step(self) -> None:
        """Advance by one inner-loop period."""
        c = self.commander
        n_modes = c.mode_changes
        c.update(self.t, self._on_ground(), self.health())
        if c.mode_changes != n_modes:  # a failsafe switched: hold or land where it is now
            self._enter_mode()
        sp = self._setpoint()
        if sp is None:
            f_cmd: Vec4 = (0.0, 0.0, 0.0, 0.0)
            self.inner.reset()
            self.applied_sp = InnerSetpoint(None, ZERO3, 0.0)
        else:
            self.applied_sp = sp
            u1, tau, wr = self.plant.wrench()
            f_cmd = self.inner.step(
                sp, self._meas_state, self._meas_omega, wr, c.landed, (u1, tau)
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
