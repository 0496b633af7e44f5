"""Analysis of a flight record: tracking error, miss distances, completion (see ground_station.report)."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

from ground_station.geo import ne_from_geo
from ground_station.missionfile import (
    COMMAND_NAMES,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
)
from ground_station.record import FlightRecord
from ground_station.reference import (
    NAV_PARAM_DEFAULTS,
    Segment,
    Target,
    _interp,
    build_reference,
    mission_targets,
    vehicle_reference,
)


@dataclass
class Analysis:
    summary: dict[str, Any]
    t_s: list[float]
    pos: list[tuple[float, float, float]]  # actual north, east, up [m]
    ref: list[tuple[float, float, float] | None]  # rebuilt reference (None outside the mission)
    targets: list[Target]
    segments: list[Segment]
    window: tuple[float, float] | None
    track_window: tuple[float, float] | None = None  # where tracking statistics are taken
    vehicle_ref: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)
    legs: list[tuple[tuple[float, float, float], tuple[float, float, float], int]] = field(
        default_factory=list
    )
    cross_track: list[tuple[float, float, float]] = field(default_factory=list)  # t, 3-D, horizontal [m]
    autopilot: str = ""


def actual_positions(
    rec: FlightRecord, home: tuple[float, float, float]
) -> tuple[list[float], list[tuple[float, float, float]], str]:
    """(t, north/east/up from home [m], source). LOCAL_POSITION_NED is preferred (float metres,
    no 1e-7 deg ~ 1 cm rounding) when its origin is home, i.e. it agrees with GLOBAL_POSITION_INT
    within 5 cm (median over common time stamps); otherwise GLOBAL_POSITION_INT."""
    g = [(t, (*ne_from_geo(lat, lon, home[0], home[1]), rel)) for t, lat, lon, rel in rec.gpos]
    loc = [(t, (x, y, -z)) for t, x, y, z in rec.lpos]
    if loc and g:
        gd = dict(g)
        diffs = sorted(math.dist(p, gd[t]) for t, p in loc if t in gd)
        if diffs and diffs[len(diffs) // 2] < 0.05:
            return [t for t, _p in loc], [p for _t, p in loc], "LOCAL_POSITION_NED (origin home, checked)"
    if g:
        return [t for t, _p in g], [p for _t, p in g], "GLOBAL_POSITION_INT"
    if loc:
        return [t for t, _p in loc], [p for _t, p in loc], "LOCAL_POSITION_NED"
    return [], [], "none"


def _axis_stats(errs: list[tuple[float, float, float]], prefix: str = "") -> dict[str, Any]:
    if not errs:
        return {}
    norm = [math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2) for e in errs]
    out: dict[str, Any] = {
        f"{prefix}max_m": max(norm),
        f"{prefix}rms_m": math.sqrt(sum(x * x for x in norm) / len(norm)),
    }
    for k, name in enumerate(("north", "east", "up")):
        out[f"{prefix}max_abs_{name}_m"] = max(abs(e[k]) for e in errs)
        out[f"{prefix}rms_{name}_m"] = math.sqrt(sum(e[k] ** 2 for e in errs) / len(errs))
    return out


def analyse(rec: FlightRecord, *, source: str = "log") -> Analysis:
    """The analysis that fits the autopilot that flew: the project's firmware against its own
    minimum-jerk planner (rebuilt), any other autopilot against straight legs (ground_station.legs)."""
    profile = rec.profile()
    if not rec.mission_items() and rec.asmc:
        an = _analyse_vehicle_reference(rec, source)
    elif profile.minimum_jerk_reference:
        an = _analyse_minjerk(rec, source=source)
    else:
        an = _analyse_legs(rec, source)
    an.autopilot = profile.label
    an.summary["autopilot"] = profile.label
    return an


def _analyse_vehicle_reference(rec: FlightRecord, source: str) -> Analysis:
    """A log without a mission from the project's firmware following a planned trajectory (the
    thesis study's flights, ``python -m sitl.sim --case``): nothing to rebuild, so the reference is
    the vehicle's own (ASMC_STATUS.pos_ref_ned), while armed; no waypoints, no completion."""
    from ground_station.record import ReportError

    if rec.home is None:
        raise ReportError("no mission and no HOME_POSITION in the log: no frame for the positions")
    t_s, pos, pos_source = actual_positions(rec, rec.home)
    vref = vehicle_reference(rec)
    vt = [t for t, _p in vref]
    t0 = next((t for t, _m, a in rec.heartbeats if a), vt[0] if vt else None)
    t_end = vt[-1] if vt else None
    t1 = next((t for t, _m, a in rec.heartbeats if t0 is not None and t > t0 and not a), t_end)
    window = (t0, t1) if t0 is not None and t1 is not None else None
    ref = [
        vehicle_reference_at(vref, vt, t, max_gap_s=0.2) if window and window[0] <= t <= window[1] else None
        for t in t_s
    ]
    errs = [(p[0] - r[0], p[1] - r[1], p[2] - r[2]) for p, r in zip(pos, ref) if r is not None]
    tracking = {"samples": len(errs), "window_t_s": list(window) if window else None, **_axis_stats(errs)}
    summary = _basic_summary(rec, source, rec.home, [], pos_source)
    summary.update(
        {
            "mission_from": "none: a trajectory flight",
            "reference": {"kind": "the vehicle's own (ASMC_STATUS.pos_ref_ned): no mission in the log"},
            "mission_start_t_s": window[0] if window else None,
            "mission_end_t_s": window[1] if window else None,
            "duration_s": (window[1] - window[0]) if window else None,
            "completed": None,
            "waypoints": [],
            "tracking_error": tracking,
            "tracking_error_vs_vehicle_reference": tracking,
            "reference_vs_vehicle_reference": {"samples": 0},
            "reference_vs_vehicle_reference_max_m": None,
            "notes": ["no mission in the log: tracking error against the vehicle's own reference (armed)"],
        }
    )
    return Analysis(summary=summary, t_s=t_s, pos=pos, ref=ref, targets=[], segments=[], window=window,
                    track_window=window, vehicle_ref=vref)


