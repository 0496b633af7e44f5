"""Command handlers: COMMAND_LONG / COMMAND_INT -> the vehicle's commander, one function per command.

``handle_command(vehicle, msg, link_id)`` decodes the seven parameters (COMMAND_INT x/y in degE7
for global frames), refuses what a command cannot mean, calls the handler from
:data:`COMMANDS` and answers COMMAND_ACK on the link the request came from.

Parameters that cannot mean anything are refused, never reinterpreted (DENIED + STATUSTEXT):
- +-inf in any parameter of any handled command;
- NaN in a parameter the command needs (:data:`REQUIRED_PARAMS`: the arm/disarm flag, the mode,
  a mission index, a message id, an interval, a speed). NaN elsewhere means "unset" (MAVSDK sends
  unused parameters as NaN) and takes the documented default.
Handlers return a MAV_RESULT, or None when they sent their own ACK (commands that answer with a
message after the ACK).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from firmware_py.modules import commander as cm
from firmware_py.modules import telemetry as tm
from mavlink_defs import dialect as d

ACCEPTED = d.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = d.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = d.MAV_RESULT_DENIED
UNSUPPORTED = d.MAV_RESULT_UNSUPPORTED
FAILED = d.MAV_RESULT_FAILED
SEV_WARNING = d.MAV_SEVERITY_WARNING

#: COMMAND_INT frames whose x/y are degrees * 1e7
_DEG_E7_FRAMES = frozenset({d.MAV_FRAME_GLOBAL, d.MAV_FRAME_GLOBAL_RELATIVE_ALT, d.MAV_FRAME_GLOBAL_INT,
                            d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, d.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                            d.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})

#: Parameter indexes (0-based) a command cannot do without: NaN there is refused.
REQUIRED_PARAMS: dict[int, tuple[int, ...]] = {
    d.MAV_CMD_COMPONENT_ARM_DISARM: (0,),
    d.MAV_CMD_DO_SET_MODE: (0, 1),
    d.MAV_CMD_DO_SET_MISSION_CURRENT: (0,),
    d.MAV_CMD_SET_MESSAGE_INTERVAL: (0, 1),
    d.MAV_CMD_REQUEST_MESSAGE: (0,),
    d.MAV_CMD_DO_CHANGE_SPEED: (1,),
}


def _num(v: float, default: float) -> float:
    """A command parameter, with NaN (MAVSDK's 'unset') replaced by ``default``."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return default
    return f if math.isfinite(f) else default


def _bad_param(command: int, p: list) -> int | None:
    """Index of the first parameter ``command`` cannot accept (see the module docstring), or None."""
    required = REQUIRED_PARAMS.get(command, ())
    for i, x in enumerate(p):
        f = float(x)
        if math.isinf(f) or (math.isnan(f) and i in required):
            return i
    return None


def handle_command(v: Any, msg: Any, link_id: int) -> None:
    is_int = msg.get_type() == "COMMAND_INT"
    c = int(msg.command)
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    if is_int:
        x, y, z = msg.x, msg.y, msg.z
        deg = msg.frame in _DEG_E7_FRAMES
        p += [x / 1e7 if deg else float(x), y / 1e7 if deg else float(y), z]
    else:
        p += [msg.param5, msg.param6, msg.param7]
    handler = COMMANDS.get(c)
    if handler is None:
        v.ack(link_id, msg, c, UNSUPPORTED)
        return
    bad = _bad_param(c, p)
    if bad is not None:
        v.text(f"Command {c}: param{bad + 1} {p[bad]!r} refused", SEV_WARNING)
        v.ack(link_id, msg, c, DENIED)
        return
    result = handler(v, p, msg, link_id)
    if result is not None:
        v.ack(link_id, msg, c, result)


def cmd_arm(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    arm = _num(p[0], 0.0)
    force = _num(p[1], 0.0) == cm.FORCE_MAGIC
    if arm == 1.0:
        ok, _ = v.arm(force=force)
        return ACCEPTED if ok else FAILED
    if arm == 0.0:
        if v.airborne and not force:
            v.text("Disarm refused: flying (force 21196)", SEV_WARNING)
            return FAILED
        v.disarm("commanded")
        return ACCEPTED
    return DENIED


def cmd_set_mode(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    mode = cm.parse_mode_request(_num(p[0], 0.0), _num(p[1], math.nan))
    if mode is None:
        v.text("No such mode", SEV_WARNING)
        return DENIED
    return v.set_mode(mode)[0]


def cmd_takeoff(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    alt = _num(p[6], 0.0)
    if alt <= 0.0:
        alt = v.params.get("TKOFF_ALT")
    return v.takeoff(alt)[0]


def cmd_land(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    return v.set_mode(cm.LAND)[0]


def cmd_rtl(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    return v.set_mode(cm.RTL)[0]


def cmd_mission_start(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    first = _num(p[0], 0.0)
    seq = int(first) if first > 0 else None
    return v.mission_start(seq)[0]


def cmd_set_current(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    seq = _num(p[0], -1.0)
    if seq != int(seq) or not v.executor.set_current(int(seq)):
        return DENIED
    v.mission_current_changed()
    v.send(v.mission_current_msg())
    return ACCEPTED


def cmd_message_interval(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    ok = v.streams.set_interval_us(int(_num(p[0], -1.0)), _num(p[1], 0.0))
    return ACCEPTED if ok else DENIED


def cmd_request_message(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    mid = int(_num(p[0], -1.0))
    name = tm.NAME_OF_ID.get(mid)
    if name == "HEARTBEAT":
        v.ack(link_id, msg, int(msg.command), ACCEPTED)
        v.send(v.heartbeat_msg(), link_id)
        return None
    m = tm.build(name, v, v.now_s) if name else None
    if m is None:
        return DENIED
    v.ack(link_id, msg, int(msg.command), ACCEPTED)
    v.send(m, link_id)
    return None


def cmd_home(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    m = tm.home_position_msg(v)
    if m is None:
        return FAILED
    v.ack(link_id, msg, int(msg.command), ACCEPTED)
    v.send(m, link_id)
    return None


def cmd_capabilities(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    v.ack(link_id, msg, int(msg.command), ACCEPTED)
    v.send(tm.autopilot_version_msg(v), link_id)
    return None


def cmd_set_home(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    if v.airborne:
        return TEMPORARILY_REJECTED
    if _num(p[0], 0.0) == 1.0:
        return DENIED if v.frame is None else ACCEPTED  # home is the origin, it stays
    lat, lon, alt = _num(p[4], math.nan), _num(p[5], math.nan), _num(p[6], math.nan)
    if not (abs(lat) <= 89.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
        return DENIED
    if v.frame is not None:
        return DENIED  # the NED origin cannot move under a running state estimate
    v.set_home(lat, lon, alt)
    v.send(tm.home_position_msg(v))
    return ACCEPTED


def cmd_change_speed(v: Any, p: list, msg: Any, link_id: int) -> int | None:
    v = _num(p[1], -1.0)
    if v <= 0.0:
        return DENIED
    v.nav.speed_override_m_s = v
    return ACCEPTED


COMMANDS: dict[int, Callable[..., int | None]] = {
    d.MAV_CMD_COMPONENT_ARM_DISARM: cmd_arm,
    d.MAV_CMD_DO_SET_MODE: cmd_set_mode,
    d.MAV_CMD_NAV_TAKEOFF: cmd_takeoff,
    d.MAV_CMD_NAV_LAND: cmd_land,
    d.MAV_CMD_NAV_RETURN_TO_LAUNCH: cmd_rtl,
    d.MAV_CMD_MISSION_START: cmd_mission_start,
    d.MAV_CMD_DO_SET_MISSION_CURRENT: cmd_set_current,
    d.MAV_CMD_SET_MESSAGE_INTERVAL: cmd_message_interval,
    d.MAV_CMD_REQUEST_MESSAGE: cmd_request_message,
    d.MAV_CMD_GET_HOME_POSITION: cmd_home,
    d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: cmd_capabilities,
    d.MAV_CMD_DO_SET_HOME: cmd_set_home,
    d.MAV_CMD_DO_CHANGE_SPEED: cmd_change_speed,
}
