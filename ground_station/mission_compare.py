"""One semantic comparison of a mission as sent with the mission the vehicle stored.

MAVLink lets an autopilot store a mission differently from what it was sent without changing what
it flies; those differences are *notes*, never failures:

* INT frames and their non-INT twins (GLOBAL_INT 5 = GLOBAL 0, GLOBAL_RELATIVE_ALT_INT 6 = 3,
  GLOBAL_TERRAIN_ALT_INT 11 = 10), and any frame of a command without a position (RTL, DO_*);
* parameters the command does not use (reserved by the spec, or dropped by the autopilot:
  `Profile.ignored_params`), NaN ("use the default") coming back as a number;
* storage quantisation: degE7 latitude/longitude, float32 or cm altitudes, float32 params;
* item 0 of an ArduPilot vehicle, which it overwrites with its own home;
* `current` and `autocontinue` flags (ArduPilot always reports autocontinue 1).

Real differences fail: count, order/command, a position more than 1 cm away horizontally
(`POSITION_TOLERANCE_M`) or an altitude more than 1 cm off, a used parameter that differs beyond
float32 rounding, a frame whose altitude reference differs (e.g. absolute vs relative).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from ground_station.missionfile import MissionItem, command_name
from ground_station.profiles import Profile

POSITION_TOLERANCE_M = 0.01
ALTITUDE_TOLERANCE_M = 0.01
_EARTH_RADIUS_M = 6_371_000.0
#: frame -> (its altitude reference class); twins share a class
_FRAME_CLASS = {
    0: "global",
    5: "global",
    3: "relative",
    6: "relative",
    10: "terrain",
    11: "terrain",
    1: "local_ned",
    2: "mission",
    4: "local_enu",
}
_GLOBAL = frozenset({"global", "relative", "terrain"})
_NAV_WITH_POSITION = frozenset({16, 17, 18, 19, 21, 22, 82})  # WAYPOINT, LOITER_*, LAND, TAKEOFF, SPLINE


@dataclass
class MissionComparison:
    differences: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def same(self) -> bool:
        return not self.differences


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _horizontal_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    dn = math.radians(lat2 - lat1) * _EARTH_RADIUS_M
    de = math.radians(lon2 - lon1) * _EARTH_RADIUS_M * math.cos(math.radians((lat1 + lat2) / 2))
    return math.hypot(dn, de)


def _num(v: float) -> float:
    return 0.0 if not math.isfinite(v) else v


def _same_param(a: float, b: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    if math.isnan(a) or math.isnan(b):
        return False
    return _f32(a) == _f32(b) or abs(a - b) <= 1e-6 * max(1.0, abs(a))


def _compare_position(
    i: int, a: MissionItem, b: MissionItem, unused: frozenset[int], cls: str, out: MissionComparison
) -> None:
    where = f"item {i} ({command_name(a.command)})"
    if cls in _GLOBAL:
        ax, ay, bx, by = _num(a.x), _num(a.y), _num(b.x), _num(b.y)
        if (ax, ay) == (0.0, 0.0) or (bx, by) == (0.0, 0.0):  # "here": lat/lon 0 (or NaN)
            d = 0.0 if (ax, ay) == (bx, by) else math.inf
        else:
            d = _horizontal_m(ax, ay, bx, by)
    else:
        d = math.hypot(_num(a.x) - _num(b.x), _num(a.y) - _num(b.y))
    if d > POSITION_TOLERANCE_M and not {5, 6} <= unused:
        how_far = f"{d:.3f} m from the file"
        if math.isinf(d):
            how_far = "lat/lon 0 ('here', or not known yet) on one side"
        out.differences.append(
            f"{where}: position {how_far} ({b.x!r}, {b.y!r} stored, {a.x!r}, {a.y!r} in the file)"
        )
    elif d > 0.0:
        out.notes.append(f"{where}: position stored {d * 1000:.1f} mm away (storage rounding or unused)")
    dz = abs(_num(a.z) - _num(b.z))
    if 7 in unused:
        if dz > 0:
            out.notes.append(f"{where}: altitude {b.z!r} (unused by the command)")
    elif dz > ALTITUDE_TOLERANCE_M:
        out.differences.append(f"{where}: altitude {b.z!r} m vs {a.z!r} m in the file ({dz:.3f} m)")
    elif dz > 0.0:
        out.notes.append(f"{where}: altitude stored {dz * 1000:.1f} mm off (storage quantisation)")


def _compare_item(i: int, a: MissionItem, b: MissionItem, profile: Profile, out: MissionComparison) -> None:
    where = f"item {i} ({command_name(a.command)})"
    if a.command != b.command:
        out.differences.append(
            f"item {i}: command {command_name(b.command)} stored, {command_name(a.command)} in the file"
        )
        return
    unused = profile.unused_params(a.command)
    has_position = a.command in _NAV_WITH_POSITION
    ca, cb = _FRAME_CLASS.get(a.frame, str(a.frame)), _FRAME_CLASS.get(b.frame, str(b.frame))
    if a.frame != b.frame:
        if ca == cb or not has_position:
            out.notes.append(f"{where}: frame {b.frame} stored for {a.frame} (equivalent here)")
        else:
            out.differences.append(f"{where}: frame {b.frame} stored, {a.frame} in the file")
            return
    for k in (1, 2, 3, 4):
        u, v = getattr(a, f"param{k}"), getattr(b, f"param{k}")
        if _same_param(u, v):
            continue
        if k in unused or (math.isnan(u) and v == 0.0):
            out.notes.append(f"{where}: param{k} {v!r} stored for {u!r} (unused by the command)")
        else:
            out.differences.append(f"{where}: param{k} {v!r} stored, {u!r} in the file")
    if has_position or not {5, 6, 7} <= unused:
        _compare_position(i, a, b, unused, ca, out)
    if a.autocontinue != b.autocontinue:
        out.notes.append(f"{where}: autocontinue {b.autocontinue} stored for {a.autocontinue}")


def compare_missions(
    sent: Sequence[MissionItem], stored: Sequence[MissionItem], profile: Profile
) -> MissionComparison:
    """Compare what was uploaded (`sent`) with what the vehicle returned (`stored`)."""
    out = MissionComparison()
    if len(sent) != len(stored):
        out.differences.append(f"vehicle has {len(stored)} items, {len(sent)} were uploaded")
        return out
    for i, (a, b) in enumerate(zip(sent, stored)):
        if i == 0 and profile.item0_is_vehicle_home:
            probe = MissionComparison()
            _compare_item(i, a, b, profile, probe)
            for d in probe.differences + probe.notes:
                out.notes.append(f"{d} (item 0 is {profile.label}'s own home)")
            continue
        _compare_item(i, a, b, profile, out)
    return out
