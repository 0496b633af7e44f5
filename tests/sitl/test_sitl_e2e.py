"""End to end against the real processes: ``python -m sitl`` with pymavlink ground stations.

Every test talks to the SITL exactly as a user's ground station would: ``python -m sitl
--speedup max --out udpout:127.0.0.1:P1 --out udpout:127.0.0.1:P2 --state-dir DIR`` is started
as a subprocess (free ports on 127.0.0.1; the suite's one launcher,
tests/support/sitl_process.py), GCS A (sysid 255/190) listens on P1 and GCS B
(sysid 250/190) on P2, both with real pymavlink sockets and the project dialect. The SITL is
stopped by SIGTERM in the fixture finalizer; the finalizer asserts exit code 0 and that the
firmware and plant processes (pids from the first stdout line) are gone.

What is checked
---------------
- A mission (home item 0, takeoff to 5 m, three waypoints 25 m apart, land) flown in AUTO: at
  each MISSION_ITEM_REACHED the vehicle's own LOCAL_POSITION_NED and GLOBAL_POSITION_INT are
  within the item's acceptance radius of the waypoint, then EXTENDED_SYS_STATE says ON_GROUND
  and HEARTBEAT says disarmed; simulated time (``time_boot_ms``) ran faster than the wall clock.
  The position streams are set to 100 Hz with SET_MESSAGE_INTERVAL: the telemetry task runs at
  50 Hz on the same scheduler ticks as the mission task and after it, so a 10 ms interval makes
  the first LOCAL_POSITION_NED after a MISSION_ITEM_REACHED the state the executor judged.
- Mission protocol: NO_SPACE, an out-of-sequence item re-requested without an error ACK (the
  upload still ends ACCEPTED),
  INVALID_PARAM5_X / 6_Y / 7, UNSUPPORTED_FRAME, UNSUPPORTED, a second concurrent uploader
  DENIED, the previous mission intact (downloaded item by item) after every failed upload, and
  a stop/start of ``python -m sitl`` on the same ``--state-dir`` keeping the mission and its id.
  The id is read from the state file: MISSION_ACK.opaque_id does not exist in pymavlink
  2.4.50's common.xml that the dialect includes, so it is not on the wire.
- Parameters: PARAM_REQUEST_LIST yields every index 0..count-1 exactly once with one count;
  PARAM_SET round trip; a rejected set (out of range) is answered with the old value.
- Commands: unknown COMMAND_LONG and COMMAND_INT -> UNSUPPORTED; COMMAND_INT variants of set
  mode and of REQUEST_MESSAGE; NaN in unused params accepted (MAVSDK style).
GCS-heartbeat loss -> RTL is covered in-process by tests/firmware_py/test_vehicle.py (both clocks) and not
repeated here.

Speeds: the tests set MIS_SPEED_M_S 5, MIS_ACC_M_S2 2.5, MIS_VZ_M_S 2, LAND_SPEED 1 by PARAM_SET
before flying, so a flight takes ~40 s of simulated time.
"""

from __future__ import annotations

import json
import math
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from sitl_process import SitlProcess

import mavlink_defs
from firmware_py.lib.geo import LocalFrame
from sitl.plant_proc import ADAMA_HOME

pytestmark = pytest.mark.slow  # starts processes / flies whole missions (make test-fast skips it)

ROOT = Path(__file__).resolve().parents[2]
D = mavlink_defs.load_dialect()
HOME = ADAMA_HOME
FRAME = LocalFrame(*HOME)
FAST_PARAMS = {"MIS_SPEED_M_S": 5.0, "MIS_ACC_M_S2": 2.5, "MIS_VZ_M_S": 2.0, "LAND_SPEED": 1.0}
EARTH_R_M = 6_371_000.0

# MAV_FRAME / MAV_CMD numbers used below
F_GLOBAL, F_MISSION, F_REL, F_LOCAL_ENU = 0, 2, 3, 4
WAYPOINT, LAND, TAKEOFF = 16, 21, 22


