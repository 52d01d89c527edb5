"""Chapter 3: backstepping position law (eq. 3.52, corrected) + attitude SMC (eq. 3.74)."""

from __future__ import annotations

from offboard.core import model
from offboard.core.controllers.common import CommandFilter, attitude_smc_c, make_command
from offboard.core.controllers.lag import InnerLagCompensator
from offboard.core.gains import ControllerGains
from offboard.core.types import AttitudeCommand, State, TrajectoryPoint, Vec3, VehicleParams


class BSMC:
    name = "bsmc"
    #: thrust from the measured attitude (eq. 3.53) or from the reference (eq. 5.92)
    thrust_measured = True
    attitude_form = "ch3"
    sliding = True

    def __init__(self, params: VehicleParams, gains: ControllerGains) -> None:
        self.params = params
        self.gains = gains
        self.filter = CommandFilter(gains.attitude.filter_rad_s)
        self._c = model.constants(params)
        self.lag = InnerLagCompensator(gains.inner_lag)

    def reset(self) -> None:
        self.filter.reset()
        self.lag.reset()

    def resume(self) -> None:
        """The next tick follows missed ones and its estimate is held (controllers.lag)."""
        self.lag.hold()

    def position(
        self, dt: float, state: State, ref: TrajectoryPoint, d_hat_p: Vec3
    ) -> AttitudeCommand:
        lag = self.lag
        return make_command(
            self.gains.position,
            self.params,
            state,
            ref,
            d_hat_p,
            self.thrust_measured,
            (lambda u: lag.step(dt, u)) if lag.enabled else None,
        )

    def attitude(
        self, dt: float, state: State, cmd: AttitudeCommand, d_hat_a: Vec3, omega_r: float = 0.0
    ) -> Vec3:
        # Theta_r itself is the virtual attitude (eq. 3.65: e3 = Theta_1r - Theta_1); the command
        # filter supplies only its derivatives, which the thesis never says how to get
        # (docs/design/control.md).
        # Filtering Theta_r too would add the filter's lag to the attitude loop.
        (_, dph, ddph), (_, dth, ddth) = self.filter.step(dt, cmd.euler_r[0], cmd.euler_r[1])
        ff = self.gains.attitude.ff_acc  # 1: eq. 3.74 as printed (AttitudeGains.ff_acc)
        ref = (cmd.euler_r, (dph, dth, cmd.yaw_rate_r), (ff * ddph, ff * ddth, cmd.yaw_acc_r))
        return attitude_smc_c(
            self._c,
            self.gains.attitude,
            self.attitude_form == "ch3",
            state,
            ref,
            d_hat_a,
            omega_r,
            self.sliding,
        )
