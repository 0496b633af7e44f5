"""Tests of the parameter system: table validation, store, persistence, MAVLink protocol."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

import mavlink_defs  # sets MAVLINK20 before pymavlink is used
from firmware_py.params import (
    ParamDef,
    ParamFileError,
    ParamProtocol,
    ParamStore,
    ParamTable,
    ParamTableError,
    f32,
    normalize_param_id,
)
from firmware_py.params import table as param_defs
from firmware_py.params.doc import render_markdown
from firmware_py.params.store import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32

ROOT = Path(__file__).resolve().parents[2]
ASMC = mavlink_defs.load_dialect()


def _p(name="GAIN", default=1.0, lo=0.0, hi=10.0, **kw) -> ParamDef:
    return ParamDef(name=name, default=default, min=lo, max=hi, unit=kw.pop("unit", "1"),
                    doc=kw.pop("doc", "A test parameter."), **kw)


def _small_table() -> ParamTable:
    return ParamTable([
        _p("GAIN", 1.0, 0.0, 10.0),
        _p("FRAC", 0.05, 0.0, 0.1),
        _p("MODE", 1.0, 0.0, 3.0, type="INT32"),
        _p("ABCDEFGHIJKLMNOP", 2.0, -5.0, 5.0),  # exactly 16 chars: no NUL on the wire
        _p("BOOT_ONLY", 0.0, 0.0, 1.0, type="INT32", reboot_required=True),
    ])


# --- table --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("defs", "match"),
    [
        ([_p("A"), _p("A")], "declared twice"),
        ([_p("ABCDEFGHIJKLMNOPQ")], "longer than 16"),
        ([_p("lower")], r"\[A-Z\]"),
        ([_p("1ABC")], r"\[A-Z\]"),
        ([_p("A", default=11.0)], "outside"),
        ([_p("A", lo=5.0, hi=1.0, default=3.0)], "min 5.0 > max 1.0"),
        ([_p("A", default=math.nan)], "not a finite number"),
        ([_p("A", hi=math.inf)], "not a finite number"),
        ([_p("A", default=1.5, type="INT32")], "integer"),
        ([_p("A", type="FLOAT")], "type"),
        ([_p("A", doc="  ")], "doc is empty"),
    ],
)
def test_table_validation_errors(defs, match):
    with pytest.raises(ParamTableError, match=match):
        ParamTable(defs)


def test_project_table_is_valid_and_ordered():
    t = param_defs.TABLE
    assert len(t) == len(param_defs.ALL_PARAMS) >= 20
    assert [t.index(d.name) for d in param_defs.ALL_PARAMS] == list(range(len(t)))
    assert isinstance(param_defs.CONTROL_PARAMS, list)
    for name, default in [("ATT_RATE_HZ", 400), ("POS_RATE_HZ", 100), ("MIS_RATE_HZ", 50),
                          ("FS_GCS_TIMEOUT", 5), ("CTL_MASS_KG", 0.5), ("MOT_OMEGA_MAX", 1000)]:
        assert t.get_def(name).default == default
    assert t.get_def("CTL_TYPE").reboot_required and t.get_def("CTL_TYPE").type == "INT32"
    # CTL_TYPE numbering matches the dialect's controller enum.
    assert t.get_def("CTL_TYPE").max == ASMC.ASMC_CONTROLLER_ASMC_FIXED


def test_docs_are_generated_and_check_detects_staleness(tmp_path):
    r = subprocess.run([sys.executable, "-m", "firmware_py.params", "--check"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    stale = tmp_path / "parameters.md"
    stale.write_text(render_markdown(param_defs.TABLE).replace("| 400 |", "| 401 |"), encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "firmware_py.params", "--check", "--out", str(stale)],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 1 and "stale" in r.stderr
    md = render_markdown(param_defs.TABLE)
    assert md.count("\n| ") == len(param_defs.TABLE) + 1  # header + one row per parameter


# --- store --------------------------------------------------------------------------------------


def test_set_get_and_rejections_keep_old_value():
    s = ParamStore(_small_table())
    seen = []
    s.subscribe(lambda name, v: seen.append((name, v)))
    assert s.get("GAIN") == 1.0 and s.version == 0
    assert s.set("GAIN", 2.5) == (True, "")
    assert s.get("GAIN") == 2.5 and s.version == 1 and seen == [("GAIN", 2.5)]
    for bad, why in [(math.nan, "not finite"), (math.inf, "not finite"), (-math.inf, "not finite"),
                     (10.5, "outside"), (-0.1, "outside"), ("abc", "not a number"), (None, "not a number")]:
        ok, reason = s.set("GAIN", bad)
        assert not ok and why in reason and "GAIN" in reason
        assert s.get("GAIN") == 2.5
    ok, reason = s.set("MODE", 1.5)
    assert not ok and "integer" in reason and s.get_int("MODE") == 1
    ok, reason = s.set("NOPE", 1.0)
    assert not ok and "unknown" in reason
    with pytest.raises(KeyError, match="NOPE"):
        s.get("NOPE")
    assert s.version == 1 and len(seen) == 1  # nothing changed since
    assert s.set("GAIN", 2.5) == (True, "unchanged") and s.version == 1 and len(seen) == 1


def test_float32_bounds_and_reboot_flag():
    s = ParamStore(_small_table())
    # A GCS can only send float32(0.1), which is slightly above the double 0.1.
    assert f32(0.1) > 0.1
    assert s.set("FRAC", f32(0.1))[0]
    assert s.get("FRAC") == f32(0.1)
    assert s.set("BOOT_ONLY", 1) == (True, "reboot required")
    assert s.reboot_pending == {"BOOT_ONLY"}


def test_persistence_round_trip_only_non_defaults(tmp_path):
    path = tmp_path / "state" / "params.json"
    s = ParamStore(_small_table(), path)
    assert not path.exists()
    s.set("GAIN", 3.25)
    s.set("MODE", 2)
    doc = json.loads(path.read_text())
    assert doc["format"] == "asmc-params" and doc["params"] == {"GAIN": 3.25, "MODE": 2.0}
    assert [p.name for p in path.parent.iterdir()] == ["params.json"]  # no temp file left behind
    s2 = ParamStore(_small_table(), path)
    assert s2.get("GAIN") == 3.25 and s2.get_int("MODE") == 2 and s2.get("FRAC") == f32(0.05)
    assert s2.warnings == []
    s2.reset_to_defaults()
    assert json.loads(path.read_text())["params"] == {}


def test_load_ignores_unknown_and_out_of_range_entries(tmp_path):
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"format": "asmc-params", "version": 1,
                                "params": {"GAIN": 99.0, "OLD_NAME": 1.0, "MODE": 3, "FRAC": "x"}}))
    s = ParamStore(_small_table(), path)
    assert s.get("GAIN") == 1.0 and s.get_int("MODE") == 3 and s.get("FRAC") == f32(0.05)
    text = "\n".join(s.warnings)
    assert "OLD_NAME" in text and "GAIN" in text and "FRAC" in text and len(s.warnings) == 3


@pytest.mark.parametrize("content", ["{not json", json.dumps([1, 2]), json.dumps({"format": "other"}),
                                     json.dumps({"format": "asmc-params", "version": 1, "params": [1]})])
def test_corrupt_file_falls_back_to_defaults_or_raises_when_strict(tmp_path, content):
    path = tmp_path / "params.json"
    path.write_text(content)
    with pytest.raises(ParamFileError, match="params.json"):
        ParamStore(_small_table(), path, strict=True)
    assert path.exists()  # strict does not touch the file
    s = ParamStore(_small_table(), path)
    assert s.get("GAIN") == 1.0
    assert len(s.warnings) == 1 and "using defaults" in s.warnings[0]
    assert not path.exists() and (tmp_path / "params.json.corrupt").read_text() == content
    s.set("GAIN", 4.0)  # the next save writes a fresh, valid file
    assert ParamStore(_small_table(), path).get("GAIN") == 4.0


def test_normalize_param_id():
    assert normalize_param_id(b"ABCDEFGHIJKLMNOP") == "ABCDEFGHIJKLMNOP"
    assert normalize_param_id(b"GAIN\x00junk") == "GAIN"
    assert normalize_param_id("gain") == "GAIN"
    assert normalize_param_id(b"ABCDEFGHIJKLMNOPQRS") == "ABCDEFGHIJKLMNOP"


# --- protocol over real pymavlink framing --------------------------------------------------------


class Link:
    """A GCS (stock common dialect) and a vehicle (our dialect) exchanging packed bytes."""

    def __init__(self, store: ParamStore, **proto_kw) -> None:
        from pymavlink.dialects.v20 import common

        self.common = common
        self.gcs = common.MAVLink(file=None, srcSystem=255, srcComponent=190)
        self.veh = ASMC.MAVLink(file=None, srcSystem=1, srcComponent=1)
        self.gcs.robust_parsing = self.veh.robust_parsing = True
        self.proto = ParamProtocol(store, self.veh, **proto_kw)

    def to_vehicle(self, msg) -> list:
        """GCS message -> bytes -> vehicle parser -> protocol -> bytes -> GCS parser."""
        received = self.veh.parse_buffer(bytes(msg.pack(self.gcs))) or []
        assert len(received) == 1, received
        replies = self.proto.handle(received[0])
        return self.to_gcs(replies)

    def to_gcs(self, replies) -> list:
        if not replies:
            return []
        wire = b"".join(bytes(m.pack(self.veh)) for m in replies)
        got = self.gcs.parse_buffer(wire) or []
        assert len(got) == len(replies)
        return got


def _values(msgs) -> list:
    return [m for m in msgs if m.get_type() == "PARAM_VALUE"]


def test_request_list_complete_and_consistent():
    store = ParamStore(param_defs.TABLE)
    link = Link(store, stream_burst=None)
    got = _values(link.to_vehicle(link.gcs.param_request_list_encode(1, 1)))
    n = len(param_defs.TABLE)
    assert len(got) == n
    assert sorted(m.param_index for m in got) == list(range(n))
    assert {m.param_count for m in got} == {n}
    for m in got:
        d = param_defs.TABLE.defs[m.param_index]
        assert m.param_id == d.name
        assert m.param_value == pytest.approx(store.get(d.name))
        assert m.param_type == (MAV_PARAM_TYPE_INT32 if d.type == "INT32" else MAV_PARAM_TYPE_REAL32)
    att = next(m for m in got if m.param_id == "ATT_RATE_HZ")
    assert att.param_value == 400.0  # C-cast INT32 encoding


def test_request_list_is_paced_and_restartable():
    store = ParamStore(param_defs.TABLE)
    link = Link(store, stream_burst=5, stream_interval_s=0.1)
    n = len(param_defs.TABLE)
    first = _values(link.to_vehicle(link.gcs.param_request_list_encode(1, 1)))
    assert [m.param_index for m in first] == [0, 1, 2, 3, 4]
    got = list(first)
    t = 100.0
    got += link.to_gcs(link.proto.poll(t))
    assert len(got) == 10
    assert link.proto.poll(t + 0.05) == []  # not due yet
    while link.proto.streaming:
        t += 0.1
        batch = link.to_gcs(link.proto.poll(t))
        assert 1 <= len(batch) <= 5
        got += batch
    assert sorted(m.param_index for m in got) == list(range(n))
    assert link.proto.poll(t + 10) == []
    # A second request restarts from index 0.
    link.to_vehicle(link.gcs.param_request_list_encode(1, 1))
    again = link.to_vehicle(link.gcs.param_request_list_encode(0, 0))
    assert [m.param_index for m in again] == [0, 1, 2, 3, 4]


def test_request_read_by_name_and_index():
    store = ParamStore(_small_table())
    link = Link(store)
    (m,) = link.to_vehicle(link.gcs.param_request_read_encode(1, 1, b"FRAC", -1))
    assert (m.param_id, m.param_index, m.param_count) == ("FRAC", 1, 5)
    assert m.param_value == pytest.approx(0.05)
    # By index: the name is ignored.
    (m,) = link.to_vehicle(link.gcs.param_request_read_encode(1, 1, b"GAIN", 2))
    assert (m.param_id, m.param_type, m.param_value) == ("MODE", MAV_PARAM_TYPE_INT32, 1.0)
    # 16-character name, no NUL terminator on the wire.
    (m,) = link.to_vehicle(link.gcs.param_request_read_encode(1, 1, b"ABCDEFGHIJKLMNOP", -1))
    assert m.param_id == "ABCDEFGHIJKLMNOP" and m.param_index == 3 and m.param_value == 2.0
    # Garbage after the NUL terminator.
    (m,) = link.to_vehicle(link.gcs.param_request_read_encode(1, 1, b"GAIN\x00xyz", -1))
    assert m.param_id == "GAIN"
    # Unknown name / index: no PARAM_VALUE, a STATUSTEXT says why.
    for req in (link.gcs.param_request_read_encode(1, 1, b"NOPE", -1),
                link.gcs.param_request_read_encode(1, 1, b"", 99)):
        out = link.to_vehicle(req)
        assert _values(out) == [] and [x.get_type() for x in out] == ["STATUSTEXT"]


def test_set_accepted_and_rejected_always_answer_with_param_value():
    store = ParamStore(_small_table())
    seen = []
    store.subscribe(lambda name, v: seen.append(name))
    link = Link(store)
    out = link.to_vehicle(link.gcs.param_set_encode(1, 1, b"GAIN", 7.5, MAV_PARAM_TYPE_REAL32))
    (pv,) = _values(out)
    assert (pv.param_id, pv.param_value, pv.param_index) == ("GAIN", 7.5, 0)
    assert store.get("GAIN") == 7.5 and seen == ["GAIN"]
    # Rejected (out of range, NaN): PARAM_VALUE with the old value plus a STATUSTEXT.
    for bad in (50.0, math.nan):
        out = link.to_vehicle(link.gcs.param_set_encode(1, 1, b"GAIN", bad, MAV_PARAM_TYPE_REAL32))
        (pv,) = _values(out)
        assert pv.param_value == 7.5
        texts = [x.text for x in out if x.get_type() == "STATUSTEXT"]
        assert len(texts) == 1 and "rejected" in texts[0]
    assert store.get("GAIN") == 7.5 and seen == ["GAIN"]
    # MAVProxy-style set of an INT32 parameter: REAL32 type, plain float value.
    (pv,) = _values(link.to_vehicle(link.gcs.param_set_encode(1, 1, b"MODE", 3.0, MAV_PARAM_TYPE_REAL32)))
    assert pv.param_type == MAV_PARAM_TYPE_INT32 and pv.param_value == 3.0 and store.get_int("MODE") == 3
    # Unknown name: no PARAM_VALUE (there is no value), a STATUSTEXT.
    out = link.to_vehicle(link.gcs.param_set_encode(1, 1, b"NOPE", 1.0, MAV_PARAM_TYPE_REAL32))
    assert _values(out) == [] and out[0].get_type() == "STATUSTEXT"
    # Reboot-required parameter: accepted, stored, and the GCS is told.
    out = link.to_vehicle(link.gcs.param_set_encode(1, 1, b"BOOT_ONLY", 1.0, MAV_PARAM_TYPE_INT32))
    assert _values(out)[0].param_value == 1.0 and "reboot" in out[1].text


def test_messages_for_other_targets_are_ignored():
    store = ParamStore(_small_table())
    link = Link(store)
    assert link.to_vehicle(link.gcs.param_set_encode(2, 1, b"GAIN", 5.0, MAV_PARAM_TYPE_REAL32)) == []
    assert link.to_vehicle(link.gcs.param_request_list_encode(1, 42)) == []
    assert store.get("GAIN") == 1.0
    assert link.to_vehicle(link.gcs.heartbeat_encode(6, 8, 0, 0, 0)) == []


def test_bytewise_int_encoding():
    store = ParamStore(_small_table())
    link = Link(store, int_encoding="bytewise")
    (m,) = link.to_vehicle(link.gcs.param_request_read_encode(1, 1, b"MODE", -1))
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 1
    wire = struct.unpack("<f", struct.pack("<i", 2))[0]
    (m,) = link.to_vehicle(link.gcs.param_set_encode(1, 1, b"MODE", wire, MAV_PARAM_TYPE_INT32))
    assert store.get_int("MODE") == 2
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 2
    with pytest.raises(ValueError, match="int_encoding"):
        ParamProtocol(store, link.veh, int_encoding="union")


def test_over_udp_with_stock_mavutil_gcs(tmp_path):
    """Vehicle: our dialect on udpin; GCS: pymavlink mavutil's own param fetch/set helpers."""
    store = ParamStore(param_defs.TABLE, tmp_path / "params.json")
    veh = mavlink_defs.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    gcs = None
    try:
        proto = ParamProtocol(store, veh.mav, stream_burst=8, stream_interval_s=0.01)
        port = veh.port.getsockname()[1]
        gcs = mavlink_defs.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                              source_component=190)
        gcs.target_system, gcs.target_component = 1, 1
        n = len(param_defs.TABLE)

        def serve_until(done, timeout_s: float) -> None:
            """Run the vehicle side and read PARAM_VALUEs on the GCS side until done(reply)."""
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                msg = veh.recv_msg()
                out = proto.handle(msg) if msg is not None else []
                for m in out + proto.poll(time.monotonic()):
                    veh.mav.send(m)
                reply = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.01)
                if reply is not None and done(reply):
                    return

        indices: set[int] = set()
        gcs.param_fetch_all()
        serve_until(lambda r: indices.add(r.param_index) or len(indices) == n, 5.0)
        assert indices == set(range(n)), f"received {len(indices)}/{n} parameters"
        gcs.param_set_send("RTL_ALT", 25.0)
        acked = []
        serve_until(lambda r: r.param_id == "RTL_ALT" and acked.append(r.param_value) is None, 3.0)
        assert acked == [25.0], "PARAM_SET not acknowledged with the new value"
        assert gcs.params["ATT_RATE_HZ"] == 400.0  # mavutil's own parameter cache
        assert store.get("RTL_ALT") == 25.0
        assert ParamStore(param_defs.TABLE, tmp_path / "params.json").get("RTL_ALT") == 25.0
    finally:
        if gcs is not None:
            gcs.close()
        veh.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.json"]  # atomic save left no temp
