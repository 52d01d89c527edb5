"""The simulated PX4 vehicle: the S500 model behind a MAVLink interface that behaves like
PX4 v1.16.0 SITL. ``start_vehicle`` runs one in a thread (paced) or in lockstep; ``offboard sitl``
in its own process.

Modules: ``vehicle`` (airframe, sensors, the tick), ``config`` (what makes a vehicle, faults,
counters), ``inputs`` (commands, set-points, vision, checked), ``targets`` (the decoded
set-points it takes), ``modes`` (each flight mode's set-point), ``failures`` (failure
injection), ``commander`` (arming, mode requirements, land detector, auto-disarm, failsafes),
``inner`` (PX4-style attitude cascade or the thesis' SMC), ``position`` (PX4-style position
control), ``estimator`` (EV fusion on a delayed horizon), ``params`` (PX4 parameters, persisted
per instance), ``mavlink`` (its MAVLink 2 server: links, encoders, handlers), ``runner``
(pacing, lockstep, the vehicle behind its server), ``camera`` (virtual Kinect), ``response``
(step responses against PX4 SIH's measured figures).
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
