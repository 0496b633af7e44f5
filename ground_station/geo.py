"""Flat-earth conversion between GPS coordinates and a local north/east frame around home.

Local tangent plane at the reference point with the WGS-84 radii of curvature taken at its
latitude (meridional radius for north, prime-vertical radius times cos(latitude) for east): the
same convention as the vehicle (firmware_py.geo.LocalFrame), so a target the report rebuilds from
a mission's lat/lon is the point the vehicle's navigator flies to. (A spherical Earth, as
ArduPilot uses, differs from it by 0.3-0.7 % of the distance depending on latitude: 2.6 cm over
4 m at Adama's 8.5 deg N, as large as the tracking error the report measures.) The flat-earth error
itself is below 1 cm at 1 km from the reference point.
"""

from __future__ import annotations

import math

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)


def _m_per_rad(ref_lat_deg: float) -> tuple[float, float]:
    """(metres north per radian of latitude, metres east per radian of longitude) at ref_lat_deg."""
    s = math.sin(math.radians(ref_lat_deg))
    w = math.sqrt(1.0 - _E2 * s * s)
    r_north = WGS84_A_M * (1.0 - _E2) / (w * w * w)
    r_east = WGS84_A_M / w * math.cos(math.radians(ref_lat_deg))
    return r_north, r_east


def ne_from_geo(
    lat_deg: float, lon_deg: float, ref_lat_deg: float, ref_lon_deg: float
) -> tuple[float, float]:
    """(north_m, east_m) of (lat, lon) relative to the reference point."""
    r_n, r_e = _m_per_rad(ref_lat_deg)
    dlon = (lon_deg - ref_lon_deg + 180.0) % 360.0 - 180.0
    return math.radians(lat_deg - ref_lat_deg) * r_n, math.radians(dlon) * r_e


def geo_from_ne(north_m: float, east_m: float, ref_lat_deg: float, ref_lon_deg: float) -> tuple[float, float]:
    """(lat_deg, lon_deg) of the point north_m, east_m from the reference point."""
    r_n, r_e = _m_per_rad(ref_lat_deg)
    lon = ref_lon_deg + math.degrees(east_m / r_e)
    return ref_lat_deg + math.degrees(north_m / r_n), (lon + 180.0) % 360.0 - 180.0
