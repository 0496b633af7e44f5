"""Mission protocol: the vehicle's MissionServer over real pymavlink framing, and the ground
station's mission_client against it over real UDP sockets on 127.0.0.1."""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from firmware_py.modules import mission_protocol as mp
from firmware_py.modules.mission_protocol import MissionServer, StoredItem
from ground_station import mission_client as mc
from ground_station.missionfile import MissionItem

GCS = (255, 190)
OTHER_GCS = (254, 191)
LAT_E7, LON_E7 = 473977420, 85455940  # Zurich-ish


class Wire:
    """Client encoders -> bytes -> server parser -> MissionServer -> bytes -> client parser."""

    def __init__(self, server: MissionServer, server_mav: mavlink2.MAVLink) -> None:
        self.server = server
        self.server_mav = server_mav
        self.server_rx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.clients = {ids: mavlink2.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
                        for ids in (GCS, OTHER_GCS)}
        self.client_rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def _deliver(self, out: list) -> list:
        got = []
        for msg in out:
            buf = msg.pack(self.server_mav)
            self.server_mav.seq = (self.server_mav.seq + 1) % 256
            got += self.client_rx.parse_buffer(buf) or []
        return got

    def send(self, name: str, *args, now_s: float = 0.0, sender=GCS, **kw) -> list:
        cli = self.clients[sender]
        msg = getattr(cli, f"{name}_encode")(*args, **kw)
        buf = msg.pack(cli)
        cli.seq = (cli.seq + 1) % 256
        out = []
        for m in self.server_rx.parse_buffer(buf) or []:
            out += self.server.handle(m, now_s)
        return self._deliver(out)

    def poll(self, now_s: float) -> list:
        return self._deliver(self.server.poll(now_s))


def make(tmp_path: Path | None = None, **kw) -> Wire:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    storage = tmp_path / "mission.json" if tmp_path is not None else None
    return Wire(MissionServer(mav, storage_path=storage, **kw), mav)


def wp(seq: int, *, lat_e7: int = LAT_E7, lon_e7: int = LON_E7, alt_m: float = 10.0, cmd: int = 16,
       frame: int = 6, p1: float = 0.0, p2: float = 0.0) -> tuple:
    """Arguments of mission_item_int_encode for target 1/1."""
    return (1, 1, seq, frame, cmd, 0, 1, p1, p2, 0.0, math.nan, lat_e7 + seq * 1000, lon_e7, alt_m, 0)


def legacy_wp(lat_deg: float, lon_deg: float) -> tuple:
    """Arguments of mission_item_encode (legacy float coordinates), seq 0, relative-alt frame."""
    return (1, 1, 0, 3, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, lat_deg, lon_deg, 10.0, 0)


def types(msgs: list) -> list[str]:
    return [m.get_type() for m in msgs]


def upload(w: Wire, items: list[tuple], *, now_s: float = 0.0, sender=GCS) -> list:
    """Upload through the protocol, checking each request; returns the final replies."""
    out = w.send("mission_count", 1, 1, len(items), 0, now_s=now_s, sender=sender)
    for i, args in enumerate(items):
        assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == i
        assert (out[0].target_system, out[0].target_component) == sender
        out = w.send("mission_item_int", *args, now_s=now_s, sender=sender)
    return out


PLAN = [wp(0), wp(1, cmd=22, alt_m=5.0), wp(2, cmd=19, p1=3.0), wp(3, cmd=178, frame=2, p2=4.0),
        wp(4, cmd=177, frame=2, p1=1.0, p2=2.0), wp(5, cmd=20, frame=2), wp(6, cmd=21, alt_m=0.0)]


def test_upload_then_download_int_and_legacy(tmp_path: Path) -> None:
    w = make(tmp_path)
    changes = []
    w.server.on_change = lambda items, mid: changes.append((len(items), mid))
    out = upload(w, PLAN)
    assert types(out) == ["MISSION_ACK"] and out[0].type == mp.MAV_MISSION_ACCEPTED
    assert (out[0].target_system, out[0].target_component) == GCS
    assert len(w.server.items) == len(PLAN)
    assert w.server.mission_id == mp.mission_crc(w.server.items) != 0
    assert changes == [(len(PLAN), w.server.mission_id)]
    third = w.server.items[2]
    assert math.isnan(third.param4)
    assert third == StoredItem(seq=2, frame=6, command=19, current=0, autocontinue=1, param1=3.0, param2=0.0,
                               param3=0.0, param4=third.param4, x=LAT_E7 + 2000, y=LON_E7, z=10.0)

    out = w.send("mission_request_list", 1, 1, 0)
    assert types(out) == ["MISSION_COUNT"] and out[0].count == len(PLAN)
    for i, args in enumerate(PLAN):
        (item,) = w.send("mission_request_int", 1, 1, i, 0)
        assert item.get_type() == "MISSION_ITEM_INT"
        assert (item.seq, item.frame, item.command) == (i, args[3], args[4])
        assert (item.x, item.y) == (args[11], args[12])
        assert item.z == pytest.approx(args[13]) and item.param1 == pytest.approx(args[7])
        assert math.isnan(item.param4)
    # legacy MISSION_REQUEST is served with MISSION_ITEM in float degrees
    (item,) = w.send("mission_request", 1, 1, 0, 0)
    assert item.get_type() == "MISSION_ITEM"
    assert item.x == pytest.approx(LAT_E7 / 1e7, abs=1e-5) and item.y == pytest.approx(LON_E7 / 1e7, abs=1e-5)
    # a request past the end is refused, not crashed on
    out = w.send("mission_request_int", 1, 1, len(PLAN), 0)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == mp.MAV_MISSION_INVALID_SEQUENCE


