"""Flight record, analysis and report (PNG figures, summary.json, summary.md).

Design
------
`FlightRecord.feed(msg)` takes decoded pymavlink messages one at a time, from a live link
(`fly` feeds it from its receive loop) or from a log (`read_log()` opens the .tlog with
``mavlink_defs.mavlink_connection`` and feeds every message): one reader for both.

Time base: VEHICLE time (seconds since the vehicle booted), taken from the last `time_boot_ms`
(ATTITUDE, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ...) or `time_usec` of our dialect messages
(ASMC_STATUS, ROTOR_STATUS: since boot) seen. Messages without a time stamp (MISSION_CURRENT,
MISSION_ITEM_REACHED, HEARTBEAT) get the vehicle time of the last stamped message. This keeps the
rebuilt reference right when the SITL runs faster or slower than the wall clock.

Mission: the vehicle's MISSION_ITEM_INT (a complete 0..count-1 set, e.g. from the verify download
of `fly`) is the mission; if the log holds none, the items the ground station uploaded are used.
Item 0 is home (ArduPilot convention). Frame for everything: north, east, up [m] from home;
actual position from GLOBAL_POSITION_INT (lat/lon, relative_alt), else LOCAL_POSITION_NED.

Planned reference (the vehicle's mission executor, rebuilt): between consecutive navigation
targets a rest-to-rest minimum-jerk segment (firmware_py.trajectory) of duration
``min_duration_s(distance, MIS_SPEED_M_S, MIS_ACC_M_S2)``; parameters from PARAM_VALUE in the
log, else the firmware defaults (the summary says which). Targets: TAKEOFF climbs to its altitude
above the previous position, WAYPOINT/LOITER_TIME go to their position, LAND descends to the
ground at its position (previous position when lat/lon are 0), RTL goes to home on the ground
(the vehicle's real RTL climbs first; the reference here is a straight approximation),
DO_CHANGE_SPEED changes the speed of the following segments, DO_JUMP is not followed. Segment k
starts when the vehicle's MISSION_CURRENT first names item k (its own clock), and the reference
holds at the target until the next segment starts. The vehicle's own reference
(ASMC_STATUS.pos_ref_ned) is drawn too, and the largest gap between the two is reported.

Figures use matplotlib's Agg backend (no display), constrained layout, labelled axes with units;
reference lines are dashed black/grey, actual solid colour.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.trajectory import MinJerkTrajectory, min_duration_s
from ground_station.geo import ne_from_geo
from ground_station.missionfile import (
    COMMAND_NAMES,
    GLOBAL_FRAMES,
    LOCAL_FRAMES,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_JUMP,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MissionItem,
)

#: Navigation parameters the reference depends on, with the firmware defaults (param_defs.py)
#: used when the log holds no PARAM_VALUE for them.
NAV_PARAM_DEFAULTS = {
    "MIS_SPEED_M_S": 2.0,
    "MIS_ACC_M_S2": 1.0,
    "MIS_VZ_M_S": 1.5,
    "LAND_SPEED": 0.5,
    "LAND_ALT_SLOW": 2.0,
}
SEGMENT_T_MIN_S = 0.2  # navigator.plan_segment's floor
LAND_REPOSITION_M = 0.5  # navigator.land: a horizontal move first when farther than this
COPTER_MODE_AUTO = 3
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
ARDUCOPTER_MODES = {
    0: "STABILIZE",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    9: "LAND",
    17: "BRAKE",
}

_STAMPED_MS = ("ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")
_STAMPED_US_SINCE_BOOT = ("ASMC_STATUS", "ROTOR_STATUS", "TASK_STATS")
_EVENTS = ("HEARTBEAT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT")


class ReportError(ValueError):
    """The log cannot be analysed (one line)."""


def mode_name(custom_mode: int) -> str:
    return ARDUCOPTER_MODES.get(custom_mode, f"MODE{custom_mode}")


# --------------------------------------------------------------------------- record
@dataclass
class FlightRecord:
    """Everything the report needs, collected from a message stream (live or log)."""

    vehicle_sysid: int | None = None
    t_vehicle_s: float | None = None
    t_first_wall_s: float | None = None
    t_last_wall_s: float | None = None
    messages: int = 0
    mission: list[MissionItem] = field(default_factory=list)
    uploaded: list[MissionItem] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    gpos: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, lat, lon, rel_alt_m
    lpos: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, z (NED m)
    att: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, roll, pitch, yaw rad
    asmc: list[dict[str, Any]] = field(default_factory=list)
    rotor: list[dict[str, Any]] = field(default_factory=list)
    heartbeats: list[tuple[float, int, bool]] = field(default_factory=list)  # t, custom_mode, armed
    current: list[tuple[float, int]] = field(default_factory=list)  # t, seq (changes only)
    reached: list[tuple[float, int]] = field(default_factory=list)  # t, seq (first each)
    statustext: list[tuple[float, str]] = field(default_factory=list)
    _count_vehicle: int | None = None
    _items_vehicle: dict[int, MissionItem] = field(default_factory=dict)
    _count_gcs: int | None = None
    _items_gcs: dict[int, MissionItem] = field(default_factory=dict)
    _pending: list[Any] = field(default_factory=list)

    def _is_vehicle(self, msg: Any) -> bool:
        return self.vehicle_sysid is not None and msg.get_srcSystem() == self.vehicle_sysid

    def feed(self, msg: Any, t_wall_s: float | None = None) -> None:
        """Take one decoded message (t_wall_s: log or receive time, seconds since the epoch)."""
        mtype = msg.get_type()
        if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
            return
        self.messages += 1
        if t_wall_s is not None:
            if self.t_first_wall_s is None:
                self.t_first_wall_s = t_wall_s
            self.t_last_wall_s = t_wall_s
        if mtype == "HEARTBEAT" and self.vehicle_sysid is None:
            if msg.type != MAV_TYPE_GCS and msg.autopilot != MAV_AUTOPILOT_INVALID:
                self.vehicle_sysid = msg.get_srcSystem()
        src_vehicle = self._is_vehicle(msg)
        if not src_vehicle:
            self._feed_gcs(msg, mtype)
            return
        first_stamp = self.t_vehicle_s is None
        if mtype in _STAMPED_MS and hasattr(msg, "time_boot_ms"):
            self.t_vehicle_s = msg.time_boot_ms * 1e-3
        elif mtype in _STAMPED_US_SINCE_BOOT:
            self.t_vehicle_s = msg.time_usec * 1e-6
        if first_stamp and self.t_vehicle_s is not None and self._pending:
            pending, self._pending = self._pending, []
            for m in pending:  # events seen before any time stamp: at the first stamp
                self._vehicle_msg(m, m.get_type(), self.t_vehicle_s)
        if self.t_vehicle_s is None and mtype in _EVENTS:
            self._pending.append(msg)
        self._vehicle_msg(msg, mtype, self.t_vehicle_s)

    def _vehicle_msg(self, msg: Any, mtype: str, t: float | None) -> None:
        if mtype == "MISSION_COUNT" and getattr(msg, "mission_type", 0) == 0:
            self._count_vehicle = int(msg.count)
            self._items_vehicle = {}
        elif mtype == "MISSION_ITEM_INT" and getattr(msg, "mission_type", 0) == 0:
            self._items_vehicle[int(msg.seq)] = _item_from_int(msg)
            self._complete_vehicle()
        elif mtype == "PARAM_VALUE":
            self.params[str(msg.param_id)] = float(msg.param_value)
        elif t is None:
            return
        elif mtype == "GLOBAL_POSITION_INT":
            self.gpos.append((t, msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt * 1e-3))
        elif mtype == "LOCAL_POSITION_NED":
            self.lpos.append((t, msg.x, msg.y, msg.z))
        elif mtype == "ATTITUDE":
            self.att.append((t, msg.roll, msg.pitch, msg.yaw))
        elif mtype == "ASMC_STATUS":
            self.asmc.append(
                {
                    "t": t,
                    **{
                        k: getattr(msg, k)
                        for k in (
                            "sigma_x",
                            "sigma_y",
                            "sigma_z",
                            "sigma_roll",
                            "sigma_pitch",
                            "sigma_yaw",
                            "dist_hat_lin",
                            "dist_hat_ang",
                            "mass_hat_kg",
                            "hover_thrust_n",
                            "pos_ref_ned",
                            "att_ref",
                            "sat_flags",
                            "controller_id",
                        )
                    },
                }
            )
        elif mtype == "ROTOR_STATUS":
            self.rotor.append(
                {"t": t, **{k: getattr(msg, k) for k in ("omega_cmd", "omega_meas", "thrust_n", "torque_nm")}}
            )
        elif mtype == "HEARTBEAT":
            armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            if not self.heartbeats or self.heartbeats[-1][1:] != (msg.custom_mode, armed):
                self.heartbeats.append((t, int(msg.custom_mode), armed))
        elif mtype == "MISSION_CURRENT":
            if not self.current or self.current[-1][1] != msg.seq:
                self.current.append((t, int(msg.seq)))
        elif mtype == "MISSION_ITEM_REACHED":
            if not any(s == msg.seq and t - tr < 1.0 for tr, s in self.reached):
                self.reached.append((t, int(msg.seq)))
        elif mtype == "STATUSTEXT":
            self.statustext.append((t, str(msg.text)))

    def _feed_gcs(self, msg: Any, mtype: str) -> None:
        # what a ground station sent: the mission it uploaded
        if mtype == "MISSION_COUNT" and getattr(msg, "mission_type", 0) == 0:
            self._count_gcs = int(msg.count)
            self._items_gcs = {}
        elif mtype == "MISSION_ITEM_INT" and getattr(msg, "mission_type", 0) == 0:
            self._items_gcs[int(msg.seq)] = _item_from_int(msg)
            if self._count_gcs is not None and len(self._items_gcs) == self._count_gcs:
                self.uploaded = [self._items_gcs[i] for i in range(self._count_gcs)]

    def _complete_vehicle(self) -> None:
        n = self._count_vehicle
        if n is not None and n > 0 and all(i in self._items_vehicle for i in range(n)):
            self.mission = [self._items_vehicle[i] for i in range(n)]

    def mission_items(self) -> list[MissionItem]:
        return self.mission or self.uploaded


def _item_from_int(m: Any) -> MissionItem:
    frame = int(m.frame)
    s = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    return MissionItem(
        seq=int(m.seq),
        frame=frame,
        command=int(m.command),
        current=int(m.current),
        autocontinue=int(m.autocontinue),
        param1=float(m.param1),
        param2=float(m.param2),
        param3=float(m.param3),
        param4=float(m.param4),
        x=m.x / s,
        y=m.y / s,
        z=float(m.z),
    )


def read_log(path: str | os.PathLike[str]) -> FlightRecord:
    """Decode a .tlog (our dialect) into a FlightRecord."""
    import mavlink_defs

    path = Path(path)
    if not path.is_file():
        raise ReportError(f"{path}: file not found")
    conn = mavlink_defs.mavlink_connection(str(path), robust_parsing=True)
    rec = FlightRecord()
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            rec.feed(m, getattr(m, "_timestamp", None))
    finally:
        conn.close()
    if rec.messages == 0:
        raise ReportError(f"{path}: no MAVLink messages in the log")
    return rec


# --------------------------------------------------------------------------- analysis
@dataclass(frozen=True)
class Target:
    """A navigation target of the rebuilt reference: mission seq, command, north/east/up [m]."""

    seq: int
    command: int
    ne_up_m: tuple[float, float, float]


@dataclass(frozen=True)
class Segment:
    """One piece of the rebuilt reference (north/east/up [m]): a rest-to-rest minimum-jerk move
    (`traj`), or a constant-speed descent (`traj` None, LAND's final phase). Holds `end_m` after."""

    seq: int
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    t0_s: float
    duration_s: float
    traj: MinJerkTrajectory | None

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.duration_s

    def pos(self, t_s: float) -> tuple[float, float, float]:
        if t_s >= self.t_end_s:
            return self.end_m
        if self.traj is not None:
            return tuple(self.traj.sample(t_s).pos_m)  # type: ignore[return-value]
        f = max(0.0, t_s - self.t0_s) / self.duration_s
        return tuple(a + (b - a) * f for a, b in zip(self.start_m, self.end_m))  # type: ignore[return-value]


@dataclass
class Analysis:
    summary: dict[str, Any]
    t_s: list[float]
    pos: list[tuple[float, float, float]]  # actual north, east, up [m]
    ref: list[tuple[float, float, float] | None]  # rebuilt reference (None outside the mission)
    targets: list[Target]
    segments: list[Segment]
    window: tuple[float, float] | None


def _up_of(item: MissionItem, home_alt_m: float) -> float:
    return item.z - home_alt_m if item.frame in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT) else item.z


