"""Stock clients, unmodified, fly the SITL: MAVProxy 1.8.75 (CLI) and MAVSDK-Python 4.1.0.

Both tests start ``python -m sitl --speedup max`` with two GCS links: one for the client under
test, one for a pymavlink watcher (``tests/sitl/test_sitl_e2e.Gcs``, sysid 250) that checks what the
vehicle really did (MISSION_ITEM_REACHED, HEARTBEAT armed flag and custom_mode,
LOCAL_POSITION_NED at the end). The SITL is stopped in a finalizer that asserts its children
are gone.

MAVProxy is the installed ``mavproxy.py`` next to the interpreter, with its default module
list, driven through a stdin pipe as a user types (``param set``, ``wp load``, ``wp list``,
``arm throttle``, ``mode AUTO``, ``mode RTL``); its stdout is read by a thread. HOME, the state
base directory and the working directory are a tmp dir, so it writes nothing in the repo. It
is stopped by closing its stdin (EOF ends its input loop; SIGTERM alone does not interrupt the
blocked read), then SIGTERM, then SIGKILL if it is still running.

MAVSDK 4.x is the native binding (libcmavsdk through ctypes): there is no ``mavsdk_server``
process any more; the library runs in this process and ``Mavsdk.destroy()`` (the ``async
with`` exit) stops its threads and sockets. The connection URL is ``udpin://0.0.0.0:PORT``
(MAVSDK listens; the vehicle's ``--out udpout:127.0.0.1:PORT`` sends to it). Each awaited call
has an asyncio timeout.
"""

from __future__ import annotations

import asyncio
import math
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sitl_process import SitlProcess
from test_sitl_e2e import FAST_PARAMS, FRAME, HOME, e7
from test_sitl_e2e import Gcs as Watcher

pytestmark = pytest.mark.slow  # starts processes / flies whole missions (make test-fast skips it)

D = __import__("mavlink_defs").load_dialect()
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


@pytest.fixture
def sitl2(tmp_path):
    """A SITL with two links: (SitlProcess, client port, watcher)."""
    s = SitlProcess(tmp_path, n_links=2)
    w = Watcher(s.ports[1], sysid=250)
    try:
        w.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 20.0, "HEARTBEAT")
        yield s, s.ports[0], w
    finally:
        w.close()
        rc, _, err = s.stop()
        assert rc == 0, err


def _vehicle_hb(w: Watcher, pred, timeout_s: float, what: str, since: int | None = None):
    return w.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and pred(m), timeout_s,
                  what, since)


def _wpl(path: Path, rows: list[tuple]) -> Path:
    """QGC WPL 110: INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE."""
    lines = ["QGC WPL 110"]
    for k, (frame, cmd, p1, p2, lat, lon, alt) in enumerate(rows):
        lines.append("\t".join(str(v) for v in (k, int(k == 0), frame, cmd, p1, p2, 0, 0, f"{lat:.8f}",
                                                f"{lon:.8f}", alt, 1)))
    path.write_text("\n".join(lines) + "\n")
    return path


def _ll(north_m: float, east_m: float) -> tuple[float, float]:
    lat, lon = e7(north_m, east_m)
    return lat / 1e7, lon / 1e7


# ------------------------------------------------------------------------------ MAVProxy
class MavProxy:
    """``mavproxy.py --master udpin:127.0.0.1:PORT`` with stdin/stdout pipes."""

    def __init__(self, port: int, tmp: Path) -> None:
        (tmp / "home").mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, HOME=str(tmp / "home"))
        env.pop("DISPLAY", None)
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", f"--state-basedir={tmp}",
             "--aircraft=interop"], cwd=tmp, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def send(self, command: str) -> int:
        """Type one command; returns the output line index from which to look for its answer."""
        n = len(self.lines)
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return n

    def expect(self, text: str, timeout_s: float, since: int = 0) -> int:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for k in range(since, len(self.lines)):
                if text in self.lines[k]:
                    return k
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy printed no {text!r} within {timeout_s} s; last lines:\n"
                             + "\n".join(self.lines[-25:]))

    def stop(self) -> None:
        """End of input (its input loop sets the stop event on EOF), then SIGTERM, then SIGKILL."""
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        for action in (None, self.proc.terminate, self.proc.kill):
            if action is not None and self.proc.poll() is None:
                action()
            try:
                self.proc.wait(timeout=5)
                break
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(timeout=5)


_WP_LINE = re.compile(r"(?<![\d.])(\d+ [03] -?\d+\.\d+ -?\d+\.\d+ -?\d+\.\d+) p1=")


