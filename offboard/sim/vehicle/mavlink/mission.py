"""The simulated vehicle's side of MAVLink's mission protocol, as PX4 answers it: upload
(MISSION_COUNT -> MISSION_REQUEST_INT per item -> MISSION_ACK), download (MISSION_REQUEST_LIST
-> MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT), MISSION_CLEAR_ALL,
MISSION_SET_CURRENT, and the progress a client follows (MISSION_CURRENT with the mission state,
MISSION_ITEM_REACHED). Only the mission type is stored; geofence and rally uploads of zero items
are acknowledged (MAVSDK clears them), others refused. What the items mean is
``offboard.core.px4_mission``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from offboard.core.px4_mission import Item, check

MISSION_TYPE_MISSION = 0
MISSION_TYPE_ALL = 255
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_INVALID_SEQUENCE = 13
MAX_ITEMS = 500


@dataclass
class _Upload:
    count: int
    items: list[Item]
    partner: tuple[int, int]


class MissionServer:
    """One vehicle's mission transfers; ``send(link, msg)`` goes out on the link it came in."""

    def __init__(self, vehicle: Any) -> None:
        self.vehicle = vehicle
        self._upload: _Upload | None = None

    @property
    def mission(self) -> Any:
        return self.vehicle.mission

    def handle(self, link: Any, msg: Any) -> bool:
        """Handle ``msg`` if it is a mission message; True when it was one."""
        handler = _HANDLERS.get(msg.get_type())
        if handler is None:
            return False
        mission_type = int(getattr(msg, "mission_type", 0))
        handler(self, link, msg, (msg.get_srcSystem(), msg.get_srcComponent()), mission_type)
        return True

    def _count(self, link: Any, msg: Any, src: tuple[int, int], mission_type: int) -> None:
        tx = link.tx
        if mission_type != MISSION_TYPE_MISSION:
            result = MAV_MISSION_ACCEPTED if msg.count == 0 else MAV_MISSION_UNSUPPORTED
            link.send(tx.mission_ack_encode(src[0], src[1], result, mission_type))
        elif msg.count == 0:
            self._install(link, src, [])
        elif msg.count > MAX_ITEMS:
            link.send(tx.mission_ack_encode(src[0], src[1], MAV_MISSION_ERROR, 0))
        else:
            self._upload = _Upload(int(msg.count), [], src)
            link.send(tx.mission_request_int_encode(src[0], src[1], 0, 0))

    def _request_list(
        self, link: Any, msg: Any, src: tuple[int, int], mission_type: int
    ) -> None:
        n = len(self.mission.items) if mission_type == MISSION_TYPE_MISSION else 0
        link.send(link.tx.mission_count_encode(src[0], src[1], n, mission_type))

    def _request(self, link: Any, msg: Any, src: tuple[int, int], mission_type: int) -> None:
        items = self.mission.items
        tx = link.tx
        if mission_type != MISSION_TYPE_MISSION or not 0 <= msg.seq < len(items):
            link.send(tx.mission_ack_encode(src[0], src[1], MAV_MISSION_INVALID_SEQUENCE,
                                            mission_type))
            return
        it = items[msg.seq]
        link.send(tx.mission_item_int_encode(
            src[0], src[1], it.seq, it.frame, it.command, int(it.seq == self.mission.current),
            it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0,
        ))

    def _clear_all(self, link: Any, msg: Any, src: tuple[int, int], mission_type: int) -> None:
        if mission_type in (MISSION_TYPE_MISSION, MISSION_TYPE_ALL):
            self.mission.set_items([])
        link.send(link.tx.mission_ack_encode(src[0], src[1], MAV_MISSION_ACCEPTED, mission_type))

    def _set_current(self, link: Any, msg: Any, src: tuple[int, int], mission_type: int) -> None:
        tx = link.tx
        if self.mission.set_current(int(msg.seq)):
            link.send(self.current_message(tx))
        else:
            link.send(tx.mission_ack_encode(src[0], src[1], MAV_MISSION_INVALID_SEQUENCE, 0))

    def _item_float(self, link: Any, msg: Any, src: tuple[int, int], mission_type: int) -> None:
        self._item(link, msg, src, False)

    def _item_int(self, link: Any, msg: Any, src: tuple[int, int], mission_type: int) -> None:
        self._item(link, msg, src, True)

    def _item(self, link: Any, msg: Any, src: tuple[int, int], is_int: bool) -> None:
        up = self._upload
        tx = link.tx
        if up is None or src != up.partner:
            return  # no upload under way with this sender: PX4 ignores it too
        expected = len(up.items)
        if msg.seq != expected:  # a retransmission or a gap: ask again for the one we need
            link.send(tx.mission_request_int_encode(src[0], src[1], expected, 0))
            return
        x, y = (int(msg.x), int(msg.y)) if is_int else (int(msg.x * 1e7), int(msg.y * 1e7))
        up.items.append(Item(int(msg.seq), int(msg.frame), int(msg.command), float(msg.param1),
                             float(msg.param2), float(msg.param3), float(msg.param4), x, y,
                             float(msg.z), int(msg.autocontinue)))
        if len(up.items) < up.count:
            link.send(tx.mission_request_int_encode(src[0], src[1], len(up.items), 0))
            return
        self._upload = None
        self._install(link, src, up.items)

    def _install(self, link: Any, src: tuple[int, int], items: list[Item]) -> None:
        why = check(items)
        tx = link.tx
        if why is not None:
            self.vehicle.say(3, f"Mission rejected: {why}"[:50])
            link.send(tx.mission_ack_encode(src[0], src[1], MAV_MISSION_ERROR, 0))
            return
        self.mission.set_items(items)
        link.send(tx.mission_ack_encode(src[0], src[1], MAV_MISSION_ACCEPTED, 0))
        link.send(self.current_message(tx))

    def current_message(self, tx: Any) -> Any:
        m = self.mission
        return tx.mission_current_encode(m.current, len(m.items), m.state, 0)

    def after_step(self, links: list[Any]) -> None:
        """MISSION_ITEM_REACHED (and the new MISSION_CURRENT) for what was reached this tick."""
        reached = self.mission.drain_reached()
        for seq in reached:
            for link in links:
                link.send(link.tx.mission_item_reached_encode(seq))
        if reached:
            for link in links:
                link.send(self.current_message(link.tx))


# message type -> handler(server, link, msg, (src system, src component), mission type)
_HANDLERS: dict[str, Callable[[MissionServer, Any, Any, tuple[int, int], int], None]] = {
    "MISSION_COUNT": MissionServer._count,
    "MISSION_ITEM_INT": MissionServer._item_int,
    "MISSION_ITEM": MissionServer._item_float,
    "MISSION_REQUEST_LIST": MissionServer._request_list,
    "MISSION_REQUEST_INT": MissionServer._request,
    "MISSION_REQUEST": MissionServer._request,
    "MISSION_CLEAR_ALL": MissionServer._clear_all,
    "MISSION_SET_CURRENT": MissionServer._set_current,
}
