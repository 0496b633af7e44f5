"""MAVLink message routing: every message from a ground-station link to the service that owns it.

Functions of the vehicle ``v`` (``firmware_py.modules.vehicle.Vehicle``, whose ``handle_message``
and ``task_protocols`` call them). Order of :func:`route`: the signing / GCS-sysid policy
(``firmware_py.modules.security``) first; our own messages reflected back and BAD_DATA dropped;
GCS HEARTBEATs (and, once a GCS was seen, its requests) feed the GCS-link failsafe timer
(``firmware_py.modules.failsafe``); PARAM_* to the parameter protocol, MISSION_* to the mission
server (both addressed by their own target fields); everything else only when addressed to us:
commands (``commands``), SET_MODE, REQUEST_DATA_STREAM (``telemetry``), position targets
(``guided``), MAVLink FTP (``ftp``).

Replies go back on the link the request came from; PARAM_VALUE after a PARAM_SET and STATUSTEXT
go to every link. The protocols' re-requests (wall-clock timers, :func:`serve_protocols`) go to
the link of the mission uploader and of the parameter-list requester.
"""

from __future__ import annotations

from typing import Any

from firmware_py.modules import commander as cm
from firmware_py.modules.commands import handle_command
from firmware_py.modules.failsafe import GCS_TRAFFIC
from firmware_py.modules.ftp import ftp_reply
from firmware_py.modules.guided import handle_position_target
from mavlink_defs import dialect as d

SET_MODE_MSG_ID = 11  # ArduPilot answers the SET_MODE message with COMMAND_ACK(command=11)


def route(v: Any, msg: Any, link_id: int, now_wall_s: float) -> None:
    """Hand ``msg`` (received on ``link_id``) to its service; see the module docstring."""
    if not v.security.admit(v, msg, link_id, now_wall_s):
        return  # signing / GCS-sysid policy (firmware_py.modules.security)
    mtype = msg.get_type()
    if mtype == "BAD_DATA":
        return
    if msg.get_srcSystem() == v.sysid and msg.get_srcComponent() == v.compid:
        return  # our own message reflected back
    if mtype == "HEARTBEAT":
        if msg.type == d.MAV_TYPE_GCS or msg.autopilot == d.MAV_AUTOPILOT_INVALID:
            gcs_heard(v, now_wall_s)
        return
    if mtype in GCS_TRAFFIC and v.gcs_link.seen and v.security.trusted(msg):
        gcs_heard(v, now_wall_s)  # a request addressed to us proves a live GCS link too
    if mtype.startswith("PARAM_"):
        if mtype == "PARAM_REQUEST_LIST":
            v.param_link = link_id
        for m in v.param_proto.handle(msg):
            broadcast = mtype == "PARAM_SET" or m.get_type() == "STATUSTEXT"
            v.send(m, None if broadcast else link_id)
        return
    if mtype.startswith("MISSION_"):
        if mtype == "MISSION_COUNT":
            v.mission_link = link_id
        for m in v.mission.handle(msg, now_wall_s):
            v.send(m, None if m.get_type() == "STATUSTEXT" else link_id)
        if mtype == "MISSION_SET_CURRENT":
            v.send(v.mission_current_msg())
        return
    if v._for_us(msg):
        _addressed(v, msg, mtype, link_id)


def _addressed(v: Any, msg: Any, mtype: str, link_id: int) -> None:
    """The messages that act only when addressed to this vehicle (or broadcast)."""
    if mtype in ("COMMAND_LONG", "COMMAND_INT"):
        handle_command(v, msg, link_id)
    elif mtype == "SET_MODE":
        mode = cm.parse_mode_request(msg.base_mode, msg.custom_mode)
        result = d.MAV_RESULT_DENIED if mode is None else v.set_mode(mode)[0]
        if mode is None:
            v.text("No such mode", d.MAV_SEVERITY_WARNING)
        v.ack(link_id, msg, SET_MODE_MSG_ID, result)
    elif mtype == "REQUEST_DATA_STREAM":
        v.streams.set_data_stream(int(msg.req_stream_id), float(msg.req_message_rate), bool(msg.start_stop))
    elif mtype in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
        handle_position_target(v, msg)
    elif mtype == "FILE_TRANSFER_PROTOCOL":
        v.send(ftp_reply(v.mav, msg), link_id)


def gcs_heard(v: Any, now_wall_s: float) -> None:
    """GCS traffic: refresh the GCS-link timer; announce a regained link."""
    if v.gcs_link.heard(now_wall_s, v.now_s):
        v.text("GCS link regained", d.MAV_SEVERITY_NOTICE)


def serve_protocols(v: Any, now_wall_s: float) -> None:
    """The mission and parameter protocols' wall-clock timers: re-requests go to the uploader's
    link, a paced parameter list to the requester's."""
    for m in v.mission.poll(now_wall_s):
        v.send(m, None if m.get_type() == "STATUSTEXT" else v.mission_link)
    for m in v.param_proto.poll(now_wall_s):
        v.send(m, v.param_link)
