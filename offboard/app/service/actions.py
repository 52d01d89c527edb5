"""Actions, parameters and vehicle status for the flight service: through MAVSDK when
``link.mavsdk`` allows it and MAVSDK is up, through the pymavlink link otherwise (DESIGN 5).

The setpoint stream, vision forwarding and the telemetry the control loop reads never come
here: they stay on :class:`~offboard.io.mavlink_link.MavlinkLink`.

Per call: a refusal by the vehicle is a refusal (``CommandError``, as pymavlink reports it);
MAVSDK failing (timeout, no system, internal error) is published as an event and the same
request goes out through pymavlink at once. After :data:`MAX_FAILURES` failures in a row
MAVSDK is dropped for the rest of the flight (event). Nothing here blocks the event loop.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from offboard.io.mavlink_link import CommandError, MavlinkLink
from offboard.io.mavsdk_client import (
    MavsdkClient,
    MavsdkFailed,
    MavsdkRefused,
    MavsdkUnavailable,
    mavsdk_import_error,
)
from offboard.io.px4 import LandedState, Px4Mode

if TYPE_CHECKING:
    from offboard.app.service.link import VehicleLink

log = logging.getLogger("offboard.service")

MAX_FAILURES = 3
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_LAND = 21
_ACTION_CMD = {
    "arm": MAV_CMD_COMPONENT_ARM_DISARM,
    "disarm": MAV_CMD_COMPONENT_ARM_DISARM,
    "kill": MAV_CMD_COMPONENT_ARM_DISARM,
    "land": MAV_CMD_NAV_LAND,
}
# how long MAVSDK gets before the same request goes out through pymavlink
ACTION_TIMEOUT_S = {"arm": 3.0, "disarm": 3.0, "land": 3.0, "kill": 1.0, "hold": 3.0}

EventFn = Callable[[str, str, str], None]  # (name, detail, level)


class MavsdkRequired(RuntimeError):
    """``link.mavsdk: on`` and MAVSDK cannot serve this flight."""


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """Non-critical status (flight log, events); NaN/"" where the backend does not know."""

    via: str
    flight_mode: str
    armed: bool
    landed_state: str
    battery_v: float = math.nan
    battery_pct: float = math.nan
    local_position_ok: bool | None = None


class VehicleActions:
    """See the module docstring. ``mode``: ``link.mavsdk`` (auto | on | off)."""

    def __init__(
        self,
        link: VehicleLink,
        mode: str,
        event: EventFn,
        *,
        system_id: int = 1,
        target_system: int = 1,
        protected_streams: frozenset[int] = frozenset(),
        rt_priority: int = 0,
    ) -> None:
        if mode not in ("auto", "on", "off"):
            raise ValueError(f"link.mavsdk: {mode!r}")
        self.link = link
        self.mode = mode
        self.event = event
        self.system_id = system_id
        self.target_system = target_system
        self.protected_streams = protected_streams  # message rates the service sets itself
        self.rt_priority = rt_priority  # MAVSDK's Python threads (below the loop's priority)
        self.sdk: MavsdkClient | None = None
        self.failures = 0
        self.settled = mode == "off"  # the backend is decided (status waits for it)
        self._closing: list[MavsdkClient] = []
        self.used: dict[str, str] = {}  # action or parameter -> backend that served it last

    @property
    def via(self) -> str:
        """The backend actions go through now."""
        return "mavsdk" if self.sdk is not None and self.sdk.ready else "pymavlink"

    # --- start / stop ---------------------------------------------------------------------------

    async def start(self) -> None:
        """Create MAVSDK on the link (call before the loop thread raises its priority)."""
        if self.mode == "off":
            self.event(
                "mavsdk", "off (link.mavsdk: off): pymavlink for actions and parameters", "info"
            )
            return
        why = mavsdk_import_error()
        if why is not None:
            self.settled = True
            self._unavailable(f"mavsdk not importable ({why})")
            return
        if not isinstance(self.link, MavlinkLink):  # MAVSDK shares a MAVLink link's port
            self.settled = True
            self._unavailable("the link is not MAVLink")
            return
        sdk = MavsdkClient(
            self.link,
            system_id=self.system_id,
            target_system=self.target_system,
            protected_streams=self.protected_streams,
            rt_priority=self.rt_priority,
        )
        try:
            await sdk.start()
        except MavsdkUnavailable as exc:
            self.settled = True
            self._unavailable(str(exc))
            return
        self.sdk = sdk
        self.event(
            "mavsdk",
            f"MAVSDK {sdk.version} started on the link (raw connection, "
            f"component {sdk.component_id})",
            "info",
        )

    async def wait_ready(self, timeout_s: float) -> None:
        """Wait for MAVSDK to discover the vehicle; without it, pymavlink (``auto``) or
        MavsdkRequired (``on``)."""
        if self.sdk is None:
            self.settled = True
            return
        ok = await self.sdk.wait_autopilot(timeout_s)
        self.settled = True
        if ok:
            self.event(
                "mavsdk",
                f"MAVSDK sees system {self.target_system}: actions and parameters through MAVSDK",
                "info",
            )
            return
        self._drop(f"MAVSDK did not discover system {self.target_system} within {timeout_s:g} s")
        if self.mode == "on":
            raise MavsdkRequired(
                f"link.mavsdk is on, but MAVSDK did not discover system "
                f"{self.target_system} within {timeout_s:g} s"
            )

    def _unavailable(self, why: str) -> None:
        if self.mode == "on":
            raise MavsdkRequired(f"link.mavsdk is on, but {why}")
        self.event("mavsdk", f"{why}: pymavlink for actions and parameters", "warning")

    def _drop(self, why: str) -> None:
        if self.sdk is not None:
            self.close()
            self.event("mavsdk", f"{why}: pymavlink from now on", "warning")

    def close(self) -> None:
        """Stop MAVSDK (returns at once; see :meth:`aclose`)."""
        if self.sdk is not None:
            self.sdk.close()
            self._closing.append(self.sdk)
            self.sdk = None

    async def aclose(self, timeout_s: float = 3.0) -> None:
        """Stop MAVSDK and wait (without blocking the loop) for its teardown, so the process
        never exits with MAVSDK half destroyed."""
        self.close()
        loop = asyncio.get_running_loop()
        t_end = loop.time() + timeout_s
        while any(not c.closed for c in self._closing) and loop.time() < t_end:  # noqa: ASYNC110
            await asyncio.sleep(0.02)
        self._closing = [c for c in self._closing if not c.closed]

    def _failed(self, what: str, exc: Exception) -> None:
        self.failures += 1
        self.event("mavsdk", f"{what} failed through MAVSDK ({exc}); pymavlink instead", "warning")
        if self.failures >= MAX_FAILURES:
            self._drop(f"{self.failures} MAVSDK failures in a row")

    # --- actions --------------------------------------------------------------------------------

    async def _action(self, name: str, fallback: Callable[[], Awaitable[Any]]) -> str:
        """Run ``name`` through MAVSDK, or ``fallback`` (pymavlink); the backend used."""
        sdk = self.sdk
        if sdk is not None and sdk.ready:
            try:
                await sdk.action(name, ACTION_TIMEOUT_S[name])
                self.failures = 0
                self.used[name] = "mavsdk"
                return "mavsdk"
            except MavsdkRefused as exc:
                self.failures = 0
                raise CommandError(
                    _ACTION_CMD.get(name, 0), None, f"{exc} (through MAVSDK)"
                ) from None
            except MavsdkFailed as exc:
                self._failed(name, exc)
        await fallback()
        self.used[name] = "pymavlink"
        return "pymavlink"

    async def arm(self) -> str:
        return await self._action("arm", self.link.arm)

    async def disarm(self, force: bool = False) -> str:
        """Disarm; ``force`` (param2 21196) is the emergency stop (MAVSDK's ``kill``)."""
        if force:
            return await self.kill()
        return await self._action("disarm", self.link.disarm)

    async def kill(self) -> str:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 0, param2 21196: motors off, in the air too."""
        return await self._action("kill", lambda: self.link.disarm(force=True))

    async def land(self) -> str:
        return await self._action("land", self.link.land)

    # --- parameters -----------------------------------------------------------------------------

    async def get_params(
        self, names: tuple[str, ...], int_names: frozenset[str] = frozenset()
    ) -> tuple[dict[str, float | None], str]:
        """Read ``names`` (None: not read; ``int_names``: the INT32 ones); the backend used."""
        out: dict[str, float | None] = {}
        via = "pymavlink"
        for name in names:
            value: float | None = None
            sdk = self.sdk
            if sdk is not None and sdk.ready:
                try:
                    value = await sdk.get_param(name, is_int=name in int_names)
                    self.failures = 0
                    via = "mavsdk"
                except MavsdkRefused:
                    via = "mavsdk"
                    value = None  # PX4 has no such parameter: pymavlink would not find it either
                    out[name] = value
                    self.used[f"param {name}"] = via
                    continue
                except MavsdkFailed as exc:
                    self._failed(f"reading {name}", exc)
            if value is None:
                try:
                    value = await self.link.get_param(name)
                    via = "pymavlink"
                except CommandError:
                    value = None
            out[name] = value
            self.used[f"param {name}"] = via
        return out, via

    # --- status ---------------------------------------------------------------------------------

    async def status(self) -> VehicleStatus | None:
        """Mode, armed, landed state, battery, health: MAVSDK's telemetry plugin, or what the
        pymavlink link knows (no health); None while the backend is being decided, before PX4's
        first heartbeat, or when MAVSDK does not know the flight mode yet. A failed MAVSDK poll
        falls back to the link's view."""
        if not self.settled:
            return None
        sdk = self.sdk
        if sdk is not None and sdk.ready:
            try:
                st = await sdk.status()
            except MavsdkFailed as exc:
                log.debug("MAVSDK status: %s", exc)
            else:
                if st.flight_mode == "UNKNOWN":
                    return None
                return VehicleStatus(
                    "mavsdk",
                    st.flight_mode,
                    st.armed,
                    st.landed_state,
                    st.battery_v,
                    st.battery_pct,
                    st.local_position_ok,
                )
        hb = self.link.heartbeat.value
        if hb is None:
            return None
        mode = Px4Mode.from_custom_mode(hb.custom_mode)
        ls = self.link.landed_state.value
        try:
            landed = LandedState(ls).name if ls is not None else "UNKNOWN"
        except ValueError:
            landed = "UNKNOWN"
        bat = self.link.battery.value
        return VehicleStatus(
            "pymavlink",
            mode.name if mode is not None else f"custom {hb.custom_mode}",
            hb.armed,
            landed,
            bat.voltage_v if bat is not None else math.nan,
            bat.remaining_pct if bat is not None else math.nan,
        )
