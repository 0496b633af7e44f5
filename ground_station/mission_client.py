"""Ground-station side of the MAVLink mission protocol (upload, download, clear).

Design
------
Blocking functions over a `pymavlink.mavutil` connection (`master`), in the spirit of MAVSDK's
mission_raw: they send with `master.mav` (looked up afresh each time, because mavutil swaps it
when the link switches to MAVLink 2), receive with `master.recv_match`, and accept only messages
from (target_system, target_component) addressed to us (or broadcast).

* Items always go as MISSION_ITEM_INT (global frames degrees -> degE7, LOCAL_NED metres ->
  m*1e4, MISSION frame param5/6 rounded, NaN -> 0), also in answer to a legacy MISSION_REQUEST
  (the float MISSION_ITEM loses up to 0.5 m of longitude at 149 deg); downloads ask with
  MISSION_REQUEST_INT.
* Time-outs adapt to the measured round trip (`RoundTrip`: Jacobson/Karels, Karn's rule: only
  replies to a first transmission are timed): time-out = srtt + 4 rttvar, at least
  `MIN_TIMEOUT_S`, at most `timeout_s` (the spec's 250 ms for mission items). One estimate per
  connection, shared by every transaction on it. On a time-out the last message is re-sent;
  after `retries` re-sends (20 by default) AND `retries` x `timeout_s` (5 s) of silence,
  `MissionProtocolError` is raised (past the re-sends, at `timeout_s`): 20 adaptive 20-ms
  time-outs alone would be 0.4 s, shorter than ArduPilot's 1-s re-request of a lost request.
* MISSION_ACK(INVALID_SEQUENCE) is not final (ArduPilot sends it for a duplicate and re-requests
  only 1 s after its lost request; answering a re-sent item it is taken as the request for the
  next one, `_upload_reply`); only the final ACK is the result. A final ACK other than ACCEPTED raises, naming
  the MAV_MISSION_RESULT. No final ACK after the last item raises `FinalAckMissing`: the vehicle
  may well have stored the mission (the ACK was lost), so callers download before they report a
  failure (ground_station.clients.upload_and_verify). So does a refusal of the RE-SENT last item:
  ArduPilot answers any item outside an upload with MISSION_ACK(MAV_MISSION_ERROR) (GCS_Common.cpp,
  handle_mission_item: `!prot->receiving`), which is what the copy of the last item meets when
  the vehicle took the plan and only its ACCEPTED was lost. It comes one round trip after the
  re-send, instead of `retries` time-outs of silence.
* Items are sent with seq = their position in the list given (their own `seq` is not used).
  For an ArduPilot-identity vehicle, home must be item 0 (see missionfile.with_home).
* `on_retry(what, attempt)` is called before every re-send, so a progress display can say so.

Every error is one line: "<endpoint>: <what was expected or what went wrong>".
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from firmware_py.lib.rtt import RoundTrip
from ground_station.missionfile import POSITION_COMMANDS, MissionItem, from_wire, scale_for_frame

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_OPERATION_CANCELLED = 15
MAV_MISSION_TYPE_MISSION = 0

_RESULT_NAMES = {
    0: "MAV_MISSION_ACCEPTED", 1: "MAV_MISSION_ERROR", 2: "MAV_MISSION_UNSUPPORTED_FRAME",
    3: "MAV_MISSION_UNSUPPORTED", 4: "MAV_MISSION_NO_SPACE", 5: "MAV_MISSION_INVALID",
    6: "MAV_MISSION_INVALID_PARAM1", 7: "MAV_MISSION_INVALID_PARAM2", 8: "MAV_MISSION_INVALID_PARAM3",
    9: "MAV_MISSION_INVALID_PARAM4", 10: "MAV_MISSION_INVALID_PARAM5_X",
    11: "MAV_MISSION_INVALID_PARAM6_Y", 12: "MAV_MISSION_INVALID_PARAM7",
    13: "MAV_MISSION_INVALID_SEQUENCE", 14: "MAV_MISSION_DENIED", 15: "MAV_MISSION_OPERATION_CANCELLED",
}

Progress = Callable[[int, int], None]
OnRetry = Callable[[str, int], None]
ITEM_TIMEOUT_S = 0.25
MIN_TIMEOUT_S = 0.02
MISSION_RETRIES = 20
# the INVALID_SEQUENCE shortcut (_upload_reply) is taken for a re-sent item at most this many
# items past the highest the vehicle asked for: a stale ACK then leads the upload at most
# GUESS_AHEAD + 1 items ahead of the vehicle (review12 M3: unbounded, it ran 28 items ahead); 0
# would wait for ArduPilot's 1-s re-request whenever two requests in a row are lost (20-item
# upload at 30 % loss, 30 seeds, machine loaded: median 3.12 s, max 6.34 s with 0; 1.76 / 5.62 s
# with 1; docs/ground-station.md)
GUESS_AHEAD = 1


class MissionProtocolError(RuntimeError):
    """The mission transaction failed (time-out or refusal); the message is one line."""


class MissionRefused(MissionProtocolError):
    """A final MISSION_ACK other than ACCEPTED: `result` is its MAV_MISSION_RESULT, `before_items`
    says the vehicle refused before it asked for any item (the reply to MISSION_COUNT)."""

    def __init__(self, message: str, result: int, before_items: bool) -> None:
        super().__init__(message)
        self.result = result
        self.before_items = before_items


class FinalAckMissing(MissionProtocolError):
    """Every item was sent but no final MISSION_ACK came: the outcome is unknown until a download."""


def round_trip(master: Any) -> RoundTrip:
    """The connection's round-trip estimate (created on first use)."""
    rt = getattr(master, "_gs_round_trip", None)
    if rt is None:
        rt = RoundTrip()
        try:
            master._gs_round_trip = rt
        except AttributeError:  # pragma: no cover - a connection without attributes
            pass
    return rt