def test_download_without_final_ack_blocks_nothing() -> None:
    w = make()
    upload(w, PLAN[:2])
    w.send("mission_request_list", 1, 1, 0)
    w.send("mission_request_int", 1, 1, 0, 0)  # MAVProxy `wp list`: no final ACK ever comes
    out = w.send("mission_request_list", 1, 1, 0)
    assert types(out) == ["MISSION_COUNT"] and out[0].count == 2
    out = upload(w, PLAN[:3], now_s=1.0)
    assert out[0].type == mp.MAV_MISSION_ACCEPTED and len(w.server.items) == 3


@pytest.mark.parametrize(("args", "legacy", "expected"), [
    (wp(0, lat_e7=900_000_001), False, mp.MAV_MISSION_INVALID_PARAM5_X),
    (wp(0, lat_e7=-950_000_000), False, mp.MAV_MISSION_INVALID_PARAM5_X),
    (wp(0, lon_e7=1_800_000_001), False, mp.MAV_MISSION_INVALID_PARAM6_Y),
    (wp(0, alt_m=math.nan), False, mp.MAV_MISSION_INVALID_PARAM7),
    (wp(0, p1=math.nan), False, mp.MAV_MISSION_INVALID_PARAM1),
    (wp(0, cmd=19, p1=math.nan), False, mp.MAV_MISSION_INVALID_PARAM1),
    (wp(0, frame=4), False, mp.MAV_MISSION_UNSUPPORTED_FRAME),
    (wp(0, frame=2), False, mp.MAV_MISSION_UNSUPPORTED_FRAME),   # a waypoint needs a position frame
    (wp(0, cmd=31000), False, mp.MAV_MISSION_UNSUPPORTED),
    (wp(0, cmd=177, frame=2, p1=5.0), False, mp.MAV_MISSION_INVALID_PARAM1),  # jump past the end
    (legacy_wp(math.nan, 8.5), True, mp.MAV_MISSION_INVALID_PARAM5_X),
    (legacy_wp(47.3, math.nan), True, mp.MAV_MISSION_INVALID_PARAM6_Y),
    (legacy_wp(91.0, 8.5), True, mp.MAV_MISSION_INVALID_PARAM5_X),
])
def test_item_validation_codes_keep_old_mission(args: tuple, legacy: bool, expected: int) -> None:
    w = make()
    upload(w, PLAN[:2])
    old_items, old_id = w.server.items, w.server.mission_id
    out = w.send("mission_count", 1, 1, 2, 0, now_s=1.0)
    assert types(out) == ["MISSION_REQUEST_INT"]
    out = w.send("mission_item" if legacy else "mission_item_int", *args, now_s=1.0)
    assert types(out) == ["MISSION_ACK"] and out[0].type == expected
    assert not w.server.upload_in_progress
    assert w.server.items is old_items and w.server.mission_id == old_id


def test_custom_validator_refuses() -> None:
    w = make(validate_item=lambda item: mp.MAV_MISSION_INVALID_PARAM7 if item.z > 100.0 else None)
    out = upload(w, [wp(0, alt_m=50.0)])
    assert out[0].type == mp.MAV_MISSION_ACCEPTED
    out = w.send("mission_count", 1, 1, 1, 0)
    out = w.send("mission_item_int", *wp(0, alt_m=150.0))
    assert out[0].type == mp.MAV_MISSION_INVALID_PARAM7 and w.server.items[0].z == 50.0


def test_no_space_names_limit_and_count_zero_clears() -> None:
    w = make(max_items=5)
    upload(w, PLAN[:3])
    out = w.send("mission_count", 1, 1, 6, 0)
    assert types(out) == ["MISSION_ACK", "STATUSTEXT"] and out[0].type == mp.MAV_MISSION_NO_SPACE
    assert "5" in out[1].text and len(w.server.items) == 3
    out = w.send("mission_count", 1, 1, 0, 0)
    assert types(out) == ["MISSION_ACK"] and out[0].type == mp.MAV_MISSION_ACCEPTED
    assert w.server.items == () and w.server.mission_id == 0


def test_out_of_sequence_and_duplicate_items_are_dropped_and_re_requested() -> None:
    """The spec: an out-of-sequence item is dropped and the expected one re-requested, not an error."""
    w = make()
    w.send("mission_count", 1, 1, 3, 0, now_s=0.0)
    # a wrong seq right after the request: that request is still on the way, nothing more to say
    assert w.send("mission_item_int", *wp(1), now_s=0.001) == []
    # later on, the expected item is re-requested, and no MISSION_ACK (no error) is sent
    out = w.send("mission_item_int", *wp(1), now_s=0.2)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    out = w.send("mission_item_int", *wp(0), now_s=0.3)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1
    out = w.send("mission_item_int", *wp(0), now_s=0.6)  # a duplicate (our request 1 was lost)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1
    out = w.send("mission_item_int", *wp(2), now_s=0.9)  # ahead of the expected one
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 1
    assert w.server.upload_in_progress and w.server.items == ()
    w.send("mission_item_int", *wp(1), now_s=1.0)
    out = w.send("mission_item_int", *wp(2), now_s=1.1)
    assert types(out) == ["MISSION_ACK"] and out[0].type == mp.MAV_MISSION_ACCEPTED
    assert [i.seq for i in w.server.items] == [0, 1, 2]
    assert w.server.stats["items_out_of_sequence"] == 4 and w.server.stats["rerequests_out_of_sequence"] == 3


