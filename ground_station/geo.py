"""Flat-earth conversion between GPS coordinates and a local north/east frame around home.

A thin wrapper around the vehicle's own :class:`firmware_py.lib.geo.LocalFrame` (local tangent plane
with the WGS-84 radii of curvature at the reference latitude), so a target the report rebuilds
from a mission's lat/lon is exactly the point the vehicle's navigator flies to. (A spherical
Earth, as ArduPilot uses, differs by 0.3-0.7 % of the distance: 2.6 cm over 4 m at Adama's
8.5 deg N, as large as the tracking error the report measures.)
"""

from __future__ import annotations

from firmware_py.lib.geo import LocalFrame


def ne_from_geo(
    lat_deg: float, lon_deg: float, ref_lat_deg: float, ref_lon_deg: float
) -> tuple[float, float]:
    """(north_m, east_m) of (lat, lon) relative to the reference point."""
    n, e, _ = LocalFrame(ref_lat_deg, ref_lon_deg, 0.0).to_ned(lat_deg, lon_deg, 0.0)
    return n, e


def geo_from_ne(north_m: float, east_m: float, ref_lat_deg: float, ref_lon_deg: float) -> tuple[float, float]:
    """(lat_deg, lon_deg) of the point north_m, east_m from the reference point."""
    lat, lon, _ = LocalFrame(ref_lat_deg, ref_lon_deg, 0.0).to_global(north_m, east_m, 0.0)
    return lat, lon
