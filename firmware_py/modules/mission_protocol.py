"""Vehicle side of the MAVLink mission protocol, as a pure state machine.

Design
------
`MissionServer` owns the stored mission and answers the mission micro-service. It does no I/O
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

import inspect
import json
import math
import os
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from firmware_py.lib.rtt import RoundTrip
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
    crc = zlib.crc32(json.dumps([_item_to_json(i) for i in items], sort_keys=True,
                                separators=(",", ":")).encode())
    return crc or 1


def _nan_to_none(v: float) -> float | None:
    return None if math.isnan(v) else v


def _item_to_json(item: StoredItem) -> dict[str, Any]:
    d = asdict(item)
    for k in ("param1", "param2", "param3", "param4", "z"):
        d[k] = _nan_to_none(d[k])
    return d


def _item_from_json(d: Any, index: int) -> StoredItem:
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


MIN_REREQUEST_GAP_S = 0.02   # never re-request an item more often than this on duplicates


@dataclass
class _Upload:
    """One upload transaction (one MISSION_COUNT) of one uploader."""

    peer: tuple[int, int]
    count: int
    received: list[StoredItem]
    use_int: bool
    last_progress_s: float      # MISSION_COUNT or the last accepted item
    last_request_s: float       # the expected item was last requested then
    first_request_s: float      # ... and first requested then (RTT sample on a first-try answer)
    requests_for_expected: int  # how many times the expected item was requested
    wait_s: float               # timer: re-request when last_request_s + wait_s has passed
    unanswered: int = 0         # timer re-requests since the uploader was last heard


@dataclass(frozen=True)
class _Completed:
    """How the last upload ended, to repeat its final ACK to a re-sent copy of its last item."""

    peer: tuple[int, int]
    seq: int
    item: dict[str, Any]  # canonical form of the item that ended the upload (_item_to_json)
    result: int
    opaque_id: int
    at_s: float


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
        self.timeout_s = float(timeout_s)
        self.max_timeout_s = max(float(max_timeout_s), self.timeout_s)
        self.retries = int(retries)
        self.upload_timeout_s = float(upload_timeout_s)
        self.ack_linger_s = self.upload_timeout_s if ack_linger_s is None else float(ack_linger_s)
        self.final_ack_repeats = int(final_ack_repeats)
        self._repeats_left = 0
        self._repeat_at_s = 0.0
        self._repeat_gap_s = 0.0
        self._validate_extra = validate_item
        self._items: tuple[StoredItem, ...] = ()
        self._mission_id = 0
        self._upload: _Upload | None = None
        self._completed: _Completed | None = None
        self.last_activity_s = -math.inf  # when a mission message for us was last handled
        self._rtt = RoundTrip()  # of the uploader's answers (firmware_py.lib.rtt), kept across uploads
        # Counters (for tests and diagnostics).
        self.stats = {"uploads_started": 0, "uploads_committed": 0, "uploads_failed": 0,
                      "uploads_cancelled_by_client": 0, "uploads_timed_out": 0, "items_out_of_sequence": 0,
                      "rerequests_timer": 0, "rerequests_out_of_sequence": 0, "final_acks_repeated": 0,
                      "final_acks_unasked": 0}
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
        return self._upload is not None

    def transfer_active(self, now_s: float, window_s: float = 1.0) -> bool:
        """True during an upload and for `window_s` after any mission message was handled (a
        download is stateless, so recent traffic is the sign of one). The integrator uses it to
        answer mission traffic at once instead of at its normal, slower service rate."""
        return self._upload is not None or 0.0 <= now_s - self.last_activity_s < window_s

    @property
    def sysid(self) -> int:
        return int(self._mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self._mav.srcComponent)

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
        if self._repeats_left and self._completed is not None and peer == self._completed.peer:
            self._repeats_left = 0  # the uploader speaks again: it is past its upload (or re-sends)
        return handler(self, msg, peer, now_s)

    def poll(self, now_s: float) -> list[Any]:
        """Re-requests and time-outs; call every loop (every 20 ms or so: the shortest timer is
        `timeout_s`). Returns the messages to send."""
        up = self._upload
        if up is None:
            return self._poll_final_ack(now_s)
        if now_s < up.last_request_s or now_s < up.last_progress_s:  # clock went backwards
            up.last_request_s = up.first_request_s = up.last_progress_s = now_s
            return []
        if now_s - up.last_progress_s >= self.upload_timeout_s:
            return self._cancel_upload(f"no progress for {self.upload_timeout_s:g} s")
        if now_s - up.last_request_s >= up.wait_s:
            if up.unanswered >= self.retries:
                return self._cancel_upload(f"{up.unanswered} requests unanswered")
            up.unanswered += 1
            up.wait_s = min(2.0 * up.wait_s, self.max_timeout_s)
            self.stats["rerequests_timer"] += 1
            return [self._request(up, now_s)]
        return []

    def _poll_final_ack(self, now_s: float) -> list[Any]:
        """Repeat the final ACK unasked a few times: on a lossy link it is the one message whose
        loss the vehicle cannot notice (the client's re-sent last item would also get it again, but
        only if that gets through). A spec client ignores an ACK when it has no upload running, and
        the repeats stop as soon as the uploader is heard again (e.g. its next MISSION_COUNT)."""
        done = self._completed
        if not self._repeats_left or done is None:
            return []
        if now_s < done.at_s:  # clock went backwards
            self._repeats_left = 0
            return []
        if now_s < self._repeat_at_s:
            return []
        self._repeats_left -= 1
        self._repeat_gap_s *= 2.0
        self._repeat_at_s = now_s + self._repeat_gap_s
        self.stats["final_acks_unasked"] += 1
        return [self._ack(done.peer, done.result, opaque_id=done.opaque_id)]

    @property
    def rto_s(self) -> float:
        """Current re-request timeout of an expected item, s."""
        return self._rtt.timeout_s(self.max_timeout_s, self.timeout_s, unsampled_s=self.timeout_s)

    @property
    def srtt_s(self) -> float | None:
        """Smoothed round trip of the uploader's answers, s (None before the first)."""
        return self._rtt.srtt_s

    @srtt_s.setter
    def srtt_s(self, value: float | None) -> None:  # None forgets the estimate (tests)
        self._rtt.srtt_s = value

    # ----------------------------------------------------------------- helpers
    def _ack(self, peer: tuple[int, int], result: int, mission_type: int = MAV_MISSION_TYPE_MISSION,
             opaque_id: int = 0) -> Any:
        return encode(self._mav, "mission_ack", target_system=peer[0], target_component=peer[1],
                      type=result, mission_type=mission_type, opaque_id=opaque_id)

    def _statustext(self, text: str, severity: int = MAV_SEVERITY_WARNING) -> Any:
        return encode(self._mav, "statustext", severity=severity, text=text.encode()[:50])

    def _request(self, up: _Upload, now_s: float) -> Any:
        """The request for the expected item (and its bookkeeping)."""
        if up.requests_for_expected == 0:
            up.first_request_s = now_s
        up.requests_for_expected += 1
        up.last_request_s = now_s
        seq = len(up.received)
        name = "mission_request_int" if up.use_int else "mission_request"
        return encode(self._mav, name, target_system=up.peer[0], target_component=up.peer[1], seq=seq,
                      mission_type=MAV_MISSION_TYPE_MISSION)

    def _cancel_upload(self, why: str) -> list[Any]:
        up = self._upload
        assert up is not None
        self._upload = None
        self.stats["uploads_timed_out"] += 1
        return [self._ack(up.peer, MAV_MISSION_OPERATION_CANCELLED),
                self._statustext(f"Mission upload cancelled at item {len(up.received)}/{up.count}: {why}")]

    def _new_upload(self, peer: tuple[int, int], count: int, now_s: float) -> _Upload:
        return _Upload(peer=peer, count=count, received=[], use_int=True, last_progress_s=now_s,
                       last_request_s=now_s, first_request_s=now_s, requests_for_expected=0,
                       wait_s=self.rto_s)

    def _commit(self, items: tuple[StoredItem, ...]) -> str | None:
        """Persist then adopt `items`; returns an error string (and keeps the old mission)."""
        if self.storage_path is not None:
            try:
                self._save(items)
            except OSError as exc:
                return f"Mission not saved: {exc.strerror or exc}"
        self._items = items
        self._mission_id = mission_crc(items)
        self.current_seq = 0
        if self.on_change is not None:
            self.on_change(self._items, self._mission_id)
        return None

    def _finish(self, peer: tuple[int, int], items: tuple[StoredItem, ...], now_s: float) -> list[Any]:
        error = self._commit(items)
        out: list[Any] = []
        if error is None:
            result, oid = MAV_MISSION_ACCEPTED, self._mission_id
            self.stats["uploads_committed"] += 1
        else:
            result, oid = MAV_MISSION_ERROR, 0
            self.stats["uploads_failed"] += 1
            out.append(self._statustext(error))
        if items:
            self._remember_end(peer, items[-1], result, oid, now_s)
        out.insert(0, self._ack(peer, result, opaque_id=oid))
        return out

    def _remember_end(self, peer: tuple[int, int], item: StoredItem, result: int, opaque_id: int,
                      now_s: float) -> None:
        self._completed = _Completed(peer=peer, seq=item.seq, item=_item_to_json(item), result=result,
                                     opaque_id=opaque_id, at_s=now_s)
        self._repeats_left = self.final_ack_repeats
        self._repeat_gap_s = self.rto_s
        self._repeat_at_s = now_s + self._repeat_gap_s

    # ----------------------------------------------------------------- upload
    def _on_count(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        count = int(msg.count)
        if mtype != MAV_MISSION_TYPE_MISSION:
            # Fence/rally: an always-empty store; emptying it is fine, filling it is not.
            return [self._ack(peer, MAV_MISSION_ACCEPTED if count == 0 else MAV_MISSION_UNSUPPORTED, mtype)]
        if self._upload is not None and self._upload.peer != peer:
            return [self._ack(peer, MAV_MISSION_DENIED),
                    self._statustext("Mission upload denied: another upload in progress")]
        # A MISSION_COUNT always starts afresh: whatever this uploader had sent before is dropped.
        self._upload = None
        self._completed = None
        self._repeats_left = 0
        if count > self.max_items:
            return [self._ack(peer, MAV_MISSION_NO_SPACE),
                    self._statustext(f"Mission too long: {count} items, max {self.max_items}")]
        self.stats["uploads_started"] += 1
        if count == 0:
            return self._finish(peer, (), now_s)
        up = self._new_upload(peer, count, now_s)
        self._upload = up
        return [self._request(up, now_s)]

    def _item_result(self, msg: Any, item: StoredItem, is_int: bool, count: int) -> int:
        result = check_item(item, count)
        if result == MAV_MISSION_ACCEPTED and not is_int and item.command in POSITION_COMMANDS:
            if not math.isfinite(msg.x):  # legacy float coordinates can be NaN: refuse, don't crash
                result = MAV_MISSION_INVALID_PARAM5_X
            elif not math.isfinite(msg.y):
                result = MAV_MISSION_INVALID_PARAM6_Y
        if result == MAV_MISSION_ACCEPTED and self._validate_extra is not None:
            result = self._validate_extra(item) or MAV_MISSION_ACCEPTED
        return result

    def _on_item(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        up = self._upload
        seq = int(msg.seq)
        if up is None:
            return self._repeat_final_ack(msg, is_int, peer, now_s)
        if up.peer != peer:
            return [self._ack(peer, MAV_MISSION_DENIED)]
        up.unanswered = 0  # the uploader is alive: losses, not silence, so no back-off
        up.wait_s = self.rto_s
        if getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) != MAV_MISSION_TYPE_MISSION:
            self._upload = None
            self.stats["uploads_failed"] += 1
            return [self._ack(peer, MAV_MISSION_UNSUPPORTED)]
        if not is_int:
            up.use_int = False  # a legacy client: ask it the legacy way from now on
        expected = len(up.received)
        if seq != expected:
            # Out of sequence or a duplicate: drop it and re-request the expected item (not an error),
            # unless it was requested a moment ago (that request or its answer is still on the way).
            self.stats["items_out_of_sequence"] += 1
            gap_s = self.timeout_s / 2.0 if self.srtt_s is None else 2.0 * self.srtt_s
            gap_s = min(max(gap_s, MIN_REREQUEST_GAP_S), self.rto_s)
            if now_s - up.last_request_s < gap_s:
                return []
            self.stats["rerequests_out_of_sequence"] += 1
            return [self._request(up, now_s)]
        item = _stored_from_msg(msg, is_int)
        result = self._item_result(msg, item, is_int, up.count)
        if result != MAV_MISSION_ACCEPTED:
            self._upload = None
            self.stats["uploads_failed"] += 1
            self._remember_end(peer, item, result, 0, now_s)
            return [self._ack(peer, result)]
        if up.requests_for_expected == 1:  # Karn: only a first-try answer is a clean RTT sample
            self._rtt.sample(now_s - up.first_request_s)
        up.received.append(item)
        up.last_progress_s = now_s
        up.requests_for_expected = 0
        up.wait_s = self.rto_s
        if len(up.received) == up.count:
            self._upload = None
            return self._finish(peer, tuple(up.received), now_s)
        return [self._request(up, now_s)]

    def _repeat_final_ack(self, msg: Any, is_int: bool, peer: tuple[int, int], now_s: float) -> list[Any]:
        """An item outside an upload: the final ACK again if it is a copy of the item that ended
        the last upload (its ACK was lost), else nothing (a stray item, as ArduPilot ignores)."""
        done = self._completed
        if done is None or done.peer != peer or int(msg.seq) != done.seq or \
                not 0.0 <= now_s - done.at_s <= self.ack_linger_s:
            return []
        if _item_to_json(_stored_from_msg(msg, is_int)) != done.item:
            return []  # same seq, other content: not ours to acknowledge
        self.stats["final_acks_repeated"] += 1
        return [self._ack(peer, done.result, opaque_id=done.opaque_id)]

    # ----------------------------------------------------------------- download
    def _on_request_list(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        count, oid = (len(self._items), self._mission_id) if mtype == MAV_MISSION_TYPE_MISSION else (0, 0)
        return [encode(self._mav, "mission_count", target_system=peer[0], target_component=peer[1],
                       count=count, mission_type=mtype, opaque_id=oid)]

    def _on_request(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        if mtype != MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, MAV_MISSION_UNSUPPORTED, mtype)]
        seq = int(msg.seq)
        if not 0 <= seq < len(self._items):
            return [self._ack(peer, MAV_MISSION_INVALID_SEQUENCE),
                    self._statustext(f"Mission request for item {seq}, only {len(self._items)} items")]
        it = self._items[seq]
        common = dict(target_system=peer[0], target_component=peer[1], seq=it.seq, frame=it.frame,
                      command=it.command, current=it.current, autocontinue=it.autocontinue,
                      param1=it.param1, param2=it.param2, param3=it.param3, param4=it.param4, z=it.z,
                      mission_type=MAV_MISSION_TYPE_MISSION)
        if msg.get_type() == "MISSION_REQUEST_INT":
            return [encode(self._mav, "mission_item_int", x=it.x, y=it.y, **common)]
        scale = scale_for_frame(it.frame)
        return [encode(self._mav, "mission_item", x=it.x / scale, y=it.y / scale, **common)]

    def _on_ack(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        # The client's final ACK of a download needs no state. An error ACK (OPERATION_CANCELLED or
        # any other non-ACCEPTED result) from our uploader cancels the upload; an ACCEPTED from it
        # can only be a late ACK of one of its downloads and must not kill the upload.
        up = self._upload
        if up is not None and up.peer == peer and int(msg.type) != MAV_MISSION_ACCEPTED and \
                getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) == MAV_MISSION_TYPE_MISSION:
            self._upload = None
            self.stats["uploads_cancelled_by_client"] += 1
        return []

    # ----------------------------------------------------------------- other
    def _on_clear_all(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        if mtype not in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
            return [self._ack(peer, MAV_MISSION_ACCEPTED, mtype)]  # fence/rally are always empty
        if self._upload is not None and self._upload.peer != peer:
            return [self._ack(peer, MAV_MISSION_DENIED, mtype)]
        self._upload = None
        error = self._commit(())
        if error is not None:
            return [self._ack(peer, MAV_MISSION_ERROR, mtype), self._statustext(error)]
        return [self._ack(peer, MAV_MISSION_ACCEPTED, mtype, opaque_id=0)]

    def _on_set_current(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        seq = int(msg.seq)
        if not 0 <= seq < len(self._items):
            return [self._statustext(f"Set current item {seq} refused: mission has {len(self._items)} items")]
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

    # ----------------------------------------------------------------- persistence
    def _save(self, items: tuple[StoredItem, ...]) -> None:
        assert self.storage_path is not None
        save_mission(self.storage_path, items)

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


def save_mission(path: Path, items: tuple[StoredItem, ...]) -> None:
    """Write ``items`` to the mission file ``path`` atomically (temporary file, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": STORAGE_FORMAT, "version": STORAGE_VERSION, "mission_id": mission_crc(items),
           "items": [_item_to_json(i) for i in items]}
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
    items = tuple(_item_from_json(d, i) for i, d in enumerate(raw))
    for it in items:
        result = check_item(it, len(items))
        if result != MAV_MISSION_ACCEPTED or it.mission_type != MAV_MISSION_TYPE_MISSION:
            raise ValueError(f"item {it.seq} refused (MAV_MISSION_RESULT {result})")
    return items


def _stored_from_msg(msg: Any, is_int: bool) -> StoredItem:
    """The item of a received MISSION_ITEM_INT (``is_int``) or legacy MISSION_ITEM."""
    frame = int(msg.frame)
    if is_int:
        x, y = int(msg.x), int(msg.y)
    else:
        x, y = _float_to_int(msg.x, frame), _float_to_int(msg.y, frame)
    return StoredItem(seq=int(msg.seq), frame=frame, command=int(msg.command), current=int(msg.current),
                      autocontinue=int(msg.autocontinue), param1=float(msg.param1),
                      param2=float(msg.param2), param3=float(msg.param3), param4=float(msg.param4),
                      x=x, y=y, z=float(msg.z), mission_type=MAV_MISSION_TYPE_MISSION)


def _float_to_int(v: float, frame: int) -> int:
    """Legacy MISSION_ITEM float x/y to the integer encoding (clamped to int32). NaN/inf become 0:
    unused fields of commands without a position; for the others the caller refuses them."""
    if not math.isfinite(v):
        return 0
    n = round(v * scale_for_frame(frame))
    return max(-(2**31), min(2**31 - 1, n))
