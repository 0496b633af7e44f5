"""The upload transaction of the mission protocol (ground -> vehicle), as a pure state machine.

:class:`MissionUpload` is the "Upload" part of ``firmware_py.modules.mission_protocol``'s
docstring (and of docs/protocols.md): one MISSION_COUNT starts a transaction, items are taken
strictly in order, the expected item is re-requested by an adaptive timer (RTO from the measured
round trip, doubling while unanswered), the transaction is abandoned after ``retries`` silent
re-requests or ``upload_timeout_s`` without progress, and its final ACK is repeated (to a re-sent
last item for ``ack_linger_s``, and unasked ``final_ack_repeats`` times). The mission server
dispatches the upload messages here; committing the plan is the server's (``commit``).
No I/O, no clock: ``now_s`` is wall-clock-rate time given by the caller.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from firmware_py.lib.rtt import RoundTrip
from firmware_py.modules.mission_items import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_PARAM5_X,
    MAV_MISSION_INVALID_PARAM6_Y,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_UNSUPPORTED,
    POSITION_COMMANDS,
    StoredItem,
    ack_msg,
    check_item,
    encode,
    item_to_json,
    statustext_msg,
    stored_from_msg,
)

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
    item: dict[str, Any]  # canonical form of the item that ended the upload (item_to_json)
    result: int
    opaque_id: int
    at_s: float


class MissionUpload:
    """Upload transactions of one mission server (the parameters: see ``MissionServer``).

    ``commit(items) -> (error or None, opaque_id)`` persists and adopts a complete plan;
    ``stats`` is the server's counter dict (the upload counters are incremented here)."""

    def __init__(self, mav: Any, *, commit: Callable[[tuple[StoredItem, ...]], tuple[str | None, int]],
                 stats: dict[str, int], max_items: int, timeout_s: float, max_timeout_s: float,
                 retries: int, upload_timeout_s: float, ack_linger_s: float, final_ack_repeats: int,
                 validate_item: Callable[[StoredItem], int | None] | None) -> None:
        self._mav = mav
        self._commit = commit
        self.stats = stats
        self.max_items = max_items
        self.timeout_s = timeout_s
        self.max_timeout_s = max_timeout_s
        self.retries = retries
        self.upload_timeout_s = upload_timeout_s
        self.ack_linger_s = ack_linger_s
        self.final_ack_repeats = final_ack_repeats
        self._validate_extra = validate_item
        self._repeats_left = 0
        self._repeat_at_s = 0.0
        self._repeat_gap_s = 0.0
        self._upload: _Upload | None = None
        self._completed: _Completed | None = None
        self._rtt = RoundTrip()  # of the uploader's answers (firmware_py.lib.rtt), kept across uploads

    # ----------------------------------------------------------------- state
    @property
    def active(self) -> bool:
        return self._upload is not None

    def held_by_other(self, peer: tuple[int, int]) -> bool:
        """An upload of another uploader runs (``peer`` is refused with DENIED)."""
        return self._upload is not None and self._upload.peer != peer

    def abort(self) -> None:
        """Drop the running upload silently (MISSION_CLEAR_ALL by its uploader)."""
        self._upload = None

    def heard(self, peer: tuple[int, int]) -> None:
        """A mission message from ``peer``: if it ended the last upload, it is past it (or re-sends):
        no more unasked final ACKs."""
        if self._repeats_left and self._completed is not None and peer == self._completed.peer:
            self._repeats_left = 0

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

    # ----------------------------------------------------------------- timers
    def poll(self, now_s: float) -> list[Any]:
        """Re-requests, time-outs and the unasked final-ACK repeats; the messages to send."""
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
        return [ack_msg(self._mav, done.peer, done.result, opaque_id=done.opaque_id)]

    # ----------------------------------------------------------------- helpers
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
        text = f"Mission upload cancelled at item {len(up.received)}/{up.count}: {why}"
        return [ack_msg(self._mav, up.peer, MAV_MISSION_OPERATION_CANCELLED), statustext_msg(self._mav, text)]

    def _finish(self, peer: tuple[int, int], items: tuple[StoredItem, ...], now_s: float) -> list[Any]:
        error, mission_id = self._commit(items)
        out: list[Any] = []
        if error is None:
            result, oid = MAV_MISSION_ACCEPTED, mission_id
            self.stats["uploads_committed"] += 1
        else:
            result, oid = MAV_MISSION_ERROR, 0
            self.stats["uploads_failed"] += 1
            out.append(statustext_msg(self._mav, error))
        if items:
            self._remember_end(peer, items[-1], result, oid, now_s)
        out.insert(0, ack_msg(self._mav, peer, result, opaque_id=oid))
        return out

    def _remember_end(self, peer: tuple[int, int], item: StoredItem, result: int, opaque_id: int,
                      now_s: float) -> None:
        self._completed = _Completed(peer=peer, seq=item.seq, item=item_to_json(item), result=result,
                                     opaque_id=opaque_id, at_s=now_s)
        self._repeats_left = self.final_ack_repeats
        self._repeat_gap_s = self.rto_s
        self._repeat_at_s = now_s + self._repeat_gap_s

    # ----------------------------------------------------------------- messages
    def on_count(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        count = int(msg.count)
        if mtype != MAV_MISSION_TYPE_MISSION:
            # Fence/rally: an always-empty store; emptying it is fine, filling it is not.
            return [ack_msg(self._mav, peer, MAV_MISSION_ACCEPTED if count == 0 else MAV_MISSION_UNSUPPORTED,
                            mtype)]
        if self.held_by_other(peer):
            return [ack_msg(self._mav, peer, MAV_MISSION_DENIED),
                    statustext_msg(self._mav, "Mission upload denied: another upload in progress")]
        # A MISSION_COUNT always starts afresh: whatever this uploader had sent before is dropped.
        self._upload = None
        self._completed = None
        self._repeats_left = 0
        if count > self.max_items:
            return [ack_msg(self._mav, peer, MAV_MISSION_NO_SPACE),
                    statustext_msg(self._mav, f"Mission too long: {count} items, max {self.max_items}")]
        self.stats["uploads_started"] += 1
        if count == 0:
            return self._finish(peer, (), now_s)
        up = _Upload(peer=peer, count=count, received=[], use_int=True, last_progress_s=now_s,
                     last_request_s=now_s, first_request_s=now_s, requests_for_expected=0,
                     wait_s=self.rto_s)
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

    def _out_of_sequence(self, up: _Upload, now_s: float) -> list[Any]:
        """Out of sequence or a duplicate: drop it and re-request the expected item (not an error),
        unless it was requested a moment ago (that request or its answer is still on the way)."""
        self.stats["items_out_of_sequence"] += 1
        gap_s = self.timeout_s / 2.0 if self.srtt_s is None else 2.0 * self.srtt_s
        gap_s = min(max(gap_s, MIN_REREQUEST_GAP_S), self.rto_s)
        if now_s - up.last_request_s < gap_s:
            return []
        self.stats["rerequests_out_of_sequence"] += 1
        return [self._request(up, now_s)]

    def on_item(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[Any]:
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        up = self._upload
        if up is None:
            return self._repeat_final_ack(msg, is_int, peer, now_s)
        if up.peer != peer:
            return [ack_msg(self._mav, peer, MAV_MISSION_DENIED)]
        up.unanswered = 0  # the uploader is alive: losses, not silence, so no back-off
        up.wait_s = self.rto_s
        if getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) != MAV_MISSION_TYPE_MISSION:
            self._upload = None
            self.stats["uploads_failed"] += 1
            return [ack_msg(self._mav, peer, MAV_MISSION_UNSUPPORTED)]
        if not is_int:
            up.use_int = False  # a legacy client: ask it the legacy way from now on
        if int(msg.seq) != len(up.received):
            return self._out_of_sequence(up, now_s)
        item = stored_from_msg(msg, is_int)
        result = self._item_result(msg, item, is_int, up.count)
        if result != MAV_MISSION_ACCEPTED:
            self._upload = None
            self.stats["uploads_failed"] += 1
            self._remember_end(peer, item, result, 0, now_s)
            return [ack_msg(self._mav, peer, result)]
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
        if item_to_json(stored_from_msg(msg, is_int)) != done.item:
            return []  # same seq, other content: not ours to acknowledge
        self.stats["final_acks_repeated"] += 1
        return [ack_msg(self._mav, peer, done.result, opaque_id=done.opaque_id)]

    def on_ack(self, msg: Any, peer: tuple[int, int]) -> None:
        """An error ACK (OPERATION_CANCELLED or any other non-ACCEPTED result) from our uploader
        cancels the upload; an ACCEPTED from it can only be a late ACK of one of its downloads and
        must not kill the upload."""
        up = self._upload
        if up is not None and up.peer == peer and int(msg.type) != MAV_MISSION_ACCEPTED and \
                getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) == MAV_MISSION_TYPE_MISSION:
            self._upload = None
            self.stats["uploads_cancelled_by_client"] += 1
