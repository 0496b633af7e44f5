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

import bisect
import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from firmware_py.navigator import LAND_RAMP_S, LAND_REPOSITION_M, SEGMENT_T_MIN_S  # the vehicle's planner
from firmware_py.trajectory import min_duration_s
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
    "LAND_UNDERSHOOT": 0.5,
    "MIS_ACC_RAD_M": 0.5,
}
STAGE_SLACK_S = 0.03  # LAND's next stage starts within one mission period (50 Hz) of the last one's end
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
    home: tuple[float, float, float] | None = None  # HOME_POSITION lat, lon [deg], alt [m AMSL]
    stamps: list[float] = field(default_factory=list)  # every vehicle time stamp seen [s]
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
        if self.t_vehicle_s is not None and (not self.stamps or self.stamps[-1] != self.t_vehicle_s):
            self.stamps.append(self.t_vehicle_s)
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
        elif mtype == "HOME_POSITION":
            self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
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
    """One piece of the rebuilt reference (north/east/up [m] from home).

    kind "minjerk": the navigator's rest-to-rest quintic from `start_m` to `end_m` in `duration_s`.
    kind "land": its final descent: the sink rate ramps linearly to `descent_m_s` over `ramp_s`,
    then stays constant until `end_m` (LAND_UNDERSHOOT below the ground). Before `t0_s` a piece
    holds `start_m`, after its end `end_m`. `t0_from` says how the start instant was found."""

    seq: int
    kind: str
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    t0_s: float
    duration_s: float
    descent_m_s: float = 0.0
    ramp_s: float = 0.0
    t0_from: str = "event"

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.duration_s

    def pos(self, t_s: float) -> tuple[float, float, float]:
        dt = t_s - self.t0_s
        if dt <= 0.0:
            return self.start_m
        if dt >= self.duration_s:
            return self.end_m
        if self.kind == "minjerk":
            tau = dt / self.duration_s
            s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
            a, b = self.start_m, self.end_m
            return (a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s)
        return (self.start_m[0], self.start_m[1], max(self.start_m[2] - self._sunk_m(dt), self.end_m[2]))

    def _sunk_m(self, dt: float) -> float:
        v, r = self.descent_m_s, self.ramp_s
        return 0.5 * v * dt * dt / r if dt < r else v * (dt - 0.5 * r)

    def time_at_up_s(self, up_m: float) -> float:
        """(land pieces) the instant the descent passes height `up_m`."""
        return self.t0_s + _land_time_s(self.start_m[2] - up_m, self.descent_m_s, self.ramp_s)


def _land_time_s(drop_m: float, v_m_s: float, ramp_s: float) -> float:
    """Time the navigator's final descent (ramp then constant v) takes to sink `drop_m`."""
    if drop_m <= 0.0:
        return 0.0
    if drop_m <= 0.5 * v_m_s * ramp_s:
        return math.sqrt(2.0 * drop_m * ramp_s / v_m_s)
    return drop_m / v_m_s + 0.5 * ramp_s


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


def _up_of(item: MissionItem, home_alt_m: float) -> float:
    return item.z - home_alt_m if item.frame in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT) else item.z


def mission_targets(
    items: list[MissionItem], home: tuple[float, float, float] | None = None
) -> tuple[tuple[float, float, float], list[Target], list[str], dict[int, float]]:
    """(home lat/lon/alt, navigation targets in north/east/up from home, notes, speed changes by seq).

    `home` is the vehicle's (HOME_POSITION); without it item 0 (ArduPilot's home slot) is used."""
    if not items:
        raise ReportError("no mission in the log (no complete MISSION_ITEM_INT set from the vehicle or GCS)")
    h = items[0]
    home = home if home is not None else (h.x, h.y, h.z)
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
            if math.isfinite(it.param2) and it.param2 > 0:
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


