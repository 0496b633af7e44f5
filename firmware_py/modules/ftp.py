"""MAVLink FTP, answered as an empty file system.

The vehicle has no files, and AUTOPILOT_VERSION does not claim MAV_PROTOCOL_CAPABILITY_FTP.
MAVProxy nevertheless starts every session with an FTP download of ``@PARAM/param.pck`` and
falls back to PARAM_REQUEST_LIST only after ~12 s without an answer. So each
FILE_TRANSFER_PROTOCOL request is answered at once as an empty file system would: NAK
FileNotFound for opcodes that name a path (open, list, create, remove, ...), NAK UnknownCommand
for the rest, ACK for TerminateSession/ResetSessions; MAVProxy then reads the parameters with
the parameter protocol at once.
"""

from __future__ import annotations

from typing import Any

FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS, FTP_ACK, FTP_NAK = 1, 2, 128, 129
FTP_PATH_OPCODES = frozenset({3, 4, 6, 8, 9, 10, 11, 12, 13, 14, 16})  # list, open, create, remove, ...
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10


def ftp_reply(mav: Any, msg: Any) -> Any | None:
    """The answer to one FILE_TRANSFER_PROTOCOL request, as an empty file system (module docstring)."""
    raw = bytes(msg.payload)
    if len(raw) < 12:
        return None
    seq, session, opcode = raw[0] | raw[1] << 8, raw[2], raw[3]
    if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
        reply, size, data = FTP_ACK, 0, b""
    else:
        err = FTP_ERR_FILE_NOT_FOUND if opcode in FTP_PATH_OPCODES else FTP_ERR_UNKNOWN_COMMAND
        reply, size, data = FTP_NAK, 1, bytes([err])
    nxt = (seq + 1) & 0xFFFF
    hdr = bytes([nxt & 0xFF, nxt >> 8, session, reply, size, opcode, 0, 0, 0, 0, 0, 0])
    payload = list(hdr + data) + [0] * (251 - len(hdr) - len(data))
    return mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), payload)
