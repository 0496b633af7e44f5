"""Analysis of a flight by an autopilot other than the project's: the planned path as straight legs.

ArduCopter and PX4 do not run the project's minimum-jerk planner, so nothing is compared with it.
The planned path is the polyline home (where the mission started) -> target -> target ...
(TAKEOFF straight up, LAND straight down, RTL straight to home: the real RTL first climbs to
RTL_ALT, so RTL legs are left out of the cross-track statistics and a note says so).

* cross-track error: 3-D and horizontal distance of each position sample (AUTO, armed) from the
  leg the vehicle was on (the leg ending at the item MISSION_CURRENT names);
* miss distance: closest approach to each target while it was current, against the vehicle's own
  acceptance radius (ArduCopter WPNAV_RADIUS in cm, PX4 NAV_ACC_RAD in m, converted by the
  profile), so "within radius" means what the autopilot means by reaching a waypoint;
* completed: the final item was reached (MISSION_ITEM_REACHED), or it is a NAV_LAND / RTL that
  became current during the mission and the vehicle disarmed afterwards (ArduCopter reports no
  reached event for it). "Became current": a MISSION_CURRENT named it, or the vehicle reported the
  item just before it reached (ArduCopter then moves on to the next item). A short final descent
  can carry a single MISSION_CURRENT naming the LAND, the one sent on the change: on a lossy link
  that one message may be all there was, so it alone must not decide.
"""

from __future__ import annotations

import math
from typing import Any

from ground_station.missionfile import COMMAND_NAMES, MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH
from ground_station.profiles import Profile
from ground_station.record import FlightRecord
from ground_station.reference import Target

Vec = tuple[float, float, float]


def point_to_segment_m(p: Vec, a: Vec, b: Vec, *, horizontal: bool = False) -> float:
    """Distance from p to the segment a-b (3-D, or in the north-east plane)."""
    dims = 2 if horizontal else 3
    ab = [b[k] - a[k] for k in range(dims)]
    ap = [p[k] - a[k] for k in range(dims)]
    den = sum(c * c for c in ab)
    f = 0.0 if den == 0.0 else max(0.0, min(1.0, sum(ab[k] * ap[k] for k in range(dims)) / den))
    return math.sqrt(sum((ap[k] - f * ab[k]) ** 2 for k in range(dims)))


def mission_window(rec: FlightRecord, profile: Profile) -> tuple[float | None, float | None]:
    """First instant armed in AUTO .. first disarm after it (vehicle time)."""
    auto = profile.mode("AUTO").custom_mode
    t_start = next((t for t, mode, armed in rec.heartbeats if mode == auto and armed), None)
    if t_start is None:
        return None, None
    t_end = next((t for t, _m, armed in rec.heartbeats if t > t_start and not armed), None)
    return t_start, t_end


def _current_at(rec: FlightRecord, t: float, t_start: float) -> int:
    """The furthest item MISSION_CURRENT has named from the mission's start `t_start` to t:
    ArduCopter resets it to 1 when the mission ends, while the vehicle still stands armed at the
    landing point (DO_JUMP is not followed). What it named before the start (the previous flight's
    last item, still reported until the new mission starts) does not count."""
    seq = 0
    for tc, s in rec.current:
        if tc > t:
            break
        if tc >= t_start:
            seq = max(seq, s)
    return seq


def leg_index(targets: list[Target], seq: int) -> int:
    """Index of the target the vehicle flies to when MISSION_CURRENT is `seq`."""
    for k, tg in enumerate(targets):
        if tg.seq >= seq:
            return k
    return len(targets) - 1


def cross_track(
    rec: FlightRecord,
    targets: list[Target],
    t_s: list[float],
    pos: list[Vec],
    window: tuple[float, float],
    start: Vec,
) -> tuple[list[tuple[float, float, float]], list[tuple[Vec, Vec, int]]]:
    """[(t, 3-D error, horizontal error)] over the window (RTL legs excluded) and the legs drawn."""
    legs = [(start if k == 0 else targets[k - 1].ne_up_m, tg.ne_up_m, tg.seq) for k, tg in enumerate(targets)]
    out = []
    for t, p in zip(t_s, pos):
        if not window[0] <= t <= window[1] or not targets:
            continue
        k = leg_index(targets, _current_at(rec, t, window[0]))
        if targets[k].command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            continue
        a, b, _seq = legs[k]
        out.append((t, point_to_segment_m(p, a, b), point_to_segment_m(p, a, b, horizontal=True)))
    return out, legs


def waypoint_entries(
    rec: FlightRecord,
    targets: list[Target],
    t_s: list[float],
    pos: list[Vec],
    window: tuple[float, float],
    radius_m: float | None,
) -> list[dict[str, Any]]:
    """Per target: miss distance (closest approach while it or the next one was current: the switch
    comes at the acceptance radius) vs the acceptance radius."""
    wps = []
    in_window = [(t, p) for t, p in zip(t_s, pos) if window[0] <= t <= window[1]]
    legs_at = [leg_index(targets, _current_at(rec, t, window[0])) for t, _p in in_window]
    for k, tg in enumerate(targets):
        ds = [math.dist(p, tg.ne_up_m) for (_t, p), leg in zip(in_window, legs_at) if leg in (k, k + 1)]
        reached = [t for t, s in rec.reached if s == tg.seq]
        miss = min(ds) if ds else None
        radius = radius_m if tg.command not in (MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH) else None
        wps.append(
            {
                "seq": tg.seq,
                "command": COMMAND_NAMES.get(tg.command, str(tg.command)),
                "target_north_east_up_m": list(tg.ne_up_m),
                "acceptance_radius_m": radius,
                "started": bool(ds),
                "reached": bool(reached),
                "reached_t_s": reached[0] if reached else None,
                "miss_distance_m": miss,
                "within_acceptance_radius": None if miss is None or radius is None else miss <= radius,
                "distance_at_reached_m": None,
            }
        )
    return wps


def completed(rec: FlightRecord, targets: list[Target], t_end: float | None,
              t_start: float | None = None) -> bool:
    """Whether the mission completed (module docstring); `t_start`..`t_end` is the mission window
    (armed in AUTO .. the disarm): a final LAND/RTL must have become current inside it."""
    if not targets:
        return False
    last = targets[-1]
    if any(s == last.seq for _t, s in rec.reached):
        return True
    if last.command not in (MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH) or t_end is None:
        return False
    lo = -math.inf if t_start is None else t_start
    if any(lo <= t <= t_end for t, s in rec.current if s == last.seq):
        return True
    before = last.seq - 1  # the item ArduCopter leaves for the LAND / RTL when it reaches it
    return (len(targets) > 1 and targets[-2].seq == before
            and any(lo <= t <= t_end for t, s in rec.reached if s == before))


def stats(xt: list[tuple[float, float, float]]) -> dict[str, Any]:
    if not xt:
        return {"samples": 0}
    e3 = [e for _t, e, _h in xt]
    eh = [h for _t, _e, h in xt]
    return {
        "samples": len(xt),
        "max_m": max(e3),
        "rms_m": math.sqrt(sum(e * e for e in e3) / len(e3)),
        "max_horizontal_m": max(eh),
        "rms_horizontal_m": math.sqrt(sum(e * e for e in eh) / len(eh)),
    }