def mission_targets(
    items: list[MissionItem],
) -> tuple[tuple[float, float, float], list[Target], list[str], dict[int, float]]:
    """(home lat/lon/alt, navigation targets in north/east/up from home, notes, speed changes by seq)."""
    if not items:
        raise ReportError("no mission in the log (no complete MISSION_ITEM_INT set from the vehicle or GCS)")
    h = items[0]
    home = (h.x, h.y, h.z)
    notes: list[str] = []
    speeds: dict[int, float] = {}
    prev = (0.0, 0.0, 0.0)
    out: list[Target] = []
    for it in items[1:]:
        c = it.command
        if it.frame in GLOBAL_FRAMES and c in (
            MAV_CMD_NAV_WAYPOINT,
            MAV_CMD_NAV_LOITER_TIME,
            MAV_CMD_NAV_TAKEOFF,
            MAV_CMD_NAV_LAND,
        ):
            has_pos = not (it.x == 0.0 and it.y == 0.0)
            ne = ne_from_geo(it.x, it.y, home[0], home[1]) if has_pos else prev[:2]
            up = _up_of(it, home[2])
        elif it.frame in LOCAL_FRAMES:
            ne, up = (it.x, it.y), -it.z
        else:
            ne, up = prev[:2], prev[2]
        if c == MAV_CMD_NAV_TAKEOFF:
            p = (prev[0], prev[1], up)  # ArduPilot takes off where it stands
        elif c in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):
            p = (ne[0], ne[1], up)
        elif c == MAV_CMD_NAV_LAND:
            p = (ne[0], ne[1], 0.0)
        elif c == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            p = (0.0, 0.0, 0.0)
            notes.append(f"item {it.seq}: RTL drawn as a straight segment to home on the ground")
        elif c == MAV_CMD_DO_CHANGE_SPEED:
            if it.param2 > 0:
                speeds[it.seq] = it.param2
            continue
        elif c == MAV_CMD_DO_JUMP:
            notes.append(f"item {it.seq}: DO_JUMP not followed by the rebuilt reference")
            continue
        else:
            continue
        out.append(Target(seq=it.seq, command=c, ne_up_m=(float(p[0]), float(p[1]), float(p[2]))))
        prev = p
    return home, out, notes, speeds


