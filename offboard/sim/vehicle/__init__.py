"""The simulated PX4 vehicle (issue 5): the S500 model behind a MAVLink interface that behaves like
PX4 v1.16.0 SITL. ``start_vehicle`` runs one in a thread (paced) or in lockstep; ``offboard sitl``
in its own process.

Modules: ``vehicle`` (airframe, sensors, modes' set-points, faults), ``commander`` (arming,
mode requirements, land detector, auto-disarm, failsafes), ``inner`` (PX4-style attitude
cascade or the thesis' SMC), ``position`` (PX4-style position control), ``estimator`` (EV fusion
on a delayed horizon), ``params`` (PX4 parameters, persisted per instance), ``runner`` (pacing,
lockstep, the MAVLink endpoint of ``offboard.sim.vehicle.mavlink``), ``camera`` (virtual Kinect),
``response`` (step responses against PX4 SIH's measured figures).
"""

from offboard.sim.vehicle.runner import SitlRunner, VehicleHandle, start_vehicle
from offboard.sim.vehicle.vehicle import Faults, SimVehicle, VehicleConfig

__all__ = [
    "Faults",
    "SimVehicle",
    "SitlRunner",
    "VehicleConfig",
    "VehicleHandle",
    "start_vehicle",
]
