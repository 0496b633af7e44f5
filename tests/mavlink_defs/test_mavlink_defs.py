"""Tests of the project dialect: generation check, wire round trips, interop with stock parsers."""

from __future__ import annotations

import glob
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

import mavlink_defs
from mavlink_defs import generate

ROOT = Path(__file__).resolve().parents[2]
ASMC = mavlink_defs.load_dialect()
OUR_IDS = {
    "ASMC_STATUS": ASMC.MAVLINK_MSG_ID_ASMC_STATUS,
    "ROTOR_STATUS": ASMC.MAVLINK_MSG_ID_ROTOR_STATUS,
    "TASK_STATS": ASMC.MAVLINK_MSG_ID_TASK_STATS,
}


def _encoder(sysid: int = 1, compid: int = 1):
    mav = ASMC.MAVLink(file=None, srcSystem=sysid, srcComponent=compid)
    return mav


def _sample_messages(mav) -> list:
    """One instance of each custom message with distinct, float32-exact values."""
    asmc = ASMC.MAVLink_asmc_status_message(
        time_usec=123_456_789_012,
        sigma_x=0.5, sigma_y=-0.25, sigma_z=1.75, sigma_roll=0.125, sigma_pitch=-2.0, sigma_yaw=3.5,
        dist_hat_lin=[0.5, -1.5, 9.75], dist_hat_ang=[0.0625, -0.125, 0.25],
        mass_hat_kg=0.5, hover_thrust_n=4.90625, inertia_hat=[0.0078125, 0.0078125, 0.015625],
        pos_ref_ned=[1.0, 2.0, -2.5], vel_ref_ned=[0.5, 0.0, -0.25], att_ref=[0.0, 0.125, 1.5],
        sat_flags=ASMC.ASMC_SAT_THRUST_UPPER | ASMC.ASMC_SAT_ADAPT_FROZEN,
        controller_id=ASMC.ASMC_CONTROLLER_ASMC_THESIS,
    )
    rotor = ASMC.MAVLink_rotor_status_message(
        time_usec=42, omega_cmd=[200.0, 201.0, 202.5, 203.25], omega_meas=[199.0, 200.5, 202.0, 203.0],
        thrust_n=4.90625, torque_nm=[0.001953125, -0.00390625, 0.0],
    )
    task = ASMC.MAVLink_task_stats_message(
        time_usec=7, task_index=2, task_count=5, name=b"att_ctrl", rate_hz=400.0, budget_us=1000.0,
        mean_us=312.5, max_us=1500.0, p99_us=875.25, run_count=4_000_000_000, overrun_count=17,
    )
    return [asmc, rotor, task]


def _expected_values(msg) -> dict:
    out = {}
    for name in msg.get_fieldnames():
        v = getattr(msg, name)
        out[name] = v.decode() if isinstance(v, bytes) else v
    return out


# --- generation ---------------------------------------------------------------------------------


def test_committed_module_is_up_to_date():
    ok, why = generate.check(generate.DEFAULT_XML, generate.DEFAULT_OUT)
    assert ok, why


