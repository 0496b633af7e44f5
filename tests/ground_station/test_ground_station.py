"""Ground station tests that need no SITL: tlog, log/kill, replay timing, serial upload over a pty,
CLI bad input, report on a synthetic log made of real encoded messages.

The "vehicle" in these tests is the firmware's real mission and parameter services
(firmware_py.modules.mission_protocol.MissionServer, firmware_py.params.ParamProtocol) behind a real
transport (UDP socket via mavutil, or a pty pair), plus an ArduPilot-identity HEARTBEAT.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest

import mavlink_defs
from firmware_py.lib.trajectory import MinJerkTrajectory, min_duration_s
from firmware_py.modules.mission_protocol import MissionServer
from firmware_py.params import ParamProtocol, ParamStore
from firmware_py.params.table import TABLE
from ground_station import cli
from ground_station.geo import geo_from_ne, ne_from_geo
from ground_station.missionfile import read_plan, read_wpl, with_home
from ground_station.report import read_log
from ground_station.tlog import TlogWriter, read_tlog

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "ground_station" / "missions"
PY = sys.executable
DIALECT = mavlink_defs.load_dialect()


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def encoder(sysid: int = 1, compid: int = 1):
    return DIALECT.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def vehicle_heartbeat(mav, *, custom_mode: int = 5, armed: bool = False):
    base = 1 | (128 if armed else 0)  # CUSTOM_MODE_ENABLED | SAFETY_ARMED
    return mav.heartbeat_encode(2, 3, base, custom_mode, 4)  # QUADROTOR, ARDUPILOTMEGA, ACTIVE


# --------------------------------------------------------------------------- a vehicle's services
class Services:
    """HEARTBEAT + MissionServer + ParamProtocol; `send` puts one packed message on the wire."""

    def __init__(self, tmp_path: Path, send) -> None:
        self.mav = DIALECT.MAVLink(_Sink(send), srcSystem=1, srcComponent=1)
        self.missions = MissionServer(self.mav, storage_path=tmp_path / "mission.json")
        self.params = ParamProtocol(ParamStore(TABLE), self.mav, stream_burst=None)
        self.received: list[str] = []
        self._next_hb = 0.0

    def step(self, msg, now: float) -> None:
        out = []
        if msg is not None and msg.get_type() != "BAD_DATA":
            self.received.append(msg.get_type())
            out += self.missions.handle(msg, now)
            out += self.params.handle(msg)
        out += self.missions.poll(now)
        out += self.params.poll(now)
        if now >= self._next_hb:
            out.append(vehicle_heartbeat(self.mav))
            self._next_hb = now + 0.5
        for m in out:
            self.mav.send(m)


class _Sink:
    def __init__(self, send) -> None:
        self._send = send

    def write(self, buf: bytes) -> None:
        self._send(buf)


class UdpVehicle:
    """Services behind a real UDP socket sending to the ground station's udpin port."""

    def __init__(self, tmp_path: Path) -> None:
        self.gcs_port = free_udp_port()
        self.conn = mavlink_defs.mavlink_connection(
            f"udpout:127.0.0.1:{self.gcs_port}", source_system=1, source_component=1
        )
        self.svc = Services(tmp_path, self.conn.write)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.02)
            except OSError:  # ECONNREFUSED while the GCS port is closed
                m = None
            try:
                self.svc.step(m, time.monotonic())
            except OSError:
                pass

    @property
    def connect(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        self.conn.close()


@pytest.fixture
def udp_vehicle(tmp_path: Path):
    v = UdpVehicle(tmp_path)
    yield v
    v.close()


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# --------------------------------------------------------------------------- tlog
def test_tlog_round_trip_and_pymavlink_reads_it(tmp_path: Path) -> None:
    from pymavlink import mavutil

    mav = encoder()
    t0 = 1_700_000_000_000_000
    msgs = [
        vehicle_heartbeat(mav),
        mav.attitude_encode(1234, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0),
        mav.global_position_int_encode(1300, 85400000, 392700000, 1713000, 1000, 0, 0, 0, 0),
        mav.asmc_status_encode(
            1400000,
            0.1,
            0.2,
            0.3,
            0.4,
            0.5,
            0.6,
            [1, 2, 3],
            [4, 5, 6],
            0.5,
            4.9,
            [0.01, 0.01, 0.02],
            [1.0, 2.0, -3.0],
            [0, 0, 0],
            [0, 0, 0],
            3,
            0,
        ),
        mav.statustext_encode(6, b"hello"),
    ]
    path = tmp_path / "rt.tlog"
    with TlogWriter(path) as w:
        for i, m in enumerate(msgs):
            w.write(m.pack(mav), t_us=t0 + i * 100_000)
    recs = list(read_tlog(path))
    assert [r.packet for r in recs] == [m.get_msgbuf() for m in msgs]
    assert [r.t_us for r in recs] == [t0 + i * 100_000 for i in range(len(msgs))]

    # plain pymavlink (its default dialect: our ASMC_STATUS is unknown to it and skipped)
    conn = mavutil.mavlink_connection(str(path))
    seen = []
    while (m := conn.recv_match()) is not None:
        seen.append((m.get_type(), round(m._timestamp, 3)))
    conn.close()
    assert ("HEARTBEAT", round(t0 * 1e-6, 3)) in seen
    assert ("ATTITUDE", round(t0 * 1e-6 + 0.1, 3)) in seen
    assert ("STATUSTEXT", round(t0 * 1e-6 + 0.4, 3)) in seen

    # our dialect decodes everything, in order
    conn = mavlink_defs.mavlink_connection(str(path))
    types = []
    while (m := conn.recv_match()) is not None:
        types.append(m.get_type())
    conn.close()
    assert types == ["HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "ASMC_STATUS", "STATUSTEXT"]


def test_tlog_flushes_within_a_second_and_torn_record_ends_cleanly(tmp_path: Path) -> None:
    mav = encoder()
    path = tmp_path / "flush.tlog"
    w = TlogWriter(path)
    try:
        for _ in range(20):
            w.write(vehicle_heartbeat(mav).pack(mav))
        time.sleep(1.0)
        assert len(list(read_tlog(path))) == 20  # on disk while the writer is still open
    finally:
        w.close()
    with open(path, "ab") as f:  # a torn final record, as a killed writer may leave
        f.write(struct.pack(">Q", 1) + vehicle_heartbeat(mav).pack(mav)[:5])
    assert len(list(read_tlog(path))) == 20


def _msgid(packet: bytes) -> int:
    if packet[0] == 0xFD:  # MAVLink 2: 24-bit id in bytes 7..9
        return packet[7] | packet[8] << 8 | packet[9] << 16
    return packet[5]


def test_log_killed_with_sigkill_leaves_a_log_pymavlink_reads(tmp_path: Path) -> None:
    from pymavlink import mavutil

    port = free_udp_port()
    out = tmp_path / "killed.tlog"
    proc = subprocess.Popen(
        [PY, "-m", "ground_station", "log", str(out), "--connect", f"udpin:127.0.0.1:{port}", "-q"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    sender = mavlink_defs.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    sent = 0
    try:
        # start the send window once the logger is up (it creates the log when it starts),
        # so a slow start-up on a loaded machine does not eat the window
        t_wait = time.monotonic() + 20.0
        while not out.exists() and time.monotonic() < t_wait and proc.poll() is None:
            time.sleep(0.02)
        # send until the open log holds 50 records (it flushes while open), then 1.5 s more;
        # counting on disk rather than sending for a fixed time keeps a slow start-up on a
        # loaded machine from leaving too few records (20 s cap)
        on_disk = 0
        t_first = time.monotonic() + 20.0
        t_end = math.inf
        while time.monotonic() < min(t_end, t_first + 1.5) and proc.poll() is None:
            sender.mav.send(sender.mav.attitude_encode(sent, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            sent += 1
            time.sleep(0.01)
            if t_end == math.inf and sent % 10 == 0 and out.exists():
                on_disk = sum(1 for r in read_tlog(out) if _msgid(r.packet) == 30)  # ATTITUDE
                if on_disk >= 50:
                    t_end = time.monotonic() + 1.5
        t_kill = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
        sender.close()
    assert proc.returncode == -signal.SIGKILL
    conn = mavutil.mavlink_connection(str(out))
    got = []
    while (m := conn.recv_match(type="ATTITUDE")) is not None:
        got.append((m.time_boot_ms, m._timestamp))
    conn.close()
    # what it received up to <= 1 s before the kill is on disk
    assert on_disk >= 50, f"only {on_disk} of {sent} messages reached the open log in 20 s"
    assert len(got) >= on_disk, f"only {len(got)} of {sent} messages in the log"
    assert [g[0] for g in got] == sorted(g[0] for g in got)
    assert t_kill - got[-1][1] <= 1.2


# --------------------------------------------------------------------------- replay
def test_replay_at_speed_10_same_messages_in_order_with_timing(tmp_path: Path, capsys) -> None:
    """Paced at the log's spacing / 10: the median packet within 30 ms of its scheduled time."""
    mav = encoder()
    gcs = encoder(255, 190)
    path = tmp_path / "replay.tlog"
    t0 = 1_700_000_000_000_000
    expected = []
    offsets_us = []
    with TlogWriter(path) as w:
        t = 0
        for i in range(60):
            t += 20_000 + (i % 7) * 30_000  # irregular spacing, 20..200 ms, ~6 s in total
            m = mav.attitude_encode(i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            w.write(m.pack(mav), t_us=t0 + t)
            expected.append(m.get_msgbuf())
            offsets_us.append(t)
            if i % 10 == 0:  # ground-station packets are not re-sent by default
                w.write(gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs), t_us=t0 + t + 1000)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10.0)  # the replay's start (its link set-up) may take seconds on a loaded machine
    port = sock.getsockname()[1]
    got: list[tuple[float, bytes]] = []

    def listen() -> None:
        while len(got) < len(expected):
            try:
                data = sock.recv(2048)
            except TimeoutError:
                return
            got.append((time.monotonic(), data))
            sock.settimeout(1.0)  # then the log's largest gap / 10 is 20 ms: 1 s of silence is the end

    th = threading.Thread(target=listen)
    th.start()
    try:
        code, out, _err = run_cli(
            ["replay", str(path), "--out", f"udpout:127.0.0.1:{port}", "--speed", "10"], capsys
        )
        th.join(timeout=15)
    finally:
        sock.close()
    assert code == 0, out
    assert [d for _t, d in got] == expected
    # Arrival minus schedule (log offset / 10), aligned on the best-aligned packet so that a
    # receiver thread starved for one packet on a loaded machine does not shift the reference.
    due = [off * 1e-7 for off in offsets_us]
    skew = [ta - d for (ta, _d), d in zip(got, due)]
    lags = sorted(s - min(skew) for s in skew)
    # Paced, not sent as fast as possible: the arrivals span the schedule's ~0.6 s ...
    assert got[-1][0] - got[0][0] >= (due[-1] - due[0]) - 0.030, lags  # a late-read first packet: 10-20 ms
    # ... and on schedule: a replay that drifts (sleeps added up) or ignores the spacing fails.
    assert lags[len(lags) // 2] < 0.030, lags
    span = got[-1][0] - got[0][0]
    assert span == pytest.approx((offsets_us[-1] - offsets_us[0]) * 1e-7, abs=0.03)


def test_replay_start_offset_skips_the_beginning(tmp_path: Path, capsys) -> None:
    mav = encoder()
    path = tmp_path / "seek.tlog"
    with TlogWriter(path) as w:
        for i in range(10):
            w.write(mav.attitude_encode(i, 0, 0, 0, 0, 0, 0).pack(mav), t_us=1_000_000_000 + i * 100_000)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.3)
    try:
        code, _out, _err = run_cli(
            [
                "replay",
                str(path),
                "--out",
                f"udpout:127.0.0.1:{sock.getsockname()[1]}",
                "--speed",
                "20",
                "--start-s",
                "0.55",
                "-q",
            ],
            capsys,
        )
        parser = DIALECT.MAVLink(None)
        seen = []
        while True:
            try:
                seen += [m.time_boot_ms for m in parser.parse_buffer(sock.recv(2048)) or []]
            except TimeoutError:
                break
    finally:
        sock.close()
    assert code == 0
    assert seen == [6, 7, 8, 9]


# --------------------------------------------------------------------------- serial via a pty pair
def test_serial_upload_and_download_through_a_pty(tmp_path: Path, capsys) -> None:
    master_fd, slave_fd = os.openpty()
    tty.setraw(slave_fd)
    slave_name = os.ttyname(slave_fd)
    svc = Services(tmp_path, lambda buf: os.write(master_fd, buf))
    parser = DIALECT.MAVLink(None)
    parser.robust_parsing = True
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            r, _w, _x = select.select([master_fd], [], [], 0.02)
            msgs = []
            if r:
                try:
                    data = os.read(master_fd, 4096)
                except OSError:
                    return
                msgs = parser.parse_buffer(data) or []
            now = time.monotonic()
            for m in msgs:
                svc.step(m, now)
            svc.step(None, now)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        mission = MISSIONS / "thesis.waypoints"
        code, out, err = run_cli(
            ["upload", str(mission), "--connect", slave_name, "--baud", "57600", "--timeout", "5"], capsys
        )
        assert code == 0, err
        assert "uploaded 6 items" in out
        stored = svc.missions.items
        items = read_wpl(mission)
        assert [(s.command, s.frame) for s in stored] == [(i.command, i.frame) for i in items]
        assert [s.x for s in stored] == [round(i.x * 1e7) for i in items]
        back = tmp_path / "back.waypoints"
        code, _out, err = run_cli(["download", str(back), "--connect", slave_name, "--baud", "57600"], capsys)
        assert code == 0, err
        assert all(cli.same_item(a, b) is None for a, b in zip(items, read_wpl(back)))
    finally:
        stop.set()
        th.join(timeout=2)
        os.close(master_fd)
        os.close(slave_fd)


# --------------------------------------------------------------------------- UDP: files, params, bad input
def test_udp_plan_round_trip_and_json(udp_vehicle: UdpVehicle, tmp_path: Path, capsys) -> None:
    plan = MISSIONS / "thesis.plan"
    code, out, err = run_cli(["upload", str(plan), "--connect", udp_vehicle.connect, "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["items"] == 6
    assert len(udp_vehicle.svc.missions.items) == 6  # home inserted as item 0
    back = tmp_path / "back.plan"
    code, out, err = run_cli(["download", str(back), "--connect", udp_vehicle.connect, "-q"], capsys)
    assert code == 0, err
    a_items, a_home = read_plan(plan)
    b_items, b_home = read_plan(back)
    assert b_home == pytest.approx(a_home)
    assert all(
        cli.same_item(a, b) is None for a, b in zip(with_home(a_items, a_home), with_home(b_items, b_home))
    )
    code, _out, err = run_cli(["clear", "--connect", udp_vehicle.connect], capsys)
    assert code == 0, err
    assert udp_vehicle.svc.missions.items == ()


def test_udp_params_list_get_set(udp_vehicle: UdpVehicle, capsys) -> None:
    c = udp_vehicle.connect
    code, out, err = run_cli(["params", "list", "--connect", c, "--json"], capsys)
    assert code == 0, err
    values = json.loads(out)["params"]
    assert set(values) == set(TABLE.names())
    code, out, err = run_cli(["params", "set", "MIS_SPEED_M_S", "3.5", "--connect", c], capsys)
    assert code == 0, err
    assert "MIS_SPEED_M_S = 3.5" in out
    code, out, _err = run_cli(["params", "get", "MIS_SPEED_M_S", "--connect", c], capsys)
    assert code == 0 and "3.5" in out
    code, _out, err = run_cli(["params", "set", "MIS_SPEED_M_S", "99", "--connect", c], capsys)  # max 15
    assert code == cli.EXIT_REFUSED
    assert len(err.strip().splitlines()) == 1 and "kept 3.5" in err


def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = (MISSIONS / "hop.waypoints").read_text().splitlines()  # header, home, takeoff, waypoint, land

    def field(k: int, value: str) -> str:  # the waypoint line (file line 4) with field k replaced
        f = good[3].split("\t")
        f[k] = value
        return "\n".join(good[:3] + ["\t".join(f)] + good[4:])

    cases = {
        "malformed": (
            "\n".join(good[:3] + ["\t".join(good[3].split("\t")[:11])] + good[4:]),
            "expected 12 fields",
        ),
        "unknown_command": (field(3, "183"), "unsupported command 183"),
        "nan_coordinate": (field(8, "nan"), "latitude nan"),
        "out_of_range": (field(9, "181.5"), "longitude 181.5"),
        "not_a_number": (field(10, "high"), "ALT is not a number"),
        "empty": ("QGC WPL 110\n", "mission is empty"),
    }
    out = {}
    for name, (text, reason) in cases.items():
        p = tmp_path / f"{name}.waypoints"
        p.write_text(text + "\n")
        out[name] = (p, reason)
    out["missing"] = (tmp_path / "nope.waypoints", "file not found")
    return out


def test_bad_input_one_line_nonzero_nothing_uploaded(udp_vehicle: UdpVehicle, tmp_path: Path, capsys) -> None:
    for name, (path, reason) in _bad_files(tmp_path).items():
        code, out, err = run_cli(["upload", str(path), "--connect", udp_vehicle.connect], capsys)
        lines = err.strip().splitlines()
        assert code == cli.EXIT_USAGE, name
        assert len(lines) == 1 and reason in lines[0] and str(path) in lines[0], (name, err)
        if name not in ("missing", "empty"):
            assert "item 2 (line 4)" in lines[0], (name, err)
    time.sleep(0.1)
    assert "MISSION_COUNT" not in udp_vehicle.svc.received
    assert udp_vehicle.svc.missions.items == ()
    # fly refuses the same way, before talking to the vehicle
    code, _out, err = run_cli(
        [
            "fly",
            str(tmp_path / "empty.waypoints"),
            "--log",
            str(tmp_path / "x.tlog"),
            "--connect",
            udp_vehicle.connect,
        ],
        capsys,
    )
    assert code == cli.EXIT_USAGE and len(err.strip().splitlines()) == 1
    assert "MISSION_COUNT" not in udp_vehicle.svc.received


def test_fly_bad_truth_link_is_one_line_and_nothing_is_sent(udp_vehicle: UdpVehicle, tmp_path: Path,
                                                             capsys) -> None:
    """``fly --truth`` wants a receive-only ``udpin:``; anything else is refused before the vehicle
    hears anything (no mission upload, no arming)."""
    mission = Path(__file__).resolve().parents[2] / "ground_station" / "missions" / "thesis.waypoints"
    for bad in ("tcp:127.0.0.1:5760", "udpout:127.0.0.1:9"):
        code, _out, err = run_cli(["fly", str(mission), "--log", str(tmp_path / "x.tlog"), "--truth", bad,
                                   "--connect", udp_vehicle.connect], capsys)
        assert code == cli.EXIT_USAGE and len(err.strip().splitlines()) == 1 and "--truth" in err, err
    assert "MISSION_COUNT" not in udp_vehicle.svc.received


def test_unknown_command_and_bad_options_are_one_line(capsys) -> None:
    for argv in (["takeoff"], ["upload"], ["replay", "x.tlog"], ["upload", "f", "--timeout", "-1"], []):
        code, _out, err = run_cli(argv, capsys)
        assert code == cli.EXIT_USAGE, argv
        assert len(err.strip().splitlines()) == 1, (argv, err)


def test_dead_link_times_out_naming_endpoint(tmp_path: Path, capsys) -> None:
    port = free_udp_port()
    t = time.monotonic()
    code, out, err = run_cli(
        [
            "upload",
            str(MISSIONS / "hop.waypoints"),
            "--connect",
            f"udpin:127.0.0.1:{port}",
            "--timeout",
            "0.5",
            "--json",
        ],
        capsys,
    )
    # --timeout is honoured: well under the 5 s default, with room for a loaded machine
    assert time.monotonic() - t < 4.0
    assert code == cli.EXIT_LINK
    line = err.strip()
    assert len(line.splitlines()) == 1
    assert f"udpin:127.0.0.1:{port}" in line and "no HEARTBEAT" in line
    assert json.loads(out) == {"ok": False, "error": line.removeprefix("asmc-gcs: error: "), "exit_code": 3}
    code, _out, err = run_cli(
        ["params", "list", "--connect", "/dev/nonexistent-tty", "--timeout", "1"], capsys
    )
    assert code == cli.EXIT_LINK and "/dev/nonexistent-tty" in err and len(err.strip().splitlines()) == 1


# --------------------------------------------------------------------------- report on a synthetic log
HOME = (8.54, 39.27, 1712.0)
OFFSET_N_M = 0.15  # constant north tracking offset injected in the synthetic flight


LIFTOFF_DELAY_S = 1.5  # the vehicle sits on the ground this long after the takeoff item starts
LAND_RAMP_S = 0.5  # firmware_py.modules.navigator: the final descent's speed ramps in over 0.5 s


def vehicle_model_reference(
    targets, speed: float, acc: float, vz: float = 1.5, land_slow_m: float = 2.0, land_speed: float = 0.5
):
    """The navigator's pieces for our missions, written out independently of the report:
    [(seq, start, end, duration_s, kind)] (kind "mj" min-jerk or "lin" constant speed)."""

    def dur(a, b):
        return max(
            min_duration_s(math.dist(a, b), speed, acc, t_min_s=0.2),
            min_duration_s(abs(b[2] - a[2]), vz, acc, t_min_s=0.2),
        )

    pieces = []
    prev = (0.0, 0.0, 0.0)
    for seq, tgt, is_land in targets:
        if is_land:
            mid = (prev[0], prev[1], land_slow_m)
            pieces.append((seq, prev, mid, dur(prev, mid), "mj"))
            end = (prev[0], prev[1], 0.0)
            # the navigator's final descent: sink rate ramps in over LAND_RAMP_S, then constant
            pieces.append((seq, mid, end, land_slow_m / land_speed + 0.5 * LAND_RAMP_S, "lin"))
        else:
            pieces.append((seq, prev, tgt, dur(prev, tgt), "mj"))
            end = tgt
        prev = end
    return pieces


def synthetic_flight_log(path: Path, *, speed: float = 2.0, acc: float = 1.0) -> dict:
    """A flight of the bundled thesis mission encoded as real messages: the vehicle follows the
    navigator's reference with a constant OFFSET_N_M north offset, lifts off LIFTOFF_DELAY_S
    after the takeoff item starts, and holds 1 s at each target. Vehicle time runs 4x faster than
    the log's wall clock (a fast SITL)."""
    mav = encoder()
    gcs = encoder(255, 190)
    items = read_wpl(MISSIONS / "thesis.waypoints")
    t_wall0 = 1_700_000_000.0
    clock = {"t": 0.0}
    w = TlogWriter(path)

    def put(m, enc=mav) -> None:
        w.write(m.pack(enc), t_us=int((t_wall0 + clock["t"] / 4.0) * 1e6))

    put(vehicle_heartbeat(mav))
    put(gcs.heartbeat_encode(6, 8, 0, 0, 4), gcs)
    for name, v in (("MIS_SPEED_M_S", speed), ("MIS_ACC_M_S2", acc)):
        put(mav.param_value_encode(name.encode(), v, 9, 40, 7))
    put(mav.mission_count_encode(255, 190, len(items), 0))
    for it in items:
        s = 1e7
        put(
            mav.mission_item_int_encode(
                255,
                190,
                it.seq,
                it.frame,
                it.command,
                0,
                1,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                round(it.x * s),
                round(it.y * s),
                it.z,
                0,
            )
        )
    targets = [(1, (0.0, 0.0, 1.0), False)]
    for it in items[2:5]:
        n, e = ne_from_geo(it.x, it.y, HOME[0], HOME[1])
        targets.append((it.seq, (n, e, it.z), False))
    targets.append((5, None, True))
    pieces = vehicle_model_reference(targets, speed, acc)
    dt = 0.05
    clock["t"] = 10.0
    put(mav.attitude_encode(10000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    put(vehicle_heartbeat(mav, custom_mode=3, armed=True))
    reached = []
    hb_next = 0.0

    def emit(p) -> None:
        t = clock["t"]
        n, e, up = p[0] + OFFSET_N_M, p[1], max(0.0, p[2])
        lat, lon = geo_from_ne(n, e, HOME[0], HOME[1])
        ms = int(t * 1000)
        put(
            mav.global_position_int_encode(
                ms,
                round(lat * 1e7),
                round(lon * 1e7),
                round((HOME[2] + up) * 1000),
                round(up * 1000),
                0,
                0,
                0,
                0,
            )
        )
        put(mav.attitude_encode(ms, 0.05 * math.sin(t), -0.04 * math.sin(0.7 * t), 0.01, 0.0, 0.0, 0.0))
        put(
            mav.asmc_status_encode(
                int(t * 1e6),
                0.01 * math.sin(t),
                0.0,
                -0.02,
                0.001,
                0.002,
                0.0,
                [0.1, -0.1, 0.2 * math.tanh(t - 10)],
                [0.0, 0.01, 0.0],
                0.5 + 0.05 * math.tanh(t - 10),
                4.9,
                [0.01, 0.01, 0.02],
                [p[0], p[1], -p[2]],
                [0.0, 0.0, 0.0],
                [0.05 * math.sin(t), 0.0, 0.0],
                0,
                0,
            )
        )
        put(
            mav.rotor_status_encode(
                int(t * 1e6),
                [600 + 10 * math.sin(t + i) for i in range(4)],
                [598 + 10 * math.sin(t + i) for i in range(4)],
                4.9 + 0.1 * math.sin(t),
                [0.001, -0.002, 0.0005],
            )
        )

    def run_until(t_stop, pos_of) -> None:
        nonlocal hb_next
        while clock["t"] < t_stop - 1e-9:
            clock["t"] += dt
            emit(pos_of(clock["t"]))
            if clock["t"] >= hb_next:
                put(vehicle_heartbeat(mav, custom_mode=3, armed=True))
                hb_next = clock["t"] + 1.0

    current = None
    t_piece_end = 0.0
    for k, (seq, a, b, T, kind) in enumerate(pieces):
        t0 = clock["t"]
        if seq != current:
            put(mav.mission_current_encode(seq))
            current = seq
            if seq == 1:
                run_until(clock["t"] + LIFTOFF_DELAY_S, lambda t: (0.0, 0.0, 0.0))
            t0 = clock["t"]
        else:  # the next stage of the same item (LAND) follows at once, as the navigator's does
            t0 = t_piece_end
        t_piece_end = t0 + T
        if kind == "mj":
            traj = MinJerkTrajectory([a, b], durations_s=[T], t0_s=t0)
            run_until(t0 + T, lambda t, traj=traj: traj.sample(t).pos_m)
        else:
            def sink(t, a=a, b=b, t0=t0):
                dt, v, r = t - t0, 0.5, LAND_RAMP_S
                dz = 0.5 * v * dt * dt / r if dt < r else v * (dt - 0.5 * r)
                return (a[0], a[1], max(b[2], a[2] - dz))

            run_until(t0 + T, sink)
        last_of_item = k + 1 == len(pieces) or pieces[k + 1][0] != seq
        if last_of_item:
            put(mav.mission_item_reached_encode(seq))
            reached.append((clock["t"], seq))
            run_until(clock["t"] + 1.0, lambda t, b=b: b)
    put(vehicle_heartbeat(mav, custom_mode=3, armed=False))
    w.close()
    return {"targets": targets, "pieces": pieces, "reached": reached, "items": items}


def test_report_on_synthetic_log(tmp_path: Path, capsys) -> None:
    log = tmp_path / "flight.tlog"
    truth = synthetic_flight_log(log)
    out_dir = tmp_path / "report"
    code, out, err = run_cli(["report", str(log), "--out", str(out_dir)], capsys)
    assert code == 0, err
    figs = [
        "path_3d.png",
        "position.png",
        "tracking_error.png",
        "attitude.png",
        "rotors.png",
        "controller.png",
    ]
    for f in figs + ["summary.json", "summary.md"]:
        assert (out_dir / f).stat().st_size > 1000 if f.endswith(".png") else (out_dir / f).exists(), f
    for f in figs:
        assert (out_dir / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = json.loads((out_dir / "summary.json").read_text())
    assert s["completed"] is True
    assert s["reference"]["params_from"].startswith("log, firmware defaults for MIS_VZ_M_S")
    assert s["reference"]["params"]["MIS_SPEED_M_S"] == 2.0
    assert [w["seq"] for w in s["waypoints"]] == [1, 2, 3, 4, 5]
    assert [e["seq"] for e in s["reached_events"]] == [seq for _t, seq in truth["reached"]]
    assert all(w["reached"] for w in s["waypoints"])
    # the injected constant offset is what the rebuilt reference measures (geo rounding: 1e-7 deg ~ 1 cm)
    te = s["tracking_error"]
    assert te["max_abs_north_m"] == pytest.approx(OFFSET_N_M, abs=0.02)
    assert te["max_abs_east_m"] < 0.02 and te["max_abs_up_m"] < 0.002
    assert te["max_m"] == pytest.approx(OFFSET_N_M, abs=0.02)
    # closest approach: the offset path passes waypoint 2 at the offset's component across the leg
    # (0,0,1) -> (4,1,1), i.e. 0.15 / sqrt(17); every other target is approached head-on
    misses = {w["seq"]: w["miss_distance_m"] for w in s["waypoints"]}
    assert misses.pop(2) == pytest.approx(OFFSET_N_M / math.sqrt(17.0), abs=0.01)
    assert all(m == pytest.approx(OFFSET_N_M, abs=0.02) for m in misses.values()), misses
    assert s["reference_vs_vehicle_reference_max_m"] < 0.002
    total = LIFTOFF_DELAY_S + sum(T for *_x, T, _k in truth["pieces"]) + len(truth["targets"])
    assert s["duration_s"] == pytest.approx(total, abs=0.2)
    # the takeoff climb is anchored at lift-off, not at the item's start
    seg0 = s["reference"]["segments"][0]
    assert seg0["t0_s"] - s["mission_start_t_s"] == pytest.approx(LIFTOFF_DELAY_S, abs=0.06)
    md = (out_dir / "summary.md").read_text()
    assert "![path_3d.png](path_3d.png)" in md and "| 3 | NAV_WAYPOINT |" in md


def test_report_uses_vehicle_time_and_logged_params(tmp_path: Path) -> None:
    """A log with other MIS_ speed/acc: the rebuilt reference follows them (otherwise the
    tracking error would be large), proving the params come from the log."""
    log = tmp_path / "fast.tlog"
    synthetic_flight_log(log, speed=3.0, acc=2.0)
    rec = read_log(log)
    from ground_station.report import analyse

    s = analyse(rec).summary
    assert (s["reference"]["speed_m_s"], s["reference"]["acc_m_s2"]) == (3.0, 2.0)
    assert s["tracking_error"]["max_m"] == pytest.approx(OFFSET_N_M, abs=0.02)


def test_report_bad_log_is_one_line(tmp_path: Path, capsys) -> None:
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"not a log at all" * 10)
    for path in (junk, tmp_path / "missing.tlog"):
        code, _out, err = run_cli(["report", str(path), "--out", str(tmp_path / "r")], capsys)
        assert code == cli.EXIT_USAGE and len(err.strip().splitlines()) == 1 and str(path) in err