def result_name(result: int) -> str:
    return _RESULT_NAMES.get(result, f"MAV_MISSION_RESULT {result}")


def _endpoint(master: Any) -> str:
    return str(getattr(master, "address", None) or master)


_SIG: dict[tuple[type, str], frozenset[str]] = {}


def _send(master: Any, name: str, **fields: Any) -> None:
    """Encode `name` with the connection's current dialect (dropping fields it lacks) and send."""
    mav = master.mav
    fn = getattr(mav, f"{name}_encode")
    key = (type(mav), name)
    if key not in _SIG:
        _SIG[key] = frozenset(inspect.signature(fn).parameters)
    mav.send(fn(**{k: v for k, v in fields.items() if k in _SIG[key]}))


class _Link:
    """Filtering receive with an adaptive deadline, and re-send on time-out."""

    def __init__(self, master: Any, target_system: int, target_component: int, timeout_s: float,
                 retries: int, mission_type: int, on_retry: OnRetry | None = None) -> None:
        self.master = master
        self.ts = target_system
        self.tc = target_component
        self.timeout_s = timeout_s
        self.retries = retries
        self.mission_type = mission_type
        self.on_retry = on_retry
        self.rtt = round_trip(master)
        self.name = _endpoint(master)
        self.resends = 0
        self.attempt = 0

    def _ours(self, m: Any) -> bool:
        if m.get_srcSystem() != self.ts or (self.tc != 0 and m.get_srcComponent() != self.tc):
            return False
        mine = (self.master.source_system, self.master.source_component)
        ts, tc = getattr(m, "target_system", 0), getattr(m, "target_component", 0)
        if ts not in (0, mine[0]) or tc not in (0, mine[1]):
            return False
        return getattr(m, "mission_type", MAV_MISSION_TYPE_MISSION) == self.mission_type

    def wait(self, types: Sequence[str], accept: Callable[[Any], bool], resend: Callable[[], None],
             expected: str) -> Any:
        """Return the first message of `types` from the target that `accept`s; re-send on time-out.
        The first transmission has just been made by the caller. `self.attempt` is the number of
        re-sends made so far in this wait (for `accept`). Gives up after `retries` re-sends AND
        `retries` * `timeout_s` of silence: adaptive time-outs of a fast link would otherwise
        spend the re-sends in well under a second (20 x 20 ms), less than a vehicle's own
        re-request interval (ArduPilot: 1 s); once they are spent, re-sends go at `timeout_s`."""
        t_first = t_sent = time.monotonic()
        silence_s = self.retries * self.timeout_s
        attempt = 0
        while True:
            self.attempt = attempt
            patient = attempt >= self.retries
            timeout = self.timeout_s if patient else self.rtt.timeout_s(self.timeout_s, MIN_TIMEOUT_S)
            deadline = t_sent + timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                m = self.master.recv_match(type=list(types), blocking=True, timeout=left)
                if m is not None and self._ours(m) and accept(m):
                    if attempt == 0:
                        self.rtt.sample(time.monotonic() - t_sent)
                    return m
            if patient and time.monotonic() - t_first >= silence_s:
                break
            self.resends += 1
            if self.on_retry is not None:
                self.on_retry(expected, attempt + 1)
            resend()
            t_sent = time.monotonic()
            attempt += 1
        raise MissionProtocolError(
            f"{self.name}: no {expected} from {self.ts}/{self.tc} after {attempt + 1} attempts in "
            f"{time.monotonic() - t_first:.1f} s "
            f"(time-out {self.rtt.timeout_s(self.timeout_s, MIN_TIMEOUT_S):.2f} s)")


