"""Mission items: the model on the wire (``StoredItem``, the MISSION_ITEM_INT fields), the one rule
set of an item (``item_problem``), the plan id (``mission_crc``), the mission file (JSON, written
atomically) and the dialect-tolerant message encoder. Shared by the vehicle's mission server
(``mission_protocol``, ``mission_upload``), its mission executor and the ground station.

Stored coordinates (`StoredItem.x`, `.y`, the MISSION_ITEM_INT encoding): global frames degrees
* 1e7, LOCAL_NED metres * 1e4, MISSION frame (DO_ commands) the raw integer param5/param6; `z` is
a float (metres, or param7).
"""

from __future__ import annotations

import inspect
import json
import math
import os
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from mavlink_defs import dialect as _d

# MAVLink numbers from the generated dialect (common.xml through asmc.xml), not typed by hand
MAV_MISSION_ACCEPTED = _d.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = _d.MAV_MISSION_ERROR
MAV_MISSION_UNSUPPORTED_FRAME = _d.MAV_MISSION_UNSUPPORTED_FRAME
MAV_MISSION_UNSUPPORTED = _d.MAV_MISSION_UNSUPPORTED
MAV_MISSION_NO_SPACE = _d.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID = _d.MAV_MISSION_INVALID
MAV_MISSION_INVALID_PARAM1 = _d.MAV_MISSION_INVALID_PARAM1
MAV_MISSION_INVALID_PARAM2 = _d.MAV_MISSION_INVALID_PARAM2
MAV_MISSION_INVALID_PARAM3 = _d.MAV_MISSION_INVALID_PARAM3
MAV_MISSION_INVALID_PARAM4 = _d.MAV_MISSION_INVALID_PARAM4
MAV_MISSION_INVALID_PARAM5_X = _d.MAV_MISSION_INVALID_PARAM5_X
MAV_MISSION_INVALID_PARAM6_Y = _d.MAV_MISSION_INVALID_PARAM6_Y
MAV_MISSION_INVALID_PARAM7 = _d.MAV_MISSION_INVALID_PARAM7
MAV_MISSION_INVALID_SEQUENCE = _d.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_DENIED = _d.MAV_MISSION_DENIED
MAV_MISSION_OPERATION_CANCELLED = _d.MAV_MISSION_OPERATION_CANCELLED
MAV_MISSION_TYPE_MISSION = _d.MAV_MISSION_TYPE_MISSION
MAV_MISSION_TYPE_FENCE = _d.MAV_MISSION_TYPE_FENCE
MAV_MISSION_TYPE_RALLY = _d.MAV_MISSION_TYPE_RALLY
MAV_MISSION_TYPE_ALL = _d.MAV_MISSION_TYPE_ALL
MAV_FRAME_GLOBAL = _d.MAV_FRAME_GLOBAL
MAV_FRAME_LOCAL_NED = _d.MAV_FRAME_LOCAL_NED
MAV_FRAME_MISSION = _d.MAV_FRAME_MISSION
MAV_FRAME_GLOBAL_RELATIVE_ALT = _d.MAV_FRAME_GLOBAL_RELATIVE_ALT
MAV_FRAME_GLOBAL_INT = _d.MAV_FRAME_GLOBAL_INT
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = _d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MAV_CMD_NAV_WAYPOINT = _d.MAV_CMD_NAV_WAYPOINT
MAV_CMD_NAV_LOITER_TIME = _d.MAV_CMD_NAV_LOITER_TIME
MAV_CMD_NAV_RETURN_TO_LAUNCH = _d.MAV_CMD_NAV_RETURN_TO_LAUNCH
MAV_CMD_NAV_LAND = _d.MAV_CMD_NAV_LAND
MAV_CMD_NAV_TAKEOFF = _d.MAV_CMD_NAV_TAKEOFF
MAV_CMD_DO_JUMP = _d.MAV_CMD_DO_JUMP
MAV_CMD_DO_CHANGE_SPEED = _d.MAV_CMD_DO_CHANGE_SPEED
MAV_SEVERITY_WARNING = _d.MAV_SEVERITY_WARNING
MAV_SEVERITY_INFO = _d.MAV_SEVERITY_INFO

GLOBAL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_INT,
                           MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
LOCAL_FRAMES = frozenset({MAV_FRAME_LOCAL_NED})
POSITION_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND,
                               MAV_CMD_NAV_TAKEOFF})
NON_POSITION_COMMANDS = frozenset({MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_DO_JUMP, MAV_CMD_DO_CHANGE_SPEED})
SUPPORTED_COMMANDS = POSITION_COMMANDS | NON_POSITION_COMMANDS
SUPPORTED_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES | {MAV_FRAME_MISSION}

DEG_E7 = 1e7          # global frames: x, y in degrees * 1e7
LOCAL_SCALE = 1e4     # LOCAL_NED: x, y in metres * 1e4
MAX_LAT_E7 = 900_000_000
MAX_LON_E7 = 1_800_000_000