# ------------------------------------------------------------------------------ processes
class Gcs:
    """A pymavlink ground station on ``udpin:127.0.0.1:PORT``; keeps every message it received."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190) -> None:
        self.sysid, self.compid = sysid, compid
        self.conn = mavlink_defs.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                                    source_component=compid)
        # a large receive buffer: at max speedup the vehicle streams hundreds of datagrams per wall
        # second and a busy test process must not lose them (the kernel caps it at rmem_max)
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.mav = self.conn.mav
        self.msgs: list = []
        self.heartbeats = True
        self._hb_wall = 0.0

    def pump(self, timeout_s: float = 0.02) -> None:
        now = time.monotonic()
        if self.heartbeats and now - self._hb_wall >= 0.5:
            self._hb_wall = now
            self.mav.heartbeat_send(D.MAV_TYPE_GCS, D.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        # pymavlink's recv_match(blocking=True, timeout=0) returns None even with data queued
        m = self.conn.recv_match(blocking=False)
        if m is None and timeout_s > 0.0:
            m = self.conn.recv_match(blocking=True, timeout=timeout_s)
        while m is not None:
            if m.get_type() != "BAD_DATA":
                self.msgs.append(m)
            m = self.conn.recv_match(blocking=False)

    def drain(self) -> int:
        """Read what is queued; returns the index of the next message to come."""
        self.pump(0.0)
        return len(self.msgs)

    def wait(self, pred, timeout_s: float, what: str, since: int | None = None):
        i = len(self.msgs) if since is None else since
        end = time.monotonic() + timeout_s
        while True:
            while i < len(self.msgs):
                m = self.msgs[i]
                i += 1
                if pred(m):
                    return m
            if time.monotonic() > end:
                texts = [m.text for m in self.msgs[-400:] if m.get_type() == "STATUSTEXT"]
                raise AssertionError(f"GCS {self.sysid}: no {what} within {timeout_s} s (texts {texts[-6:]})")
            self.pump()

    def for_me(self, m) -> bool:
        return (m.target_system, m.target_component) == (self.sysid, self.compid)

    def command(self, cmd: int, *p: float, use_int: bool = False, frame: int = 0, x: int = 0, y: int = 0,
                z: float = 0.0, timeout_s: float = 3.0):
        """COMMAND_LONG (or COMMAND_INT) with retries; returns its COMMAND_ACK, checked addressed to us."""
        params = [*p, *([0.0] * (7 - len(p)))]
        for confirmation in range(3):
            since = self.drain()
            if use_int:
                self.mav.command_int_send(1, 1, frame, cmd, 0, 0, *params[:4], x, y, z)
            else:
                self.mav.command_long_send(1, 1, cmd, confirmation, *params)
            try:
                ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                                timeout_s / 3, f"COMMAND_ACK({cmd})", since)
            except AssertionError:
                continue
            assert self.for_me(ack), f"COMMAND_ACK addressed to {ack.target_system}/{ack.target_component}"
            return ack
        raise AssertionError(f"command {cmd} not acknowledged")

    def set_param(self, name: str, value: float):
        since = self.drain()
        self.mav.param_set_send(1, 1, name.encode(), value, D.MAV_PARAM_TYPE_REAL32)
        return self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3.0,
                         f"PARAM_VALUE {name}", since)

    def close(self) -> None:
        self.conn.close()


# ------------------------------------------------------------------------------ missions
@dataclass(frozen=True)
class Item:
    """One MISSION_ITEM_INT's content (x, y: degE7 in global frames)."""

    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0

    def send(self, gcs: Gcs, seq: int) -> None:
        gcs.mav.mission_item_int_send(1, 1, seq, self.frame, self.command, 0, 1, self.param1, self.param2,
                                      self.param3, self.param4, self.x, self.y, self.z, 0)


def e7(north_m: float, east_m: float) -> tuple[int, int]:
    lat, lon, _ = FRAME.to_global(north_m, east_m, 0.0)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def waypoint(north_m: float, east_m: float, alt_m: float, *, radius_m: float, hold_s: float = 0.0) -> Item:
    x, y = e7(north_m, east_m)
    return Item(F_REL, WAYPOINT, param1=hold_s, param2=radius_m, x=x, y=y, z=alt_m)


def home_item() -> Item:
    x, y = e7(0.0, 0.0)
    return Item(F_GLOBAL, WAYPOINT, x=x, y=y, z=HOME[2])


def upload(gcs: Gcs, items: list[Item], *, timeout_s: float = 10.0) -> int:
    """Plain MISSION_COUNT / REQUEST_INT / ITEM_INT upload; returns the final MISSION_ACK type."""
    since = gcs.drain()
    gcs.mav.mission_count_send(1, 1, len(items), 0)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = gcs.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK") and gcs.for_me(m),
                     end - time.monotonic(), "mission request/ack", since)
        since = len(gcs.msgs)
        if m.get_type() == "MISSION_ACK":
            return m.type
        items[m.seq].send(gcs, m.seq)
    raise AssertionError("upload did not finish")