def _record_facts(rec: FlightRecord, source: str, home: Any, items: list) -> dict[str, Any]:
    """The summary's first entries: where the log, the vehicle, home and the mission came from."""
    return {
        "source": source,
        "vehicle_sysid": rec.vehicle_sysid,
        "messages": rec.messages,
        "home_lat_lon_alt": list(home),
        "home_from": "HOME_POSITION" if rec.home is not None else "mission item 0",
        "mission_items": len(items),
        "mission_from": "vehicle (MISSION_ITEM_INT)" if rec.mission else "ground station upload",
    }


def _basic_summary(rec: FlightRecord, source: str, home: Any, items: list, pos_source: str) -> dict[str, Any]:
    return {
        **_record_facts(rec, source, home, items),
        "time_base": "vehicle time since boot [s] (time_boot_ms / time_usec of the vehicle's messages)",
        "position_source": pos_source,
        "reached_events": [{"seq": s, "t_s": t} for t, s in rec.reached],
        "statustext": [txt for _t, txt in rec.statustext][-20:],
        "log_wall_span_s": (
            rec.t_last_wall_s - rec.t_first_wall_s
            if rec.t_first_wall_s is not None and rec.t_last_wall_s is not None
            else None
        ),
    }


def _analyse_legs(rec: FlightRecord, source: str) -> Analysis:
    """Straight legs, cross-track error, miss distance against the vehicle's acceptance radius."""
    from ground_station import legs as lg

    profile = rec.profile()
    items = rec.mission_items()
    home, targets, notes, _speeds = mission_targets(items, rec.home)
    t_s, pos, pos_source = actual_positions(rec, home)
    t_start, t_end = lg.mission_window(rec, profile)
    if t_start is not None and t_end is None and t_s:
        t_end = t_s[-1]
    window = (t_start, t_end) if t_start is not None and t_end is not None else None
    radius = profile.to_si("wp_radius", rec.params)
    up = profile.units.get("wp_radius")
    if radius is None and up is not None:
        notes.append(f"{up.name} not in the log: no acceptance radius to judge the miss distances by")
    start = (0.0, 0.0, 0.0)
    if window is not None and pos:
        start = next((p for t, p in zip(t_s, pos) if t >= window[0]), pos[0])
    xt, legs = lg.cross_track(rec, targets, t_s, pos, window, start) if window else ([], [])
    wps = lg.waypoint_entries(rec, targets, t_s, pos, window, radius) if window else []
    if any(tg.command == 20 for tg in targets):
        notes.append(
            "RTL legs drawn straight to home and left out of the cross-track error "
            "(the autopilot climbs to its RTL altitude first)"
        )
    summary = _basic_summary(rec, source, home, items, pos_source)
    summary.update(
        {
            "reference": {
                "kind": "straight legs between the mission's targets (no planner model)",
                "acceptance_radius_m": radius,
                "acceptance_radius_param": None if up is None else f"{up.name} [{up.unit}]",
                "params": {k: v for k, v in rec.params.items()},
            },
            "mission_start_t_s": t_start,
            "mission_end_t_s": t_end,
            "duration_s": (t_end - t_start) if window else None,
            "completed": lg.completed(rec, targets, t_end, t_start),
            "waypoints": wps,
            "cross_track_error": lg.stats(xt),
            "tracking_error": {},
            "notes": notes,
        }
    )
    return Analysis(
        summary=summary,
        t_s=t_s,
        pos=pos,
        ref=[None] * len(t_s),
        targets=targets,
        segments=[],
        window=window,
        track_window=window,
        legs=legs,
        cross_track=xt,
    )