def _interp(series: list[tuple[float, ...]], t: float) -> tuple[float, ...] | None:
    """Sample of `series` (sorted by t) nearest before or at t (zero-order hold)."""
    lo, hi = 0, len(series)
    while lo < hi:
        mid = (lo + hi) // 2
        if series[mid][0] <= t:
            lo = mid + 1
        else:
            hi = mid
    return series[lo - 1] if lo else None


def _s_inverse(frac: float) -> float:
    """tau in [0, 1] with 10 tau^3 - 15 tau^4 + 6 tau^5 = frac (the rest-to-rest profile)."""
    lo, hi = 0.0, 1.0
    frac = min(max(frac, 0.0), 1.0)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if mid**3 * (10.0 - 15.0 * mid + 6.0 * mid * mid) < frac:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _liftoff_time(rec: FlightRecord, t_cmd: float, climb: Segment, actual: list[tuple[float, Any]]) -> float:
    """When the takeoff climb began: the vehicle's reference (ASMC_STATUS) or, without it, the
    actual altitude first rises a little above the ground after the takeoff item started; the
    start is that instant minus the time the min-jerk profile needs for the rise seen."""
    h = climb.end_m[2] - climb.start_m[2]
    if h <= 0:
        return t_cmd
    series = (
        [(r["t"], -r["pos_ref_ned"][2], 0.01) for r in rec.asmc]
        if rec.asmc
        else [(t, p[2], 0.05) for t, p in actual]
    )
    base = next((u for t, u, _thr in series if t >= t_cmd), None)
    if base is None:
        return t_cmd
    for t, u, thr in series:
        if t >= t_cmd and u - base > thr:
            return max(t_cmd, t - climb.duration_s * _s_inverse((u - base) / h))
    return t_cmd