def test_duplicates_do_not_multiply_requests() -> None:
    """Every item arriving twice (a duplicating link) must not double the requests."""
    w = make()
    out = w.send("mission_count", 1, 1, 20, 0, now_s=0.0)
    t = 0.0
    requests = 0
    for seq in range(20):
        assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == seq
        requests += 1
        t += 0.01
        out = w.send("mission_item_int", *wp(seq), now_s=t)
        dup = w.send("mission_item_int", *wp(seq), now_s=t + 0.001)
        assert dup == [] or seq == 19  # the last one's copy gets the final ACK again
    assert out[0].type == mp.MAV_MISSION_ACCEPTED and requests == 20


def test_final_ack_repeated_for_a_resent_last_item_while_the_client_may_retry() -> None:
    w = make(upload_timeout_s=8.0)
    out = upload(w, PLAN[:3], now_s=10.0)
    assert out[0].type == mp.MAV_MISSION_ACCEPTED
    for t in (10.3, 11.8, 13.3, 16.0, 17.9):  # a client's retries (its final ACK kept getting lost)
        out = w.send("mission_item_int", *PLAN[2], now_s=t)
        assert types(out) == ["MISSION_ACK"] and out[0].type == mp.MAV_MISSION_ACCEPTED
        assert (out[0].target_system, out[0].target_component) == GCS
    assert w.send("mission_item_int", *PLAN[2], now_s=18.1) == []       # linger over
    out = upload(w, PLAN[:3], now_s=20.0)
    assert w.send("mission_item_int", *PLAN[1], now_s=20.1) == []       # not the last item
    assert w.send("mission_item_int", *wp(2, alt_m=99.0), now_s=20.1) == []  # the same seq, other content
    assert w.send("mission_item_int", *PLAN[2], now_s=20.1, sender=OTHER_GCS) == []  # another client
    assert not w.server.upload_in_progress and w.server.stats["final_acks_repeated"] == 5


def test_refusal_repeated_for_a_resent_refused_item_and_old_mission_kept() -> None:
    w = make()
    upload(w, PLAN[:2])
    old = w.server.items
    w.send("mission_count", 1, 1, 3, 0, now_s=1.0)
    w.send("mission_item_int", *wp(0), now_s=1.0)
    bad = wp(1, alt_m=math.nan)
    out = w.send("mission_item_int", *bad, now_s=1.1)
    assert types(out) == ["MISSION_ACK"] and out[0].type == mp.MAV_MISSION_INVALID_PARAM7
    out = w.send("mission_item_int", *bad, now_s=1.5)  # its refusal got lost
    assert types(out) == ["MISSION_ACK"] and out[0].type == mp.MAV_MISSION_INVALID_PARAM7
    assert w.server.items is old and not w.server.upload_in_progress


def test_timer_re_requests_back_off_then_cancel_keeps_old_mission() -> None:
    w = make(timeout_s=0.25, max_timeout_s=2.0, retries=5)
    upload(w, PLAN[:2])
    old = w.server.items
    w.server.srtt_s = None  # the in-memory wire answers in 0 s: forget that round trip
    w.send("mission_count", 1, 1, 3, 0, now_s=100.0)
    w.send("mission_item_int", *wp(0), now_s=100.0)
    times = []
    t = 100.0
    cancelled = None
    while t < 112.0 and cancelled is None:
        t = round(t + 0.01, 3)
        for m in w.poll(t):
            if m.get_type() == "MISSION_REQUEST_INT":
                assert m.seq == 1 and (m.target_system, m.target_component) == GCS
                times.append(t)
            elif m.get_type() == "MISSION_ACK":
                cancelled = (t, m.type)
    # 0.25 s, then doubling up to 2 s; after 5 unanswered re-requests the upload is abandoned
    assert times == pytest.approx([100.25, 100.75, 101.75, 103.75, 105.75])
    assert cancelled == (pytest.approx(107.75), mp.MAV_MISSION_OPERATION_CANCELLED)
    assert w.server.items is old and not w.server.upload_in_progress


def test_no_progress_timeout_cancels_even_if_the_client_keeps_talking() -> None:
    w = make(upload_timeout_s=8.0)
    w.send("mission_count", 1, 1, 3, 0, now_s=0.0)
    w.send("mission_item_int", *wp(0), now_s=0.0)
    t = 0.0
    cancelled = None
    while cancelled is None and t < 20.0:
        t = round(t + 0.1, 3)
        w.send("mission_item_int", *wp(0), now_s=t)  # a stuck client re-sending item 0 forever
        for m in w.poll(t):
            if m.get_type() == "MISSION_ACK":
                cancelled = t
    assert cancelled == pytest.approx(8.0) and w.server.items == ()


def test_re_request_timeout_adapts_to_the_round_trip() -> None:
    w = make(timeout_s=0.25, max_timeout_s=2.0)
    out = w.send("mission_count", 1, 1, 30, 0, now_s=0.0)
    t = 0.0
    for seq in range(29):
        assert out[0].seq == seq
        t += 0.6  # a slow radio: every answer comes 0.6 s after its request
        out = w.send("mission_item_int", *wp(seq), now_s=t)
    assert w.server.srtt_s == pytest.approx(0.6, rel=0.05) and w.server.rto_s >= 0.6
    assert w.poll(t + 0.5) == []  # no premature re-request on a link that is merely slow
    assert types(w.poll(t + w.server.rto_s + 0.01)) == ["MISSION_REQUEST_INT"]


