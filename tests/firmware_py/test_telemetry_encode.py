"""A diverged estimate (non-finite, or beyond what an int32 MAVLink field holds) never stops the
firmware: the GLOBAL_POSITION_INT / GPS_RAW_INT builders skip the message, and a message whose
fields cannot be encoded anyway is dropped and counted by the links (``tx_encode_errors``)."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest

import mavlink_defs
from firmware_py.hal import MemoryLink
from firmware_py.hal.sitl import MavLink
from firmware_py.lib.geo import LocalFrame
from firmware_py.modules import telemetry as tm
from firmware_py.topics import VehicleState
from sitl.__main__ import free_udp_port
from sitl.plant_proc import ADAMA_HOME

D = mavlink_defs.load_dialect()


def _vehicle(pos_ned_m, vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rad=0.3):
    st = VehicleState(time_s=1.0, pos_ned_m=pos_ned_m, vel_ned_m_s=vel_ned_m_s, euler_rad=(0.0, 0.0, yaw_rad),
                      euler_rate_rad_s=(0.0, 0.0, 0.0), rates_body_rad_s=(0.0, 0.0, 0.0),
                      accel_ned_m_s2=(0.0, 0.0, 0.0), rotor_gyro_rad_s=0.0)
    return SimpleNamespace(state=st, frame=LocalFrame(*ADAMA_HOME),
                           mav=D.MAVLink(None, srcSystem=1, srcComponent=1))


@pytest.mark.parametrize("name", ["GLOBAL_POSITION_INT", "GPS_RAW_INT"])
@pytest.mark.parametrize("pos", [(-4.6e23, -3.6e23, 5.0e22), (math.nan, 0.0, 0.0), (0.0, math.inf, 0.0),
                                 (0.0, 0.0, -3.0e6)])  # the last: relative altitude 3e9 mm > int32
def test_diverged_estimate_skips_the_global_messages(name, pos):
    assert tm.build(name, _vehicle(pos), 1.0) is None


@pytest.mark.parametrize("name", ["GLOBAL_POSITION_INT", "GPS_RAW_INT"])
def test_sane_estimate_builds_the_global_messages(name):
    v = _vehicle((1.0, -2.0, -3.0), vel_ned_m_s=(math.nan, 1.0, math.inf), yaw_rad=math.nan)
    m = tm.build(name, v, 1.0)
    assert m is not None
    (back,) = D.MAVLink(None).parse_buffer(m.pack(v.mav))
    assert back.get_type() == name and abs(back.lat * 1e-7 - v.frame.to_global(1.0, -2.0, -3.0)[0]) < 1e-7
    if name == "GLOBAL_POSITION_INT":
        assert back.relative_alt == 3000 and back.hdg == 65535 and back.vx == 0  # unknown heading, NaN speed


def _unencodable(mav):
    return mav.global_position_int_encode(0, 1 << 40, 0, 0, 0, 0, 0, 0, 0)  # lat beyond int32


def test_memory_link_drops_and_counts_an_unencodable_message():
    a, b = MemoryLink.pair(lambda: D.MAVLink(None, srcSystem=1, srcComponent=1),
                           lambda: D.MAVLink(None, srcSystem=255, srcComponent=190))
    a.send(_unencodable(a.mav))
    a.send(a.mav.heartbeat_encode(2, 3, 0, 0, 4))
    assert a.tx_encode_errors == 1
    assert [m.get_type() for m in b.recv_pending()] == ["HEARTBEAT"]


def test_mavlink_link_drops_and_counts_an_unencodable_message():
    port = free_udp_port()
    rx = MavLink(f"udpin:127.0.0.1:{port}", link_id=1, source_system=255)
    tx = MavLink(f"udpout:127.0.0.1:{port}", link_id=0, source_system=1)
    try:
        tx.send(_unencodable(tx.conn.mav))
        tx.send(tx.conn.mav.heartbeat_encode(2, 3, 0, 0, 4))
        assert tx.tx_encode_errors == 1 and tx.tx_count == 1
        got = []
        for _ in range(50):
            got += rx.recv_pending()
            if got:
                break
            time.sleep(0.02)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
    finally:
        tx.close()
        rx.close()