def build_reference(
    rec: FlightRecord,
    targets: list[Target],
    speed_changes: dict[int, float],
    lim: dict[str, float],
    t_start: float | None,
    actual: list[tuple[float, Any]],
) -> list[Segment]:
    """The vehicle navigator's planned reference (firmware_py.navigator), rebuilt from the mission:
    a min-jerk segment per target with T = max(min_duration_s(3-D distance, speed, acc),
    min_duration_s(vertical distance, MIS_VZ_M_S, acc)), started at the vehicle's MISSION_CURRENT
    for the item; TAKEOFF starts at lift-off; LAND = (reposition if > 0.5 m away), min-jerk descent
    to LAND_ALT_SLOW, constant LAND_SPEED descent to the ground."""
    acc, vz = lim["MIS_ACC_M_S2"], lim["MIS_VZ_M_S"]
    segs: list[Segment] = []
    prev = (0.0, 0.0, 0.0)
    speed = lim["MIS_SPEED_M_S"]

    def minjerk(seq: int, a: tuple[float, float, float], b: tuple[float, float, float], t0: float) -> Segment:
        T = max(
            min_duration_s(math.dist(a, b), speed, acc, t_min_s=SEGMENT_T_MIN_S),
            min_duration_s(abs(b[2] - a[2]), vz, acc, t_min_s=SEGMENT_T_MIN_S),
        )
        return Segment(
            seq=seq,
            start_m=a,
            end_m=b,
            t0_s=t0,
            duration_s=T,
            traj=MinJerkTrajectory([a, b], durations_s=[T], t0_s=t0),
        )

    for tg in targets:
        for s_seq in sorted(speed_changes):
            if s_seq < tg.seq and (not segs or s_seq > segs[-1].seq):
                speed = speed_changes[s_seq]
        t0 = next(
            (t for t, s in rec.current if s == tg.seq and (t_start is None or t >= t_start - 1e-9)), None
        )
        if t0 is None:
            break
        if tg.command == MAV_CMD_NAV_TAKEOFF:
            climb = minjerk(tg.seq, prev, (prev[0], prev[1], tg.ne_up_m[2]), t0)
            segs.append(minjerk(tg.seq, climb.start_m, climb.end_m, _liftoff_time(rec, t0, climb, actual)))
        elif tg.command == MAV_CMD_NAV_LAND:
            p, t = prev, t0
            if math.hypot(tg.ne_up_m[0] - p[0], tg.ne_up_m[1] - p[1]) > LAND_REPOSITION_M:
                segs.append(minjerk(tg.seq, p, (tg.ne_up_m[0], tg.ne_up_m[1], p[2]), t))
                p, t = segs[-1].end_m, segs[-1].t_end_s
            if p[2] > lim["LAND_ALT_SLOW"] + 0.05:
                segs.append(minjerk(tg.seq, p, (p[0], p[1], lim["LAND_ALT_SLOW"]), t))
                p, t = segs[-1].end_m, segs[-1].t_end_s
            if p[2] > 0.0:
                end = (p[0], p[1], 0.0)
                segs.append(
                    Segment(
                        seq=tg.seq,
                        start_m=p,
                        end_m=end,
                        t0_s=t,
                        duration_s=p[2] / lim["LAND_SPEED"],
                        traj=None,
                    )
                )
        else:
            segs.append(minjerk(tg.seq, prev, tg.ne_up_m, t0))
        prev = segs[-1].end_m
    return segs


