"""Vehicle side of the MAVLink mission protocol, as a pure state machine.

Design
------
`MissionServer` owns the stored mission and answers the mission micro-service. The code is
split by concern: this module dispatches, serves downloads, CLEAR_ALL and SET_CURRENT and owns
the stored plan; `mission_upload.MissionUpload` is the upload transaction (the state machine
below); `mission_items` is the item model, its rules, the plan id and the mission file. It does no I/O
and reads no clock: the caller feeds every received message to `handle(msg, now_s)`, calls
`poll(now_s)` regularly (every loop, at least a few times per second) for re-requests and time
outs, and sends the messages both return. Every reply is addressed to the sender's sysid/compid
(MAVProxy ignores a MISSION_REQUEST not addressed exactly to it); STATUSTEXT is broadcast.

The messages returned are unpacked pymavlink message objects built with the `mav` encoder given
at construction (its `srcSystem`/`srcComponent` are this vehicle's ids, used to filter incoming
targets). Send them with `mav.send(msg)` if the encoder has a file, else `msg.pack(mav)`.
Fields a dialect lacks (e.g. `opaque_id`, absent from pymavlink 2.4.50's common.xml, or every
extension field under MAVLink 1) are silently left out, so any dialect works.

Clock: `now_s` must be WALL-clock-rate time (e.g. `time.monotonic()`), not simulated time: the
peers are ground stations whose own timeouts run on the wall clock, so a 1.5 s re-request must be
1.5 real seconds even when the simulation runs faster or slower. Time going backwards is
tolerated (the timers restart).

Upload (ground -> vehicle)
    MISSION_COUNT -> MISSION_REQUEST_INT(0) ... -> MISSION_ACK(ACCEPTED, opaque_id); the state
    machine is written down in docs/protocols.md. In short:
    - A MISSION_COUNT always starts a fresh upload (a partial one of the same uploader is
      discarded); another uploader (other sysid/compid) gets DENIED while one runs.
    - Items are taken strictly in order. An out-of-sequence or duplicate item is dropped and the
      expected item re-requested (no error ACK: the spec says out-of-sequence is recoverable and
      clients end an upload on any error ACK). That re-request is rate-limited (at most one per
      `2 * srtt`, at least 20 ms apart), so duplicates cannot multiply into a request flood.
    - The expected item is re-requested by a timer: first after the retransmission timeout
      (RTO = srtt + 4 * rttvar measured on first-try items, clamped to [timeout_s,
      max_timeout_s] = [0.1 s, 2 s]; 0.1 s until measured), doubling after each
      unanswered re-request and back to the RTO whenever the uploader is heard (a lossy but live
      link gets steady re-requests, a silent one fewer and fewer). After `retries` unanswered
      re-requests, or `upload_timeout_s` without progress (ArduPilot's 8 s rule), the upload is
      abandoned: MISSION_ACK(OPERATION_CANCELLED) and a STATUSTEXT. Timers run on `poll(now_s)` (wall clock).
    - A MISSION_ACK with an error (OPERATION_CANCELLED or any other non-ACCEPTED result) from
      the uploader cancels the upload silently; an ACCEPTED there is a late ACK of one of its
      downloads and is ignored.
    - An item that fails validation ends the upload with the matching MAV_MISSION_RESULT.
    - The mission is committed (persisted, then adopted) only when the last item of ONE upload
      (one MISSION_COUNT) was accepted; every failure leaves the old mission intact. Items are
      never carried from one upload to the next.
    - For `ack_linger_s` after the upload ended (8 s by default, longer than a client's 5
      retries at 1.5 s), a re-sent copy of the item that ended it (the last item, or the refused
      one) is answered with the same final MISSION_ACK, so a lost final ACK costs one retry.
      The final ACK is also repeated unasked `final_ack_repeats` (2) times, after 1 and 2 RTO,
      unless the uploader is heard first: it is the one loss the vehicle cannot notice.
    A client answering with legacy MISSION_ITEM (float lat/lon) is then asked with legacy
    MISSION_REQUEST.

Download (vehicle -> ground)
    MISSION_REQUEST_LIST -> MISSION_COUNT(count, opaque_id); MISSION_REQUEST_INT(seq) is answered
    with MISSION_ITEM_INT, legacy MISSION_REQUEST(seq) with MISSION_ITEM (float). The download is
    stateless: requests are served whenever they come, so a client that never sends the final
    ACK (MAVProxy after `wp list`) blocks nothing, and a new REQUEST_LIST simply starts over.

Mission types
    Only MAV_MISSION_TYPE_MISSION is stored. FENCE and RALLY behave as an always-empty store:
    REQUEST_LIST is answered with MISSION_COUNT(0) (what many vehicles do, and what makes QGC and
    MAVSDK happy), CLEAR_ALL and an upload of count 0 are ACCEPTED (it is empty and stays so), an
    upload of a non-empty fence/rally plan gets MISSION_ACK(UNSUPPORTED). CLEAR_ALL with
    MAV_MISSION_TYPE_ALL clears the mission.

Identity of a plan
    `mission_id` (the MAVLink `opaque_id`) is CRC32 of the canonical content, 0 for an empty
    mission (the spec's "no mission"); a non-empty plan whose CRC is 0 gets 1. It survives a
    restart because it is recomputed from the stored content.

Stored coordinates (`StoredItem.x`, `.y`, the MISSION_ITEM_INT encoding)
    Global frames: degrees * 1e7. LOCAL_NED: metres * 1e4. MISSION frame (DO_ commands): the raw
    integer param5/param6. `z` is a float (metres, or param7).

ArduPilot identity
    The vehicle advertises MAV_AUTOPILOT_ARDUPILOTMEGA for interoperability, and ground stations
    then treat mission item 0 as home: MAVProxy's `wp load` uploads WPL line 0 (home) as item 0,
    and QGC for ArduPilot inserts home as item 0. MAVSDK's `mission_raw` uploads exactly what it
    is given and adds no home item. This layer deliberately does NOT special-case item 0; it
    stores exactly what was uploaded. Skipping a home item 0 is the mission executor's decision.

Supported commands: NAV_WAYPOINT(16), NAV_LOITER_TIME(19), NAV_RETURN_TO_LAUNCH(20), NAV_LAND(21),
NAV_TAKEOFF(22), DO_JUMP(177), DO_CHANGE_SPEED(178); frames GLOBAL(0), LOCAL_NED(1),
GLOBAL_RELATIVE_ALT(3), GLOBAL_INT(5), GLOBAL_RELATIVE_ALT_INT(6), and MISSION(2) for the
commands without a position (RTL, DO_JUMP, DO_CHANGE_SPEED).

Persistence: an accepted mission is written atomically (tmp file, fsync, os.replace) as JSON of
the MISSION_ITEM_INT fields (NaN params as null) to `storage_path` and loaded at construction. A
corrupt file gives an empty mission and a one-line `load_warning`, never an exception.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

# the item model, its numbers and rules, re-exported: this module is where the vehicle, the
# mission executor and the ground station import them from
from firmware_py.modules.mission_items import (  # noqa: F401
    COMMAND_NAMES,
    DEG_E7,
    GLOBAL_FRAMES,
    LOCAL_FRAMES,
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
    MAV_FRAME_MISSION,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID,
    MAV_MISSION_INVALID_PARAM1,
    MAV_MISSION_INVALID_PARAM2,
    MAV_MISSION_INVALID_PARAM3,
    MAV_MISSION_INVALID_PARAM4,
    MAV_MISSION_INVALID_PARAM5_X,
    MAV_MISSION_INVALID_PARAM6_Y,
    MAV_MISSION_INVALID_PARAM7,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAX_LAT_E7,
    MAX_LON_E7,
    NON_POSITION_COMMANDS,
    POSITION_COMMANDS,
    STORAGE_FORMAT,
    STORAGE_VERSION,
    SUPPORTED_COMMANDS,
    SUPPORTED_FRAMES,
    StoredItem,
    ack_msg,
    check_item,
    encode,
    item_problem,
    load_mission,
    mission_crc,
    save_mission,
    scale_for_frame,
    statustext_msg,
)
from firmware_py.modules.mission_upload import MIN_REREQUEST_GAP_S, MissionUpload  # noqa: F401


class MissionServer:
    """Mission micro-service of one vehicle component. See the module docstring."""

    def __init__(self, mav: Any, *, storage_path: Path | None, max_items: int = 512,
                 timeout_s: float = 0.1, max_timeout_s: float = 2.0, retries: int = 5,
                 upload_timeout_s: float = 8.0, ack_linger_s: float | None = None,
                 final_ack_repeats: int = 2,
                 validate_item: Callable[[StoredItem], int | None] | None = None) -> None:
        """`timeout_s`: first (and shortest) re-request interval of an expected item, s. Not the
        spec's 250 ms client item timeout on purpose: a vehicle timer in phase with the client's
        re-sends collapses with them into one attempt per 250 ms (docs/protocols.md: 89 % vs
        99.9 % exact uploads at 30 % loss). The interval adapts to the measured round trip and doubles
        per unanswered re-request up to `max_timeout_s`. `retries`: unanswered timer
        re-requests before the upload is abandoned. `upload_timeout_s`: longest time without
        progress before it is abandoned. `ack_linger_s` (default `upload_timeout_s`): how long a
        re-sent last item still gets the final ACK again. `final_ack_repeats`: how many times the
        final ACK is repeated unasked (after 1, 2, 4 ... RTO) until the uploader is heard again.

        `validate_item(item)` may add vehicle-specific checks after the built-in ones; it
        returns None or MAV_MISSION_ACCEPTED to accept, else the MAV_MISSION_RESULT to refuse."""
        self._mav = mav
        self.storage_path = Path(storage_path) if storage_path is not None else None
        self.max_items = int(max_items)
        self._items: tuple[StoredItem, ...] = ()
        self._mission_id = 0
        self.last_activity_s = -math.inf  # when a mission message for us was last handled
        # Counters (for tests and diagnostics).
        self.stats = {"uploads_started": 0, "uploads_committed": 0, "uploads_failed": 0,
                      "uploads_cancelled_by_client": 0, "uploads_timed_out": 0, "items_out_of_sequence": 0,
                      "rerequests_timer": 0, "rerequests_out_of_sequence": 0, "final_acks_repeated": 0,
                      "final_acks_unasked": 0}
        upload_timeout_s = float(upload_timeout_s)
        self.upload = MissionUpload(
            mav, commit=self._commit_upload, stats=self.stats, max_items=self.max_items,
            timeout_s=float(timeout_s), max_timeout_s=max(float(max_timeout_s), float(timeout_s)),
            retries=int(retries), upload_timeout_s=upload_timeout_s,
            ack_linger_s=upload_timeout_s if ack_linger_s is None else float(ack_linger_s),
            final_ack_repeats=int(final_ack_repeats), validate_item=validate_item)
        # Hooks for the integrator / mission executor.
        self.on_change: Callable[[tuple[StoredItem, ...], int], None] | None = None
        self.on_set_current: Callable[[int], None] | None = None
        self.current_seq = 0
        self.load_warning: str | None = None
        self._load()

    # ----------------------------------------------------------------- public state
    @property
    def items(self) -> tuple[StoredItem, ...]:
        return self._items

    @property
    def mission_id(self) -> int:
        return self._mission_id

    @property
    def upload_in_progress(self) -> bool:
        return self.upload.active

    def transfer_active(self, now_s: float, window_s: float = 1.0) -> bool:
        """True during an upload and for `window_s` after any mission message was handled (a
        download is stateless, so recent traffic is the sign of one). The integrator uses it to
        answer mission traffic at once instead of at its normal, slower service rate."""
        return self.upload.active or 0.0 <= now_s - self.last_activity_s < window_s

    @property
    def sysid(self) -> int:
        return int(self._mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self._mav.srcComponent)

    @property
    def rto_s(self) -> float:
        """Current re-request timeout of an expected item, s."""
        return self.upload.rto_s

    @property
    def srtt_s(self) -> float | None:
        """Smoothed round trip of the uploader's answers, s (None before the first)."""
        return self.upload.srtt_s

    @srtt_s.setter
    def srtt_s(self, value: float | None) -> None:  # None forgets the estimate (tests)
        self.upload.srtt_s = value

    def mission_current(self, seq: int | None = None, *, mission_state: int = 0,
                        mission_mode: int = 0) -> Any:
        """A MISSION_CURRENT message (total and mission_id filled in where the dialect has them)."""
        return encode(self._mav, "mission_current", seq=self.current_seq if seq is None else seq,
                      total=len(self._items), mission_state=mission_state, mission_mode=mission_mode,
                      mission_id=self._mission_id)

    # ----------------------------------------------------------------- entry points
    def handle(self, msg: Any, now_s: float) -> list[Any]:
        """Process one received message; returns the messages to send."""
        mtype = msg.get_type()
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            return []
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.sysid) or tc not in (0, self.compid):
            return []
        self.last_activity_s = now_s
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        self.upload.heard(peer)
        return handler(self, msg, peer, now_s)

    def poll(self, now_s: float) -> list[Any]:
        """Re-requests and time-outs; call every loop (every 20 ms or so: the shortest timer is
        `timeout_s`). Returns the messages to send."""
        return self.upload.poll(now_s)

    # ----------------------------------------------------------------- the stored plan
    def _commit(self, items: tuple[StoredItem, ...]) -> str | None:
        """Persist then adopt `items`; returns an error string (and keeps the old mission)."""
        if self.storage_path is not None:
            try:
                save_mission(self.storage_path, items)
            except OSError as exc:
                return f"Mission not saved: {exc.strerror or exc}"
        self._items = items
        self._mission_id = mission_crc(items)
        self.current_seq = 0
        if self.on_change is not None:
            self.on_change(self._items, self._mission_id)
        return None

    def _commit_upload(self, items: tuple[StoredItem, ...]) -> tuple[str | None, int]:
        return self._commit(items), self._mission_id

    def _load(self) -> None:
        path = self.storage_path
        if path is None or not path.exists():
            return
        try:
            items = load_mission(path, self.max_items)
        except (OSError, UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError is a ValueError
            self.load_warning = f"{path}: corrupt mission file ({exc}); starting with an empty mission"
            return
        self._items = items
        self._mission_id = mission_crc(items)

    # ----------------------------------------------------------------- upload (mission_upload)
    def _on_count(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        return self.upload.on_count(msg, peer, now_s)

    def _on_item(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        return self.upload.on_item(msg, peer, now_s)

    def _on_ack(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        # The client's final ACK of a download needs no state; an ACK may end our upload.
        self.upload.on_ack(msg, peer)
        return []

    # ----------------------------------------------------------------- download
    def _on_request_list(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        count, oid = (len(self._items), self._mission_id) if mtype == MAV_MISSION_TYPE_MISSION else (0, 0)
        return [encode(self._mav, "mission_count", target_system=peer[0], target_component=peer[1],
                       count=count, mission_type=mtype, opaque_id=oid)]

    def _on_request(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        if mtype != MAV_MISSION_TYPE_MISSION:
            return [ack_msg(self._mav, peer, MAV_MISSION_UNSUPPORTED, mtype)]
        seq = int(msg.seq)
        if not 0 <= seq < len(self._items):
            why = f"Mission request for item {seq}, only {len(self._items)} items"
            return [ack_msg(self._mav, peer, MAV_MISSION_INVALID_SEQUENCE), statustext_msg(self._mav, why)]
        it = self._items[seq]
        common = dict(target_system=peer[0], target_component=peer[1], seq=it.seq, frame=it.frame,
                      command=it.command, current=it.current, autocontinue=it.autocontinue,
                      param1=it.param1, param2=it.param2, param3=it.param3, param4=it.param4, z=it.z,
                      mission_type=MAV_MISSION_TYPE_MISSION)
        if msg.get_type() == "MISSION_REQUEST_INT":
            return [encode(self._mav, "mission_item_int", x=it.x, y=it.y, **common)]
        scale = scale_for_frame(it.frame)
        return [encode(self._mav, "mission_item", x=it.x / scale, y=it.y / scale, **common)]

    # ----------------------------------------------------------------- other
    def _on_clear_all(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        if mtype not in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
            return [ack_msg(self._mav, peer, MAV_MISSION_ACCEPTED, mtype)]  # fence/rally are always empty
        if self.upload.held_by_other(peer):
            return [ack_msg(self._mav, peer, MAV_MISSION_DENIED, mtype)]
        self.upload.abort()
        error = self._commit(())
        if error is not None:
            return [ack_msg(self._mav, peer, MAV_MISSION_ERROR, mtype), statustext_msg(self._mav, error)]
        return [ack_msg(self._mav, peer, MAV_MISSION_ACCEPTED, mtype, opaque_id=0)]

    def _on_set_current(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        seq = int(msg.seq)
        if not 0 <= seq < len(self._items):
            return [statustext_msg(self._mav,
                                   f"Set current item {seq} refused: mission has {len(self._items)} items")]
        self.current_seq = seq
        if self.on_set_current is not None:
            self.on_set_current(seq)
        return []  # the integrator answers with MISSION_CURRENT (see mission_current())

    _HANDLERS: dict[str, Callable[[MissionServer, Any, tuple[int, int], float], list[Any]]] = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_ACK": _on_ack,
        "MISSION_CLEAR_ALL": _on_clear_all,
        "MISSION_SET_CURRENT": _on_set_current,
    }
