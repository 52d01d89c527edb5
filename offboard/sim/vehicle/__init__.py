"""The simulated PX4 vehicle (issue 5): the S500 model behind a MAVLink interface that behaves
like PX4 v1.16.0 SITL. ``start_vehicle`` runs one in a thread; ``offboard sitl`` in a process."""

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