def test_check_cli_exit_codes(tmp_path):
    ok = subprocess.run(
        [sys.executable, "-m", "mavlink_defs.generate", "--check"], cwd=ROOT, capture_output=True, text=True
    )
    assert ok.returncode == 0, ok.stderr
    # A temporary copy of the XML with one extra field must make the committed module stale.
    text = generate.DEFAULT_XML.read_text(encoding="utf-8")
    marker = '<field type="uint32_t" name="overrun_count">'
    assert marker in text
    extra = '<field type="uint32_t" name="extra_count">Extra.</field>\n      '
    changed = text.replace(marker, extra + marker)
    xml = tmp_path / "asmc.xml"
    xml.write_text(changed, encoding="utf-8")
    bad = subprocess.run(
        [sys.executable, "-m", "mavlink_defs.generate", "--check", "--xml", str(xml), "--out",
         str(generate.DEFAULT_OUT)],
        cwd=ROOT, capture_output=True, text=True,
    )
    assert bad.returncode == 1
    assert "stale" in bad.stderr
    # And generating from the changed copy into a temp path produces a module with the new field.
    out = tmp_path / "asmc.py"
    gen = subprocess.run(
        [sys.executable, "-m", "mavlink_defs.generate", "--xml", str(xml), "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True,
    )
    assert gen.returncode == 0, gen.stderr
    mod = generate.load_module_from_text(out.read_text(encoding="utf-8"), "changed_asmc")
    assert "extra_count" in mod.MAVLink_task_stats_message.fieldnames
    assert mod.MAVLink_task_stats_message.crc_extra != ASMC.MAVLink_task_stats_message.crc_extra


def test_generation_is_deterministic_and_bad_xml_is_reported(tmp_path):
    assert generate.generate_text(generate.DEFAULT_XML) == generate.generate_text(generate.DEFAULT_XML)
    broken = tmp_path / "broken.xml"
    broken.write_text("<mavlink><include>common.xml</include><messages><message id='x'/>", encoding="utf-8")
    with pytest.raises(generate.GenerateError, match="broken.xml"):
        generate.generate_text(broken)
    with pytest.raises(generate.GenerateError, match="no such dialect XML"):
        generate.generate_text(tmp_path / "missing.xml")


def test_ids_and_names_collide_with_no_pymavlink_dialect():
    import pymavlink

    stock = Path(pymavlink.__file__).parent / "dialects" / "v20"
    used_ids, used_names = set(), set()
    for f in glob.glob(str(stock / "*.xml")):
        for m in re.finditer(r'<message\s+id="(\d+)"\s+name="(\w+)"', Path(f).read_text(encoding="utf-8")):
            used_ids.add(int(m.group(1)))
            used_names.add(m.group(2))
    assert len(used_ids) > 300  # really read the stock definitions
    for name, msgid in OUR_IDS.items():
        assert msgid in mavlink_defs.MSG_ID_RANGE
        assert msgid not in used_ids, (name, msgid)
        assert name not in used_names, name


def test_dialect_contains_common_and_enums():
    assert ASMC.WIRE_PROTOCOL_VERSION == "2.0"
    assert ASMC.MAVLINK_MSG_ID_HEARTBEAT == 0 and ASMC.MAVLINK_MSG_ID_PARAM_VALUE == 22
    assert ASMC.ASMC_CONTROLLER_ASMC == 0 and ASMC.ASMC_CONTROLLER_ASMC_FIXED == 3
    bits = [e for e in ASMC.enums["ASMC_SAT_FLAGS"] if e != ASMC.ASMC_SAT_FLAGS_ENUM_END]
    assert all(b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits) == 8
    from mavlink_defs import dialect

    assert dialect is ASMC


# --- wire ---------------------------------------------------------------------------------------


def test_round_trip_through_mavlink2_framing():
    tx, rx = _encoder(sysid=7, compid=1), _encoder(sysid=255, compid=190)
    for msg in _sample_messages(tx):
        expected = _expected_values(msg)
        buf = msg.pack(tx)
        assert buf[0] == 0xFD  # MAVLink 2 magic
        msgid = buf[7] | (buf[8] << 8) | (buf[9] << 16)
        assert msgid == OUR_IDS[msg.get_type()]
        # The checksum covers header (without magic), payload and the message's CRC extra.
        from pymavlink.generator.mavcrc import x25crc

        crc = x25crc(bytes(buf[1:-2]))
        crc.accumulate(bytes([type(msg).crc_extra]))
        assert struct.unpack("<H", bytes(buf[-2:]))[0] == crc.crc
        decoded = rx.parse_buffer(bytes(buf))
        assert decoded is not None and len(decoded) == 1
        got = decoded[0]
        assert got.get_type() == msg.get_type()
        assert got.get_srcSystem() == 7
        for name, value in expected.items():
            assert getattr(got, name) == pytest.approx(value), name


def test_wrong_crc_extra_is_rejected():
    tx = _encoder()
    buf = bytearray(_sample_messages(tx)[1].pack(tx))
    # Recompute the checksum with a different CRC extra: a receiver with our definition rejects it.
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc(bytes(buf[1:-2]))
    crc.accumulate(bytes([(ASMC.MAVLink_rotor_status_message.crc_extra + 1) & 0xFF]))
    buf[-2:] = struct.pack("<H", crc.crc)
    rx = _encoder()
    rx.robust_parsing = True
    out = rx.parse_buffer(bytes(buf)) or []
    assert [m.get_type() for m in out] == ["BAD_DATA"]


def test_stock_common_parser_ignores_our_messages():
    from pymavlink.dialects.v20 import common

    tx = _encoder()
    stream = b"".join(m.pack(tx) for m in _sample_messages(tx))
    hb = ASMC.MAVLink_heartbeat_message(
        type=ASMC.MAV_TYPE_QUADROTOR, autopilot=ASMC.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode=0, custom_mode=0,
        system_status=ASMC.MAV_STATE_STANDBY, mavlink_version=3,
    )
    stream += hb.pack(tx)
    gcs = common.MAVLink(file=None, srcSystem=255, srcComponent=190)
    gcs.robust_parsing = True
    got = gcs.parse_buffer(stream) or []
    types = [m.get_type() for m in got]
    assert types[-1] == "HEARTBEAT"
    assert all(t.startswith("UNKNOWN_") or t == "BAD_DATA" for t in types[:-1]), types
    assert {f"UNKNOWN_{i}" for i in OUR_IDS.values()} <= set(types)


def test_mavlink_connection_udp_pair_speaks_our_dialect():
    rx = mavlink_defs.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    tx = None
    try:
        port = rx.port.getsockname()[1]
        tx = mavlink_defs.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        assert tx.WIRE_PROTOCOL_VERSION == "2.0"
        status = _sample_messages(tx.mav)[0]
        got = None
        deadline = time.monotonic() + 3.0
        while got is None and time.monotonic() < deadline:
            tx.mav.send(status)
            got = rx.recv_match(type="ASMC_STATUS", blocking=True, timeout=0.2)
        assert got is not None, "ASMC_STATUS not received over UDP"
        assert got.controller_id == ASMC.ASMC_CONTROLLER_ASMC_THESIS
        assert list(got.pos_ref_ned) == [1.0, 2.0, -2.5]
        with pytest.raises(TypeError, match="dialect"):
            mavlink_defs.mavlink_connection("udpin:127.0.0.1:0", dialect="common")
    finally:
        if tx is not None:
            tx.close()
        rx.close()


def test_check_tolerates_other_pymavlink_templates_but_not_other_definitions(tmp_path):
    committed = generate.DEFAULT_OUT.read_text(encoding="utf-8")
    header, body = committed.split("\n", 1)
    assert header.startswith(generate.HEADER_PREFIX)
    # Same definitions, text as if produced by another pymavlink's templates.
    other = tmp_path / "asmc.py"
    other.write_text(f"{generate.HEADER_PREFIX}0.0.1\n# template comment\n{body}", encoding="utf-8")
    ok, why = generate.check(generate.DEFAULT_XML, other)
    assert ok and "0.0.1" in why
    # Changed definition of one of our messages: stale even across versions.
    xml = tmp_path / "asmc.xml"
    xml.write_text(
        generate.DEFAULT_XML.read_text(encoding="utf-8").replace('name="p99_us"', 'name="p95_us"'),
        encoding="utf-8",
    )
    ok, why = generate.check(xml, other)
    assert not ok and "stale" in why
    # Same version recorded: any text difference is stale.
    (tmp_path / "v").mkdir()
    same_version = tmp_path / "v" / "asmc.py"
    same_version.write_text(f"{header}\n# template comment\n{body}", encoding="utf-8")
    assert not generate.check(generate.DEFAULT_XML, same_version)[0]
