"""Mission files of the ground station: QGC WPL 110 text files and QGroundControl `.plan` JSON.

Design
------
Both formats are read into one typed value, a list of frozen `MissionItem`s in "float" form:
x, y are degrees for the global frames and metres for LOCAL_NED; params, x, y, z may be NaN.
Everything read is then checked by `validate()`, which refuses what the vehicle cannot execute
(the same command and frame set as firmware_py.modules.mission_protocol) BEFORE anything is uploaded.
Every problem is one line: `MissionFileError("<file>: item N (line L): <reason>")`.

Home and numbering
------------------
* WPL (MAVProxy's convention): line 0 is home, and the file is uploaded verbatim, so item 0 of
  the vehicle is home. `read_wpl` returns every line, seq = line index; DO_JUMP targets (param1)
  are seqs of that numbering.
* `.plan` (QGroundControl's convention): the mission items EXCLUDE home, which is
  `mission.plannedHomePosition` [lat, lon, AMSL alt]. `read_plan` returns the items with
  seq 0..n-1 and home separately; a DO_JUMP's param1 (a `doJumpId` in the file) is translated to
  the 0-based index of the target in the returned list.
  To upload a `.plan` to an ArduPilot-identity vehicle (which, like MAVProxy and QGC for
  ArduPilot, takes item 0 as home), call `with_home(items, home)`: it inserts home as item 0 and
  shifts every seq and DO_JUMP target by one, so QGC's doJumpId N becomes vehicle seq N (QGC
  numbers its items from 1 because home is 0). `split_home(items)` is the inverse, for saving a
  mission downloaded from such a vehicle as `.plan`. MAVSDK's mission_raw adds no home item; a
  plan for it is uploaded without `with_home`.
* ComplexItems (survey, corridor scan, structure scan) are refused: the vehicle only executes
  the simple items, and expanding a survey into waypoints is QGroundControl's job.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

WPL_HEADER = "QGC WPL 110"

# the MAVLink numbers, the item model on the wire and its rules are the vehicle's (one definition
# for both sides of the protocol; firmware_py.modules.mission_protocol)
from firmware_py.modules.mission_protocol import (  # noqa: E402, F401  (re-exported to the ground station)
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
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_MISSION,
    POSITION_COMMANDS,
    SUPPORTED_COMMANDS,
    SUPPORTED_FRAMES,
    StoredItem,
    item_problem,
    scale_for_frame,
)

# .plan defaults (QGroundControl values for an ArduPilot multirotor)
PLAN_FIRMWARE_ARDUPILOT = 3   # MAV_AUTOPILOT_ARDUPILOTMEGA
PLAN_VEHICLE_QUADROTOR = 2    # MAV_TYPE_QUADROTOR


class MissionFileError(ValueError):
    """A mission file cannot be read or contains something the vehicle cannot fly (one line)."""


@dataclass(frozen=True)
class MissionItem:
    """One mission item. x, y: degrees (global frames) or metres (LOCAL_NED); z: metres (altitude
    in the frame) or param7; param1..4, x, y, z may be NaN where the command leaves them unused."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float


def command_name(command: int) -> str:
    name = COMMAND_NAMES.get(command)
    if name is not None:
        return f"MAV_CMD_{name}"
    try:
        from pymavlink.dialects.v20 import common
        entry = common.enums["MAV_CMD"].get(command)
        if entry is not None:
            return entry.name
    except ImportError:  # pragma: no cover - pymavlink is a dependency
        pass
    return f"command {command}"


# --------------------------------------------------------------------------- validation
def to_stored(item: MissionItem) -> StoredItem:
    """The item as MISSION_ITEM_INT carries it (x/y degE7 for global frames, metres*1e4 local)."""
    k = scale_for_frame(item.frame)
    return StoredItem(seq=item.seq, frame=item.frame, command=item.command, current=item.current,
                      autocontinue=item.autocontinue, param1=item.param1, param2=item.param2,
                      param3=item.param3, param4=item.param4, x=int(round(item.x * k)),
                      y=int(round(item.y * k)), z=item.z)


def from_wire(m: Any, *, legacy: bool = False) -> MissionItem:
    """The item of a MISSION_ITEM_INT (or a ``StoredItem``, which has its fields); with ``legacy``
    of a MISSION_ITEM, whose x, y are already degrees / metres. The inverse of ``to_stored``."""
    frame = int(m.frame)
    s = 1.0 if legacy else scale_for_frame(frame)
    return MissionItem(seq=int(m.seq), frame=frame, command=int(m.command), current=int(m.current),
                       autocontinue=int(m.autocontinue), param1=float(m.param1), param2=float(m.param2),
                       param3=float(m.param3), param4=float(m.param4), x=float(m.x) / s, y=float(m.y) / s,
                       z=float(m.z))


