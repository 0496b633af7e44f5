"""Mission executor: runs the stored mission items through the navigator, in simulated time.

Design
------
The executor is a small state machine over the items of ``MissionServer.items``; it turns each
navigation item into one navigator procedure (``firmware_py.modules.navigator``) and reports progress as
events (``current``, ``reached``, ``complete``, ``text``) that the vehicle turns into
MISSION_CURRENT, MISSION_ITEM_REACHED and STATUSTEXT. It never reads a clock: ``step(now_s)``
gets simulated time, so a mission flies the same at any speedup.

Item 0 and home (ArduPilot identity)
    With the ArduPilot identity ground stations put home in item 0: MAVProxy's ``wp load`` sends
    WPL line 0, QGC for ArduPilot inserts it; both as NAV_WAYPOINT in MAV_FRAME_GLOBAL (absolute
    altitude). MAVSDK's ``mission_raw`` adds nothing and uses relative-altitude frames. Rule: item
    0 is treated as home and skipped iff it is a NAV_WAYPOINT in an absolute-altitude global frame
    (GLOBAL or GLOBAL_INT). A mission whose real first waypoint is given that way loses it; give it
    in GLOBAL_RELATIVE_ALT(_INT) or put a takeoff first.

Items
    NAV_TAKEOFF (z = altitude; climbs above the current point; lat/lon ignored), NAV_WAYPOINT
    (param1 hold s, param2 acceptance radius m, default MIS_ACC_RAD_M), NAV_LOITER_TIME (param1 s;
    reached after the loiter), NAV_LAND (lat/lon 0 = here), NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED
    (param2 m/s; <= 0 or NaN = unchanged), DO_JUMP (param1 target seq, param2 repeats, -1 = for
    ever). Lat = lon = 0 means "the current horizontal position", altitude 0 in a relative frame
    means "the current altitude" (ArduPilot's conventions). A position item met on the ground
    takes off first (the controller's lift-off, then the segment).
    Reached: the segment has ended and the vehicle is within the acceptance radius (3-D), then
    the hold time has passed; MISSION_ITEM_REACHED is sent then, and the next item starts.
    End of the list without a landing: the vehicle holds (the vehicle switches to LOITER).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from firmware_py.lib.geo import LocalFrame
from firmware_py.modules.mission_protocol import (
    DEG_E7,
    LOCAL_SCALE,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_JUMP,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_LOCAL_NED,
    StoredItem,
)
from firmware_py.modules.navigator import Navigator
from firmware_py.topics import Vec3

# MISSION_STATE (common.xml)
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5

ABSOLUTE_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)
RELATIVE_FRAMES = (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class MissionEvent:
    """kind: 'current' (seq), 'reached' (seq), 'complete' (seq = last), 'text' (text), 'land'."""

    kind: str
    seq: int = 0
    text: str = ""


def is_home_item(items: tuple[StoredItem, ...]) -> bool:
    """Item 0 is the ArduPilot-style home placeholder (see module docstring)."""
    return bool(items) and items[0].command == MAV_CMD_NAV_WAYPOINT and items[0].frame in ABSOLUTE_FRAMES


def item_target_ned(item: StoredItem, frame: LocalFrame | None, here_ned_m: Vec3) -> Vec3:
    """Target point (NED about home) of a position item; ValueError if it needs a missing home."""
    if item.frame == MAV_FRAME_LOCAL_NED:
        return (item.x / LOCAL_SCALE, item.y / LOCAL_SCALE, item.z)  # LOCAL_NED z is down
    if frame is None:
        raise ValueError(f"mission item {item.seq}: global frame needs a home position")
    if item.x == 0 and item.y == 0:
        n, e = here_ned_m[0], here_ned_m[1]
    else:
        n, e, _ = frame.to_ned(item.x / DEG_E7, item.y / DEG_E7, frame.alt0_m)
    if item.frame in RELATIVE_FRAMES:
        d = here_ned_m[2] if item.z == 0.0 else -item.z
    else:
        d = frame.alt0_m - item.z
    return (n, e, d)


class MissionExecutor:
    """Sequences mission items; see the module docstring.

    ``nav`` is the vehicle's navigator; ``default_radius_m()`` the MIS_ACC_RAD_M parameter.
    """

    def __init__(self, nav: Navigator, *, default_radius_m: Callable[[], float]) -> None:
        self.nav = nav
        self._default_radius = default_radius_m
        self.items: tuple[StoredItem, ...] = ()
        self.current = 0
        self.state = MISSION_STATE_NO_MISSION
        self.frame: LocalFrame | None = None
        self._jumps_left: dict[int, int] = {}
        self._phase = ""  # "" not started item, "moving", "holding", "wait_land"
        self._hold_until_s = 0.0
        self._target: Vec3 = (0.0, 0.0, 0.0)
        self._radius_m = 0.5

    # ------------------------------------------------------------------ control
    def load(self, items: tuple[StoredItem, ...]) -> None:
        self.items = tuple(items)
        self.current = self.first_seq
        self.state = MISSION_STATE_NOT_STARTED if self.n_real else MISSION_STATE_NO_MISSION
        self._jumps_left = {}
        self._phase = ""

    @property
    def first_seq(self) -> int:
        return 1 if is_home_item(self.items) else 0

    @property
    def n_real(self) -> int:
        return len(self.items) - self.first_seq

    @property
    def running(self) -> bool:
        return self.state == MISSION_STATE_ACTIVE

    def start(self, seq: int | None = None) -> list[MissionEvent]:
        """Begin (or resume at ``seq``); a completed mission restarts from its first item."""
        if self.n_real == 0:
            return [MissionEvent("text", text="Mission: no items")]
        if seq is not None and self.first_seq <= seq < len(self.items):
            self.current = seq
        elif self.state == MISSION_STATE_COMPLETE or self.current >= len(self.items):
            self.current = self.first_seq
            self._jumps_left = {}
        self.current = max(self.current, self.first_seq)
        self.state = MISSION_STATE_ACTIVE
        self._phase = ""
        return [MissionEvent("current", seq=self.current)]

    def pause(self) -> None:
        """Stop stepping; a mission whose last item was reached counts as complete."""
        if self.state == MISSION_STATE_ACTIVE:
            self.state = MISSION_STATE_COMPLETE if self.current >= len(self.items) else MISSION_STATE_PAUSED
        self._phase = ""

    def set_current(self, seq: int) -> bool:
        """Jump to ``seq`` (re-planned at the next step if running). False if out of range."""
        if not 0 <= seq < len(self.items):
            return False
        self.current = max(seq, self.first_seq)
        self._phase = ""
        if self.state == MISSION_STATE_COMPLETE:
            self.state = MISSION_STATE_NOT_STARTED
        return True

    # ------------------------------------------------------------------ stepping
    def step(self, now_s: float, pos_ned_m: Vec3, *, airborne: bool, landed: bool) -> list[MissionEvent]:
        """Advance at the mission rate. ``landed``: the vehicle's landed detector fired."""
        if self.state != MISSION_STATE_ACTIVE:
            return []
        ev: list[MissionEvent] = []
        for _ in range(len(self.items) + 2):  # non-navigation items chain within one step
            if self.current >= len(self.items):
                self.state = MISSION_STATE_COMPLETE
                ev.append(MissionEvent("complete", seq=len(self.items) - 1))
                return ev
            item = self.items[self.current]
            if self._phase == "":
                done = self._begin(item, now_s, pos_ned_m, airborne, ev)
                if done:
                    continue
                return ev
            if self._progress(item, now_s, pos_ned_m, landed, ev):
                self._advance(ev)
                if self.state != MISSION_STATE_ACTIVE:
                    return ev
                continue
            return ev
        return ev

    def _advance(self, ev: list[MissionEvent]) -> None:
        self.current += 1
        self._phase = ""
        if self.current < len(self.items):
            ev.append(MissionEvent("current", seq=self.current))

    def _begin(self, item: StoredItem, now_s: float, pos: Vec3, airborne: bool,
               ev: list[MissionEvent]) -> bool:
        """Start ``item``; True if it completed immediately (DO_ items, skipped or refused ones)."""
        if item.command == MAV_CMD_DO_CHANGE_SPEED:
            self._do_change_speed(item, ev)
            return True
        if item.command == MAV_CMD_DO_JUMP:
            self._do_jump(item, ev)
            return True
        here = self.nav.sample(now_s)[0] if self.nav.proc != "idle" else pos
        try:
            started = self._begin_nav(item, now_s, pos, here, airborne, ev)
        except ValueError as exc:
            ev.append(MissionEvent("text", text=str(exc)[:50]))
            started = False
        if not started:
            self._advance(ev)
        return not started

    def _do_change_speed(self, item: StoredItem, ev: list[MissionEvent]) -> None:
        if math.isfinite(item.param2) and item.param2 > 0.0:
            self.nav.speed_override_m_s = float(item.param2)
            ev.append(MissionEvent("text", text=f"Speed {item.param2:.1f} m/s"))
        self._advance(ev)

    def _do_jump(self, item: StoredItem, ev: list[MissionEvent]) -> None:
        left = self._jumps_left.get(item.seq)
        if left is None:
            left = int(item.param2) if math.isfinite(item.param2) else 0
        if left == 0:
            self._advance(ev)
            return
        self._jumps_left[item.seq] = left - 1 if left > 0 else -1
        self.current = int(item.param1)
        self._phase = ""
        # jumping back re-arms the inner jumps' counters, as ArduPilot does
        for s in list(self._jumps_left):
            if int(item.param1) <= s < item.seq:
                del self._jumps_left[s]
        ev.append(MissionEvent("current", seq=self.current))

    def _begin_nav(self, item: StoredItem, now_s: float, pos: Vec3, here: Vec3, airborne: bool,
                   ev: list[MissionEvent]) -> bool:
        """Hand a navigation item to the navigator and set the phase that waits for it; False if
        the command is not one the executor flies (skipped). ``here``: the reference now [m]."""
        cmd = item.command
        nav = self.nav
        if cmd == MAV_CMD_NAV_TAKEOFF:
            alt = self._takeoff_alt_m(item)
            nav.takeoff(now_s, pos, alt, airborne)
            self._target = (here[0], here[1], -alt)
            self._radius_m = self._radius(item)
            self._phase = "moving"
        elif cmd in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):
            target = item_target_ned(item, self.frame, here)
            self._radius_m = self._radius(item) if cmd == MAV_CMD_NAV_WAYPOINT else self._default_radius()
            self._target = target
            if not airborne:
                nav.takeoff(now_s, pos, -target[2], airborne)
                self._phase = "lifting"
            else:
                nav.goto(now_s, pos, target)
                self._phase = "moving"
        elif cmd in (MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH):
            if cmd == MAV_CMD_NAV_LAND:
                nav.land(now_s, pos, self._land_xy(item, here))
            else:
                nav.rtl(now_s, pos)
            ev.append(MissionEvent("land", seq=item.seq))
            self._phase = "wait_land"
        else:
            ev.append(MissionEvent("text", text=f"Mission item {item.seq}: command {cmd} skipped"))
            return False
        return True

    def _takeoff_alt_m(self, item: StoredItem) -> float:
        """Takeoff altitude above home [m] of a NAV_TAKEOFF item in any of its frames."""
        if item.frame == MAV_FRAME_LOCAL_NED:
            return -item.z
        if item.frame in ABSOLUTE_FRAMES and self.frame is not None:
            return item.z - self.frame.alt0_m
        return item.z

    def _land_xy(self, item: StoredItem, here: Vec3) -> tuple[float, float] | None:
        """Landing point (north, east) [m] of a NAV_LAND item; None (land here) when x = y = 0."""
        if item.x == 0 and item.y == 0:
            return None
        t = item_target_ned(item, self.frame, here)
        return (t[0], t[1])

    def _radius(self, item: StoredItem) -> float:
        r = item.param2 if item.command == MAV_CMD_NAV_WAYPOINT else math.nan
        return float(r) if math.isfinite(r) and r > 0.0 else self._default_radius()

    def _progress(self, item: StoredItem, now_s: float, pos: Vec3, landed: bool,
                  ev: list[MissionEvent]) -> bool:
        """True when ``item`` is reached (MISSION_ITEM_REACHED appended)."""
        nav = self.nav
        if self._phase == "lifting":
            if nav.arrived or (nav.proc == "takeoff" and nav.stage == "climb"):
                nav.goto(now_s, pos, self._target)
                self._phase = "moving"
            return False
        if self._phase == "wait_land":
            if landed:
                ev.append(MissionEvent("reached", seq=item.seq))
                return True
            return False
        if self._phase == "moving":
            if not nav.arrived:
                return False
            err = math.dist(pos, self._target) if item.command != MAV_CMD_NAV_TAKEOFF else abs(
                pos[2] - self._target[2])
            if err > self._radius_m:
                return False
            hold = item.param1 if item.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) else 0.0
            hold = hold if math.isfinite(hold) and hold > 0.0 else 0.0
            self._hold_until_s = now_s + hold
            self._phase = "holding"
        if self._phase == "holding" and now_s >= self._hold_until_s:
            ev.append(MissionEvent("reached", seq=item.seq))
            return True
        return False
