"""What MAVSDK-Python's own examples do (takeoff_and_land, offboard_position_ned,
offboard_velocity_ned, offboard_attitude, mission, all_params), through either binding: the
native ``mavsdk`` 4.x (``mavsdk.asyncio``, no server process) or the classic gRPC one
(``mavsdk_grpc``, which starts the ``mavsdk_server`` binary it ships). ``Drone`` is the few
calls the examples make, so one scenario runs against both and against a real PX4 SITL."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

from offboard.core.geo import GeoOrigin, to_global


async def until(pred: Callable[[], Awaitable[bool]], timeout_s: float, what: str) -> None:
    """Poll ``pred`` every 50 ms; AssertionError naming ``what`` after ``timeout_s``."""
    t_end = time.monotonic() + timeout_s
    while not await pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        await asyncio.sleep(0.05)


class Drone:
    """The examples' calls; subclasses bind them to one MAVSDK API."""

    async def health(self) -> Any: ...
    async def position_ned(self) -> tuple[float, float, float]: ...
    async def in_air(self) -> bool: ...
    async def armed(self) -> bool: ...
    async def flight_mode(self) -> str: ...
    async def home(self) -> tuple[float, float, float]: ...
    async def param_names(self) -> list[str]: ...
    async def arm(self) -> None: ...
    async def set_takeoff_altitude(self, alt_m: float) -> None: ...
    async def takeoff(self) -> None: ...
    async def land(self) -> None: ...
    async def offboard_position(self, n: float, e: float, d: float, yaw_deg: float) -> None: ...
    async def offboard_velocity(self, vn: float, ve: float, vd: float, yaw: float) -> None: ...
    async def offboard_attitude(self, roll: float, pitch: float, yaw: float, th: float) -> None:
        ...
    async def offboard_start(self) -> None: ...
    async def offboard_stop(self) -> None: ...
    async def upload_mission(self, wps: list[tuple[float, float, float]], speed: float) -> None:
        ...
    async def start_mission(self) -> None: ...
    async def mission_finished(self) -> bool: ...
    async def close(self) -> None: ...


class NativeDrone(Drone):
    """``mavsdk`` 4.x: ``Mavsdk`` + ``add_any_connection``, plugins per system."""

    @classmethod
    async def connect(cls, url: str) -> NativeDrone:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        self = cls()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self.sdk = Mavsdk(cfg)
        await self.sdk.__aenter__()
        await self.sdk.add_any_connection(url)
        system = await self.sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, f"no autopilot on {url}"
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mission import MissionAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self.tel, self.act = TelemetryAsync(system), ActionAsync(system)
        self.off, self.mis = OffboardAsync(system), MissionAsync(system)
        self.par = ParamAsync(system)
        return self

    async def health(self) -> Any:
        return await self.tel.health()

    async def position_ned(self) -> tuple[float, float, float]:
        p = (await self.tel.position_velocity_ned()).position
        return p.north_m, p.east_m, p.down_m

    async def in_air(self) -> bool:
        return bool(await self.tel.in_air())

    async def armed(self) -> bool:
        return bool(await self.tel.armed())

    async def flight_mode(self) -> str:
        return str((await self.tel.flight_mode()).name)

    async def home(self) -> tuple[float, float, float]:
        h = await self.tel.home()
        return h.latitude_deg, h.longitude_deg, h.absolute_altitude_m

    async def param_names(self) -> list[str]:
        ps = await self.par.get_all_params()
        return [p.name for p in (*ps.int_params, *ps.float_params)]

    async def arm(self) -> None:
        await self.act.arm()

    async def set_takeoff_altitude(self, alt_m: float) -> None:
        await self.act.set_takeoff_altitude(alt_m)

    async def takeoff(self) -> None:
        await self.act.takeoff()

    async def land(self) -> None:
        await self.act.land()

    async def offboard_position(self, n: float, e: float, d: float, yaw_deg: float) -> None:
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw

        await self.off.set_position_ned(PositionNedYaw(n, e, d, yaw_deg))

    async def offboard_velocity(self, vn: float, ve: float, vd: float, yaw: float) -> None:
        from mavsdk.asyncio.plugins.offboard import VelocityNedYaw

        await self.off.set_velocity_ned(VelocityNedYaw(vn, ve, vd, yaw))

    async def offboard_attitude(self, roll: float, pitch: float, yaw: float, th: float) -> None:
        from mavsdk.asyncio.plugins.offboard import Attitude

        await self.off.set_attitude(Attitude(roll, pitch, yaw, th))

    async def offboard_start(self) -> None:
        await self.off.start()

    async def offboard_stop(self) -> None:
        await self.off.stop()

    async def upload_mission(self, wps: list[tuple[float, float, float]], speed: float) -> None:
        from mavsdk.asyncio.plugins.mission import MissionItem, MissionPlan

        items = [MissionItem(latitude_deg=la, longitude_deg=lo, relative_altitude_m=alt,
                             speed_m_s=speed, is_fly_through=True, acceptance_radius_m=1.0)
                 for la, lo, alt in wps]
        await self.mis.set_return_to_launch_after_mission(False)
        await self.mis.upload_mission(MissionPlan(items))

    async def start_mission(self) -> None:
        await self.mis.start_mission()

    async def mission_finished(self) -> bool:
        return bool(await self.mis.is_mission_finished())

    async def close(self) -> None:
        await self.sdk.__aexit__(None, None, None)


