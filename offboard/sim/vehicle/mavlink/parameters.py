"""PX4's parameter protocol on the simulated vehicle: PARAM_REQUEST_LIST / _READ answered with
PARAM_VALUE, PARAM_SET checked (name, type, PX4's range) and the kept value broadcast on every
link. INT32 parameters travel bytewise in the float field, as PX4 encodes them."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Any

from offboard.io import px4
from offboard.sim.vehicle.mavlink.link import UdpLink

if TYPE_CHECKING:
    from offboard.sim.vehicle.mavlink.endpoint import MavlinkVehicleEndpoint


def int_as_float(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def float_as_int(value: float) -> float:
    return float(struct.unpack("<i", struct.pack("<f", value))[0])


def param_value(ep: MavlinkVehicleEndpoint, name: str) -> Any:
    ps = ep.vehicle.params
    val = ps.get(name)
    if ps.is_int(name):
        f, ptype = int_as_float(val), px4.MAV_PARAM_TYPE_INT32
    else:
        f, ptype = float(val), px4.MAV_PARAM_TYPE_REAL32
    return ep.links[0].tx.param_value_encode(name.encode(), f, ptype, len(ps), ps.index(name))


def _name(raw: Any) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()


def _source(msg: Any) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def request_list(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    ps = ep.vehicle.params
    for i in range(len(ps)):
        link.send(param_value(ep, ps.name_at(i)))


def request_read(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    ps = ep.vehicle.params
    name: str | None
    if msg.param_index >= 0:
        name = ps.name_at(msg.param_index)
    else:
        name = _name(msg.param_id)
        if name not in ps:
            name = None
    if name is None:
        ep.vehicle.counters.rejected_params += 1
        return
    ep.requests.append((ep.vehicle.t, "param-read", name, _source(msg), None))
    link.send(param_value(ep, name))


def set_param(ep: MavlinkVehicleEndpoint, link: UdpLink, msg: Any) -> None:
    v = ep.vehicle
    ps = v.params
    name = _name(msg.param_id)
    if name not in ps:
        v.counters.rejected_params += 1
        ep.reject_text(f"Parameter {name[:16]} unknown")
        return
    is_int = ps.is_int(name)
    if msg.param_type != (px4.MAV_PARAM_TYPE_INT32 if is_int else px4.MAV_PARAM_TYPE_REAL32):
        v.counters.rejected_params += 1
        ep.reject_text(f"Parameter {name} type mismatch")
        link.send(param_value(ep, name))
        return
    value = float_as_int(msg.param_value) if is_int else float(msg.param_value)
    ep.requests.append((v.t, "param-set", name, _source(msg), value))
    try:
        ps.set(name, value)
    except ValueError:  # out of PX4's range (or not finite): kept, and the kept value echoed
        v.counters.rejected_params += 1
        v.say(px4.MAV_SEVERITY_WARNING, f"[pm] {name}: {value:g} out of range")
    for each in ep.links:  # PX4 broadcasts the new value
        each.send(param_value(ep, name))