def test_uploader_ack_cancels_and_later_items_are_not_taken() -> None:
    """The issue's mixed mission: the client abandons an upload, its next MISSION_COUNT is lost, and
    it answers the vehicle's stale request with items of its new mission."""
    w = make()
    upload(w, PLAN[:2])
    old = w.server.items
    w.send("mission_count", 1, 1, 5, 0, now_s=1.0)
    for seq in range(3):
        w.send("mission_item_int", *wp(seq), now_s=1.0)
    # an ACCEPTED from the uploader (a late ACK of one of its downloads) does not cancel
    assert w.send("mission_ack", 1, 1, mp.MAV_MISSION_ACCEPTED, 0, now_s=1.1) == []
    assert w.server.upload_in_progress
    # another client's ACK does not cancel either
    w.send("mission_ack", 1, 1, mp.MAV_MISSION_OPERATION_CANCELLED, 0, now_s=1.1, sender=OTHER_GCS)
    assert w.server.upload_in_progress
    assert w.send("mission_ack", 1, 1, mp.MAV_MISSION_OPERATION_CANCELLED, 0, now_s=1.2) == []
    assert not w.server.upload_in_progress
    for seq in range(3, 5):  # the new plan's items 3..4 (its MISSION_COUNT was lost)
        assert w.send("mission_item_int", *wp(seq, alt_m=42.0), now_s=1.3) == []
    assert w.poll(30.0) == [] and w.server.items is old


def test_new_count_starts_afresh_and_never_mixes_two_uploads() -> None:
    w = make()
    w.send("mission_count", 1, 1, 4, 0, now_s=0.0)
    for seq in range(3):  # upload A gets items 0..2 of 4
        w.send("mission_item_int", *wp(seq, alt_m=11.0), now_s=0.0)
    out = w.send("mission_count", 1, 1, 4, 0, now_s=1.0)  # upload B
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    # A's last item arriving late is not taken as B's
    out = w.send("mission_item_int", *wp(3, alt_m=11.0), now_s=1.1)
    assert types(out) in ([], ["MISSION_REQUEST_INT"]) and all(m.seq == 0 for m in out)
    for seq in range(4):
        out = w.send("mission_item_int", *wp(seq, alt_m=22.0), now_s=1.2)
    assert out[0].type == mp.MAV_MISSION_ACCEPTED
    assert [i.z for i in w.server.items] == [22.0] * 4


def test_second_uploader_denied_first_completes() -> None:
    w = make()
    w.send("mission_count", 1, 1, 2, 0)
    w.send("mission_item_int", *wp(0))
    out = w.send("mission_count", 1, 1, 1, 0, sender=OTHER_GCS)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == mp.MAV_MISSION_DENIED
    assert (out[0].target_system, out[0].target_component) == OTHER_GCS
    out = w.send("mission_item_int", *wp(0), sender=OTHER_GCS)
    assert out[0].type == mp.MAV_MISSION_DENIED
    out = w.send("mission_clear_all", 1, 1, 0, sender=OTHER_GCS)
    assert out[0].type == mp.MAV_MISSION_DENIED
    out = w.send("mission_item_int", *wp(1))
    assert types(out) == ["MISSION_ACK"] and out[0].type == mp.MAV_MISSION_ACCEPTED
    assert (out[0].target_system, out[0].target_component) == GCS and len(w.server.items) == 2


def test_messages_for_other_vehicles_are_ignored() -> None:
    w = make()
    assert w.send("mission_count", 2, 1, 1, 0) == []
    assert w.send("mission_request_list", 1, 5, 0) == []
    assert types(w.send("mission_request_list", 0, 0, 0)) == ["MISSION_COUNT"]


def test_legacy_uploader_is_asked_with_mission_request() -> None:
    w = make()
    out = w.send("mission_count", 1, 1, 2, 0)
    assert types(out) == ["MISSION_REQUEST_INT"]
    out = w.send("mission_item", 1, 1, 0, 3, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 47.397742, 8.545594, 10.0, 0)
    assert types(out) == ["MISSION_REQUEST"] and out[0].seq == 1
    out = w.send("mission_item", 1, 1, 1, 2, 20, 0, 1, 0.0, 0.0, 0.0, 0.0, math.nan, math.nan, math.nan, 0)
    assert out[0].type == mp.MAV_MISSION_ACCEPTED
    first = w.server.items[0]
    assert abs(first.x - 473977420) <= 20 and abs(first.y - 85455940) <= 20  # float32 resolution
    assert (w.server.items[1].x, w.server.items[1].y) == (0, 0)


def test_fence_and_rally_are_an_empty_store() -> None:
    w = make()
    upload(w, PLAN[:2])
    before = w.server.items
    for mtype in (mp.MAV_MISSION_TYPE_FENCE, mp.MAV_MISSION_TYPE_RALLY):
        out = w.send("mission_count", 1, 1, 3, mtype)
        assert types(out) == ["MISSION_ACK"]
        assert out[0].type == mp.MAV_MISSION_UNSUPPORTED and out[0].mission_type == mtype
        out = w.send("mission_request_list", 1, 1, mtype)
        assert types(out) == ["MISSION_COUNT"] and out[0].count == 0 and out[0].mission_type == mtype
        out = w.send("mission_clear_all", 1, 1, mtype)
        assert out[0].type == mp.MAV_MISSION_ACCEPTED and out[0].mission_type == mtype
        out = w.send("mission_request_int", 1, 1, 0, mtype)
        assert out[0].type == mp.MAV_MISSION_UNSUPPORTED
    assert w.server.items is before


