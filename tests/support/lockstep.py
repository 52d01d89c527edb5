"""A lockstep simulated vehicle and its pymavlink pilot, for the tests of how the vehicle
behaves toward a plain MAVLink client (simulated time advances only while the client waits).
The ``sitl`` fixture (tests/conftest.py) gives one on instance 20, or the instance its
``indirect`` parameter names."""

from __future__ import annotations

from offboard.core import model
from offboard.io.px4 import MavResult
from offboard.sim.vehicle import VehicleConfig, VehicleHandle, start_vehicle
from offboard.sim.vehicle.mavlink import EndpointConfig
from tests.support.pilot import PymavlinkPilot

LEVEL_NORTH = (1.0, 0.0, 0.0, 0.0)  # q_ned_frd: level, nose North


class Sitl:
    """A lockstep vehicle and its pymavlink pilot."""

    def __init__(self, instance: int, cfg: VehicleConfig | None = None) -> None:
        self.handle: VehicleHandle = start_vehicle(
            cfg or VehicleConfig(), EndpointConfig(instance=instance, gcs_port=0), lockstep=True
        )
        self.v = self.handle.vehicle
        self.pilot = PymavlinkPilot(
            14540 + instance, advance=self.handle.advance, clock=lambda: self.v.t
        )
        assert self.pilot.wait_heartbeat(2.0) is not None
        self.hover = model.thrust_norm_from_force(self.v.vp, self.v.vp.hover_thrust_n)

    def close(self) -> None:
        self.pilot.close()
        self.handle.stop()

    def __enter__(self) -> Sitl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def fly_to_loiter(self, alt_m: float = 1.0) -> None:
        p = self.pilot
        self.v.params.set("MIS_TAKEOFF_ALT", alt_m, persist=False)
        assert p.takeoff() == MavResult.ACCEPTED
        assert p.arm() == MavResult.ACCEPTED
        assert p.wait(lambda: p.mode == "AUTO.LOITER", 10.0)
        p.wait(lambda: False, 1.0)  # settle

    def stream(self, seconds: float, q: tuple[float, float, float, float] = LEVEL_NORTH,
               thrust: float | None = None, hz: float = 50.0) -> None:
        """Send attitude set-points at ``hz`` for ``seconds`` of simulated time."""
        th = self.hover if thrust is None else thrust
        n = int(seconds * hz)
        for _ in range(n):
            self.pilot.attitude_setpoint(q, th)
            self.pilot.step(1.0 / hz)

