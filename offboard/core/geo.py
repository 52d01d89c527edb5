"""Local NED <-> WGS-84 around an origin, as PX4's ``MapProjection`` does it (azimuthal
equidistant on a sphere of the Earth's mean radius): how the simulated vehicle reports a global
position (GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION) and reads mission items given in
latitude / longitude. Pure functions; angles in degrees outside, metres and NED inside."""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Where local NED (0, 0, 0) is: latitude, longitude (deg) and altitude AMSL (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


# PX4 SITL's default home (PX4_HOME_LAT / PX4_HOME_LON / PX4_HOME_ALT): Zurich, Irchel park
PX4_SITL_ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def to_global(o: GeoOrigin, north_m: float, east_m: float, down_m: float) -> tuple[float, ...]:
    """NED metres -> (lat deg, lon deg, alt AMSL m)."""
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    lat0, lon0 = math.radians(o.lat_deg), math.radians(o.lon_deg)
    if c < 1e-12:
        return o.lat_deg, o.lon_deg, o.alt_m - down_m
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(
        y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c
    )
    return math.degrees(lat), math.degrees(lon), o.alt_m - down_m


def to_local(o: GeoOrigin, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, ...]:
    """(lat deg, lon deg, alt AMSL m) -> NED metres."""
    lat0, lon0 = math.radians(o.lat_deg), math.radians(o.lon_deg)
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    cos_d = math.cos(lon - lon0)
    arg = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * cos_d
    arg = max(-1.0, min(1.0, arg))
    c = math.acos(arg)
    k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * cos_d)
    east = k * math.cos(lat) * math.sin(lon - lon0)
    return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, o.alt_m - alt_m