def _final_ack_error(link: _Link, ack: Any, what: str, before_items: bool = False) -> MissionRefused:
    return MissionRefused(f"{link.name}: {what} refused by {link.ts}/{link.tc}: {result_name(ack.type)}",
                          int(ack.type), before_items)


def upload_mission(master: Any, items: Sequence[MissionItem], *, target_system: int = 1,
                   target_component: int = 1, timeout_s: float = ITEM_TIMEOUT_S,
                   retries: int = MISSION_RETRIES, progress: Progress | None = None,
                   mission_type: int = MAV_MISSION_TYPE_MISSION, on_retry: OnRetry | None = None) -> int:
    """Upload `items`; returns the vehicle's opaque_id of the new plan (0 if it reports none).

    `progress(done, total)` is called as the vehicle confirms items (done = items it has taken).
    Raises ValueError before sending anything if an item cannot be encoded, MissionProtocolError
    on time-out or refusal.
    """
    total = len(items)
    encoded = [_encode_item(i, it) for i, it in enumerate(items)]
    link = _Link(master, target_system, target_component, timeout_s, retries, mission_type, on_retry)
    last_sent: list[Callable[[], None]] = []

    def send_count() -> None:
        _send(master, "mission_count", target_system=target_system, target_component=target_component,
              count=total, mission_type=mission_type)

    last_resent = [False]  # the last item has been sent more than once

    def resend() -> None:
        last_resent[0] = total > 0 and sent_seq == total - 1
        (last_sent[-1] if last_sent else send_count)()

    _drain(master)
    send_count()
    sent_seq: int | None = None  # last item sent
    asked = 0  # the highest item the vehicle has asked for: it holds every item before it
    done = 0
    while True:
        try:
            m = link.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                          lambda m, sent=sent_seq, lo=asked: _upload_reply(
                              m, total, sent, lo, link.attempt > 0 and _may_guess(sent, lo)),
                          resend, _upload_expected(total, sent_seq))
        except MissionProtocolError as exc:
            if total > 0 and sent_seq == total - 1:
                raise FinalAckMissing(str(exc)) from None
            # giving up: tell the vehicle, so it never completes this upload with items of another
            _send(master, "mission_ack", target_system=target_system, target_component=target_component,
                  type=MAV_MISSION_OPERATION_CANCELLED, mission_type=mission_type)
            raise
        if m.get_type() == "MISSION_ACK":
            if m.type != MAV_MISSION_ACCEPTED and last_resent[0]:
                raise FinalAckMissing(
                    f"{link.name}: {result_name(m.type)} to the re-sent last item {sent_seq} of {total} "
                    "(a vehicle that has taken the plan refuses items outside an upload)")
            if m.type not in (MAV_MISSION_ACCEPTED, MAV_MISSION_INVALID_SEQUENCE):
                last = "none" if sent_seq is None else str(sent_seq)
                raise _final_ack_error(link, m, f"mission upload of {total} items (last item sent: {last})",
                                       sent_seq is None)
            if m.type == MAV_MISSION_ACCEPTED:
                if progress is not None:
                    progress(total, total)
                return int(getattr(m, "opaque_id", 0) or 0)
        if m.get_type() == "MISSION_ACK":  # INVALID_SEQUENCE to a re-sent item: it has it (_upload_reply)
            seq = int(sent_seq) + 1
        else:
            seq = int(m.seq)
            asked = max(asked, seq)
        if not 0 <= seq < total:
            raise MissionProtocolError(f"{link.name}: vehicle requested item {seq} of a {total}-item plan")
        if seq > done:
            done = seq
            if progress is not None:
                progress(done, total)

        def send_item(seq: int = seq) -> None:  # INT also for a legacy MISSION_REQUEST
            _send(master, "mission_item_int", target_system=target_system, target_component=target_component,
                  mission_type=mission_type, **encoded[seq])

        last_sent[:] = [send_item]
        sent_seq = seq
        last_resent[0] = False  # a first transmission (resend() marks the copies)
        send_item()