def analyse(rec: FlightRecord, *, source: str = "log") -> Analysis:
    """Rebuild the reference, compute tracking errors and per-waypoint miss distances."""
    items = rec.mission_items()
    home, targets, notes, speed_changes = mission_targets(items)
    lim = {name: rec.params.get(name, default) for name, default in NAV_PARAM_DEFAULTS.items()}
    missing = [name for name in NAV_PARAM_DEFAULTS if name not in rec.params]
    param_source = "log" if not missing else f"log, firmware defaults for {', '.join(missing)}"
    speed, acc = lim["MIS_SPEED_M_S"], lim["MIS_ACC_M_S2"]

    # actual positions, north/east/up from home
    t_s: list[float] = []
    pos: list[tuple[float, float, float]] = []
    if rec.gpos:
        for t, lat, lon, rel in rec.gpos:
            n, e = ne_from_geo(lat, lon, home[0], home[1])
            t_s.append(t)
            pos.append((n, e, rel))
        pos_source = "GLOBAL_POSITION_INT"
    elif rec.lpos:
        for t, x, y, z in rec.lpos:
            t_s.append(t)
            pos.append((x, y, -z))
        pos_source = "LOCAL_POSITION_NED"
    else:
        pos_source = "none"
        notes.append("no position messages (GLOBAL_POSITION_INT / LOCAL_POSITION_NED) in the log")

    # mission window: first time in AUTO and armed .. first disarm after it
    t_start = next((t for t, mode, armed in rec.heartbeats if mode == COPTER_MODE_AUTO and armed), None)
    first_seg = next((t for t, s in rec.current if targets and s >= targets[0].seq), None)
    if t_start is None:
        t_start = first_seg
    t_end = None
    if t_start is not None:
        t_end = next((t for t, _m, armed in rec.heartbeats if t > t_start and not armed), None)
        if t_end is None and t_s:
            t_end = t_s[-1]

    # segments, anchored at the vehicle's MISSION_CURRENT changes
    segments = build_reference(rec, targets, speed_changes, lim, t_start, list(zip(t_s, pos)))

    def ref_at(t: float) -> tuple[float, float, float] | None:
        if not segments or t_start is None or t < t_start or (t_end is not None and t > t_end):
            return None
        active = None
        for sg in segments:
            if sg.t0_s <= t:
                active = sg
        if active is None:
            return segments[0].start_m
        return active.pos(t)

    ref = [ref_at(t) for t in t_s]
    errs = [(p[0] - r[0], p[1] - r[1], p[2] - r[2]) for p, r in zip(pos, ref) if r is not None]
    err_norm = [math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2) for e in errs]
    tracking: dict[str, Any] = {"samples": len(errs)}
    if errs:
        tracking.update(
            {
                "max_m": max(err_norm),
                "rms_m": math.sqrt(sum(x * x for x in err_norm) / len(err_norm)),
                "max_abs_north_m": max(abs(e[0]) for e in errs),
                "max_abs_east_m": max(abs(e[1]) for e in errs),
                "max_abs_up_m": max(abs(e[2]) for e in errs),
            }
        )

    # vehicle's own reference vs rebuilt
    ref_gap = None
    if rec.asmc and segments:
        gaps = []
        for row in rec.asmc:
            r = ref_at(row["t"])
            if r is not None:
                pr = row["pos_ref_ned"]
                gaps.append(math.dist(r, (pr[0], pr[1], -pr[2])))
        ref_gap = max(gaps) if gaps else None

    # per-waypoint miss distance: closest approach while the item was the target
    wps = []
    seg_by_seq: dict[int, Segment] = {}
    for sg in segments:
        seg_by_seq.setdefault(sg.seq, sg)  # the first piece of each item
    for k, tg in enumerate(targets):
        sg = seg_by_seq.get(tg.seq)
        reached = [t for t, s in rec.reached if s == tg.seq]
        entry: dict[str, Any] = {
            "seq": tg.seq,
            "command": COMMAND_NAMES.get(tg.command, str(tg.command)),
            "target_north_east_up_m": list(tg.ne_up_m),
            "started": sg is not None,
            "reached": bool(reached),
            "reached_t_s": reached[0] if reached else None,
            "miss_distance_m": None,
            "distance_at_reached_m": None,
        }
        if sg is not None and pos:
            nxt = seg_by_seq.get(targets[k + 1].seq) if k + 1 < len(targets) else None
            t_hi = nxt.t0_s if nxt is not None else (t_end if t_end is not None else t_s[-1])
            ds = [math.dist(p, tg.ne_up_m) for t, p in zip(t_s, pos) if sg.t0_s <= t <= t_hi + 1e-9]
            if ds:
                entry["miss_distance_m"] = min(ds)
            if reached:
                smp = _interp([(t, *p) for t, p in zip(t_s, pos)], reached[0])
                if smp is not None:
                    entry["distance_at_reached_m"] = math.dist(smp[1:], tg.ne_up_m)
        wps.append(entry)

    last = targets[-1] if targets else None
    completed = False
    if last is not None:
        completed = any(s == last.seq for _t, s in rec.reached)
        if (
            not completed
            and last.command == MAV_CMD_NAV_LAND
            and last.seq in seg_by_seq
            and t_end is not None
        ):
            completed = any(not armed for t, _m, armed in rec.heartbeats if t >= seg_by_seq[last.seq].t0_s)
    summary: dict[str, Any] = {
        "source": source,
        "vehicle_sysid": rec.vehicle_sysid,
        "messages": rec.messages,
        "home_lat_lon_alt": list(home),
        "mission_items": len(items),
        "mission_from": "vehicle (MISSION_ITEM_INT)" if rec.mission else "ground station upload",
        "reference": {
            "speed_m_s": speed,
            "acc_m_s2": acc,
            "params": lim,
            "params_from": param_source,
            "segments": [{"seq": sg.seq, "t0_s": sg.t0_s, "duration_s": sg.duration_s} for sg in segments],
        },
        "position_source": pos_source,
        "mission_start_t_s": t_start,
        "mission_end_t_s": t_end,
        "duration_s": (t_end - t_start) if t_start is not None and t_end is not None else None,
        "completed": completed,
        "reached_events": [{"seq": s, "t_s": t} for t, s in rec.reached],
        "waypoints": wps,
        "tracking_error": tracking,
        "reference_vs_vehicle_reference_max_m": ref_gap,
        "notes": notes,
        "statustext": [txt for _t, txt in rec.statustext][-20:],
    }
    window = (t_start, t_end) if t_start is not None and t_end is not None else None
    return Analysis(
        summary=summary, t_s=t_s, pos=pos, ref=ref, targets=targets, segments=segments, window=window
    )