def _item_problem(item: MissionItem, count: int) -> str | None:
    """What the file side must check before an item can be encoded at all (finite, int32 range,
    0/1 flags), then the vehicle's own rules (``item_problem``) on the encoded item."""
    if item.current not in (0, 1):
        return f"CURRENT must be 0 or 1, got {item.current}"
    if item.autocontinue not in (0, 1):
        return f"AUTOCONTINUE must be 0 or 1, got {item.autocontinue}"
    if item.command in POSITION_COMMANDS and item.frame in SUPPORTED_FRAMES:
        if item.frame in GLOBAL_FRAMES:
            if not (math.isfinite(item.x) and -90.0 <= item.x <= 90.0):
                return f"latitude {item.x} is not within -90..90 degrees"
            if not (math.isfinite(item.y) and -180.0 <= item.y <= 180.0):
                return f"longitude {item.y} is not within -180..180 degrees"
        elif item.frame != MAV_FRAME_MISSION:
            if not (math.isfinite(item.x) and math.isfinite(item.y)):
                return f"local position ({item.x}, {item.y}) m is not finite"
            if abs(item.x) > 2e5 or abs(item.y) > 2e5:  # metres*1e4 must fit int32
                return f"local position ({item.x}, {item.y}) m is beyond 200 km"
    x = item.x if math.isfinite(item.x) else 0.0
    y = item.y if math.isfinite(item.y) else 0.0
    p = item_problem(to_stored(replace(item, x=x, y=y)), count)
    if p is None:
        return None
    reason = p[1]
    if item.command not in SUPPORTED_COMMANDS:
        named = f"command {item.command} ({command_name(item.command)})"
        reason = reason.replace(f"command {item.command}", named)
    return reason


def validate(items: Sequence[MissionItem], *, source: str | os.PathLike[str],
             locations: Sequence[str] | None = None) -> None:
    """Raise MissionFileError for the first item the vehicle could not execute.

    `locations[i]` (e.g. "line 5", "mission.items[3]") is quoted after "item N" when given.
    """
    if not items:
        raise MissionFileError(f"{source}: mission is empty")
    for i, item in enumerate(items):
        where = f"item {i}" + (f" ({locations[i]})" if locations is not None else "")
        if item.seq != i:
            raise MissionFileError(f"{source}: {where}: sequence number {item.seq}, expected {i}")
        problem = _item_problem(item, len(items))
        if problem is not None:
            raise MissionFileError(f"{source}: {where}: {problem}")


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionFileError(f"{path}: file not found") from None
    except UnicodeDecodeError as exc:
        raise MissionFileError(f"{path}: not a text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read ({exc.strerror})") from None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# --------------------------------------------------------------------------- WPL
_WPL_FIELDS = ("INDEX", "CURRENT", "FRAME", "COMMAND", "P1", "P2", "P3", "P4", "LAT", "LON", "ALT",
               "AUTOCONTINUE")


def read_wpl(path: str | os.PathLike[str]) -> list[MissionItem]:
    """Read and validate a QGC WPL 110 file (tab- or space-separated). Home is line 0, verbatim."""
    path = Path(path)
    lines = _read_text(path).splitlines()
    numbered = [(n, ln.strip()) for n, ln in enumerate(lines, start=1) if ln.strip()]
    if not numbered or not numbered[0][1].startswith("QGC WPL"):
        first = numbered[0][1][:40] if numbered else ""
        raise MissionFileError(f"{path}: line 1: expected header '{WPL_HEADER}', got '{first}'")
    hdr_line, hdr = numbered[0]
    if hdr.split() != WPL_HEADER.split():
        raise MissionFileError(
            f"{path}: line {hdr_line}: unsupported format '{hdr}', expected '{WPL_HEADER}'")
    items: list[MissionItem] = []
    where: list[str] = []
    for line_no, text in numbered[1:]:
        n = len(items)
        fields = text.split()
        if len(fields) != 12:
            raise MissionFileError(f"{path}: item {n} (line {line_no}): expected 12 fields "
                                   f"({' '.join(_WPL_FIELDS)}), got {len(fields)}")
        values: list[Any] = []
        for k, (name, raw) in enumerate(zip(_WPL_FIELDS, fields, strict=True)):
            try:
                values.append(int(raw) if k in (0, 1, 2, 3, 11) else float(raw))
            except ValueError:
                kind = "an integer" if k in (0, 1, 2, 3, 11) else "a number"
                raise MissionFileError(f"{path}: item {n} (line {line_no}): {name} is not {kind}: "
                                       f"'{raw}'") from None
        index, current, frame, command, p1, p2, p3, p4, lat, lon, alt, auto = values
        if index != n:
            raise MissionFileError(f"{path}: item {n} (line {line_no}): INDEX is {index}, expected {n}")
        items.append(MissionItem(seq=index, frame=frame, command=command, current=current,
                                 autocontinue=auto, param1=p1, param2=p2, param3=p3, param4=p4,
                                 x=lat, y=lon, z=alt))
        where.append(f"line {line_no}")
    validate(items, source=path, locations=where)
    return items