def test_clear_all_and_set_current() -> None:
    w = make()
    picked = []
    w.server.on_set_current = picked.append
    upload(w, PLAN[:3])
    assert w.send("mission_set_current", 1, 1, 2) == []
    assert picked == [2] and w.server.current_seq == 2
    cur = w._deliver([w.server.mission_current()])[0]
    assert (cur.seq, cur.total) == (2, 3)
    out = w.send("mission_set_current", 1, 1, 7)
    assert types(out) == ["STATUSTEXT"] and "7" in out[0].text and picked == [2]
    old_id = w.server.mission_id
    out = w.send("mission_clear_all", 1, 1, 0)
    assert out[0].type == mp.MAV_MISSION_ACCEPTED
    assert w.server.items == () and w.server.mission_id == 0 != old_id


def test_restart_keeps_mission_and_id_and_corrupt_file_is_empty(tmp_path: Path) -> None:
    w = make(tmp_path)
    upload(w, PLAN)
    items, mid = w.server.items, w.server.mission_id
    again = make(tmp_path)
    assert again.server.load_warning is None
    assert again.server.mission_id == mid
    assert [(i.seq, i.command, i.x, i.y, i.z) for i in again.server.items] == \
        [(i.seq, i.command, i.x, i.y, i.z) for i in items]
    assert math.isnan(again.server.items[0].param4)
    assert not list(tmp_path.glob("*.tmp"))
    (tmp_path / "mission.json").write_text('{"format": "asmc-quad-mission", "version": 1, "items": [{"s')
    broken = make(tmp_path)
    assert broken.server.items == () and broken.server.mission_id == 0
    assert "corrupt mission file" in broken.server.load_warning and "\n" not in broken.server.load_warning


def test_opaque_id_is_reported_where_the_dialect_has_it(tmp_path: Path) -> None:
    """Upstream MAVLink has opaque_id (MISSION_ACK, MISSION_COUNT) and mission_id (MISSION_CURRENT)
    as extensions; pymavlink 2.4.50's common.xml does not. Generate a dialect that has them."""
    from pymavlink.generator import mavgen

    xml = tmp_path / "missionid.xml"
    xml.write_text("""<?xml version="1.0"?>
<mavlink><version>3</version><messages>
 <message id="44" name="MISSION_COUNT"><field type="uint8_t" name="target_system"/>
  <field type="uint8_t" name="target_component"/><field type="uint16_t" name="count"/><extensions/>
  <field type="uint8_t" name="mission_type"/><field type="uint32_t" name="opaque_id"/></message>
 <message id="47" name="MISSION_ACK"><field type="uint8_t" name="target_system"/>
  <field type="uint8_t" name="target_component"/><field type="uint8_t" name="type"/><extensions/>
  <field type="uint8_t" name="mission_type"/><field type="uint32_t" name="opaque_id"/></message>
 <message id="43" name="MISSION_REQUEST_LIST"><field type="uint8_t" name="target_system"/>
  <field type="uint8_t" name="target_component"/><extensions/><field type="uint8_t" name="mission_type"/>
 </message>
</messages></mavlink>""")
    out_py = tmp_path / "missionid.py"
    opts = mavgen.Opts(str(out_py), wire_protocol="2.0", language="Python3", validate=False)
    assert mavgen.mavgen(opts, [str(xml)])
    import importlib.util
    spec = importlib.util.spec_from_file_location("missionid_dialect", out_py)
    dialect = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dialect)
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    cli = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    srv_rx = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    # the generated dialect lacks MISSION_ITEM_INT: fill the store by a restart from a file instead
    store = tmp_path / "mission.json"
    seed = make(tmp_path)
    upload(seed, PLAN[:2])
    server = MissionServer(mav, storage_path=store)
    assert server.mission_id != 0
    (rx,) = srv_rx.parse_buffer(cli.mission_request_list_encode(1, 1, 0).pack(cli))
    (count,) = server.handle(rx, 0.0)
    assert (count.count, count.opaque_id) == (2, server.mission_id)
    (rx,) = srv_rx.parse_buffer(cli.mission_count_encode(1, 1, 0, 0).pack(cli))
    (ack,) = server.handle(rx, 0.0)
    assert ack.type == mp.MAV_MISSION_ACCEPTED and ack.opaque_id == 0 == server.mission_id


# --------------------------------------------------------------------------- over UDP
class UdpVehicle:
    """MissionServer behind a real `udpin` mavutil connection, served by a thread."""

    def __init__(self, tmp_path: Path, *, drop_first_item: bool = False, duplicate_first_item: bool = False,
                 stale_ack_on_count: bool = False, **server_kw) -> None:
        self.stale_ack_on_count = stale_ack_on_count
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.port = self.conn.port.getsockname()[1]
        self.mav = mavlink2.MAVLink(self.conn, srcSystem=1, srcComponent=1)
        self.server = MissionServer(self.mav, storage_path=tmp_path / "udp_mission.json", **server_kw)
        self.drop_first_item = drop_first_item
        self.duplicate_first_item = duplicate_first_item
        self.dropped = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            now = time.monotonic()
            out = []
            if msg is not None:
                if msg.get_type() == "MISSION_ITEM_INT" and self.drop_first_item and self.dropped == 0:
                    self.dropped += 1
                    msg = None
                elif msg.get_type() == "MISSION_ITEM_INT" and self.duplicate_first_item and self.dropped == 0:
                    self.dropped += 1
                    out += self.server.handle(msg, now)
            if msg is not None and msg.get_type() == "MISSION_COUNT" and self.stale_ack_on_count:
                # a late duplicate ACCEPTED of an earlier upload, arriving before the first request
                out.append(self.mav.mission_ack_encode(255, 190, mp.MAV_MISSION_ACCEPTED, 0))
            if msg is not None:
                out += self.server.handle(msg, now)
            out += self.server.poll(now)
            for m in out:
                self.mav.send(m)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        self.conn.close()