def download(gcs: Gcs) -> list[Item]:
    since = gcs.drain()
    gcs.mav.mission_request_list_send(1, 1, 0)
    cnt = gcs.wait(lambda m: m.get_type() == "MISSION_COUNT" and gcs.for_me(m), 3.0, "MISSION_COUNT", since)
    out = []
    for seq in range(cnt.count):
        since = gcs.drain()
        gcs.mav.mission_request_int_send(1, 1, seq, 0)
        it = gcs.wait(lambda m, n=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == n and gcs.for_me(m),
                      3.0, f"MISSION_ITEM_INT {seq}", since)
        out.append(Item(it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z))
    gcs.mav.mission_ack_send(1, 1, 0, 0)
    return out


def flight_mission() -> list[Item]:
    return [home_item(), Item(F_REL, TAKEOFF, z=5.0),
            waypoint(25.0, 0.0, 5.0, radius_m=1.0, hold_s=0.5),
            waypoint(25.0, 25.0, 5.0, radius_m=0.8),
            waypoint(0.0, 25.0, 5.0, radius_m=0.6),
            Item(F_REL, LAND)]


def ground_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Equirectangular distance on a sphere (independent of firmware_py.lib.geo; < 1 mm error at 50 m)."""
    la = math.radians((lat1_deg + lat2_deg) / 2.0)
    dn = math.radians(lat2_deg - lat1_deg) * EARTH_R_M
    de = math.radians(lon2_deg - lon1_deg) * EARTH_R_M * math.cos(la)
    return math.hypot(dn, de)


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    s = SitlProcess(tmp, n_links=2)
    a = Gcs(s.ports[0])
    b = Gcs(s.ports[1], sysid=250)
    try:
        for g in (a, b):  # a udpin socket can answer only once the vehicle has sent to it
            g.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 20.0, "HEARTBEAT")
        yield s, a, b
    finally:
        a.close()
        b.close()
        rc, _, err = s.stop()
        assert rc == 0, err


# ------------------------------------------------------------------------------ flight
def test_mission_flown_end_to_end(sitl):
    s, gcs, _ = sitl
    for name, value in FAST_PARAMS.items():
        assert gcs.set_param(name, value).param_value == pytest.approx(value)
    for mid in (D.MAVLINK_MSG_ID_LOCAL_POSITION_NED, D.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        assert gcs.command(D.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 10_000).result == D.MAV_RESULT_ACCEPTED
    items = flight_mission()
    assert upload(gcs, items) == D.MAV_MISSION_ACCEPTED
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 3.0, "HEARTBEAT")
    assert (hb.type, hb.autopilot) == (D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_ARDUPILOTMEGA)
    start = gcs.drain()
    assert gcs.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == D.MAV_RESULT_ACCEPTED
    wall0 = time.monotonic()
    assert gcs.command(D.MAV_CMD_DO_SET_MODE, D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3).result == 0  # AUTO
    gcs.wait(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 5, 90.0, "land reached", start)
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
             and not m.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED, 5.0, "disarmed HEARTBEAT")
    wall_s = time.monotonic() - wall0
    ext = gcs.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE", 5.0, "EXTENDED_SYS_STATE")
    assert ext.landed_state == D.MAV_LANDED_STATE_ON_GROUND
    # the landing is judged, reported and disarmed in one tick whose telemetry follows those
    # messages: read on until a position stamped after the last MISSION_ITEM_REACHED has arrived
    i_land = max(k for k in range(start, len(gcs.msgs)) if gcs.msgs[k].get_type() == "MISSION_ITEM_REACHED")
    gcs.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 5.0, "position after landing", i_land)
    gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0, "position after landing", i_land)
    flight = gcs.msgs[start:]
    assert any(m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == D.MAV_LANDED_STATE_IN_AIR
               for m in flight)

    reached: dict[int, tuple] = {}
    for k, m in enumerate(flight):
        if m.get_type() != "MISSION_ITEM_REACHED":
            continue
        prev = next(x for x in reversed(flight[:k]) if x.get_type() == "LOCAL_POSITION_NED")
        lpos = next((x for x in flight[k:] if x.get_type() == "LOCAL_POSITION_NED"), None)
        gpos = next((x for x in flight[k:] if x.get_type() == "GLOBAL_POSITION_INT"), None)
        assert lpos is not None and gpos is not None, f"no position after MISSION_ITEM_REACHED {m.seq}"
        # consecutive 50 Hz samples (none lost): lpos is the state of the tick that judged the item
        assert lpos.time_boot_ms - prev.time_boot_ms <= 21 and gpos.time_boot_ms == lpos.time_boot_ms
        reached.setdefault(m.seq, (lpos, gpos))
    assert sorted(reached) == [1, 2, 3, 4, 5]
    for seq in (2, 3, 4):
        it = items[seq]
        lpos, gpos = reached[seq]
        target = FRAME.to_ned(it.x / 1e7, it.y / 1e7, HOME[2] + it.z)
        d_local = math.dist((lpos.x, lpos.y, lpos.z), target)
        d_global = math.hypot(ground_distance_m(gpos.lat / 1e7, gpos.lon / 1e7, it.x / 1e7, it.y / 1e7),
                              gpos.relative_alt / 1000.0 - it.z)
        print(f"waypoint {seq}: reached {d_local:.3f} m (local), {d_global:.3f} m (global) from target, "
              f"radius {it.param2} m")
        assert d_local <= it.param2 and d_global <= it.param2 + 0.02  # GLOBAL_POSITION_INT: 1e-7 deg, mm
    lpos, _ = reached[1]
    assert abs(-lpos.z - 5.0) <= 0.5  # takeoff: MIS_ACC_RAD_M (default 0.5 m) vertically
    lpos, gpos = reached[5]
    assert abs(lpos.z) < 0.1 and math.hypot(lpos.x, lpos.y - 25.0) < 1.0 and abs(gpos.relative_alt) < 100
    # lockstep faster than real time: simulated time from the vehicle's own stamps
    t_ms = [m.time_boot_ms for m in flight if m.get_type() == "LOCAL_POSITION_NED"]
    sim_s = (t_ms[-1] - t_ms[0]) / 1000.0
    print(f"flight: {sim_s:.1f} s simulated in {wall_s:.1f} s wall = {sim_s / wall_s:.1f}x real time")
    assert sim_s > 20.0 and sim_s / wall_s > 1.5
    cur = [m for m in flight if m.get_type() == "MISSION_CURRENT"]
    assert cur[-1].seq == 5 and cur[-1].mission_state == D.MISSION_STATE_COMPLETE


# ------------------------------------------------------------------------------ mission protocol
def _expect_mission(gcs: Gcs, items: list[Item]) -> None:
    got = download(gcs)
    assert len(got) == len(items)
    for a, b in zip(got, items):
        assert (a.frame, a.command, a.x, a.y) == (b.frame, b.command, b.x, b.y)
        assert a.z == pytest.approx(b.z) and a.param2 == pytest.approx(b.param2)


def test_mission_error_codes_keep_the_old_mission(sitl):
    _, gcs, _ = sitl
    good = [Item(F_REL, TAKEOFF, z=3.0), waypoint(10.0, 0.0, 3.0, radius_m=0.7), Item(F_REL, LAND)]
    assert upload(gcs, good) == D.MAV_MISSION_ACCEPTED
    since = gcs.drain()
    gcs.mav.mission_count_send(1, 1, 60_000, 0)
    ack = gcs.wait(lambda m: m.get_type() == "MISSION_ACK" and gcs.for_me(m), 3.0, "MISSION_ACK", since)
    assert ack.type == D.MAV_MISSION_NO_SPACE
    x, y = e7(5.0, 5.0)
    bad = {
        D.MAV_MISSION_INVALID_PARAM5_X: Item(F_REL, WAYPOINT, x=910_000_000, y=y, z=3.0),
        D.MAV_MISSION_INVALID_PARAM6_Y: Item(F_REL, WAYPOINT, x=x, y=1_810_000_000, z=3.0),
        D.MAV_MISSION_INVALID_PARAM7: Item(F_REL, WAYPOINT, x=x, y=y, z=math.nan),
        D.MAV_MISSION_UNSUPPORTED_FRAME: Item(F_LOCAL_ENU, WAYPOINT, x=x, y=y, z=3.0),
        D.MAV_MISSION_UNSUPPORTED: Item(F_REL, 31_000, x=x, y=y, z=3.0),
        D.MAV_MISSION_INVALID_PARAM1: Item(F_REL, WAYPOINT, param1=math.nan, x=x, y=y, z=3.0),
    }
    for code, item in bad.items():
        result = upload(gcs, [Item(F_REL, TAKEOFF, z=3.0), item, Item(F_REL, LAND)])
        assert result == code, f"expected MAV_MISSION_RESULT {code}, got {result}"
    _expect_mission(gcs, good)


def test_out_of_sequence_item_is_re_requested_not_an_error(sitl):
    _, gcs, _ = sitl
    items = [Item(F_REL, TAKEOFF, z=4.0), waypoint(0.0, 12.0, 4.0, radius_m=0.9), Item(F_REL, LAND)]
    since = gcs.drain()
    gcs.mav.mission_count_send(1, 1, len(items), 0)
    req = gcs.wait(lambda m: m.get_type() == "MISSION_REQUEST_INT" and gcs.for_me(m), 3.0, "request 0", since)
    assert req.seq == 0
    time.sleep(0.1)  # past the vehicle's duplicate guard (2 x round trip, >= 20 ms)
    since = gcs.drain()
    items[1].send(gcs, 1)  # out of order: dropped, item 0 re-requested, and no error ACK (the spec)
    again = gcs.wait(lambda m: m.get_type() == "MISSION_REQUEST_INT" and gcs.for_me(m), 3.0, "re-request",
                     since)
    assert again.seq == 0
    assert not [m for m in gcs.msgs[since:] if m.get_type() == "MISSION_ACK" and gcs.for_me(m)]
    # carry on correctly: the upload completes
    items[0].send(gcs, 0)
    since2 = len(gcs.msgs)
    while True:
        m = gcs.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK") and gcs.for_me(m), 3.0,
                     "request/ack", since2)
        since2 = len(gcs.msgs)
        if m.get_type() == "MISSION_ACK":
            break
        items[m.seq].send(gcs, m.seq)
    assert m.type == D.MAV_MISSION_ACCEPTED
    _expect_mission(gcs, items)


def test_second_uploader_denied(sitl):
    _, a, b = sitl
    old = download(a)
    new = [Item(F_REL, TAKEOFF, z=2.0), waypoint(3.0, 3.0, 2.0, radius_m=0.5), Item(F_REL, LAND)]
    since_a = a.drain()
    a.mav.mission_count_send(1, 1, len(new), 0)
    req = a.wait(lambda m: m.get_type() == "MISSION_REQUEST_INT" and a.for_me(m), 3.0, "request 0", since_a)
    assert req.seq == 0
    since_b = b.drain()
    b.mav.mission_count_send(1, 1, 2, 0)
    ack_b = b.wait(lambda m: m.get_type() == "MISSION_ACK" and b.for_me(m), 3.0, "MISSION_ACK for B", since_b)
    assert ack_b.type == D.MAV_MISSION_DENIED
    # B's try did not disturb A's upload, and the old mission is still served meanwhile
    assert [i.command for i in download(b)] == [i.command for i in old]
    since_a = a.drain()
    for seq in range(len(new)):
        if seq:
            r = a.wait(lambda m, n=seq: m.get_type() == "MISSION_REQUEST_INT" and a.for_me(m) and m.seq == n,
                       3.0, f"request {seq}", since_a)
            since_a = a.msgs.index(r) + 1
        new[seq].send(a, seq)
    ack = a.wait(lambda m: m.get_type() == "MISSION_ACK" and a.for_me(m), 3.0, "final ACK", since_a)
    assert ack.type == D.MAV_MISSION_ACCEPTED
    _expect_mission(b, new)


# ------------------------------------------------------------------------------ parameters
def test_parameter_list_and_set(sitl):
    _, gcs, _ = sitl
    since = gcs.drain()
    gcs.mav.param_request_list_send(1, 1)
    first = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE", 3.0, "PARAM_VALUE", since)
    count = first.param_count
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        got = {m.param_index: m for m in gcs.msgs[since:] if m.get_type() == "PARAM_VALUE"}
        if len(got) == count:
            break
        gcs.pump()
    vals = [m for m in gcs.msgs[since:] if m.get_type() == "PARAM_VALUE"]
    assert sorted({m.param_index for m in vals}) == list(range(count)) and count >= 30
    assert {m.param_count for m in vals} == {count}
    names = {m.param_index: m.param_id for m in vals}
    assert len(set(names.values())) == count and "MIS_SPEED_M_S" in names.values()
    # set round trip, then read back by name and by index
    idx = next(i for i, n in names.items() if n == "RTL_ALT")
    assert gcs.set_param("RTL_ALT", 7.5).param_value == pytest.approx(7.5)
    since = gcs.drain()
    gcs.mav.param_request_read_send(1, 1, b"", idx)
    pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == idx, 3.0, "read by index",
                  since)
    assert pv.param_id == "RTL_ALT" and pv.param_value == pytest.approx(7.5)
    # rejected (above max 120 m): answered with the old value, and a STATUSTEXT says why
    since = gcs.drain()
    rej = gcs.set_param("RTL_ALT", 500.0)
    assert rej.param_value == pytest.approx(7.5)
    gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "rejected" in m.text, 2.0, "rejection text", since)
    assert gcs.set_param("RTL_ALT", 10.0).param_value == pytest.approx(10.0)


# ------------------------------------------------------------------------------ commands
def test_commands_unknown_int_and_nan(sitl):
    _, gcs, _ = sitl
    nan = math.nan
    assert gcs.command(31_999, 1, 2).result == D.MAV_RESULT_UNSUPPORTED
    assert gcs.command(31_999, use_int=True).result == D.MAV_RESULT_UNSUPPORTED
    # COMMAND_INT variants: REQUEST_MESSAGE (answered by the message itself) and set mode
    since = gcs.drain()
    ack = gcs.command(D.MAV_CMD_REQUEST_MESSAGE, D.MAVLINK_MSG_ID_AUTOPILOT_VERSION, use_int=True)
    assert ack.result == D.MAV_RESULT_ACCEPTED
    av = gcs.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 3.0, "AUTOPILOT_VERSION", since)
    assert av.capabilities & D.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert av.capabilities & D.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    assert gcs.command(D.MAV_CMD_DO_SET_MODE, 1, 5, use_int=True).result == D.MAV_RESULT_ACCEPTED  # LOITER
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.custom_mode == 5, 3.0,
             "LOITER heartbeat")
    # MAVSDK style: every unused param NaN
    assert gcs.command(D.MAV_CMD_DO_SET_MODE, 129, 4, nan, nan, nan, nan, nan).result == 0  # GUIDED
    since = gcs.drain()
    assert gcs.command(D.MAV_CMD_GET_HOME_POSITION, nan, nan, nan, nan, nan, nan, nan).result == 0
    home = gcs.wait(lambda m: m.get_type() == "HOME_POSITION", 3.0, "HOME_POSITION", since)
    assert (home.latitude, home.longitude) == e7(0.0, 0.0)
    assert gcs.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1, nan, nan, nan, nan, nan, nan).result == 0
    assert gcs.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 0, nan, nan, nan, nan, nan, nan).result == 0
    # unknown mode: DENIED
    assert gcs.command(D.MAV_CMD_DO_SET_MODE, 1, 77).result == D.MAV_RESULT_DENIED


# ------------------------------------------------------------------------------ restart
def test_restart_keeps_mission_and_id(tmp_path):
    """Stop and start ``python -m sitl`` on one --state-dir: same mission, same id; a new plan, new id."""
    state = tmp_path / "state"
    items = [home_item(), Item(F_REL, TAKEOFF, z=6.0), waypoint(-8.0, 4.0, 6.0, radius_m=0.4),
             Item(F_REL, LAND)]
    changed = [*items[:2], waypoint(-8.0, 5.0, 6.0, radius_m=0.4), items[3]]
    ids = []
    for run in range(2):
        s = SitlProcess(tmp_path / f"run{run}", state_dir=state)
        gcs = Gcs(s.ports[0])
        try:
            gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 20.0, "HEARTBEAT")
            if run == 0:
                assert upload(gcs, items) == D.MAV_MISSION_ACCEPTED
                ids.append(_stored_id(state))
            else:
                _expect_mission(gcs, items)  # served from the restarted firmware's storage
                cur = gcs.wait(lambda m: m.get_type() == "MISSION_CURRENT", 5.0, "MISSION_CURRENT")
                assert cur.total == len(items)
                ids.append(_loaded_id(download(gcs)))  # the id the firmware recomputes from what it loaded
                assert upload(gcs, changed) == D.MAV_MISSION_ACCEPTED
                ids.append(_stored_id(state))
        finally:
            gcs.close()
            rc, _, err = s.stop()
            assert rc == 0, err
    assert ids[0] == ids[1] != 0 and ids[2] not in (0, ids[0])


def _stored_id(state: Path) -> int:
    return int(json.loads((state / "mission.json").read_text())["mission_id"])


def _loaded_id(items: list[Item]) -> int:
    from firmware_py.modules.mission_protocol import StoredItem, mission_crc

    return mission_crc(tuple(StoredItem(seq=k, frame=i.frame, command=i.command, current=0, autocontinue=1,
                                        param1=i.param1, param2=i.param2, param3=i.param3, param4=i.param4,
                                        x=i.x, y=i.y, z=i.z) for k, i in enumerate(items)))