# --------------------------------------------------------------------------- figures
def _fig(plt: Any, nrows: int, title: str, height: float = 2.6):
    fig, axes = plt.subplots(
        nrows, 1, figsize=(10, max(3.5, height * nrows)), sharex=True, layout="constrained", squeeze=False
    )
    fig.suptitle(title)
    return fig, [a[0] for a in axes]


def _mark_events(ax: Any, rec: FlightRecord, t0: float) -> None:
    for t, _s in rec.reached:
        ax.axvline(t - t0, color="tab:green", lw=0.6, alpha=0.5)


def write_report(
    rec: FlightRecord, out_dir: str | os.PathLike[str], *, source: str = "log"
) -> dict[str, Any]:
    """Analyse `rec`, write PNGs + summary.json + summary.md into out_dir; returns the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    an = analyse(rec, source=source)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures: list[str] = []
    skipped: list[str] = []
    t0 = an.window[0] if an.window else (an.t_s[0] if an.t_s else 0.0)
    tx = [t - t0 for t in an.t_s]
    ref_ok = [(t, r) for t, r in zip(tx, an.ref) if r is not None]

    def save(fig: Any, name: str) -> None:
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figures.append(name)

    if an.pos:
        # 3D path
        fig = plt.figure(figsize=(9, 7.5), layout="constrained")
        ax = fig.add_subplot(projection="3d")
        ax.plot(
            [p[1] for p in an.pos],
            [p[0] for p in an.pos],
            [p[2] for p in an.pos],
            color="tab:blue",
            lw=1.4,
            label="actual path",
        )
        if ref_ok:
            ax.plot(
                [r[1] for _t, r in ref_ok],
                [r[0] for _t, r in ref_ok],
                [r[2] for _t, r in ref_ok],
                "k--",
                lw=1.2,
                label="planned min-jerk reference",
            )
        if an.targets:
            ax.scatter(
                [tg.ne_up_m[1] for tg in an.targets],
                [tg.ne_up_m[0] for tg in an.targets],
                [tg.ne_up_m[2] for tg in an.targets],
                color="tab:red",
                marker="o",
                s=30,
                label="mission targets",
            )
            for tg in an.targets:
                ax.text(tg.ne_up_m[1], tg.ne_up_m[0], tg.ne_up_m[2], f" {tg.seq}", fontsize=8)
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
        ax.set_zlabel("up [m]")
        ax.set_title("3D path: actual vs planned reference (from home)")
        ax.legend(loc="upper left")
        save(fig, "path_3d.png")

        # position per axis
        fig, axes = _fig(plt, 3, "Position per axis (from home)")
        for k, (name, col) in enumerate((("north", "tab:blue"), ("east", "tab:orange"), ("up", "tab:green"))):
            axes[k].plot(tx, [p[k] for p in an.pos], color=col, lw=1.3, label=f"actual {name}")
            if ref_ok:
                axes[k].plot(
                    [t for t, _r in ref_ok],
                    [r[k] for _t, r in ref_ok],
                    "k--",
                    lw=1.1,
                    label="planned reference",
                )
            if rec.asmc:
                sign = -1.0 if k == 2 else 1.0
                axes[k].plot(
                    [row["t"] - t0 for row in rec.asmc],
                    [sign * row["pos_ref_ned"][k] for row in rec.asmc],
                    color="0.55",
                    ls=":",
                    lw=1.1,
                    label="vehicle reference (ASMC_STATUS)",
                )
            _mark_events(axes[k], rec, t0)
            axes[k].set_ylabel(f"{name} [m]")
            axes[k].grid(alpha=0.3)
            axes[k].legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("time since mission start [s] (green lines: MISSION_ITEM_REACHED)")
        save(fig, "position.png")

        # tracking error
        if ref_ok:
            fig, axes = _fig(plt, 4, "Tracking error: actual - planned reference")
            er = [(t, p, r) for t, p, r in zip(tx, an.pos, an.ref) if r is not None]
            for k, name in enumerate(("north", "east", "up")):
                axes[k].plot([t for t, _p, _r in er], [p[k] - r[k] for _t, p, r in er], lw=1.2)
                axes[k].axhline(0.0, color="k", lw=0.6)
                axes[k].set_ylabel(f"{name} error [m]")
                axes[k].grid(alpha=0.3)
            axes[3].plot(
                [t for t, _p, _r in er], [math.dist(p, r) for _t, p, r in er], color="tab:red", lw=1.2
            )
            axes[3].set_ylabel("|error| [m]")
            axes[3].grid(alpha=0.3)
            axes[-1].set_xlabel("time since mission start [s]")
            save(fig, "tracking_error.png")
        else:
            skipped.append("tracking_error.png (no reference: mission never started in the log)")
    else:
        skipped.append("path_3d.png, position.png, tracking_error.png (no position messages)")

    if rec.att:
        fig, axes = _fig(plt, 3, "Attitude")
        ta = [a[0] - t0 for a in rec.att]
        for k, name in enumerate(("roll", "pitch", "yaw")):
            axes[k].plot(ta, [math.degrees(a[k + 1]) for a in rec.att], lw=1.2, label=f"actual {name}")
            if rec.asmc:
                axes[k].plot(
                    [row["t"] - t0 for row in rec.asmc],
                    [math.degrees(row["att_ref"][k]) for row in rec.asmc],
                    "k--",
                    lw=1.0,
                    label="reference (ASMC_STATUS)",
                )
            axes[k].set_ylabel(f"{name} [deg]")
            axes[k].grid(alpha=0.3)
            axes[k].legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("time since mission start [s]")
        save(fig, "attitude.png")
    else:
        skipped.append("attitude.png (no ATTITUDE)")

    if rec.rotor:
        fig, axes = _fig(plt, 3, "Rotor speeds and control signals (ROTOR_STATUS)")
        tr = [r["t"] - t0 for r in rec.rotor]
        colors = ("tab:blue", "tab:orange", "tab:green", "tab:red")
        for i in range(4):
            axes[0].plot(
                tr,
                [r["omega_cmd"][i] for r in rec.rotor],
                color=colors[i],
                lw=1.1,
                label=f"rotor {i + 1} cmd",
            )
            meas = [r["omega_meas"][i] for r in rec.rotor]
            if any(math.isfinite(v) for v in meas):
                axes[0].plot(tr, meas, color=colors[i], ls=":", lw=1.0, label=f"rotor {i + 1} measured")
        axes[0].set_ylabel("rotor speed [rad/s]")
        axes[0].legend(loc="best", fontsize=7, ncol=4)
        axes[1].plot(tr, [r["thrust_n"] for r in rec.rotor], color="k", lw=1.2, label="U1 thrust")
        axes[1].set_ylabel("U1 thrust [N]")
        for i, name in enumerate(("U2 roll", "U3 pitch", "U4 yaw")):
            axes[2].plot(tr, [r["torque_nm"][i] for r in rec.rotor], lw=1.1, label=f"{name} torque")
        axes[2].set_ylabel("torque [N m]")
        axes[2].legend(loc="best", fontsize=8)
        for a in axes:
            a.grid(alpha=0.3)
        axes[-1].set_xlabel("time since mission start [s]")
        save(fig, "rotors.png")
    else:
        skipped.append("rotors.png (no ROTOR_STATUS)")

    if rec.asmc:
        fig, axes = _fig(plt, 5, "Controller internals (ASMC_STATUS)", height=2.3)
        tc = [r["t"] - t0 for r in rec.asmc]
        for name in ("sigma_x", "sigma_y", "sigma_z"):
            axes[0].plot(tc, [r[name] for r in rec.asmc], lw=1.1, label=name)
        axes[0].set_ylabel("sliding surface\nposition [m/s]")
        for name in ("sigma_roll", "sigma_pitch", "sigma_yaw"):
            axes[1].plot(tc, [r[name] for r in rec.asmc], lw=1.1, label=name)
        axes[1].set_ylabel("sliding surface\nattitude [rad/s]")
        for i, ax_name in enumerate("xyz"):
            axes[2].plot(tc, [r["dist_hat_lin"][i] for r in rec.asmc], lw=1.1, label=f"beta_hat {ax_name}")
        axes[2].set_ylabel("disturbance est.\nlinear [m/s²]")
        for i, ax_name in enumerate(("roll", "pitch", "yaw")):
            axes[3].plot(tc, [r["dist_hat_ang"][i] for r in rec.asmc], lw=1.1, label=f"beta_hat {ax_name}")
        axes[3].set_ylabel("disturbance est.\nangular [rad/s²]")
        axes[4].plot(
            tc, [r["mass_hat_kg"] for r in rec.asmc], color="tab:purple", lw=1.2, label="mass estimate"
        )
        axes[4].set_ylabel("mass estimate [kg]")
        ax2 = axes[4].twinx()
        ax2.plot(
            tc,
            [r["hover_thrust_n"] for r in rec.asmc],
            color="tab:brown",
            ls="--",
            lw=1.1,
            label="hover thrust estimate",
        )
        ax2.set_ylabel("hover thrust [N]")
        h1, l1 = axes[4].get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        axes[4].legend(h1 + h2, l1 + l2, loc="best", fontsize=8)
        for a in axes[:4]:
            a.legend(loc="best", fontsize=8, ncol=3)
        for a in axes:
            a.grid(alpha=0.3)
        axes[-1].set_xlabel("time since mission start [s]")
        save(fig, "controller.png")
    else:
        skipped.append("controller.png (no ASMC_STATUS)")

    summary = dict(an.summary)
    summary["figures"] = figures
    summary["figures_skipped"] = skipped
    (out / "summary.json").write_text(
        json.dumps(clean_json(summary), indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    (out / "summary.md").write_text(summary_markdown(summary), encoding="utf-8")
    return summary


def clean_json(v: Any) -> Any:
    """Recursively replace non-finite floats by None (JSON has no NaN) and tuples by lists."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): clean_json(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [clean_json(x) for x in v]
    return v