def _analyse_minjerk(rec: FlightRecord, *, source: str = "log") -> Analysis:
    """Rebuild the reference, compute tracking errors and per-waypoint miss distances."""
    items = rec.mission_items()
    home, targets, notes, speed_changes = mission_targets(items, rec.home)
    lim, param_source = _nav_limits(rec)
    t_s, pos, pos_source = actual_positions(rec, home)
    if not t_s:
        notes.append("no position messages (GLOBAL_POSITION_INT / LOCAL_POSITION_NED) in the log")
    actual = list(zip(t_s, pos))
    t_start, t_end = _auto_window(rec, targets, t_s)
    ground_up = 0.0
    if t_start is not None and actual:
        smp = _interp(actual, t_start) or actual[0]
        ground_up = smp[1][2]
    segments = build_reference(rec, targets, speed_changes, lim, t_start, t_end, actual, ground_up)
    ref = [_reference_at(segments, t_start, t_end, t) for t in t_s]
    track = _track_window(segments, t_end, ground_up)
    vref = vehicle_reference(rec)
    first_by_seq: dict[int, Segment] = {}
    for sg in segments:
        first_by_seq.setdefault(sg.seq, sg)
    summary: dict[str, Any] = {
        **_record_facts(rec, source, home, items),
        "reference": _reference_summary(lim, param_source, ground_up, segments),
        "time_base": "vehicle time since boot [s] (time_boot_ms / time_usec of the vehicle's messages)",
        "position_source": pos_source,
        "mission_start_t_s": t_start,
        "mission_end_t_s": t_end,
        "duration_s": (t_end - t_start) if t_start is not None and t_end is not None else None,
        "log_wall_span_s": (
            rec.t_last_wall_s - rec.t_first_wall_s
            if rec.t_first_wall_s is not None and rec.t_last_wall_s is not None
            else None
        ),
        "completed": _mission_completed(rec, targets, first_by_seq, t_end, actual),
        "reached_events": [{"seq": s, "t_s": t} for t, s in rec.reached],
        "waypoints": _waypoint_misses(rec, items, targets, first_by_seq, lim, actual, t_end),
        **_tracking_errors(segments, t_start, t_end, track, actual, ref, vref),
        "notes": notes,
        "statustext": [txt for _t, txt in rec.statustext][-20:],
    }
    window = (t_start, t_end) if t_start is not None and t_end is not None else None
    return Analysis(
        summary=summary,
        t_s=t_s,
        pos=pos,
        ref=ref,
        targets=targets,
        segments=segments,
        window=window,
        track_window=track,
        vehicle_ref=vref,
    )