def test_mavproxy_wp_load_arm_auto_and_rtl(sitl2, tmp_path):
    _, port, w = sitl2
    alt = 4.0
    n1, e1 = 20.0, 20.0
    rows = [(0, 16, 0, 0, HOME[0], HOME[1], HOME[2]),  # item 0 = home (ArduPilot convention)
            (3, 22, 0, 0, 0.0, 0.0, alt),
            (3, 16, 0, 1.0, *_ll(n1, 0.0), alt),
            (3, 16, 0, 1.0, *_ll(n1, e1), alt),
            (3, 16, 0, 1.0, *_ll(0.0, e1), alt),
            (3, 21, 0, 0, 0.0, 0.0, 0.0)]
    wp1 = _wpl(tmp_path / "square.waypoints", rows)
    wp2 = _wpl(tmp_path / "out.waypoints", rows[:4])  # no land: RTL ends this one
    mp = MavProxy(port, tmp_path / "mavproxy")
    try:
        mp.expect("online system 1", 20.0)
        mp.expect("Received", 20.0)  # the parameter list (MAVFTP is tried first and refused at once)
        assert not any("FTP: request timed out" in ln for ln in mp.lines)
        for name, value in {**FAST_PARAMS, "RTL_ALT": 5.0}.items():
            since = w.drain()
            mp.send(f"param set {name} {value}")
            pv = w.wait(lambda m, n=name: m.get_type() == "PARAM_VALUE" and m.param_id == n, 5.0, name, since)
            assert pv.param_value == pytest.approx(value)
        k = mp.send(f"wp load {wp1}")
        mp.expect("Sent all 6 waypoints", 10.0, k)
        mp.expect("ACCEPTED", 10.0, k)
        k = mp.send("wp list")
        k_end = mp.expect("Saved 6 waypoints", 10.0, k)
        # One line per item, "CMD FRAME LAT LON ALT p1=..."; searched, not matched at the start,
        # because a prompt ("MAV> ") or a console message may share the line.
        listed = [m.group(1).split() for ln in mp.lines[k:k_end] if (m := _WP_LINE.search(ln))]
        assert [int(f[0]) for f in listed] == [r[1] for r in rows]
        assert [float(f[4]) for f in listed] == pytest.approx([r[6] for r in rows], abs=1e-3)
        # flight 1: the square, landed by its last item
        since = w.drain()
        k = mp.send("arm throttle")
        mp.expect("ARM_DISARM: ACCEPTED", 5.0, k)
        _vehicle_hb(w, lambda m: m.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED, 5.0, "armed", since)
        k = mp.send("mode AUTO")
        mp.expect("DO_SET_MODE: ACCEPTED", 5.0, k)
        w.wait(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 5, 60.0, "land reached", since)
        _vehicle_hb(w, lambda m: not m.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED, 5.0, "disarmed")
        reached = [m.seq for m in w.msgs[since:] if m.get_type() == "MISSION_ITEM_REACHED"]
        assert reached == [1, 2, 3, 4, 5]
        mp.expect("DISARMED", 5.0, k)
        lp = w.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0, "LOCAL_POSITION_NED")
        assert math.hypot(lp.x, lp.y - e1) < 1.0 and abs(lp.z) < 0.1
        # flight 2: out to the first corners, then `mode RTL` in mid-mission brings it home
        k = mp.send(f"wp load {wp2}")
        mp.expect("Sent all 4 waypoints", 10.0, k)
        since = w.drain()
        k = mp.send("arm throttle")
        mp.expect("ARM_DISARM: ACCEPTED", 5.0, k)
        mp.send("mode AUTO")
        w.wait(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 2, 40.0, "waypoint 2", since)
        k = mp.send("mode RTL")
        mp.expect("DO_SET_MODE: ACCEPTED", 5.0, k)
        _vehicle_hb(w, lambda m: m.custom_mode == 6, 5.0, "RTL heartbeat", since)
        _vehicle_hb(w, lambda m: not m.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED, 60.0, "disarmed after RTL")
        lp = w.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0, "LOCAL_POSITION_NED")
        assert math.hypot(lp.x, lp.y) < 0.5 and abs(lp.z) < 0.1
        assert 3 not in [m.seq for m in w.msgs[since:] if m.get_type() == "MISSION_ITEM_REACHED"]
        assert not any("fence breach" in ln for ln in mp.lines)  # SYS_STATUS: no fence, none breached
    finally:
        mp.stop()
    assert mp.proc.returncode is not None


# ------------------------------------------------------------------------------ MAVSDK
def _mavsdk_mission(alt_m: float) -> list:
    from mavsdk.plugins.mission_raw import MissionItem

    nan = math.nan
    pts = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]
    items = [MissionItem(seq=0, frame=6, command=22, current=1, autocontinue=1, param1=0.0, param2=0.0,
                         param3=0.0, param4=nan, x=0, y=0, z=alt_m, mission_type=0)]
    for k, (n, e) in enumerate(pts, start=1):
        x, y = e7(n, e)
        items.append(MissionItem(seq=k, frame=6, command=16, current=0, autocontinue=1, param1=0.0,
                                 param2=1.0, param3=0.0, param4=nan, x=x, y=y, z=alt_m, mission_type=0))
    return items


