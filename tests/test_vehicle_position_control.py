"""The simulated vehicle's PX4-style position control (AUTO.TAKEOFF, LOITER, LAND) holds the
vehicle under the chapter-3 gust with either inner loop, at any inner-loop rate.

Regression: the D term once differenced the noisy velocity at the inner loop's rate, and with the
thesis' SMC as the inner loop the vehicle under the gust left the lab in LOITER and in LAND
(seen as a fly-away after a mission abort in ``offboard demo --vehicles 3``)."""

from __future__ import annotations

import math

import pytest

from offboard.app.service.sim_vehicle import AirborneOnly
from offboard.core.disturbances import Gust
from offboard.core.types import VehicleParams
from offboard.io.px4 import MavCmd, MavResult, Px4Mode
from offboard.sim.vehicle.position import PositionSetpoint, Px4PositionControl
from offboard.sim.vehicle.vehicle import SimVehicle, VehicleConfig

NAN = math.nan


def _fly(v: SimVehicle, seconds: float) -> list[tuple[float, ...]]:
    out = []
    for _ in range(int(round(seconds / v.dt))):
        v.step()
        out.append(tuple(v.plant.x[:6]))
    return out


@pytest.mark.parametrize(("inner", "rate_hz"), [("smc", 500.0), ("smc", 1000.0), ("px4", 250.0)])
def test_loiter_and_land_hold_the_vehicle_under_the_gust(inner: str, rate_hz: float) -> None:
    dist = AirborneOnly(Gust(1.354))
    v = SimVehicle(
        VehicleConfig(disturbance=dist, inner=inner, inner_rate_hz=rate_hz, start_p_L=(0, 0.5, 0))
    )
    dist.vehicle = v
    v.set_gps_origin()
    assert v.command(MavCmd.COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0)) == MavResult.ACCEPTED
    alt = v.home_amsl_m() + 1.0
    assert v.command(MavCmd.NAV_TAKEOFF, (0, 0, 0, NAN, NAN, NAN, alt)) == MavResult.ACCEPTED
    xs = _fly(v, 12.0)
    assert v.mode == Px4Mode.AUTO_LOITER
    # the gust (1.1 m/s^2 mean, 3 m/s^2 peak) sets in at 0.8 m and pushes the vehicle off by up
    # to about 0.9 m until the velocity integrator (MPC_XY_VEL_I_ACC 0.4) has caught up ...
    assert max(math.hypot(x[0], x[1] - 0.5) for x in xs) < 1.2
    # ... then it holds (0, 0.5, 1) within the gust's swing (0.34-0.39 m measured; before the
    # fix the SMC inner loop ran away by metres): the last 4 s
    loiter = xs[-int(round(4.0 / v.dt)) :]
    dev = max(math.hypot(x[0], x[1] - 0.5) for x in loiter)
    assert dev < 0.5, dev
    assert all(0.8 < x[2] < 1.2 for x in loiter)
    # a kick toward the wall, then land: it stops, comes back toward the hold point, lands
    x = list(v.plant.x)
    x[3], x[4] = -1.5, 0.8
    v.plant.x = type(v.plant.x)(x)
    hold = v.position_estimate_L()[0]
    assert v.command(MavCmd.NAV_LAND, (0,) * 7) == MavResult.ACCEPTED
    xs = _fly(v, 4.0)
    assert v.commander.landed
    assert max(math.hypot(x[0] - hold[0], x[1] - hold[1]) for x in xs) < 1.0
    assert max(math.hypot(x[3], x[4]) for x in xs) < 2.0


def test_position_control_runs_at_its_own_rate_and_holds_between_runs() -> None:
    pc = Px4PositionControl(VehicleParams(), rate_hz=100.0)
    sp = PositionSetpoint((0.0, 0.0, 1.0), yaw=0.0)
    first = pc.update(0.001, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, sp)
    # 9 more 1 ms calls with another state: the output is held (runs every 10 ms)
    for _ in range(9):
        assert pc.update(0.001, (0.5, 0.0, 0.5), (0.3, 0.0, 0.0), 0.0, sp) == first
    assert pc.update(0.001, (0.5, 0.0, 0.5), (0.3, 0.0, 0.0), 0.0, sp) != first
    with pytest.raises(ValueError, match="rate_hz"):
        Px4PositionControl(VehicleParams(), rate_hz=0.0)