def _nav_limits(rec: FlightRecord) -> tuple[dict[str, float], str]:
    """The navigator's planning parameters as logged (firmware defaults for the missing ones) and
    where they came from."""
    lim = {name: rec.params.get(name, default) for name, default in NAV_PARAM_DEFAULTS.items()}
    missing = [name for name in NAV_PARAM_DEFAULTS if name not in rec.params]
    return lim, "log" if not missing else f"log, firmware defaults for {', '.join(missing)}"


def _auto_window(
    rec: FlightRecord, targets: list[Target], t_s: list[float]
) -> tuple[float | None, float | None]:
    """Mission window: first time in AUTO and armed .. first disarm after it (vehicle time)."""
    auto = rec.profile().mode("AUTO").custom_mode
    t_start = next((t for t, mode, armed in rec.heartbeats if mode == auto and armed), None)
    if t_start is None:
        t_start = next((t for t, s in rec.current if targets and s >= targets[0].seq), None)
    t_end = None
    if t_start is not None:
        t_end = next((t for t, _m, armed in rec.heartbeats if t > t_start and not armed), None)
        if t_end is None and t_s:
            t_end = t_s[-1]
    return t_start, t_end


def _reference_at(
    segments: list[Segment], t_start: float | None, t_end: float | None, t: float
) -> tuple[float, float, float] | None:
    """The rebuilt reference at `t` (the last piece started by then), None outside the mission."""
    if not segments or t_start is None or t < t_start or (t_end is not None and t > t_end):
        return None
    active = None
    for sg in segments:
        if sg.t0_s <= t:
            active = sg
    if active is None:
        return segments[0].start_m
    return active.pos(t)


def _track_window(
    segments: list[Segment], t_end: float | None, ground_up: float
) -> tuple[float, float] | None:
    """Where tracking statistics are taken: from the first piece's start (lift-off) to touchdown
    (the descent's reference reaching the ground; afterwards it keeps sinking by design while the
    vehicle stands on the ground) or the end of the mission."""
    if not segments or t_end is None:
        return None
    last = segments[-1]
    t1 = min(t_end, last.time_at_up_s(ground_up)) if last.kind == "land" else t_end
    return (segments[0].t0_s, t1)


def _tracking_errors(
    segments: list[Segment],
    t_start: float | None,
    t_end: float | None,
    track: tuple[float, float] | None,
    actual: list[tuple[float, tuple[float, float, float]]],
    ref: list[tuple[float, float, float] | None],
    vref: list[tuple[float, tuple[float, float, float]]],
) -> dict[str, Any]:
    """Actual vs the rebuilt reference, the vehicle's own reference vs the rebuilt one, and actual
    vs the vehicle's own reference, over the tracking window (the summary's entries)."""
    in_track = [
        (t, p, r) for (t, p), r in zip(actual, ref) if r is not None and track and track[0] <= t <= track[1]
    ]
    errs = [(p[0] - r[0], p[1] - r[1], p[2] - r[2]) for _t, p, r in in_track]
    tracking: dict[str, Any] = {"samples": len(errs), "window_t_s": list(track) if track else None}
    tracking.update(_axis_stats(errs))
    gap: dict[str, Any] = {"samples": 0}
    vs_vehicle: dict[str, Any] = {"samples": 0}
    if vref and track:
        g = []
        for t, p in vref:
            r = _reference_at(segments, t_start, t_end, t)
            if r is not None and track[0] <= t <= track[1]:
                g.append((p[0] - r[0], p[1] - r[1], p[2] - r[2]))
        gap = {"samples": len(g), **_axis_stats(g)}
        vs_vehicle = _vs_vehicle_reference(in_track, vref)
    return {
        "tracking_error": tracking,
        "tracking_error_vs_vehicle_reference": vs_vehicle,
        "reference_vs_vehicle_reference": gap,
        "reference_vs_vehicle_reference_max_m": gap.get("max_m"),
    }