def gcs(port: int):
    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)


ITEMS = [MissionItem(seq=i, frame=f, command=c, current=0, autocontinue=1, param1=p1, param2=p2, param3=0.0,
                     param4=math.nan, x=x, y=y, z=z)
         for i, (f, c, p1, p2, x, y, z) in enumerate([
             (0, 16, 0.0, 0.0, 47.397742, 8.545594, 488.0),       # home (ArduPilot identity)
             (3, 22, 0.0, 0.0, 47.397742, 8.545594, 10.0),
             (3, 16, 2.0, 0.0, 47.3980001, 8.5460002, 15.0),
             (6, 19, 5.0, 0.0, -33.8688197, 151.2092955, 20.0),
             (2, 178, 1.0, 6.5, 0.0, 0.0, 0.0),
             (1, 16, 0.0, 0.0, 12.5, -3.25, -10.0),               # LOCAL_NED, metres
             (2, 177, 2.0, 1.0, 0.0, 0.0, 0.0),
             (2, 20, 0.0, 0.0, 0.0, 0.0, 0.0)])]


def same(a: MissionItem, b: MissionItem) -> bool:
    def eq(u: float, v: float) -> bool:
        return (math.isnan(u) and math.isnan(v)) or u == pytest.approx(v, abs=1e-7)
    return (a.seq, a.frame, a.command, a.autocontinue) == (b.seq, b.frame, b.command, b.autocontinue) and \
        all(eq(getattr(a, k), getattr(b, k)) for k in ("param1", "param2", "param3", "param4", "x", "y", "z"))


@pytest.fixture
def vehicle(tmp_path: Path, request):
    v = UdpVehicle(tmp_path, **getattr(request, "param", {}))
    yield v
    v.close()


def test_udp_upload_download_round_trip(vehicle: UdpVehicle) -> None:
    master = gcs(vehicle.port)
    try:
        seen = []
        oid = mc.upload_mission(master, ITEMS, timeout_s=0.5, progress=lambda d, t: seen.append((d, t)))
        assert oid in (0, vehicle.server.mission_id)  # 0: this dialect has no opaque_id field
        assert seen[-1] == (len(ITEMS), len(ITEMS)) and [d for d, _ in seen] == sorted(d for d, _ in seen)
        assert vehicle.server.items[1].x == 473977420 and vehicle.server.items[5].x == 125000
        got = mc.download_mission(master, timeout_s=0.5)
        assert len(got) == len(ITEMS) and all(same(a, b) for a, b in zip(got, ITEMS, strict=True))
        mc.clear_mission(master, timeout_s=0.5)
        assert vehicle.server.items == () and mc.download_mission(master, timeout_s=0.5) == []
    finally:
        master.close()


@pytest.mark.parametrize("vehicle", [{"drop_first_item": True, "timeout_s": 0.3}], indirect=True)
def test_udp_dropped_item_recovered_by_retry(vehicle: UdpVehicle) -> None:
    master = gcs(vehicle.port)
    try:
        mc.upload_mission(master, ITEMS, timeout_s=0.5, retries=3)
        assert vehicle.dropped == 1
        assert [i.command for i in vehicle.server.items] == [i.command for i in ITEMS]
    finally:
        master.close()


@pytest.mark.parametrize("vehicle", [{"duplicate_first_item": True}], indirect=True)
def test_udp_duplicate_item_is_no_error(vehicle: UdpVehicle) -> None:
    master = gcs(vehicle.port)
    try:
        mc.upload_mission(master, ITEMS[:3], timeout_s=0.5)
        assert vehicle.dropped == 1 and len(vehicle.server.items) == 3
        assert vehicle.server.stats["items_out_of_sequence"] == 1
    finally:
        master.close()


@pytest.mark.parametrize("vehicle", [{"stale_ack_on_count": True}], indirect=True)
def test_udp_stale_accepted_ack_is_not_taken_for_the_result(vehicle: UdpVehicle) -> None:
    master = gcs(vehicle.port)
    try:
        mc.upload_mission(master, ITEMS, timeout_s=0.5)
        assert len(vehicle.server.items) == len(ITEMS)
    finally:
        master.close()


def test_udp_refusal_names_the_result(vehicle: UdpVehicle) -> None:
    master = gcs(vehicle.port)
    try:
        mc.upload_mission(master, ITEMS[:2], timeout_s=0.5)
        bad = [ITEMS[0], MissionItem(seq=1, frame=3, command=16, current=0, autocontinue=1, param1=0.0,
                                     param2=0.0, param3=0.0, param4=0.0, x=95.0, y=8.5, z=10.0)]
        with pytest.raises(mc.MissionProtocolError, match="MAV_MISSION_INVALID_PARAM5_X") as err:
            mc.upload_mission(master, bad, timeout_s=0.5)
        assert f"127.0.0.1:{vehicle.port}" in str(err.value) and "\n" not in str(err.value)
        assert len(vehicle.server.items) == 2
    finally:
        master.close()