def _liftoff_from_altitude(t_cmd: float, climb: Segment, actual: list[tuple[float, Any]]) -> float:
    """Without the vehicle's reference: when the takeoff climb began, from the actual altitude
    first rising 5 cm above the ground after the takeoff item started, minus the time the
    min-jerk profile needs for the rise seen."""
    h = climb.end_m[2] - climb.start_m[2]
    base = next((p[2] for t, p in actual if t >= t_cmd), None)
    if h <= 0 or base is None:
        return t_cmd
    for t, p in actual:
        if t >= t_cmd and p[2] - base > 0.05:
            return max(t_cmd, t - climb.duration_s * _s_inverse((p[2] - base) / h))
    return t_cmd


def _fit_t0(
    seg: Segment, lo: float, hi: float, samples: list[tuple[float, tuple[float, float, float]]]
) -> float | None:
    """The start instant in [lo, hi] that best lays `seg` over the vehicle's own reference
    `samples` (least squares): a coarse 10 ms scan, then 0.5 ms around the best."""
    if len(samples) < 3:
        return None

    def cost(t0: float) -> float:
        s = replace(seg, t0_s=t0)
        total = 0.0
        for t, p in samples:
            q = s.pos(t)
            total += (q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 + (q[2] - p[2]) ** 2
        return total

    hi = max(hi, lo)
    n = max(1, int(math.ceil((hi - lo) / 0.01)))
    best = min((lo + (hi - lo) * k / n for k in range(n + 1)), key=cost)
    a, b = max(lo, best - 0.01), min(hi, best + 0.01)
    m = max(1, int(math.ceil((b - a) / 0.0005)))
    return min((a + (b - a) * k / m for k in range(m + 1)), key=cost)


def build_reference(
    rec: FlightRecord,
    targets: list[Target],
    speed_changes: dict[int, float],
    lim: dict[str, float],
    t_start: float | None,
    t_end: float | None,
    actual: list[tuple[float, Any]],
    ground_up_m: float = 0.0,
) -> list[Segment]:
    """The vehicle navigator's planned reference (firmware_py.navigator), rebuilt from the mission.

    Shapes: a rest-to-rest min-jerk piece per target, T = max(min_duration_s(3-D distance, speed,
    acc), min_duration_s(vertical distance, MIS_VZ_M_S, acc)); TAKEOFF climbs from the ground point;
    LAND = (horizontal move if > 0.5 m away), min-jerk descent to LAND_ALT_SLOW above the ground,
    then the ramped LAND_SPEED descent to LAND_UNDERSHOOT below it.

    Start instants: item k starts when the vehicle makes it current (MISSION_CURRENT; the item
    current when AUTO began starts then). Those events carry no time stamp of their own, so the
    instant is only known to lie between the last and the next stamped message (one telemetry
    period, 50 ms here: 10 cm of reference at 2 m/s). With the vehicle's own reference in the log
    (ASMC_STATUS.pos_ref_ned) the start is fitted inside that bracket by least squares; the
    takeoff climb, which waits for the controller's lift-off, is fitted between the item's start
    and the next item's; LAND's stages follow each other within one mission period. Without it,
    the bracket's start is used (lift-off from the actual altitude). The fit moves start instants
    only: positions, durations and profiles stay the mission's, so the remaining gap to the
    vehicle's reference checks the rebuild."""
    acc, vz = lim["MIS_ACC_M_S2"], lim["MIS_VZ_M_S"]
    speed = lim["MIS_SPEED_M_S"]
    stamps = sorted(rec.stamps)
    vref = vehicle_reference(rec)

    def bracket(t: float) -> tuple[float, float]:
        # the next stamp of a later step: stamps of one step differ by up to 1 ms (ms vs us fields)
        i = bisect.bisect_right(stamps, t + 0.0015)
        return t, (stamps[i] if i < len(stamps) else t)

    def item_start(seq: int) -> tuple[float, float] | None:
        if t_start is None:
            return None
        before = _interp(rec.current, t_start + 1e-9)
        if before is not None and before[1] == seq:
            return bracket(t_start)
        t = next((t for t, s in rec.current if s == seq and t >= t_start - 1e-9), None)
        return None if t is None else bracket(t)

    def minjerk(seq: int, a: tuple[float, float, float], b: tuple[float, float, float], t0: float) -> Segment:
        T = max(
            min_duration_s(math.dist(a, b), speed, acc, t_min_s=SEGMENT_T_MIN_S),
            min_duration_s(abs(b[2] - a[2]), vz, acc, t_min_s=SEGMENT_T_MIN_S),
        )
        return Segment(seq=seq, kind="minjerk", start_m=a, end_m=b, t0_s=t0, duration_s=T)

    def place(seg: Segment, lo: float, hi: float, upto: float) -> Segment:
        pts = [(t, p) for t, p in vref if lo - 0.2 <= t <= upto]
        if seg.kind == "land":  # fit the descent in the air; below ground it depends on the vehicle
            pts = [(t, p) for t, p in pts if p[2] > ground_up_m + 0.05]
        t0 = _fit_t0(seg, lo, hi, pts)
        if t0 is None:
            return replace(seg, t0_s=lo)
        return replace(seg, t0_s=t0, t0_from="fit to the vehicle's reference")

    segs: list[Segment] = []
    ground = (0.0, 0.0, ground_up_m)
    prev = ground
    starts = {tg.seq: item_start(tg.seq) for tg in targets}
    horizon = t_end if t_end is not None else (actual[-1][0] if actual else math.inf)
    for k, tg in enumerate(targets):
        for s_seq in sorted(speed_changes):
            if s_seq < tg.seq and (k == 0 or s_seq > targets[k - 1].seq):
                speed = speed_changes[s_seq]
        br = starts[tg.seq]
        if br is None:
            break
        lo, hi = br
        nxt = starts.get(targets[k + 1].seq) if k + 1 < len(targets) else None
        upto = nxt[1] if nxt is not None else horizon  # the next item starts by then
        if tg.command == MAV_CMD_NAV_TAKEOFF:
            climb = minjerk(tg.seq, prev, (prev[0], prev[1], tg.ne_up_m[2]), lo)
            if vref:  # the climb ends when the item is reached, i.e. when the next one starts
                seg = place(climb, lo, max(hi, upto - climb.duration_s + STAGE_SLACK_S), upto)
            else:
                t0 = _liftoff_from_altitude(lo, climb, actual)
                seg = replace(climb, t0_s=t0, t0_from="lift-off from the actual altitude")
            segs.append(seg)
        elif tg.command == MAV_CMD_NAV_LAND:
            p = prev
            if math.hypot(tg.ne_up_m[0] - p[0], tg.ne_up_m[1] - p[1]) > LAND_REPOSITION_M:
                segs.append(place(minjerk(tg.seq, p, (tg.ne_up_m[0], tg.ne_up_m[1], p[2]), lo), lo, hi, upto))
                p = segs[-1].end_m
                lo = segs[-1].t_end_s
                hi = lo + STAGE_SLACK_S
            slow_up = ground_up_m + lim["LAND_ALT_SLOW"]
            if p[2] > slow_up + 0.05:
                segs.append(place(minjerk(tg.seq, p, (p[0], p[1], slow_up), lo), lo, hi, upto))
                p = segs[-1].end_m
                lo = segs[-1].t_end_s
                hi = lo + STAGE_SLACK_S
            floor = ground_up_m - lim["LAND_UNDERSHOOT"]
            if p[2] > floor:
                v = lim["LAND_SPEED"]
                fin = Segment(
                    seq=tg.seq,
                    kind="land",
                    start_m=p,
                    end_m=(p[0], p[1], floor),
                    t0_s=lo,
                    duration_s=_land_time_s(p[2] - floor, v, LAND_RAMP_S),
                    descent_m_s=v,
                    ramp_s=LAND_RAMP_S,
                )
                segs.append(place(fin, lo, hi, upto))
        else:
            segs.append(place(minjerk(tg.seq, prev, tg.ne_up_m, lo), lo, hi, upto))
        prev = segs[-1].end_m
        if tg.command == MAV_CMD_NAV_LAND:
            prev = (prev[0], prev[1], ground_up_m)
    return segs


def vehicle_reference(rec: FlightRecord) -> list[tuple[float, tuple[float, float, float]]]:
    """The vehicle's own position reference (ASMC_STATUS.pos_ref_ned) as (t, north/east/up [m])."""
    return [(r["t"], (r["pos_ref_ned"][0], r["pos_ref_ned"][1], -r["pos_ref_ned"][2])) for r in rec.asmc]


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
    """Rebuild the reference, compute tracking errors and per-waypoint miss distances."""
    items = rec.mission_items()
    home, targets, notes, speed_changes = mission_targets(items, rec.home)
    home_from = "HOME_POSITION" if rec.home is not None else "mission item 0"
    lim = {name: rec.params.get(name, default) for name, default in NAV_PARAM_DEFAULTS.items()}
    missing = [name for name in NAV_PARAM_DEFAULTS if name not in rec.params]
    param_source = "log" if not missing else f"log, firmware defaults for {', '.join(missing)}"
    speed, acc = lim["MIS_SPEED_M_S"], lim["MIS_ACC_M_S2"]

    t_s, pos, pos_source = actual_positions(rec, home)
    if not t_s:
        notes.append("no position messages (GLOBAL_POSITION_INT / LOCAL_POSITION_NED) in the log")
    actual = list(zip(t_s, pos))

    # mission window: first time in AUTO and armed .. first disarm after it (vehicle time)
    t_start = next((t for t, mode, armed in rec.heartbeats if mode == COPTER_MODE_AUTO and armed), None)
    if t_start is None:
        t_start = next((t for t, s in rec.current if targets and s >= targets[0].seq), None)
    t_end = None
    if t_start is not None:
        t_end = next((t for t, _m, armed in rec.heartbeats if t > t_start and not armed), None)
        if t_end is None and t_s:
            t_end = t_s[-1]

    ground_up = 0.0
    if t_start is not None and actual:
        smp = _interp(actual, t_start) or actual[0]
        ground_up = smp[1][2]
    segments = build_reference(rec, targets, speed_changes, lim, t_start, t_end, actual, ground_up)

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

    # tracking statistics: from the first piece's start (lift-off) to touchdown (the descent's
    # reference reaching the ground; afterwards it keeps sinking by design while the vehicle
    # stands on the ground) or the end of the mission
    track: tuple[float, float] | None = None
    if segments and t_end is not None:
        last = segments[-1]
        t1 = min(t_end, last.time_at_up_s(ground_up)) if last.kind == "land" else t_end
        track = (segments[0].t0_s, t1)
    in_track = [
        (t, p, r) for t, p, r in zip(t_s, pos, ref) if r is not None and track and track[0] <= t <= track[1]
    ]
    errs = [(p[0] - r[0], p[1] - r[1], p[2] - r[2]) for _t, p, r in in_track]
    tracking: dict[str, Any] = {"samples": len(errs), "window_t_s": list(track) if track else None}
    tracking.update(_axis_stats(errs))

    # the vehicle's own reference vs the rebuilt one, over the same window
    vref = vehicle_reference(rec)
    gap: dict[str, Any] = {"samples": 0}
    if vref and track:
        g = []
        for t, p in vref:
            r = ref_at(t)
            if r is not None and track[0] <= t <= track[1]:
                g.append((p[0] - r[0], p[1] - r[1], p[2] - r[2]))
        gap = {"samples": len(g), **_axis_stats(g)}
    # actual vs the vehicle's own reference at the same instants (linear interpolation between
    # ASMC_STATUS samples: < 0.5 mm for a 1 m/s^2 reference sampled at 20 Hz)
    vs_vehicle: dict[str, Any] = {"samples": 0}
    if vref and track:
        e = []
        vt = [t for t, _p in vref]
        for t, p, _r in in_track:
            i = bisect.bisect_right(vt, t)
            if 0 < i < len(vt) and vt[i] - vt[i - 1] < 0.2:
                f = (t - vt[i - 1]) / (vt[i] - vt[i - 1])
                a, b = vref[i - 1][1], vref[i][1]
                v = tuple(a[j] + (b[j] - a[j]) * f for j in range(3))
                e.append((p[0] - v[0], p[1] - v[1], p[2] - v[2]))
        vs_vehicle = {"samples": len(e), **_axis_stats(e)}

    # per-waypoint miss distance: closest approach while the item was the target
    wps = []
    first_by_seq: dict[int, Segment] = {}
    for sg in segments:
        first_by_seq.setdefault(sg.seq, sg)
    radius_default = lim["MIS_ACC_RAD_M"]
    item_by_seq = {it.seq: it for it in items}
    for k, tg in enumerate(targets):
        sg = first_by_seq.get(tg.seq)
        reached = [t for t, s in rec.reached if s == tg.seq]
        it = item_by_seq.get(tg.seq)
        radius = None
        if tg.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LOITER_TIME):
            r = it.param2 if it is not None and tg.command == MAV_CMD_NAV_WAYPOINT else math.nan
            radius = float(r) if math.isfinite(r) and r > 0 else radius_default
        entry: dict[str, Any] = {
            "seq": tg.seq,
            "command": COMMAND_NAMES.get(tg.command, str(tg.command)),
            "target_north_east_up_m": list(tg.ne_up_m),
            "acceptance_radius_m": radius,
            "started": sg is not None,
            "reached": bool(reached),
            "reached_t_s": reached[0] if reached else None,
            "miss_distance_m": None,
            "distance_at_reached_m": None,
        }
        if sg is not None and pos:
            nxt = first_by_seq.get(targets[k + 1].seq) if k + 1 < len(targets) else None
            t_lo = min(sg.t0_s, reached[0]) if reached else sg.t0_s
            t_hi = nxt.t0_s if nxt is not None else (t_end if t_end is not None else t_s[-1])
            ds = [math.dist(p, tg.ne_up_m) for t, p in zip(t_s, pos) if t_lo <= t <= t_hi + 1e-9]
            if ds:
                entry["miss_distance_m"] = min(ds)
            if reached:
                smp = _interp(actual, reached[0])
                if smp is not None:
                    entry["distance_at_reached_m"] = math.dist(smp[1], tg.ne_up_m)
        wps.append(entry)

    last_tg = targets[-1] if targets else None
    completed = False
    if last_tg is not None:
        completed = any(s == last_tg.seq for _t, s in rec.reached)
        if (
            not completed
            and last_tg.command == MAV_CMD_NAV_LAND
            and last_tg.seq in first_by_seq
            and t_end is not None
        ):
            t_land = first_by_seq[last_tg.seq].t0_s
            completed = any(not armed for t, _m, armed in rec.heartbeats if t >= t_land)
    summary: dict[str, Any] = {
        "source": source,
        "vehicle_sysid": rec.vehicle_sysid,
        "messages": rec.messages,
        "home_lat_lon_alt": list(home),
        "home_from": home_from,
        "mission_items": len(items),
        "mission_from": "vehicle (MISSION_ITEM_INT)" if rec.mission else "ground station upload",
        "reference": {
            "speed_m_s": speed,
            "acc_m_s2": acc,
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
        },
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
        "completed": completed,
        "reached_events": [{"seq": s, "t_s": t} for t, s in rec.reached],
        "waypoints": wps,
        "tracking_error": tracking,
        "tracking_error_vs_vehicle_reference": vs_vehicle,
        "reference_vs_vehicle_reference": gap,
        "reference_vs_vehicle_reference_max_m": gap.get("max_m"),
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


def _mark_window(ax: Any, window: tuple[float, float] | None, t0: float) -> None:
    if window is not None:
        for t in window:
            ax.axvline(t - t0, color="0.4", ls="--", lw=0.8)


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
    tw = an.track_window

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
            color="tab:cyan",
            lw=3.5,
            alpha=0.7,
            label="actual path",
        )
        ref_air = [r for t, r in ref_ok if tw is None or tw[0] - t0 <= t <= tw[1] - t0]
        if ref_air:
            ax.plot(
                [r[1] for r in ref_air],
                [r[0] for r in ref_air],
                [r[2] for r in ref_air],
                color="k",
                ls=(0, (4, 3)),
                lw=1.2,
                label="planned min-jerk reference (lift-off to touchdown)",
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
        spans = [max(p[k] for p in an.pos) - min(p[k] for p in an.pos) for k in (1, 0, 2)]
        ax.set_box_aspect([max(v, 0.2 * max(spans), 0.5) for v in spans])  # metres look like metres
        ax.legend(loc="upper left")
        save(fig, "path_3d.png")

        # position per axis
        fig, axes = _fig(plt, 3, "Position per axis (from home)")
        for k, (name, col) in enumerate((("north", "tab:blue"), ("east", "tab:orange"), ("up", "tab:green"))):
            axes[k].plot(tx, [p[k] for p in an.pos], color=col, lw=3.0, alpha=0.6, label=f"actual {name}")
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
            _mark_window(axes[k], tw, t0)
            axes[k].set_ylabel(f"{name} [m]")
            axes[k].grid(alpha=0.3)
            axes[k].legend(loc="best", fontsize=8)
        axes[-1].set_xlabel(
            "time since mission start [s] (green: MISSION_ITEM_REACHED; grey dashed: lift-off, touchdown)"
        )
        save(fig, "position.png")

        # tracking error, where it is measured (lift-off to touchdown), in millimetres
        er = [
            (t, p, r)
            for t, p, r in zip(an.t_s, an.pos, an.ref)
            if r is not None and tw is not None and tw[0] <= t <= tw[1]
        ]
        if er:
            fig, axes = _fig(plt, 4, "Tracking error, lift-off to touchdown: actual - reference")
            te_t = [t - t0 for t, _p, _r in er]
            vt = [t for t, _p in an.vehicle_ref]
            ev = []  # actual - vehicle's own reference, linearly interpolated
            for t, p, _r in er:
                i = bisect.bisect_right(vt, t)
                if 0 < i < len(vt):
                    f = (t - vt[i - 1]) / max(vt[i] - vt[i - 1], 1e-9)
                    a, b = an.vehicle_ref[i - 1][1], an.vehicle_ref[i][1]
                    ev.append((t - t0, tuple(p[j] - (a[j] + (b[j] - a[j]) * f) for j in range(3))))
            for k, name in enumerate(("north", "east", "up")):
                axes[k].plot(
                    te_t,
                    [1e3 * (p[k] - r[k]) for _t, p, r in er],
                    lw=1.3,
                    color="tab:blue",
                    label="vs planned reference (rebuilt from the mission)",
                )
                if ev:
                    axes[k].plot(
                        [t for t, _e in ev],
                        [1e3 * e[k] for _t, e in ev],
                        color="tab:orange",
                        ls=(0, (2, 2)),
                        lw=1.1,
                        label="vs vehicle reference (ASMC_STATUS)",
                    )
                axes[k].axhline(0.0, color="k", lw=0.6)
                axes[k].set_ylabel(f"{name} error [mm]")
            axes[3].plot(
                te_t,
                [1e3 * math.dist(p, r) for _t, p, r in er],
                color="tab:red",
                lw=1.3,
                label="|actual - planned reference|",
            )
            axes[3].set_ylabel("|error| [mm]")
            for a in axes:
                _mark_events(a, rec, t0)
                a.grid(alpha=0.3)
                a.legend(loc="upper right", fontsize=8)
            axes[-1].set_xlabel("time since mission start [s] (green lines: MISSION_ITEM_REACHED)")
            save(fig, "tracking_error.png")
        else:
            skipped.append("tracking_error.png (no reference: the mission did not start in the log)")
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


AXES = ("north", "east", "up")


def _mm(v_m: Any, nd: int = 1) -> str:
    """A length given in metres, printed in millimetres ("–" when unknown)."""
    return "–" if v_m is None else f"{v_m * 1e3:.{nd}f} mm"


def summary_lines(s: dict[str, Any]) -> list[str]:
    """Short plain-text summary (what `fly` prints). Lengths in mm: the errors are mm to cm."""
    te = s.get("tracking_error", {})
    result = "COMPLETED" if s["completed"] else "NOT completed"
    lines = [
        f"mission {result}: duration {_f(s['duration_s'], 's', 1)} (vehicle time), "
        f"max tracking error {_mm(te.get('max_m'))}, rms {_mm(te.get('rms_m'))}"
    ]
    for w in s["waypoints"]:
        radius = w.get("acceptance_radius_m")
        lines.append(
            f"  item {w['seq']:>3} {w['command']:<14} miss {_mm(w['miss_distance_m']):>9}"
            + (f" (radius {radius:g} m)" if radius is not None else "")
            + f"  {'reached' if w['reached'] else 'not reached'}"
        )
    return lines


def summary_markdown(s: dict[str, Any]) -> str:
    te = s.get("tracking_error", {})
    gap = s.get("reference_vs_vehicle_reference", {})
    vs = s.get("tracking_error_vs_vehicle_reference", {})
    ref = s["reference"]
    lat, lon, alt = s["home_lat_lon_alt"]
    result = "completed" if s["completed"] else "not completed"
    wall = s.get("log_wall_span_s")
    win = te.get("window_t_s")
    md = [
        "# Flight report",
        "",
        f"- Source: `{s['source']}`, {s['messages']} messages, vehicle system id {s['vehicle_sysid']}",
        f"- Mission: {s['mission_items']} items ({s['mission_from']}), home "
        f"{lat:.7f}, {lon:.7f}, {alt:.1f} m AMSL (from {s.get('home_from', 'mission item 0')})",
        f"- Result: **{result}**, duration {_f(s['duration_s'], 's', 1)} of vehicle time, AUTO to disarm"
        + (f" (the log spans {wall:.1f} s of wall time)" if wall is not None else ""),
        f"- Reference: minimum-jerk segments, speed {ref['speed_m_s']} m/s, "
        f"acceleration {ref['acc_m_s2']} m/s² ({ref['params_from']}); position from {s['position_source']}",
        "- Tracking error, actual - planned reference, "
        + (f"lift-off to touchdown (t = {win[0]:.2f} .. {win[1]:.2f} s)" if win else "no window")
        + f", {te.get('samples', 0)} samples:",
        "",
        "| | 3-D | north | east | up |",
        "|---|---:|---:|---:|---:|",
        "| max | " + " | ".join(_mm(te.get(k)) for k in ("max_m", *(f"max_abs_{a}_m" for a in AXES))) + " |",
        "| RMS | " + " | ".join(_mm(te.get(k)) for k in ("rms_m", *(f"rms_{a}_m" for a in AXES))) + " |",
        "",
        f"- Check of the rebuild: planned reference vs the vehicle's own (ASMC_STATUS.pos_ref_ned) max "
        f"{_mm(gap.get('max_m'), 2)}, RMS {_mm(gap.get('rms_m'), 2)}; actual vs the vehicle's own reference "
        f"max {_mm(vs.get('max_m'))}",
        "",
        "## Waypoints",
        "",
        "| item | command | target N, E, up [m] | acceptance radius [m] | miss distance [mm] | reached "
        "| distance at reached [mm] |",
        "|---:|---|---|---:|---:|---|---:|",
    ]
    for w in s["waypoints"]:
        tgt = ", ".join(f"{v:.2f}" for v in w["target_north_east_up_m"])
        radius = w.get("acceptance_radius_m")
        md.append(
            f"| {w['seq']} | {w['command']} | {tgt} | {'–' if radius is None else f'{radius:g}'} | "
            f"{_mm(w['miss_distance_m']).removesuffix(' mm')} | {'yes' if w['reached'] else 'no'} | "
            f"{_mm(w['distance_at_reached_m']).removesuffix(' mm')} |"
        )
    md += ["", "## Figures", ""]
    md += [f"![{name}]({name})" for name in s.get("figures", [])]
    if s.get("figures_skipped"):
        md += ["", "Skipped: " + "; ".join(s["figures_skipped"])]
    if s.get("notes"):
        md += ["", "## Notes", ""] + [f"- {n}" for n in s["notes"]]
    return "\n".join(md) + "\n"