def _vs_vehicle_reference(
    in_track: list, vref: list[tuple[float, tuple[float, float, float]]]
) -> dict[str, Any]:
    """Actual vs the vehicle's own reference at the same instants (linear interpolation between
    ASMC_STATUS samples: < 0.5 mm for a 1 m/s^2 reference sampled at 20 Hz)."""
    vt = [t for t, _p in vref]
    e = []
    for t, p, _r in in_track:
        v = vehicle_reference_at(vref, vt, t, max_gap_s=0.2)
        if v is not None:
            e.append((p[0] - v[0], p[1] - v[1], p[2] - v[2]))
    return {"samples": len(e), **_axis_stats(e)}


def vehicle_reference_at(
    vref: list[tuple[float, tuple[float, float, float]]], vt: list[float], t: float, *, max_gap_s: float
) -> tuple[float, ...] | None:
    """The vehicle's own reference at `t`, linearly interpolated between its samples (`vt`: their
    times); None before the first, after the last or inside a gap of `max_gap_s` or more."""
    i = bisect.bisect_right(vt, t)
    if not (0 < i < len(vt) and vt[i] - vt[i - 1] < max_gap_s):
        return None
    f = (t - vt[i - 1]) / (vt[i] - vt[i - 1])
    a, b = vref[i - 1][1], vref[i][1]
    return tuple(a[j] + (b[j] - a[j]) * f for j in range(3))


def _waypoint_misses(
    rec: FlightRecord,
    items: list,
    targets: list[Target],
    first_by_seq: dict[int, Segment],
    lim: dict[str, float],
    actual: list[tuple[float, tuple[float, float, float]]],
    t_end: float | None,
) -> list[dict[str, Any]]:
    """Per waypoint: the miss distance (closest approach while the item was the target) and the
    distance when the vehicle said it was reached."""
    wps = []
    item_by_seq = {it.seq: it for it in items}
    for k, tg in enumerate(targets):
        sg = first_by_seq.get(tg.seq)
        reached = [t for t, s in rec.reached if s == tg.seq]
        goal = tg.ne_up_m
        if tg.command == MAV_CMD_NAV_TAKEOFF and sg is not None:
            goal = sg.end_m  # a takeoff climbs where the vehicle stood (with GPS not at home)
        entry: dict[str, Any] = {
            "seq": tg.seq,
            "command": COMMAND_NAMES.get(tg.command, str(tg.command)),
            "target_north_east_up_m": list(goal),
            "acceptance_radius_m": _acceptance_radius_m(tg, item_by_seq.get(tg.seq), lim["MIS_ACC_RAD_M"]),
            "started": sg is not None,
            "reached": bool(reached),
            "reached_t_s": reached[0] if reached else None,
            "miss_distance_m": None,
            "distance_at_reached_m": None,
        }
        if sg is not None and actual:
            nxt = first_by_seq.get(targets[k + 1].seq) if k + 1 < len(targets) else None
            t_lo = min(sg.t0_s, reached[0]) if reached else sg.t0_s
            t_hi = nxt.t0_s if nxt is not None else (t_end if t_end is not None else actual[-1][0])
            ds = [math.dist(p, goal) for t, p in actual if t_lo <= t <= t_hi + 1e-9]
            if ds:
                entry["miss_distance_m"] = min(ds)
            if reached:
                smp = _interp(actual, reached[0])
                if smp is not None:
                    entry["distance_at_reached_m"] = math.dist(smp[1], goal)
        wps.append(entry)
    return wps


def _acceptance_radius_m(tg: Target, item: Any, radius_default_m: float) -> float | None:
    """The vehicle's acceptance radius for a target: the WAYPOINT's param2, else MIS_ACC_RAD_M;
    None for targets the vehicle does not judge by distance."""
    if tg.command not in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LOITER_TIME):
        return None
    r = item.param2 if item is not None and tg.command == MAV_CMD_NAV_WAYPOINT else math.nan
    return float(r) if math.isfinite(r) and r > 0 else radius_default_m