def _num(v: float) -> str:
    return "nan" if math.isnan(v) else repr(float(v))  # repr: shortest exact round trip


def write_wpl(path: str | os.PathLike[str], items: Sequence[MissionItem]) -> None:
    """Write a QGC WPL 110 file (tab-separated; seq written as the position in `items`)."""
    rows = [WPL_HEADER]
    for i, it in enumerate(items):
        rows.append("\t".join([str(i), str(it.current), str(it.frame), str(it.command),
                               *(_num(v) for v in (it.param1, it.param2, it.param3, it.param4,
                                                   it.x, it.y, it.z)),
                               str(it.autocontinue)]))
    _write_atomic(Path(path), "\n".join(rows) + "\n")


# --------------------------------------------------------------------------- .plan
def _plan_float(v: Any, what: str, fail: Any) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        fail(f"{what} is not a number: {v!r}")
    return float(v)


def read_plan(path: str | os.PathLike[str]) -> tuple[list[MissionItem], tuple[float, float, float] | None]:
    """Read and validate a QGroundControl .plan; returns (items without home, home or None).

    home = (lat_deg, lon_deg, alt_amsl_m) from mission.plannedHomePosition.
    """
    path = Path(path)
    mission = _plan_mission(path, _read_text(path))
    home = _planned_home(path, mission.get("plannedHomePosition"))
    items: list[MissionItem] = []
    where: list[str] = []
    jump_ids: dict[int, int] = {}
    for k, raw in enumerate(mission["items"]):
        loc = f"mission.items[{k}]"
        jid = raw.get("doJumpId") if isinstance(raw, dict) else None
        if isinstance(jid, int) and not isinstance(jid, bool):
            jump_ids[jid] = len(items)
        items.append(_plan_item(raw, len(items), f"{path}: item {len(items)} ({loc})"))
        where.append(loc)
    for i, it in enumerate(items):  # DO_JUMP param1: doJumpId in the file -> index in `items`
        if it.command == MAV_CMD_DO_JUMP and math.isfinite(it.param1):
            target = jump_ids.get(int(it.param1)) if it.param1 == int(it.param1) else None
            if target is None:
                raise MissionFileError(f"{path}: item {i} ({where[i]}): DO_JUMP to doJumpId "
                                       f"{it.param1:g}, which no item has")
            items[i] = replace(it, param1=float(target))
    validate(items, source=path, locations=where)
    return items, home