def test_udp_dead_endpoint_times_out_within_budget() -> None:
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    port = silent.getsockname()[1]
    master = gcs(port)
    try:
        t0 = time.monotonic()
        with pytest.raises(mc.MissionProtocolError) as err:
            mc.upload_mission(master, ITEMS, timeout_s=0.2, retries=2)
        elapsed = time.monotonic() - t0
        assert 0.55 <= elapsed < 1.2
        msg = str(err.value)
        assert f"127.0.0.1:{port}" in msg and "MISSION_REQUEST_INT for item 0" in msg and "\n" not in msg
        packets = []
        silent.settimeout(0.1)
        while True:
            try:
                packets.append(silent.recv(300))
            except TimeoutError:
                break
        assert len(packets) == 4  # MISSION_COUNT, its 2 retries, and the MISSION_ACK(CANCELLED) of giving up
        with pytest.raises(mc.MissionProtocolError, match="MISSION_COUNT"):
            mc.download_mission(master, timeout_s=0.1, retries=1)
    finally:
        master.close()
        silent.close()


@pytest.mark.parametrize("seed", range(6))
def test_random_message_soup_commits_only_whole_uploads_of_one_count(seed: int) -> None:
    """Seeded soup of MISSION_COUNTs, items of two different plans in any order (duplicates,
    reordering, items of the other plan), cancelling ACKs and timer polls from one client. Every
    commit must be exactly the items 0..count-1 received, in order, after the LAST MISSION_COUNT."""
    import random

    rng = random.Random(seed)
    w = make()
    commits = []
    w.server.on_change = lambda items, mid: commits.append(items)
    plans = {p: [wp(s, alt_m=10.0 + 10 * p + s / 100) for s in range(n)] for p, n in ((0, 4), (1, 6))}
    t = 0.0
    since_count: list[tuple[int, int]] = []  # (plan, seq) of items sent since the last MISSION_COUNT
    last_count = None
    for _ in range(3000):
        t += rng.uniform(0.0, 0.3)
        r = rng.random()
        n_before = len(commits)
        if r < 0.08:
            last_count = rng.choice([4, 6])
            since_count = []
            w.send("mission_count", 1, 1, last_count, 0, now_s=t)
        elif r < 0.1:
            w.send("mission_ack", 1, 1, rng.choice([mp.MAV_MISSION_OPERATION_CANCELLED, 0]), 0, now_s=t)
        elif r < 0.2:
            w.poll(t)
        else:
            p = rng.choice([0, 1])
            s = rng.randrange(len(plans[p]))
            since_count.append((p, s))
            w.send("mission_item_int", *plans[p][s], now_s=t)
        if len(commits) > n_before:
            items = commits[-1]
            assert len(items) == last_count and [i.seq for i in items] == list(range(last_count))
            # each committed item was sent after the last MISSION_COUNT, in order
            pos = 0
            for it in items:
                match = [k for k in range(pos, len(since_count))
                         if since_count[k][1] == it.seq and
                         abs(plans[since_count[k][0]][it.seq][13] - it.z) < 1e-4]
                assert match, f"item {it.seq} was not sent after the last MISSION_COUNT"
                pos = match[0] + 1
    assert commits  # the soup did commit something


def test_transfer_active_during_upload_and_shortly_after_download_traffic() -> None:
    w = make()
    assert not w.server.transfer_active(0.0)
    w.send("mission_count", 1, 1, 2, 0, now_s=10.0)
    assert w.server.transfer_active(100.0)  # an upload runs until it ends, however long
    w.send("mission_ack", 1, 1, mp.MAV_MISSION_OPERATION_CANCELLED, 0, now_s=10.5)
    assert w.server.transfer_active(11.0) and not w.server.transfer_active(11.6)
    w.send("mission_request_list", 1, 1, 0, now_s=20.0)
    assert w.server.transfer_active(20.9) and not w.server.transfer_active(21.0)


def test_back_off_only_while_the_uploader_is_silent() -> None:
    w = make(timeout_s=0.25, max_timeout_s=2.0)
    w.send("mission_count", 1, 1, 3, 0, now_s=0.0)
    w.server.srtt_s = None
    assert types(w.poll(0.25)) == ["MISSION_REQUEST_INT"]   # wait 0.25 s, next 0.5 s
    assert w.poll(0.6) == []
    # the client re-sends a stale item (it is alive, our requests are being lost): steady 0.25 s again
    out = w.send("mission_item_int", *wp(2), now_s=0.6)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    assert w.poll(0.8) == [] and types(w.poll(0.86)) == ["MISSION_REQUEST_INT"]


def test_final_ack_repeated_unasked_until_the_uploader_is_heard() -> None:
    w = make(timeout_s=0.25, final_ack_repeats=2)
    out = upload(w, PLAN[:3], now_s=0.0)
    assert out[0].type == mp.MAV_MISSION_ACCEPTED
    got = {t: types(w.poll(t)) for t in (0.2, 0.26, 0.5, 0.77, 1.2, 3.0, 9.0)}
    assert got == {0.2: [], 0.26: ["MISSION_ACK"], 0.5: [], 0.77: ["MISSION_ACK"], 1.2: [], 3.0: [], 9.0: []}
    # the uploader speaks again (here: it verifies by download): no repeats
    upload(w, PLAN[:2], now_s=10.0)
    w.send("mission_request_list", 1, 1, 0, now_s=10.1)
    assert w.poll(10.3) == [] and w.poll(11.0) == []
    # a new upload started: no stale ACCEPTED can be repeated into it
    upload(w, PLAN[:2], now_s=20.0)
    w.send("mission_count", 1, 1, 3, 0, now_s=20.1)
    assert all(t == "MISSION_REQUEST_INT" for t in types(w.poll(20.3)) + types(w.poll(20.8)))
    assert w.server.stats["final_acks_unasked"] == 2