STORAGE_FORMAT = "asmc-quad-mission"
STORAGE_VERSION = 1


@dataclass(frozen=True)
class StoredItem:
    """One mission item as MISSION_ITEM_INT carries it.

    x, y: degE7 for global frames, metres*1e4 for LOCAL_NED, raw int for the MISSION frame.
    z: metres (altitude in the item's frame) or param7. param1..4 may be NaN.
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MAV_MISSION_TYPE_MISSION


def scale_for_frame(frame: int) -> float:
    """Factor between a legacy MISSION_ITEM float x/y and the MISSION_ITEM_INT integer."""
    if frame in GLOBAL_FRAMES:
        return DEG_E7
    if frame in LOCAL_FRAMES:
        return LOCAL_SCALE
    return 1.0


#: The commands the vehicle flies, by name (ground-station messages quote them).
COMMAND_NAMES = {MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT", MAV_CMD_NAV_LOITER_TIME: "NAV_LOITER_TIME",
                 MAV_CMD_NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH", MAV_CMD_NAV_LAND: "NAV_LAND",
                 MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF", MAV_CMD_DO_JUMP: "DO_JUMP",
                 MAV_CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED"}


def item_problem(item: StoredItem, count: int) -> tuple[int, str] | None:
    """None if the vehicle can fly ``item``, else (MAV_MISSION_RESULT, reason in words). The one
    rule set of a mission item: the vehicle answers the result, the ground station quotes the
    reason before it uploads anything (``ground_station.missionfile.validate``).

    ``count`` is the number of items of the plan (for DO_JUMP targets).
    """
    cmd, frame = item.command, item.frame
    if cmd not in SUPPORTED_COMMANDS:
        supported = ", ".join(f"{c} {n}" for c, n in sorted(COMMAND_NAMES.items()))
        return MAV_MISSION_UNSUPPORTED, f"unsupported command {cmd}; the vehicle flies only: {supported}"
    if frame not in SUPPORTED_FRAMES or (cmd in POSITION_COMMANDS and frame == MAV_FRAME_MISSION):
        return MAV_MISSION_UNSUPPORTED_FRAME, f"unsupported frame {frame} for {COMMAND_NAMES[cmd]}"
    if cmd in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):  # param1 = hold / loiter time, s
        if not math.isfinite(item.param1) or item.param1 < 0.0:
            return (MAV_MISSION_INVALID_PARAM1,
                    f"hold time (param1) must be a finite number >= 0 s, got {item.param1}")
    if cmd == MAV_CMD_DO_JUMP:
        t = item.param1
        if not math.isfinite(t) or t != int(t) or not 0 <= t < count or int(t) == item.seq:
            return (MAV_MISSION_INVALID_PARAM1,
                    f"DO_JUMP target (param1) must be another item 0..{count - 1}, got {t}")
        if not math.isfinite(item.param2) or item.param2 < -1.0:  # repeat count, -1 = forever
            return (MAV_MISSION_INVALID_PARAM2,
                    f"DO_JUMP repeat count (param2) must be >= -1, got {item.param2}")
    if cmd == MAV_CMD_DO_CHANGE_SPEED and not math.isfinite(item.param2):  # speed, m/s
        return (MAV_MISSION_INVALID_PARAM2,
                f"DO_CHANGE_SPEED speed (param2) must be a number, got {item.param2}")
    if cmd in POSITION_COMMANDS:
        if frame in GLOBAL_FRAMES:
            if abs(item.x) > MAX_LAT_E7:
                return (MAV_MISSION_INVALID_PARAM5_X,
                        f"latitude {item.x / DEG_E7} is not within -90..90 degrees")
            if abs(item.y) > MAX_LON_E7:
                return (MAV_MISSION_INVALID_PARAM6_Y,
                        f"longitude {item.y / DEG_E7} is not within -180..180 degrees")
        if not math.isfinite(item.z):
            return MAV_MISSION_INVALID_PARAM7, f"altitude {item.z} is not a number"
    return None


def check_item(item: StoredItem, count: int) -> int:
    """MAV_MISSION_ACCEPTED or the MAV_MISSION_RESULT explaining why ``item`` is refused."""
    p = item_problem(item, count)
    return MAV_MISSION_ACCEPTED if p is None else p[0]


def mission_crc(items: tuple[StoredItem, ...]) -> int:
    """Plan id: CRC32 of the canonical content; 0 = empty mission, never 0 otherwise."""
    if not items:
        return 0
    crc = zlib.crc32(json.dumps([item_to_json(i) for i in items], sort_keys=True,
                                separators=(",", ":")).encode())
    return crc or 1


def _nan_to_none(v: float) -> float | None:
    return None if math.isnan(v) else v


def item_to_json(item: StoredItem) -> dict[str, Any]:
    d = asdict(item)
    for k in ("param1", "param2", "param3", "param4", "z"):
        d[k] = _nan_to_none(d[k])
    return d


def item_from_json(d: Any, index: int) -> StoredItem:
    if not isinstance(d, dict):
        raise ValueError(f"item {index} is not an object")
    ints = ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type")
    floats = ("param1", "param2", "param3", "param4", "z")
    kw: dict[str, Any] = {}
    for k in ints:
        v = d.get(k)
        if not isinstance(v, int) or isinstance(v, bool):
            raise ValueError(f"item {index}: field {k!r} is not an integer")
        kw[k] = v
    for k in floats:
        v = d.get(k)
        if v is None:
            kw[k] = math.nan
        elif isinstance(v, int | float) and not isinstance(v, bool):
            kw[k] = float(v)
        else:
            raise ValueError(f"item {index}: field {k!r} is not a number")
    item = StoredItem(**kw)
    if item.seq != index:
        raise ValueError(f"item {index}: seq is {item.seq}")
    return item


_ENCODE_PARAMS: dict[tuple[type, str], frozenset[str]] = {}


def encode(mav: Any, name: str, **fields: Any) -> Any:
    """Build message `name` (e.g. "mission_ack") with `mav`, dropping fields its dialect lacks."""
    fn = getattr(mav, f"{name}_encode")
    key = (type(mav), name)
    params = _ENCODE_PARAMS.get(key)
    if params is None:
        params = frozenset(inspect.signature(fn).parameters)
        _ENCODE_PARAMS[key] = params
    return fn(**{k: v for k, v in fields.items() if k in params})


def ack_msg(mav: Any, peer: tuple[int, int], result: int, mission_type: int = MAV_MISSION_TYPE_MISSION,
            opaque_id: int = 0) -> Any:
    """MISSION_ACK(``result``) to ``peer`` (sysid, compid)."""
    return encode(mav, "mission_ack", target_system=peer[0], target_component=peer[1],
                  type=result, mission_type=mission_type, opaque_id=opaque_id)


def statustext_msg(mav: Any, text: str, severity: int = MAV_SEVERITY_WARNING) -> Any:
    """A broadcast STATUSTEXT (text cut to the field's 50 bytes)."""
    return encode(mav, "statustext", severity=severity, text=text.encode()[:50])


def save_mission(path: Path, items: tuple[StoredItem, ...]) -> None:
    """Write ``items`` to the mission file ``path`` atomically (temporary file, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": STORAGE_FORMAT, "version": STORAGE_VERSION, "mission_id": mission_crc(items),
           "items": [item_to_json(i) for i in items]}
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=1, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_mission(path: Path, max_items: int) -> tuple[StoredItem, ...]:
    """The mission stored in ``path``, every item checked as an upload would be; ValueError (or
    OSError, UnicodeDecodeError) naming what is wrong."""
    doc = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(doc, dict) or doc.get("format") != STORAGE_FORMAT:
        raise ValueError("not a mission file")
    if doc.get("version") != STORAGE_VERSION:
        raise ValueError(f"unknown version {doc.get('version')!r}")
    raw = doc.get("items")
    if not isinstance(raw, list):
        raise ValueError("'items' is not a list")
    if len(raw) > max_items:
        raise ValueError(f"{len(raw)} items, max {max_items}")
    items = tuple(item_from_json(d, i) for i, d in enumerate(raw))
    for it in items:
        result = check_item(it, len(items))
        if result != MAV_MISSION_ACCEPTED or it.mission_type != MAV_MISSION_TYPE_MISSION:
            raise ValueError(f"item {it.seq} refused (MAV_MISSION_RESULT {result})")
    return items


def stored_from_msg(msg: Any, is_int: bool) -> StoredItem:
    """The item of a received MISSION_ITEM_INT (``is_int``) or legacy MISSION_ITEM."""
    frame = int(msg.frame)
    if is_int:
        x, y = int(msg.x), int(msg.y)
    else:
        x, y = float_to_int(msg.x, frame), float_to_int(msg.y, frame)
    return StoredItem(seq=int(msg.seq), frame=frame, command=int(msg.command), current=int(msg.current),
                      autocontinue=int(msg.autocontinue), param1=float(msg.param1),
                      param2=float(msg.param2), param3=float(msg.param3), param4=float(msg.param4),
                      x=x, y=y, z=float(msg.z), mission_type=MAV_MISSION_TYPE_MISSION)


def float_to_int(v: float, frame: int) -> int:
    """Legacy MISSION_ITEM float x/y to the integer encoding (clamped to int32). NaN/inf become 0:
    unused fields of commands without a position; for the others the caller refuses them."""
    if not math.isfinite(v):
        return 0
    n = round(v * scale_for_frame(frame))
    return max(-(2**31), min(2**31 - 1, n))