def _f(v: Any, unit: str = "", nd: int = 3) -> str:
    return "–" if v is None else f"{v:.{nd}f}{(' ' + unit) if unit else ''}"


def summary_lines(s: dict[str, Any]) -> list[str]:
    """Short plain-text summary (what `fly` prints)."""
    te = s.get("tracking_error", {})
    result = "COMPLETED" if s["completed"] else "NOT completed"
    lines = [
        f"mission {result}: duration {_f(s['duration_s'], 's', 1)}, "
        f"max tracking error {_f(te.get('max_m'), 'm')}, rms {_f(te.get('rms_m'), 'm')}"
    ]
    for w in s["waypoints"]:
        lines.append(
            f"  item {w['seq']:>3} {w['command']:<14} miss {_f(w['miss_distance_m'], 'm')}"
            f"  {'reached' if w['reached'] else 'not reached'}"
        )
    return lines


def summary_markdown(s: dict[str, Any]) -> str:
    te = s.get("tracking_error", {})
    ref = s["reference"]
    lat, lon, alt = s["home_lat_lon_alt"]
    result = "completed" if s["completed"] else "not completed"
    md = [
        "# Flight report",
        "",
        f"- Source: `{s['source']}`, {s['messages']} messages, vehicle system id {s['vehicle_sysid']}",
        f"- Mission: {s['mission_items']} items ({s['mission_from']}), home "
        f"{lat:.7f}, {lon:.7f}, {alt:.1f} m AMSL",
        f"- Result: **{result}**, duration {_f(s['duration_s'], 's', 1)}",
        f"- Reference: minimum-jerk segments, speed {ref['speed_m_s']} m/s, "
        f"acceleration {ref['acc_m_s2']} m/s² ({ref['params_from']}); position from {s['position_source']}",
        f"- Tracking error (3D): max {_f(te.get('max_m'), 'm')}, RMS {_f(te.get('rms_m'), 'm')}; "
        "per axis max "
        f"north {_f(te.get('max_abs_north_m'), 'm')}, east {_f(te.get('max_abs_east_m'), 'm')}, "
        f"up {_f(te.get('max_abs_up_m'), 'm')}",
        f"- Rebuilt reference vs the vehicle's own (ASMC_STATUS): max gap "
        f"{_f(s['reference_vs_vehicle_reference_max_m'], 'm')}",
        "",
        "## Waypoints",
        "",
        "| item | command | target N, E, up [m] | miss distance [m] | reached | distance at reached [m] |",
        "|---:|---|---|---:|---|---:|",
    ]
    for w in s["waypoints"]:
        tgt = ", ".join(f"{v:.2f}" for v in w["target_north_east_up_m"])
        md.append(
            f"| {w['seq']} | {w['command']} | {tgt} | {_f(w['miss_distance_m'])} | "
            f"{'yes' if w['reached'] else 'no'} | {_f(w['distance_at_reached_m'])} |"
        )
    md += ["", "## Figures", ""]
    md += [f"![{name}]({name})" for name in s.get("figures", [])]
    if s.get("figures_skipped"):
        md += ["", "Skipped: " + "; ".join(s["figures_skipped"])]
    if s.get("notes"):
        md += ["", "## Notes", ""] + [f"- {n}" for n in s["notes"]]
    return "\n".join(md) + "\n"
