"""Flat-earth conversion between GPS coordinates and a local north/east frame around home.

Equirectangular approximation with ArduPilot's scaling (1e-7 degree of latitude =
0.011131884502145034 m, i.e. a sphere of radius 6378100 m; longitude scaled by cos(latitude)
of the reference point). Exact to millimetres over the few hundred metres a mission spans.
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6378100.0
_M_PER_DEG = EARTH_RADIUS_M * math.pi / 180.0


def ne_from_geo(
    lat_deg: float, lon_deg: float, ref_lat_deg: float, ref_lon_deg: float
) -> tuple[float, float]:
    """(north_m, east_m) of (lat, lon) relative to the reference point."""
    n = (lat_deg - ref_lat_deg) * _M_PER_DEG
    dlon = (lon_deg - ref_lon_deg + 180.0) % 360.0 - 180.0
    e = dlon * _M_PER_DEG * math.cos(math.radians(ref_lat_deg))
    return n, e


def geo_from_ne(north_m: float, east_m: float, ref_lat_deg: float, ref_lon_deg: float) -> tuple[float, float]:
    """(lat_deg, lon_deg) of the point north_m, east_m from the reference point."""
    lat = ref_lat_deg + north_m / _M_PER_DEG
    lon = ref_lon_deg + east_m / (_M_PER_DEG * math.cos(math.radians(ref_lat_deg)))
    return lat, lon
