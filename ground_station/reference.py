"""The planned reference: mission targets and the project firmware's minimum-jerk segments, rebuilt
with the navigator's own code (firmware_py.modules.navigator).

See ground_station.report for the rules."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace
from typing import Any

from firmware_py.modules import navigator as nav  # the vehicle's planner
from firmware_py.modules.navigator import LAND_RAMP_S, LAND_REPOSITION_M
from firmware_py.params.table import TABLE as PARAM_TABLE
from ground_station.geo import ne_from_geo
from ground_station.missionfile import (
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
from ground_station.record import FlightRecord, ReportError

#: The firmware's defaults of the parameters the navigator plans with (its own table, not copies).
NAV_PARAM_DEFAULTS = {name: float(PARAM_TABLE.get_def(name).default)
                      for name in ("MIS_SPEED_M_S", "MIS_ACC_M_S2", "MIS_VZ_M_S", "LAND_SPEED",
                                   "LAND_ALT_SLOW", "LAND_UNDERSHOOT", "MIS_ACC_RAD_M")}
STAGE_SLACK_S = 0.03  # LAND's next stage starts within one mission period (50 Hz) of the last one's end


@dataclass(frozen=True)
class Target:
    """A navigation target of the rebuilt reference: mission seq, command, north/east/up [m]."""

    seq: int
    command: int
    ne_up_m: tuple[float, float, float]


@dataclass(frozen=True)
class Segment:
    """One piece of the rebuilt reference (north/east/up [m] from home), drawn by the navigator's
    own code (firmware_py.modules.navigator).

    kind "minjerk": the navigator's rest-to-rest segment (`plan_segment`, kept in `path`, planned
    from time 0 in NED) from `start_m` to `end_m` in `duration_s`.
    kind "land": its final descent (`final_descent`): the sink rate ramps linearly to
    `descent_m_s` over `ramp_s`, then stays constant until `end_m` (LAND_UNDERSHOOT below the
    ground). Before `t0_s` a piece holds `start_m`, after its end `end_m`. `t0_from` says how the
    start instant was found."""

    seq: int
    kind: str
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    t0_s: float
    duration_s: float
    descent_m_s: float = 0.0
    ramp_s: float = 0.0
    t0_from: str = "event"
    path: nav.Segment | None = field(default=None, repr=False, compare=False)

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.duration_s

    def pos(self, t_s: float) -> tuple[float, float, float]:
        dt = t_s - self.t0_s
        if dt <= 0.0:
            return self.start_m
        if dt >= self.duration_s:
            return self.end_m
        if self.path is not None:
            p = self.path.sample(dt)[0]
            return (p[0], p[1], -p[2])
        sunk_m = nav.final_descent(dt, self.descent_m_s, self.ramp_s)[0]
        return (self.start_m[0], self.start_m[1], max(self.start_m[2] - sunk_m, self.end_m[2]))

    def time_at_up_s(self, up_m: float) -> float:
        """(land pieces) the instant the descent passes height `up_m`."""
        return self.t0_s + nav.final_descent_time_s(self.start_m[2] - up_m, self.descent_m_s, self.ramp_s)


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
    """The vehicle navigator's planned reference (firmware_py.modules.navigator), rebuilt from the mission.

    Shapes, from the navigator's own code: a rest-to-rest min-jerk piece per target
    (`plan_segment`: T = max(min_duration_s(3-D distance, speed, acc), min_duration_s(vertical
    distance, MIS_VZ_M_S, acc))); TAKEOFF climbs from the ground point; LAND = (horizontal move if
    > LAND_REPOSITION_M away), min-jerk descent to LAND_ALT_SLOW above the ground, then the ramped
    LAND_SPEED descent (`final_descent`) to LAND_UNDERSHOOT below it.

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
    rb = _Rebuild(lim, vehicle_reference(rec), actual, ground_up_m)
    segs: list[Segment] = []
    prev = (0.0, 0.0, ground_up_m)
    starts = _item_starts(rec, targets, t_start)
    horizon = t_end if t_end is not None else (actual[-1][0] if actual else math.inf)
    for k, tg in enumerate(targets):
        for s_seq in sorted(speed_changes):
            if s_seq < tg.seq and (k == 0 or s_seq > targets[k - 1].seq):
                rb.speed_m_s = speed_changes[s_seq]
        if starts[tg.seq] is None:
            break
        lo, hi = starts[tg.seq]
        nxt = starts.get(targets[k + 1].seq) if k + 1 < len(targets) else None
        upto = nxt[1] if nxt is not None else horizon  # the next item starts by then
        if tg.command == MAV_CMD_NAV_TAKEOFF:
            segs.append(rb.takeoff(tg, prev, lo, hi, upto))
        elif tg.command == MAV_CMD_NAV_LAND:
            segs += rb.land(tg, prev, lo, hi, upto)
        else:
            segs.append(rb.place(rb.minjerk(tg.seq, prev, tg.ne_up_m, lo), lo, hi, upto))
        prev = segs[-1].end_m
        if tg.command == MAV_CMD_NAV_LAND:
            prev = (prev[0], prev[1], ground_up_m)
    return segs


def _item_starts(
    rec: FlightRecord, targets: list[Target], t_start: float | None
) -> dict[int, tuple[float, float] | None]:
    """Per target seq: the bracket (t, next stamp) in which the vehicle made it current, None if
    it never did after `t_start` (the item current when AUTO began starts then)."""
    stamps = sorted(rec.stamps)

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

    return {tg.seq: item_start(tg.seq) for tg in targets}