def _mission_completed(
    rec: FlightRecord,
    targets: list[Target],
    first_by_seq: dict[int, Segment],
    t_end: float | None,
    actual: list[tuple[float, tuple[float, float, float]]],
) -> bool:
    """The last target reached; or, for a final LAND, a disarm after it started; or, for a final
    LAND/RTL whose MISSION_ITEM_REACHED may have been lost on a lossy link, the item made current
    and a disarm after that with the last position before it within 0.5 m of the ground target."""
    if not targets:
        return False
    last_tg = targets[-1]
    if any(s == last_tg.seq for _t, s in rec.reached):
        return True
    if last_tg.command == MAV_CMD_NAV_LAND and last_tg.seq in first_by_seq and t_end is not None:
        t_land = first_by_seq[last_tg.seq].t0_s
        if any(not armed for t, _m, armed in rec.heartbeats if t >= t_land):
            return True
    if last_tg.command not in (MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH):
        return False
    t_cur = next((t for t, seq in rec.current if seq == last_tg.seq), None)
    t_dis = None if t_cur is None else next(
        (t for t, _m, armed in rec.heartbeats if t >= t_cur and not armed), None)
    before = [p for p in actual if t_dis is not None and p[0] <= t_dis]
    return bool(before) and abs(before[-1][1][2] - last_tg.ne_up_m[2]) < 0.5


def _reference_summary(
    lim: dict[str, float], param_source: str, ground_up: float, segments: list[Segment]
) -> dict[str, Any]:
    return {
        "speed_m_s": lim["MIS_SPEED_M_S"],
        "acc_m_s2": lim["MIS_ACC_M_S2"],
        "params": lim,
        "params_from": param_source,
        "ground_up_m": ground_up,
        "segments": [
            {
                "seq": sg.seq,
                "kind": sg.kind,
                "t0_s": sg.t0_s,
                "duration_s": sg.duration_s,
                "start_north_east_up_m": list(sg.start_m),
                "end_north_east_up_m": list(sg.end_m),
                "t0_from": sg.t0_from,
            }
            for sg in segments
        ],
    }


def _nearest(ts: list[float], t: float, max_dt_s: float) -> int | None:
    """Index of the time stamp in sorted ``ts`` nearest to ``t`` (None if none within max_dt_s)."""
    i = bisect.bisect_left(ts, t)
    best = None
    for j in (i - 1, i):
        if 0 <= j < len(ts) and abs(ts[j] - t) <= max_dt_s:
            if best is None or abs(ts[j] - t) < abs(ts[best] - t):
                best = j
    return best


def _at(ts: list[float], rows: list[tuple[float, ...]], t: float, max_gap_s: float,
        wrap: bool = False) -> tuple[float, ...] | None:
    """``rows`` (sampled at sorted ``ts``) at ``t``: the sample itself when one is within 1 us, else
    linear interpolation between its neighbours (angles along the short way round when ``wrap``);
    None before the first, after the last or across a gap over ``max_gap_s``."""
    i = bisect.bisect_left(ts, t - 1e-6)
    if i < len(ts) and abs(ts[i] - t) <= 1e-6:
        return rows[i]
    if i == 0 or i >= len(ts) or ts[i] - ts[i - 1] > max_gap_s:
        return None
    f = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
    a, b = rows[i - 1], rows[i]
    if wrap:
        return tuple(x + f * math.remainder(y - x, 2.0 * math.pi) for x, y in zip(a, b))
    return tuple(x + f * (y - x) for x, y in zip(a, b))