def _may_guess(sent_seq: int | None, asked: int) -> bool:
    """Whether INVALID_SEQUENCE to a copy of `sent_seq` may be taken as the next item's request:
    an item was sent, at most `GUESS_AHEAD` past the highest the vehicle asked for."""
    return sent_seq is not None and sent_seq <= asked + GUESS_AHEAD


def _upload_expected(total: int, sent_seq: int | None) -> str:
    """What the upload waits for after item `sent_seq` (None: after the count), for time-out messages."""
    if total == 0:
        return "MISSION_ACK (reply to MISSION_COUNT 0)"
    if sent_seq is None:
        return f"MISSION_REQUEST_INT for item 0 of {total} (reply to MISSION_COUNT)"
    if sent_seq == total - 1:
        return f"final MISSION_ACK after item {sent_seq} of {total}"
    return f"MISSION_REQUEST_INT for item {sent_seq + 1} of {total}"


def _upload_reply(m: Any, total: int, sent_seq: int | None, asked: int = 0, resent: bool = False) -> bool:
    """Whether `m` answers the upload: INVALID_SEQUENCE is not final, and ACCEPTED can only follow
    the last item (or a count of 0); an earlier ACCEPTED is a stale ACK of a previous upload. A
    request is ours only for item 0 (before any item was sent) or for an item from `asked` (the
    highest the vehicle asked for) to the one after the item sent: anything else is a stale
    request of an abandoned upload (MISSION_ITEM_INT carries no upload id, so answering it could
    mix two plans).

    INVALID_SEQUENCE answering a RE-SENT item (`resent`: re-sent, and at most `GUESS_AHEAD`
    items past the one the vehicle last asked for; not the last) is taken as the vehicle's
    request for the next one: ArduPilot answers a copy of an item it already holds with that
    ACK and nothing else, and re-requests the next item only 1 s after its lost request
    (MissionItemProtocol.cpp, `handle_mission_item`, `update`: wp_recv_timeout_ms 1000). The
    vehicle asked for the item sent, so it holds every item before it; refusing that item as out
    of sequence means it holds it too. A stale ACK can mislead this, and since ArduPilot refuses
    ANY item but the one it waits for with the same ACK, the copies of a wrongly guessed item
    would mislead it again: the bound from `asked` stops that GUESS_AHEAD + 1 items ahead
    (review12 M3), and the vehicle's own re-request (inside the accepted window from `asked`)
    brings the upload back."""
    if m.get_type() != "MISSION_ACK":
        seq = int(m.seq)
        return seq == 0 if sent_seq is None else asked <= seq <= sent_seq + 1
    if m.type == MAV_MISSION_INVALID_SEQUENCE:
        return resent and sent_seq is not None and sent_seq < total - 1
    return m.type != MAV_MISSION_ACCEPTED or total == 0 or sent_seq == total - 1