async def _first(gen: Any) -> Any:
    async for x in gen:
        return x
    raise AssertionError("stream ended")


class GrpcDrone(Drone):
    """``mavsdk_grpc`` (the classic API): ``System().connect`` starts its ``mavsdk_server``."""

    @classmethod
    async def connect(cls, url: str, grpc_port: int) -> GrpcDrone:
        import mavsdk_grpc

        self = cls()
        self.sys = mavsdk_grpc.System(port=grpc_port)
        await self.sys.connect(system_address=url)

        async def connected() -> bool:
            return bool((await _first(self.sys.core.connection_state())).is_connected)

        await until(connected, 30.0, "mavsdk_server to see the vehicle")
        return self

    async def health(self) -> Any:
        return await _first(self.sys.telemetry.health())

    async def position_ned(self) -> tuple[float, float, float]:
        p = (await _first(self.sys.telemetry.position_velocity_ned())).position
        return p.north_m, p.east_m, p.down_m

    async def in_air(self) -> bool:
        return bool(await _first(self.sys.telemetry.in_air()))

    async def armed(self) -> bool:
        return bool(await _first(self.sys.telemetry.armed()))

    async def flight_mode(self) -> str:
        return str((await _first(self.sys.telemetry.flight_mode())).name)

    async def home(self) -> tuple[float, float, float]:
        h = await _first(self.sys.telemetry.home())
        return h.latitude_deg, h.longitude_deg, h.absolute_altitude_m

    async def param_names(self) -> list[str]:
        ps = await self.sys.param.get_all_params()
        return [p.name for p in (*ps.int_params, *ps.float_params)]

    async def arm(self) -> None:
        await self.sys.action.arm()

    async def set_takeoff_altitude(self, alt_m: float) -> None:
        await self.sys.action.set_takeoff_altitude(alt_m)

    async def takeoff(self) -> None:
        await self.sys.action.takeoff()

    async def land(self) -> None:
        await self.sys.action.land()

    async def offboard_position(self, n: float, e: float, d: float, yaw_deg: float) -> None:
        from mavsdk_grpc.offboard import PositionNedYaw

        await self.sys.offboard.set_position_ned(PositionNedYaw(n, e, d, yaw_deg))

    async def offboard_velocity(self, vn: float, ve: float, vd: float, yaw: float) -> None:
        from mavsdk_grpc.offboard import VelocityNedYaw

        await self.sys.offboard.set_velocity_ned(VelocityNedYaw(vn, ve, vd, yaw))

    async def offboard_attitude(self, roll: float, pitch: float, yaw: float, th: float) -> None:
        from mavsdk_grpc.offboard import Attitude

        await self.sys.offboard.set_attitude(Attitude(roll, pitch, yaw, th))

    async def offboard_start(self) -> None:
        await self.sys.offboard.start()

    async def offboard_stop(self) -> None:
        await self.sys.offboard.stop()

    async def upload_mission(self, wps: list[tuple[float, float, float]], speed: float) -> None:
        from mavsdk_grpc.mission import MissionItem, MissionPlan

        nan = float("nan")
        items = [MissionItem(la, lo, alt, speed, True, nan, nan, MissionItem.CameraAction.NONE,
                             nan, nan, 1.0, nan, nan, MissionItem.VehicleAction.NONE)
                 for la, lo, alt in wps]
        await self.sys.mission.set_return_to_launch_after_mission(False)
        await self.sys.mission.upload_mission(MissionPlan(items))

    async def start_mission(self) -> None:
        await self.sys.mission.start_mission()

    async def mission_finished(self) -> bool:
        return bool(await self.sys.mission.is_mission_finished())

    async def close(self) -> None:
        self.sys._stop_mavsdk_server()