def _plan_mission(path: Path, text: str) -> dict[str, Any]:
    """The checked ``mission`` object of a .plan text (version 2, ``items`` a list)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{path}: not a QGroundControl plan (fileType is not \"Plan\")")
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise MissionFileError(f"{path}: no \"mission\" object")
    if mission.get("version") != 2:
        raise MissionFileError(f"{path}: mission version {mission.get('version')!r} unsupported, expected 2")
    if not isinstance(mission.get("items"), list):
        raise MissionFileError(f"{path}: mission.items is not a list")
    return mission


def _planned_home(path: Path, hp: Any) -> tuple[float, float, float] | None:
    """mission.plannedHomePosition as (lat_deg, lon_deg, alt_amsl_m), None when absent."""
    if hp is None:
        return None
    if not (isinstance(hp, list) and len(hp) == 3 and
            all(isinstance(v, int | float) and not isinstance(v, bool) for v in hp)):
        raise MissionFileError(f"{path}: mission.plannedHomePosition must be [lat, lon, alt], got {hp!r}")
    return (float(hp[0]), float(hp[1]), float(hp[2]))


def _plan_item(raw: Any, seq: int, where: str) -> MissionItem:
    """One SimpleItem of a .plan as item ``seq``; ``where`` starts every error message."""

    def fail(reason: str) -> None:
        raise MissionFileError(f"{where}: {reason}")

    if not isinstance(raw, dict):
        fail("is not an object")
    kind = raw.get("type")
    if kind == "ComplexItem":
        fail(f"ComplexItem '{raw.get('complexItemType', '?')}' (survey/corridor/structure scan) is "
             "not supported; convert it to simple waypoints in QGroundControl first")
    if kind != "SimpleItem":
        fail(f"unknown item type {kind!r}")
    params = raw.get("params")
    if not isinstance(params, list) or len(params) != 7:
        fail("params must be a list of 7 values (null = unused)")
    for key in ("command", "frame"):
        if not isinstance(raw.get(key), int) or isinstance(raw.get(key), bool):
            fail(f"{key} is not an integer: {raw.get(key)!r}")
    auto = raw.get("autoContinue", True)
    if not isinstance(auto, bool):
        fail(f"autoContinue is not true/false: {auto!r}")
    p = [_plan_float(v, f"params[{j}]", fail) for j, v in enumerate(params)]
    return MissionItem(seq=seq, frame=raw["frame"], command=raw["command"], current=0,
                       autocontinue=int(auto), param1=p[0], param2=p[1], param3=p[2],
                       param4=p[3], x=p[4], y=p[5], z=p[6])


def write_plan(path: str | os.PathLike[str], items: Sequence[MissionItem],
               home: tuple[float, float, float] | None, *, cruise_speed_m_s: float = 15.0,
               hover_speed_m_s: float = 5.0) -> None:
    """Write a QGroundControl .plan. `items` exclude home (use split_home() on a vehicle mission
    whose item 0 is home). Without `home`, plannedHomePosition is the first global item's lat/lon
    at altitude 0 (QGC requires one), or [0, 0, 0]."""
    if home is None:
        first = next((it for it in items if it.frame in GLOBAL_FRAMES and it.command in POSITION_COMMANDS
                      and math.isfinite(it.x) and math.isfinite(it.y)), None)
        home = (first.x, first.y, 0.0) if first is not None else (0.0, 0.0, 0.0)

    def js(v: float) -> float | None:
        return None if math.isnan(v) else float(v)

    out_items = []
    for i, it in enumerate(items):
        p1 = it.param1
        if it.command == MAV_CMD_DO_JUMP and math.isfinite(p1):
            p1 = p1 + 1.0  # index -> doJumpId of the target
        entry: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": i + 1,
            "frame": it.frame,
            "params": [js(p1), js(it.param2), js(it.param3), js(it.param4), js(it.x), js(it.y), js(it.z)],
            "type": "SimpleItem",
        }
        if it.command in POSITION_COMMANDS and it.frame in GLOBAL_FRAMES:
            entry["AMSLAltAboveTerrain"] = None
            entry["Altitude"] = js(it.z)
            entry["AltitudeMode"] = 0 if it.frame in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT) else 1
        out_items.append(entry)
    doc = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "asmc-quad ground_station",
        "mission": {
            "version": 2,
            "firmwareType": PLAN_FIRMWARE_ARDUPILOT,
            "vehicleType": PLAN_VEHICLE_QUADROTOR,
            "cruiseSpeed": cruise_speed_m_s,
            "hoverSpeed": hover_speed_m_s,
            "items": out_items,
            "plannedHomePosition": [float(home[0]), float(home[1]), float(home[2])],
        },
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }
    _write_atomic(Path(path), json.dumps(doc, indent=4, allow_nan=False) + "\n")


# --------------------------------------------------------------------------- home item 0
def with_home(items: Sequence[MissionItem], home: tuple[float, float, float]) -> list[MissionItem]:
    """Items for an ArduPilot-identity vehicle: home (lat_deg, lon_deg, alt_amsl_m) inserted as
    item 0 (NAV_WAYPOINT, frame GLOBAL), every seq and DO_JUMP target shifted by one."""
    home_item = MissionItem(seq=0, frame=MAV_FRAME_GLOBAL, command=MAV_CMD_NAV_WAYPOINT, current=0,
                            autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                            x=float(home[0]), y=float(home[1]), z=float(home[2]))
    out = [home_item]
    for it in items:
        p1 = it.param1 + 1.0 if it.command == MAV_CMD_DO_JUMP else it.param1
        out.append(replace(it, seq=it.seq + 1, param1=p1))
    return out


def split_home(items: Sequence[MissionItem]) -> tuple[list[MissionItem], tuple[float, float, float] | None]:
    """Inverse of with_home(): (items without item 0, home of item 0) for a vehicle mission whose
    item 0 is home. DO_JUMPs to item 0 cannot be expressed and raise MissionFileError."""
    if not items:
        return [], None
    h = items[0]
    out = []
    for it in items[1:]:
        p1 = it.param1
        if it.command == MAV_CMD_DO_JUMP:
            if p1 < 1:
                raise MissionFileError(f"vehicle mission: item {it.seq}: DO_JUMP to home item 0")
            p1 -= 1.0
        out.append(replace(it, seq=it.seq - 1, param1=p1))
    return out, (h.x, h.y, h.z)