def _drain(master: Any, limit: int = 1000) -> None:
    """Drop what is already queued (e.g. a late duplicate ACK of an earlier transaction)."""
    for _ in range(limit):
        if master.recv_match(blocking=False) is None:
            return


def _encode_item(index: int, it: MissionItem) -> dict[str, Any]:
    s = scale_for_frame(it.frame)
    xy = []
    for name, v in (("x", it.x), ("y", it.y)):
        if not math.isfinite(v):
            if it.command in POSITION_COMMANDS and s != 1.0:
                raise ValueError(f"item {index}: {name} is {v}; a position is required for command "
                                 f"{it.command} in frame {it.frame}")
            v = 0.0
        n = round(v * s)
        if not -(2**31) <= n < 2**31:
            raise ValueError(f"item {index}: {name}={v} does not fit MISSION_ITEM_INT in frame {it.frame}")
        xy.append(n)
    return dict(seq=index, frame=it.frame, command=it.command, current=it.current,
                autocontinue=it.autocontinue, param1=it.param1, param2=it.param2, param3=it.param3,
                param4=it.param4, x=xy[0], y=xy[1], z=it.z)


def download_mission(master: Any, *, target_system: int = 1, target_component: int = 1,
                     timeout_s: float = ITEM_TIMEOUT_S, retries: int = MISSION_RETRIES,
                     progress: Progress | None = None, mission_type: int = MAV_MISSION_TYPE_MISSION,
                     on_retry: OnRetry | None = None) -> list[MissionItem]:
    """Download the vehicle's mission (MISSION_REQUEST_INT per item, final ACK ACCEPTED)."""
    link = _Link(master, target_system, target_component, timeout_s, retries, mission_type, on_retry)

    def request_list() -> None:
        _send(master, "mission_request_list", target_system=target_system,
              target_component=target_component, mission_type=mission_type)

    _drain(master)
    request_list()
    cnt = link.wait(["MISSION_COUNT"], lambda m: True, request_list, "MISSION_COUNT")
    total = int(cnt.count)
    out: list[MissionItem] = []
    for seq in range(total):
        if progress is not None:
            progress(seq, total)

        def request(seq: int = seq) -> None:
            _send(master, "mission_request_int", target_system=target_system,
                  target_component=target_component, seq=seq, mission_type=mission_type)

        request()
        m = link.wait(["MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"],
                      lambda m, seq=seq: m.get_type() == "MISSION_ACK" or int(m.seq) == seq,
                      request, f"MISSION_ITEM_INT {seq} of {total}")
        if m.get_type() == "MISSION_ACK":
            raise _final_ack_error(link, m, f"mission download (item {seq} of {total})")
        out.append(from_wire(m, legacy=m.get_type() == "MISSION_ITEM"))
    _send(master, "mission_ack", target_system=target_system, target_component=target_component,
          type=MAV_MISSION_ACCEPTED, mission_type=mission_type)
    if progress is not None:
        progress(total, total)
    return out


def clear_mission(master: Any, *, target_system: int = 1, target_component: int = 1,
                  timeout_s: float = ITEM_TIMEOUT_S, retries: int = MISSION_RETRIES,
                  mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
    """MISSION_CLEAR_ALL; returns when the vehicle ACKs ACCEPTED, raises otherwise."""
    link = _Link(master, target_system, target_component, timeout_s, retries, mission_type)

    def clear() -> None:
        _send(master, "mission_clear_all", target_system=target_system,
              target_component=target_component, mission_type=mission_type)

    _drain(master)
    clear()
    ack = link.wait(["MISSION_ACK"], lambda m: m.type != MAV_MISSION_INVALID_SEQUENCE, clear, "MISSION_ACK")
    if ack.type != MAV_MISSION_ACCEPTED:
        raise _final_ack_error(link, ack, "mission clear")