async def _mavsdk_flight(port: int, w: Watcher) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.telemetry import FlightMode, LandedState

    async def watch(seconds: float) -> None:  # keep the watcher's socket read while MAVSDK works
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            w.pump(0.0)
            await asyncio.sleep(0.02)

    async def until(agen, pred, timeout_s: float, what: str):
        async def first():
            async for v in agen:
                if pred(v):
                    return v
        try:
            return await asyncio.wait_for(first(), timeout_s)
        except TimeoutError as exc:
            raise AssertionError(f"MAVSDK: no {what} within {timeout_s} s") from exc

    async def poll(call, timeout_s: float) -> bool:
        """True once ``await call()`` is True within ``timeout_s``, else the last answer (False)."""
        end = time.monotonic() + timeout_s
        while True:
            v = await asyncio.wait_for(call(), timeout_s)
            if v or time.monotonic() >= end:
                return v
            await asyncio.sleep(0.1)

    out: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK discovered no autopilot"
        out["autopilot"] = await system.autopilot_type()
        action, mission, tel = ActionAsync(system), MissionRawAsync(system), TelemetryAsync(system)
        param = ParamAsync(system)
        for name, value in {**FAST_PARAMS, "RTL_ALT": 5.0}.items():
            await asyncio.wait_for(param.set_param_float(name, value), 10.0)
        out["speed"] = await asyncio.wait_for(param.get_param_float("MIS_SPEED_M_S"), 10.0)
        await until(tel.subscribe_health(), lambda h: h.is_armable and h.is_global_position_ok, 10.0,
                    "armable health")
        items = _mavsdk_mission(4.0)
        await asyncio.wait_for(mission.upload_mission(items), 15.0)
        down = await asyncio.wait_for(mission.download_mission(), 15.0)
        out["downloaded"] = [(i.command, i.x, i.y) for i in down]
        out["uploaded"] = [(i.command, i.x, i.y) for i in items]
        w.drain()
        out["since"] = len(w.msgs)
        await asyncio.wait_for(action.arm(), 10.0)
        await asyncio.wait_for(mission.start_mission(), 10.0)
        watcher = asyncio.create_task(watch(120.0))
        try:
            prog = await until(mission.subscribe_mission_progress(),
                               lambda p: p.total > 0 and p.current == p.total, 60.0, "progress to the end")
            out["progress"] = (prog.current, prog.total)
            # polled / subscribed with a time-out, not read once: MAVSDK updates both from the
            # vehicle's MISSION_CURRENT / EXTENDED_SYS_STATE, which a loaded machine may deliver later
            # than the progress message (a CI flake: one of the two read False once)
            out["finished"] = await poll(mission.is_mission_finished, 5.0)
            out["mode_after"] = await until(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5.0,
                                            "HOLD after the mission")
            out["in_air"] = await until(tel.subscribe_in_air(), lambda a: a, 5.0, "in_air after the mission")
            await asyncio.wait_for(action.return_to_launch(), 10.0)
            await until(tel.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, 5.0,
                        "RTL mode")
            await until(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60.0, "ON_GROUND")
            await until(tel.subscribe_armed(), lambda a: not a, 10.0, "disarmed")
            pos = await asyncio.wait_for(tel.position(), 5.0)
            out["final"] = (pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m)
        finally:
            watcher.cancel()
    return out


def test_mavsdk_arm_upload_start_progress_rtl(sitl2):
    _, port, w = sitl2
    r = asyncio.run(asyncio.wait_for(_mavsdk_flight(port, w), 150.0))
    from mavsdk.asyncio import Autopilot

    assert r["autopilot"] == Autopilot.ARDUPILOT
    assert r["speed"] == pytest.approx(5.0)
    assert r["downloaded"] == r["uploaded"]  # mission_raw adds no home item; none is invented either
    assert r["progress"] == (4, 4) and r["finished"] and r["in_air"]
    n, e, d = FRAME.to_ned(r["final"][0], r["final"][1], HOME[2])
    assert math.hypot(n, e) < 0.5 and abs(r["final"][2]) < 0.1
    since = r["since"]
    reached = [m.seq for m in w.msgs[since:] if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2, 3]
    modes = [m.custom_mode for m in w.msgs[since:]
             if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
    assert 3 in modes and 5 in modes and 6 in modes  # AUTO, LOITER (hold at the end), RTL
    # no helper process: MAVSDK 4 runs in this process
    kids = [p for p in os.listdir("/proc") if p.isdigit() and _ppid(int(p)) == os.getpid()]
    names = [Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
             for p in kids if Path(f"/proc/{p}").exists()]
    assert not [c for c in names if "mavsdk_server" in c], names


def _ppid(pid: int) -> int:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return -1
    return int(stat.rsplit(")", 1)[1].split()[1])