# --------------------------------------------------------------------------- virtual-time lossy link
class VirtualLossyLink:
    """MissionServer and a spec-following client (as tests/torture_missions.py's) over a seeded
    lossy, duplicating, reordering channel in virtual time: real pymavlink framing, no sockets,
    thousands of uploads per second. The server is polled every 20 ms, as the firmware does."""

    def __init__(self, seed: int, *, drop: float, duplicate: float = 0.0, latency_s: tuple = (0.003, 0.003),
                 **server_kw) -> None:
        import heapq
        import random

        self._heapq = heapq
        self.rng = random.Random(seed)
        self.drop, self.duplicate, self.latency_s = drop, duplicate, latency_s
        self.smav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.server = MissionServer(self.smav, storage_path=None, **server_kw)
        self.srx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.crx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.cmav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.t = 0.0
        self.q: list = []
        self.n = 0
        self.next_poll = 0.0

    def _push(self, to: str, buf: bytes) -> None:
        for _ in range(2 if self.rng.random() < self.duplicate else 1):
            if self.rng.random() >= self.drop:
                self.n += 1
                self._heapq.heappush(self.q, (self.t + self.rng.uniform(*self.latency_s), self.n, to, buf))

    def client_send(self, msg) -> None:
        self._push("server", msg.pack(self.cmav))

    def _server_send(self, msgs: list) -> None:
        for m in msgs:
            self._push("client", m.pack(self.smav))

    def run_until(self, until: float):
        """Run the world until `until` or until a message reaches the client (returned)."""
        while True:
            at_msg = self.q[0][0] if self.q else math.inf
            if min(at_msg, self.next_poll) > until:
                self.t = until
                return None
            if self.next_poll <= at_msg:
                self.t = self.next_poll
                self.next_poll += 0.02
                self._server_send(self.server.poll(self.t))
                continue
            self.t, _, to, buf = self._heapq.heappop(self.q)
            if to == "server":
                for m in self.srx.parse_buffer(buf) or []:
                    self._server_send(self.server.handle(m, self.t))
            else:
                msgs = self.crx.parse_buffer(buf) or []
                if msgs:
                    return msgs[0]

    def upload(self, plan: list[tuple], item_timeout_s: float = 0.25, retries: int = 5) -> bool:
        n = len(plan)
        last = self.cmav.mission_count_encode(1, 1, n, 0)
        self.client_send(last)
        highest, tries, deadline = -1, retries, self.t + item_timeout_s
        while True:
            m = self.run_until(deadline)
            if m is None:
                if tries == 0:
                    cancel = mp.MAV_MISSION_OPERATION_CANCELLED
                    self.client_send(self.cmav.mission_ack_encode(1, 1, cancel, 0))
                    return False
                tries -= 1
                self.client_send(last)
                deadline = self.t + item_timeout_s
            elif m.get_type() == "MISSION_REQUEST_INT":
                seq = m.seq
                if not 0 <= seq < n or seq > highest + 1 or seq < highest:
                    continue  # a stale request of an abandoned upload
                last = self.cmav.mission_item_int_encode(*plan[seq])
                self.client_send(last)
                if seq > highest:
                    highest, tries = seq, retries
                deadline = self.t + item_timeout_s
            elif m.get_type() == "MISSION_ACK":
                if m.type == mp.MAV_MISSION_ACCEPTED:
                    if highest == n - 1:
                        return True
                elif m.type != mp.MAV_MISSION_INVALID_SEQUENCE:
                    return False


def _classify_trials(link: VirtualLossyLink, trials: int) -> dict[str, int]:
    import random

    rng = random.Random(99)
    counts = {"exact": 0, "exact_reported_failure": 0, "clean": 0, "corrupt": 0}
    for k in range(trials):
        n = rng.randint(5, 12)
        plan = [wp(s, lat_e7=LAT_E7 + 10_000 * k, alt_m=float(rng.randint(5, 50))) for s in range(n)]
        old = link.server.items
        ok = link.upload(plan)
        link.run_until(link.t + 1.0)  # let the vehicle's timers settle between trials
        got = [(i.x, i.y, i.z) for i in link.server.items]
        want = [(a[11], a[12], a[13]) for a in plan]
        if got == want:
            counts["exact" if ok else "exact_reported_failure"] += 1
        elif link.server.items == old and not ok:
            counts["clean"] += 1
        else:
            counts["corrupt"] += 1
    return counts


def test_virtual_time_lossy_uploads_exact_and_never_corrupt() -> None:
    link = VirtualLossyLink(1, drop=0.3)
    c = _classify_trials(link, 300)
    assert c["corrupt"] == 0 and c["exact"] >= 0.97 * 300, c
    # duplicates and reordering (latency 1..40 ms) on top of 20 % loss: never corrupt
    link = VirtualLossyLink(2, drop=0.2, duplicate=0.2, latency_s=(0.001, 0.04))
    c = _classify_trials(link, 200)
    assert c["corrupt"] == 0 and c["exact"] >= 0.9 * 200, c


def test_virtual_time_vehicle_timer_in_phase_with_the_client_costs_uploads() -> None:
    """Why `timeout_s` is 0.1 s and not the client's 250 ms (docs/protocols.md)."""
    in_phase = _classify_trials(VirtualLossyLink(3, drop=0.3, timeout_s=0.25), 200)
    default = _classify_trials(VirtualLossyLink(3, drop=0.3), 200)
    assert default["exact"] > in_phase["exact"] + 10, (default, in_phase)