class _Rebuild:
    """The pieces of one rebuild: the navigator's segments at the logged limits, each placed in
    time against the vehicle's own reference `vref` (north/east/up)."""

    def __init__(self, lim: dict[str, float], vref: list, actual: list, ground_up_m: float) -> None:
        self.lim = lim
        self.speed_m_s = lim["MIS_SPEED_M_S"]  # DO_CHANGE_SPEED changes it
        self.vref = vref
        self.actual = actual
        self.ground_up_m = ground_up_m

    def minjerk(self, seq: int, a: tuple[float, float, float], b: tuple[float, float, float],
                t0: float) -> Segment:
        """The navigator's rest-to-rest segment from `a` to `b` (north/east/up) starting at `t0`."""
        path = nav.plan_segment(0.0, ((a[0], a[1], -a[2]), nav.ZERO3, nav.ZERO3), (b[0], b[1], -b[2]),
                                v_max_m_s=self.speed_m_s, a_max_m_s2=self.lim["MIS_ACC_M_S2"],
                                vz_max_m_s=self.lim["MIS_VZ_M_S"])
        return Segment(seq=seq, kind="minjerk", start_m=a, end_m=b, t0_s=t0, duration_s=path.duration_s,
                       path=path)

    def place(self, seg: Segment, lo: float, hi: float, upto: float) -> Segment:
        """`seg` started in [lo, hi], fitted to the vehicle's reference up to `upto` when logged."""
        pts = [(t, p) for t, p in self.vref if lo - 0.2 <= t <= upto]
        if seg.kind == "land":  # fit the descent in the air; below ground it depends on the vehicle
            pts = [(t, p) for t, p in pts if p[2] > self.ground_up_m + 0.05]
        t0 = _fit_t0(seg, lo, hi, pts)
        if t0 is None:
            return replace(seg, t0_s=lo)
        return replace(seg, t0_s=t0, t0_from="fit to the vehicle's reference")

    def takeoff(self, tg: Target, prev: tuple[float, float, float], lo: float, hi: float,
                upto: float) -> Segment:
        """The climb to the target altitude, after the controller's lift-off, from where the vehicle
        stood when the item started: the navigator holds that ground point and climbs from its
        position estimate at lift-off (with GPS decimetres from home, not home itself). The point
        is the vehicle's own reference as the climb ends (the climb keeps north/east; earlier, the
        item is current from the upload on, before AUTO, when the reference is still zero), else
        its reported position when the item starts."""
        if self.vref:  # the climb keeps north/east: the vehicle's reference as the climb ends
            here = next((p for t, p in reversed(self.vref) if t <= upto), None)
        else:  # on the ground when the item starts
            here = next((p for t, p in self.actual if t >= hi), None)
        if here is not None:
            prev = (here[0], here[1], prev[2])
        climb = self.minjerk(tg.seq, prev, (prev[0], prev[1], tg.ne_up_m[2]), lo)
        if self.vref:  # the climb ends when the item is reached, i.e. when the next one starts
            return self.place(climb, lo, max(hi, upto - climb.duration_s + STAGE_SLACK_S), upto)
        t0 = _liftoff_from_altitude(lo, climb, self.actual)
        return replace(climb, t0_s=t0, t0_from="lift-off from the actual altitude")

    def land(self, tg: Target, p: tuple[float, float, float], lo: float, hi: float,
             upto: float) -> list[Segment]:
        """LAND's stages from `p`: reposition, descent to LAND_ALT_SLOW, the final descent."""
        segs: list[Segment] = []
        if math.hypot(tg.ne_up_m[0] - p[0], tg.ne_up_m[1] - p[1]) > LAND_REPOSITION_M:
            over = self.minjerk(tg.seq, p, (tg.ne_up_m[0], tg.ne_up_m[1], p[2]), lo)
            segs.append(self.place(over, lo, hi, upto))
            p, lo = segs[-1].end_m, segs[-1].t_end_s
            hi = lo + STAGE_SLACK_S
        slow_up = self.ground_up_m + self.lim["LAND_ALT_SLOW"]
        if p[2] > slow_up + 0.05:
            segs.append(self.place(self.minjerk(tg.seq, p, (p[0], p[1], slow_up), lo), lo, hi, upto))
            p, lo = segs[-1].end_m, segs[-1].t_end_s
            hi = lo + STAGE_SLACK_S
        floor = self.ground_up_m - self.lim["LAND_UNDERSHOOT"]
        if p[2] > floor:
            v = self.lim["LAND_SPEED"]
            fin = Segment(seq=tg.seq, kind="land", start_m=p, end_m=(p[0], p[1], floor), t0_s=lo,
                          duration_s=nav.final_descent_time_s(p[2] - floor, v, LAND_RAMP_S),
                          descent_m_s=v, ramp_s=LAND_RAMP_S)
            segs.append(self.place(fin, lo, hi, upto))
        return segs


def vehicle_reference(rec: FlightRecord) -> list[tuple[float, tuple[float, float, float]]]:
    """The vehicle's own position reference (ASMC_STATUS.pos_ref_ned) as (t, north/east/up [m])."""
    return [(r["t"], (r["pos_ref_ned"][0], r["pos_ref_ned"][1], -r["pos_ref_ned"][2])) for r in rec.asmc]