async def fly_the_examples(drone: Drone, hover_thrust: float, out: dict[str, Any]) -> None:
    """The examples' sequence; ``out`` collects what the test asserts on."""
    # every example: wait for the global position estimate and the home position
    async def healthy() -> bool:
        h = await drone.health()
        return bool(h.is_global_position_ok and h.is_home_position_ok)

    await until(healthy, 30.0, "health: global position and home ok")
    out["health"] = await drone.health()
    names = await drone.param_names()  # all_params.py
    out["n_params"] = len(names)
    out["has_COM_OF_LOSS_T"] = "COM_OF_LOSS_T" in names

    # takeoff_and_land.py
    await drone.set_takeoff_altitude(1.5)
    await drone.arm()
    await drone.takeoff()

    async def up() -> bool:  # PX4 reports Hold once the take-off altitude is reached
        return (await drone.in_air() and await drone.flight_mode() == "HOLD"
                and (await drone.position_ned())[2] < -1.0)

    await until(up, 30.0, "take-off to 1.5 m")
    out["takeoff_d"] = (await drone.position_ned())[2]

    # offboard_position_ned.py: a set-point first, then start
    n0, e0, d0 = await drone.position_ned()
    await drone.offboard_position(n0, e0, d0, 0.0)
    await drone.offboard_start()
    out["mode_offboard"] = await drone.flight_mode()
    await drone.offboard_position(n0 + 1.0, e0, -1.5, 0.0)

    async def there() -> bool:
        n, e, d = await drone.position_ned()
        return math.dist((n, e, d), (n0 + 1.0, e0, -1.5)) < 0.2

    await until(there, 20.0, "offboard position 1 m north")
    # offboard_velocity_ned.py: 0.5 m/s east for 2 s, then stop
    _n, e_before, _d = await drone.position_ned()
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        await drone.offboard_velocity(0.0, 0.5, 0.0, 0.0)
        await asyncio.sleep(0.05)
    await drone.offboard_velocity(0.0, 0.0, 0.0, 0.0)
    out["velocity_east_m"] = (await drone.position_ned())[1] - e_before
    # offboard_attitude.py: level at hover thrust for 1 s
    await drone.offboard_attitude(0.0, 0.0, 0.0, hover_thrust)
    await asyncio.sleep(1.0)
    out["mode_attitude"] = await drone.flight_mode()
    out["attitude_d"] = (await drone.position_ned())[2]
    await drone.offboard_position(*(await drone.position_ned()), 0.0)
    await drone.offboard_stop()

    # takeoff_and_land.py: land, then PX4 disarms on its own
    await drone.land()

    async def disarmed() -> bool:
        return not await drone.armed()

    await until(disarmed, 30.0, "landing and auto-disarm")

    # mission.py: two waypoints 4 m away at 2 m, then land where it ends
    lat, lon, alt = await drone.home()
    o = GeoOrigin(lat, lon, alt)
    wps = [(*to_global(o, 4.0, 0.0, 0.0)[:2], 2.0), (*to_global(o, 4.0, 3.0, 0.0)[:2], 2.0)]
    await drone.upload_mission(wps, 3.0)
    await drone.arm()
    await drone.start_mission()
    out["mode_mission"] = await drone.flight_mode()

    async def finished() -> bool:
        return await drone.mission_finished()

    await until(finished, 40.0, "the mission to finish")
    out["mission_end_ne"] = (await drone.position_ned())[:2]
    await drone.land()
    await until(disarmed, 30.0, "landing after the mission")