def estimate_vs_truth(rec: FlightRecord, home: Any = None, max_gap_s: float = 0.25, *,
                      old_pairing: bool = False) -> dict[str, Any] | None:
    """The vehicle's estimate minus a simulator's truth (SIM_STATE; ArduPilot's SIMSTATE: horizontal
    position and attitude only, the rest NaN and left out of the RMS), at the truth's samples: t [s],
    position error north/east/up [m] (the estimate: LOCAL_POSITION_NED if its origin is home, else
    GLOBAL_POSITION_INT; the truth's lat/lon/alt about HOME_POSITION), velocity error N/E/D [m/s]
    (LOCAL_POSITION_NED), attitude error roll/pitch/yaw [rad] (ATTITUDE, wrapped), each with its
    RMS. ``home`` (lat, lon, alt AMSL): HOME_POSITION's by default. None without SIM_STATE or home.

    Pairing: the truth at its own time (the SYSTEM_TIME its sender stamped it with, see
    FlightRecord.truth), the estimate linearly interpolated to that instant between its samples
    (no two samples more than ``max_gap_s`` apart); at 25 Hz and 1 m/s^2 the interpolation is off
    by < 0.2 mm. ``old_pairing``: the pairing before the plant stamped its truth -- the truth at the
    vehicle's last time stamp before it came, the estimate sample nearest to that within 60 ms
    (kept to measure what the stamp changes)."""
    home = home if home is not None else rec.home
    if not rec.truth or home is None:
        return None
    t_pos, pos, _src = actual_positions(rec, home)
    t_vel, vel = [v[0] for v in rec.lvel], [v[1:] for v in rec.lvel]
    t_att, att = [a[0] for a in rec.att], [a[1:] for a in rec.att]

    def est(ts: list[float], rows: list, t: float | None, wrap: bool = False):
        if t is None:
            return None
        if old_pairing:
            i = _nearest(ts, t, 0.06)
            return None if i is None else rows[i]
        return _at(ts, rows, t, max_gap_s, wrap)

    out: dict[str, list] = {"t_pos": [], "pos": [], "t_vel": [], "vel": [], "t_att": [], "att": []}
    for k, (t, lat, lon, alt, vn, ve, vd, roll, pitch, yaw) in enumerate(rec.truth):
        tq = rec.truth_vehicle_t[k] if old_pairing and k < len(rec.truth_vehicle_t) else t
        p = est(t_pos, pos, tq)
        if p is not None and math.isfinite(lat) and math.isfinite(lon):
            n, e = ne_from_geo(lat, lon, home[0], home[1])
            out["t_pos"].append(t)
            out["pos"].append((p[0] - n, p[1] - e, p[2] - (alt - home[2])))  # up NaN: no truth alt
        v = est(t_vel, vel, tq) if math.isfinite(vn) else None  # SIMSTATE carries no velocity
        if v is not None:
            out["t_vel"].append(t)
            out["vel"].append((v[0] - vn, v[1] - ve, v[2] - vd))
        a = est(t_att, att, tq, wrap=True)
        if a is not None:
            out["t_att"].append(t)
            out["att"].append(tuple(math.remainder(a[j] - x, 2.0 * math.pi)
                                    for j, x in enumerate((roll, pitch, yaw))))
    rms = {}
    for key in ("pos", "vel", "att"):
        rms[key] = []
        for k in range(3):
            xs = [r[k] for r in out[key] if math.isfinite(r[k])]
            rms[key].append(math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else float("nan"))
    out["rms"] = rms
    return out


def truth_pairing(rec: FlightRecord) -> dict[str, Any]:
    """How the truth was paired with the estimate, and how far the old pairing's time (the
    vehicle's last stamp before each SIM_STATE) is from the truth's own time [s]."""
    d = [t[0] - tv for t, tv in zip(rec.truth, rec.truth_vehicle_t) if tv is not None]
    n = len(rec.truth)
    return {
        "truth_rows": n,
        "truth_time": (f"the sender's SYSTEM_TIME just before each SIM_STATE ({rec.truth_stamped} of {n} "
                       "rows), else the vehicle's last time stamp"),
        "estimate": "linearly interpolated to the truth's time between its samples",
        "vehicle_stamp_lag_s": ({"mean": sum(d) / len(d), "max": max(d, key=abs)} if d and rec.truth_stamped
                                else None),
    }
