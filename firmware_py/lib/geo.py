"""Geodetic <-> local NED conversion about one origin (the vehicle's home).

Design
------
The vehicle flies a few kilometres at most, so a local tangent plane at the origin is exact to
well below the controllers' tracking error: north = dlat * R_N, east = dlon * R_E * cos(lat0),
down = -(alt - alt0), with the WGS-84 meridional radius R_N and prime-vertical radius R_E taken at
the origin's latitude. The error of this flat-earth approximation is below 1 cm at 1 km from the
origin (quadratic in distance), far smaller than the 1e-7 deg (~1.1 cm) resolution of the
MAVLink integer coordinates.

Altitudes are metres above mean sea level (AMSL) for ``alt_m``; "relative altitude" is above the
origin (home). The firmware's ``VehicleState.pos_ned_m`` is measured from this origin, so the
SITL plant and any ground station see the same lat/lon for the same NED point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)


@dataclass(frozen=True)
class LocalFrame:
    """Tangent-plane NED frame at (lat0_deg, lon0_deg, alt0_m AMSL)."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float

    def __post_init__(self) -> None:
        for name in ("lat0_deg", "lon0_deg", "alt0_m"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"LocalFrame: {name} must be finite, got {v!r}")
        if abs(self.lat0_deg) > 89.0:
            raise ValueError(f"LocalFrame: latitude {self.lat0_deg} too close to a pole (|lat| <= 89)")
        if abs(self.lon0_deg) > 180.0:
            raise ValueError(f"LocalFrame: longitude {self.lon0_deg} outside [-180, 180]")
        s = math.sin(math.radians(self.lat0_deg))
        w = math.sqrt(1.0 - _E2 * s * s)
        r_n = WGS84_A_M * (1.0 - _E2) / (w * w * w)  # meridional radius of curvature
        r_e = WGS84_A_M / w  # prime-vertical radius
        # computed once: to_ned/to_global run every step in the plant and the firmware
        object.__setattr__(self, "_radii_m", (r_n, r_e * math.cos(math.radians(self.lat0_deg))))

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(north, east, down) [m] of a point given AMSL altitude."""
        r_n, r_e = self._radii_m
        dlon = math.remainder(lon_deg - self.lon0_deg, 360.0)
        return (math.radians(lat_deg - self.lat0_deg) * r_n, math.radians(dlon) * r_e,
                -(alt_m - self.alt0_m))

    def to_global(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL) of a local NED point."""
        r_n, r_e = self._radii_m
        lon = self.lon0_deg + math.degrees(east_m / r_e)
        lon = math.remainder(lon, 360.0)
        return (self.lat0_deg + math.degrees(north_m / r_n), lon, self.alt0_m - down_m)
