"""The simulated vehicle's MAVLink 2 server over UDP, laid out as PX4 SITL does it.

Two links (PX4 ``mavlink start`` lines of ``px4-rc.mavlink``):

- offboard API link: bound to 127.0.0.1:(14580 + instance), sending to 14540 + instance
  ("onboard" stream set: ATTITUDE 100 Hz, ATTITUDE_QUATERNION and HIGHRES_IMU 50 Hz,
  LOCAL_POSITION_NED and ODOMETRY 30 Hz, EXTENDED_SYS_STATE 5 Hz, ...);
- ground-station link: bound to 127.0.0.1:(18570 + instance), sending to 14550 ("normal" set).

Each link sends to its configured port until a client talks to it, then to that first partner,
and keeps its own stream rates (SET_MESSAGE_INTERVAL applies to the link it came in on), its
own sequence numbers and its own parser. Every datagram is parsed on its own: a corrupt or
truncated frame costs that frame only. Bad input is counted in the vehicle's ``counters`` and
never raises.

Modules: ``link`` (one UDP link: socket, parser, faults), ``endpoint`` (the links, dispatch in
and schedule out), ``encoders`` (stream rates, one encoder per message sent),
``global_position`` (GPS, home and origin messages), ``handlers`` (one handler per message
received), ``setpoints`` (type masks decoded into the vehicle's set-points), ``commands``,
``parameters`` and ``mission`` (their protocols). The vehicle behind it is any object with the
``endpoint.VehicleModel`` interface (``offboard.sim.vehicle.SimVehicle``); NED/FRD <-> lab
conversions go through ``offboard.core.frames``.
"""

from offboard.sim.vehicle.mavlink.endpoint import EndpointConfig, MavlinkVehicleEndpoint
from offboard.sim.vehicle.mavlink.link import RECEIVE_BATCH

__all__ = ["RECEIVE_BATCH", "EndpointConfig", "MavlinkVehicleEndpoint"]
