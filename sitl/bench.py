"""``python -m sitl.bench [--json]``: the raw lockstep limit vs. the full stack, in one run.

(a) Raw echo: two processes exchange exactly the HIL traffic of a SITL step -- HIL_SENSOR,
    HIL_GPS (10 Hz), LOCAL_POSITION_NED, HIL_STATE_QUATERNION one way (built by the plant's own
    :class:`~sitl.plant_proc.HilPacketBuilder`), HIL_ACTUATOR_CONTROLS back (built by the
    firmware's :class:`~firmware_py.hal.HilMotorOutput`), through the same
    :class:`~firmware_py.hal.UdpHilLink` -- with no physics and no control, 400 Hz of sim time,
    as fast as possible. RTF = simulated seconds / wall seconds.
(b) Full stack: ``python -m sitl --speedup max`` (plant + firmware processes), a pymavlink GCS
    uploads the thesis waypoints (takeoff to 1 m, (4, 1, 1), (2, -3, 2), (-2, 0, 4) m
    north/east/up, land), arms, switches to AUTO and waits for the automatic disarm after landing.
    RTF = simulated time between the arm ACK and the disarm (from ATTITUDE.time_boot_ms) / wall
    time between them.
(c) CPU time per simulated step of the two lockstep processes together (user + system, from
    /proc; Linux only) over the same windows as (a) and (b), and ``cpu_ratio`` = raw / full: with
    both processes on one CPU the wall time of a step is about their CPU time, so this is what
    the full/raw ratio would be on an otherwise idle machine. Other sessions' load changes the
    wall-time ratio by 2x from run to run; it changes this one far less.
    The CPU of each process is printed too (``per process: firmware raw A -> full B us, plant raw
    C -> full D us``): what the full stack adds on each side of the exchange.
Prints both RTFs, their ratio, the CPU figures, the firmware's per-task mean/p99/max us and
overruns (from the ``task_stats.json`` the firmware writes at exit). ``--repeat N`` (default 5)
measures N rounds of (a) and (b), the order alternating ((a) then (b), then (b) then (a)), and
prints the medians with their inter-quartile ranges last: a single round moves by 1.5-2x with
the other sessions' load, the raw echo most (its CPU per step went from 116 to 173 us between
rounds of one run at load 4-5). ``--cpu`` places the lockstep pair as ``python -m sitl --cpu``
does (auto: both on the CPU idlest at start, the default; split: firmware on the first CPU, plant on the
last; none: unpinned; N: both on CPU N), for (a) and (b) alike; a comma list (``--cpu
auto,split,none``) measures each placement, interleaved round by round. With ``--json`` the
last line is one JSON object with ``raw_rtf``, ``full_rtf``, ``ratio``, ``raw_cpu_us_per_step``,
``full_cpu_us_per_step``, ``cpu_ratio``, ``added_cpu_us_per_step`` (full - raw: what the stack
adds; unlike the ratio it does not get worse when the exchange gets cheaper),
``raw_cpu_fw_us``, ``raw_cpu_plant_us``, ``full_cpu_fw_us``, ``full_cpu_plant_us`` (the
medians over the rounds of the first placement), ``iqr`` (key -> [first quartile, third
quartile]), ``placements`` (the same per placement), ``rounds`` (each round's figures, with its
``placement``) and ``tasks``. No timed assertions anywhere.
``ASMC_HIL_SPIN_US=2000 python -m sitl.bench`` measures both with busy-polling HIL sockets (see
``firmware_py.hal.UdpHilLink``); the environment reaches every process started here.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mavlink_defs
from firmware_py.hal import HilMotorOutput, UdpHilLink
from firmware_py.lib.geo import LocalFrame
from firmware_py.lib.scheduler import TaskStatsRecord, format_stats
from sitl.__main__ import free_udp_port, idlest_cpu
from sitl.plant_proc import ADAMA_HOME, HilPacketBuilder

STEP_US = 2500
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def proc_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far (None where /proc cannot tell)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime, stime (fields 14, 15 of stat)


def child_pids(pid: int) -> list[int]:
    """The direct children of ``pid`` (Linux /proc), [] where unknown."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except (OSError, ValueError):
        return []


def _role(pid: int) -> str:
    """"fw" (python -m firmware_py) or "plant" (python -m sitl.plant_proc), from /proc."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return "fw" if b"firmware_py" in f.read() else "plant"
    except OSError:
        return "plant"


def _split(cpu0: dict, cpu1: dict, steps: float) -> dict:
    """CPU us per simulated step of each lockstep process ({"fw": .., "plant": ..}; {} if unknown)."""
    if any(v is None for v in (*cpu0.values(), *cpu1.values())):
        return {}
    return {_role(p): (cpu1[p] - cpu0[p]) / steps * 1e6 for p in cpu0}


def _cpu_of(pids: list[int]) -> float | None:
    vals = [proc_cpu_s(p) for p in pids]
    return None if not vals or any(v is None for v in vals) else sum(vals)
THESIS_WAYPOINTS_NEU_M = ((4.0, 1.0, 1.0), (2.0, -3.0, 2.0), (-2.0, 0.0, 4.0))


# ------------------------------------------------------------------------------ (a) raw echo
def echo_firmware(port: int) -> int:
    """Echo peer: decode each step, answer HIL_ACTUATOR_CONTROLS with its time_usec."""
    d = mavlink_defs.load_dialect()
    link = UdpHilLink(f"udp:127.0.0.1:{port}", mav=d.MAVLink(None, srcSystem=1, srcComponent=1))
    motors = HilMotorOutput(link, 1000.0)
    omegas = (500.0, 500.0, 500.0, 500.0)
    idle_since = time.monotonic()
    while time.monotonic() - idle_since < 2.0:
        msgs = link.recv(0.1)
        for m in msgs:
            if m._header.msgId == 115:
                motors.write(m.time_usec, omegas, True)
                idle_since = time.monotonic()
    link.close()
    return 0


def echo_plant(port: int, sim_s: float, peer_pid: int | None = None) -> int:
    """Plant side of the echo: a fixed state, no physics; prints one JSON line with the timing
    (and the CPU time of both echo processes over the timed window, ``peer_pid`` the other's)."""
    d = mavlink_defs.load_dialect()
    mav = d.MAVLink(None, srcSystem=1, srcComponent=200)
    link = UdpHilLink(f"udpout:127.0.0.1:{port}", mav=mav)
    builder = HilPacketBuilder(mav, ADAMA_HOME)
    n = int(round(sim_s * 1e6 / STEP_US))
    t_us = 0
    wall0 = None
    for k in range(n + 1):
        if k == 1:
            wall0 = time.perf_counter()  # exclude the first exchange (peer start-up)
            cpu0 = time.process_time(), (proc_cpu_s(peer_pid) if peer_pid else None)
        pkt = builder.build(t_us, pos_ned_m=(1.0, 2.0, -3.0), vel_ned_m_s=(0.1, 0.2, 0.3),
                            quat_wxyz=(1.0, 0.0, 0.0, 0.0), rates_body_rad_s=(0.01, 0.02, 0.03),
                            specific_force_body_m_s2=(0.0, 0.0, -9.8))
        link.send_bytes(pkt)
        t_sent = time.monotonic()
        got = False
        while not got:
            for m in link.recv(0.1):
                if m._header.msgId == 93 and m.time_usec == t_us:
                    c = m.controls
                    _ = (c[0] * 1000.0, c[1] * 1000.0, c[2] * 1000.0, c[3] * 1000.0)
                    got = True
            if not got and time.monotonic() - t_sent > 0.1:
                link.send_bytes(pkt)
                t_sent = time.monotonic()
        t_us += STEP_US
    wall = time.perf_counter() - wall0
    cpu_s = time.process_time() - cpu0[0]
    peer_cpu = proc_cpu_s(peer_pid) if peer_pid else None
    link.close()
    fw_cpu = peer_cpu - cpu0[1] if peer_cpu is not None and cpu0[1] is not None else None
    both = cpu_s + fw_cpu if fw_cpu is not None else None
    print(json.dumps({"sim_s": n * STEP_US * 1e-6, "wall_s": wall, "steps": n, "cpu_s": both,
                      "fw_cpu_s": fw_cpu, "plant_cpu_s": cpu_s}), flush=True)
    return 0


def _placement(cpu: str) -> tuple[int | None, int | None]:
    """(firmware CPU, plant CPU) for ``--cpu`` as ``python -m sitl --speedup max`` places them:
    auto = both on the CPU idlest now (``sitl.__main__.idlest_cpu``), split = firmware on the
    first, plant on the last, N = both on N, none = (None, None)."""
    if cpu == "none" or not hasattr(os, "sched_setaffinity"):
        return None, None
    cpus = sorted(os.sched_getaffinity(0))
    if cpu in ("auto", "split"):
        if len(cpus) < 2:
            return None, None
        if cpu == "split":
            return cpus[0], cpus[-1]
        c = idlest_cpu(cpus)
        return c, c
    return int(cpu), int(cpu)


def _where(cpu: str) -> str:
    if cpu == "auto":
        return "both on the CPU idlest at start"
    fw, pl = _placement(cpu)
    if fw is None:
        return "unpinned"
    return f"both on CPU {fw}" if fw == pl else f"firmware on CPU {fw}, plant on CPU {pl}"


def _pinner(cpu_n: int | None):
    return (lambda: os.sched_setaffinity(0, {cpu_n})) if cpu_n is not None else None


def run_raw(sim_s: float, cpu: str = "auto") -> tuple[float, float | None, dict]:
    """(RTF of the raw echo, CPU us of both processes per simulated step or None, and per process:
    ``{"fw": us, "plant": us}`` or {})."""
    port = free_udp_port()
    py = sys.executable
    fw_cpu, pl_cpu = _placement(cpu)
    fw = subprocess.Popen([py, "-m", "sitl.bench", "--echo-firmware", str(port)], preexec_fn=_pinner(fw_cpu))
    try:
        out = subprocess.run([py, "-m", "sitl.bench", "--echo-plant", str(port), str(sim_s), str(fw.pid)],
                             capture_output=True, text=True, timeout=120, check=True,
                             preexec_fn=_pinner(pl_cpu)).stdout
    finally:
        fw.terminate()
        fw.wait(timeout=10)
    r = json.loads(out.strip().splitlines()[-1])
    cpu_us = r["cpu_s"] / r["steps"] * 1e6 if r.get("cpu_s") is not None else None
    split = ({"fw": r["fw_cpu_s"] / r["steps"] * 1e6, "plant": r["plant_cpu_s"] / r["steps"] * 1e6}
             if cpu_us is not None else {})
    return r["sim_s"] / r["wall_s"], cpu_us, split


# ------------------------------------------------------------------------------ (b) full stack
def thesis_mission(home=ADAMA_HOME):
    """Mission items (ground_station MissionItem) of the thesis waypoints, home as item 0."""
    from ground_station.missionfile import MissionItem

    frame = LocalFrame(*home)
    rel = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
    nan = math.nan
    items = [MissionItem(seq=0, frame=0, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0,
                         param3=0.0, param4=nan, x=home[0], y=home[1], z=home[2])]
    items.append(MissionItem(seq=1, frame=rel, command=22, current=0, autocontinue=1, param1=0.0,
                             param2=0.0, param3=0.0, param4=nan, x=home[0], y=home[1], z=1.0))
    for n, e, up in THESIS_WAYPOINTS_NEU_M:
        lat, lon, _ = frame.to_global(n, e, -up)
        items.append(MissionItem(seq=len(items), frame=rel, command=16, current=0, autocontinue=1,
                                 param1=0.0, param2=0.3, param3=0.0, param4=nan, x=lat, y=lon, z=up))
    lat, lon, _ = frame.to_global(*THESIS_WAYPOINTS_NEU_M[-1][:2], 0.0)
    items.append(MissionItem(seq=len(items), frame=rel, command=21, current=0, autocontinue=1, param1=0.0,
                             param2=0.0, param3=0.0, param4=nan, x=lat, y=lon, z=0.0))
    return items


class Gcs:
    """A minimal pymavlink ground station on ``udpin:127.0.0.1:PORT``."""

    def __init__(self, port: int) -> None:
        self.conn = mavlink_defs.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                                    source_component=190)
        self.last_hb_sent = 0.0
        self.armed = False
        self.sim_ms = None  # latest ATTITUDE.time_boot_ms
        self.texts: list[str] = []
        self.reached: list[int] = []

    def pump(self, timeout_s: float = 0.05):
        now = time.monotonic()
        if now - self.last_hb_sent > 0.5:
            self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            self.last_hb_sent = now
        m = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if m is None:
            return None
        t = m.get_type()
        if t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.armed = bool(m.base_mode & 128)
        elif t == "ATTITUDE":
            self.sim_ms = m.time_boot_ms
        elif t == "STATUSTEXT":
            self.texts.append(m.text)
        elif t == "MISSION_ITEM_REACHED":
            self.reached.append(m.seq)
        return m

    def wait(self, pred, timeout_s: float, what: str):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.pump()
            if m is not None and pred(m):
                return m
        raise TimeoutError(f"GCS: no {what} within {timeout_s} s (texts: {self.texts[-5:]})")

    def command(self, cmd: int, *p: float, timeout_s: float = 5.0):
        params = list(p) + [0.0] * (7 - len(p))
        for _ in range(3):
            self.conn.mav.command_long_send(1, 1, cmd, 0, *params)
            try:
                ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout_s / 3,
                                f"COMMAND_ACK({cmd})")
                return ack
            except TimeoutError:
                continue
        raise TimeoutError(f"GCS: command {cmd} not acknowledged")

    def close(self) -> None:
        self.conn.close()


def run_full(controller: str | None, timeout_s: float = 240.0,
             cpu: str = "auto") -> tuple[float, dict, list[TaskStatsRecord]]:
    from ground_station.mission_client import upload_mission

    gcs_port = free_udp_port()
    tmp = tempfile.TemporaryDirectory(prefix="asmc-bench-")
    state = Path(tmp.name) / "state"
    cmd = [sys.executable, "-m", "sitl", "--speedup", "max", "--out", f"udpout:127.0.0.1:{gcs_port}",
           "--state-dir", str(state), "--cpu", cpu, "--sensors", "ideal"]  # the figures' profile (python -m
    # sitl defaults to gps since 2026-12-16; its sensor models and estimator would add their cost)
    if controller:
        cmd += ["--controller", controller]
    gcs = Gcs(gcs_port)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    info: dict = {}
    try:
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 20, "HEARTBEAT")
        upload_mission(gcs.conn, thesis_mission())
        gcs.wait(lambda m: m.get_type() == "ATTITUDE", 10, "ATTITUDE")
        end = time.monotonic() + 30
        while True:
            ack = gcs.command(400, 1.0)
            if ack.result == 0:
                break
            if time.monotonic() > end:
                raise RuntimeError(f"arming refused: {gcs.texts[-3:]}")
            time.sleep(0.2)
        pair = child_pids(proc.pid)  # firmware and plant
        wall0, sim0, cpu0 = time.monotonic(), gcs.sim_ms, _cpu_of(pair)
        each0 = {p: proc_cpu_s(p) for p in pair}
        gcs.command(176, 1.0, 3.0)  # DO_SET_MODE custom AUTO (ArduCopter 3)
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                 and not m.base_mode & 128, timeout_s, "disarm after landing")
        wall1, cpu1 = time.monotonic(), _cpu_of(pair)
        each1 = {p: proc_cpu_s(p) for p in pair}
        gcs.wait(lambda m: m.get_type() == "ATTITUDE", 5, "ATTITUDE")
        sim1 = gcs.sim_ms
        steps = (sim1 - sim0) * 1e-3 * 1e6 / STEP_US
        info = {"sim_s": (sim1 - sim0) * 1e-3, "wall_s": wall1 - wall0, "reached": sorted(set(gcs.reached)),
                "cpu_us_per_step": ((cpu1 - cpu0) / steps * 1e6
                                    if cpu0 is not None and cpu1 is not None and len(pair) == 2 else None),
                "cpu_split_us": _split(each0, each1, steps) if len(pair) == 2 else {}}
    finally:
        gcs.close()
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        info["stderr_tail"] = err.strip().splitlines()[-3:] if err else []
    recs: list[TaskStatsRecord] = []
    p = state / "task_stats.json"
    if p.exists():
        recs = [TaskStatsRecord(**r) for r in json.loads(p.read_text())["tasks"]]
    tmp.cleanup()
    return info["sim_s"] / info["wall_s"], info, recs


def _round(a: argparse.Namespace, cpu: str, full_first: bool) -> tuple[dict, list[TaskStatsRecord]]:
    """One measurement of (a), (b) and (c) with placement ``cpu``, printed; returns its figures and
    the task statistics. ``full_first``: (b) before (a) (rounds alternate the order, so a drift of
    the machine's speed during a round does not favour one side)."""
    where = _where(cpu)
    if full_first:
        full, info, recs = run_full(a.controller, cpu=cpu)
        raw, raw_cpu, raw_split = run_raw(a.raw_sim_s, cpu)
    else:
        raw, raw_cpu, raw_split = run_raw(a.raw_sim_s, cpu)
        full, info, recs = run_full(a.controller, cpu=cpu)
    print(f"(a) raw lockstep echo, 2 processes ({where}), 400 Hz: RTF {raw:.2f}x real time", flush=True)
    print(f"(b) full stack, thesis mission (takeoff, 3 waypoints, land), lockstep max speed: "
          f"{info['sim_s']:.1f} s sim in {info['wall_s']:.2f} s wall, RTF {full:.2f}x; "
          f"items reached {info['reached']}", flush=True)
    ratio = full / raw
    print(f"ratio full/raw = {ratio:.3f} (floor 0.7)")
    full_cpu = info.get("cpu_us_per_step")
    full_split = info.get("cpu_split_us", {})
    cpu_ratio = raw_cpu / full_cpu if raw_cpu and full_cpu else None
    added = full_cpu - raw_cpu if cpu_ratio is not None else None
    if cpu_ratio is not None:
        print(f"(c) CPU per simulated step, both processes: raw {raw_cpu:.0f} us, full {full_cpu:.0f} us; "
              f"raw/full {cpu_ratio:.3f} (the full/raw ratio of an idle machine with the pair on one CPU); "
              f"the stack adds {added:.0f} us")
        if raw_split and full_split:
            print(f"    per process: firmware raw {raw_split['fw']:.0f} -> full {full_split['fw']:.0f} us, "
                  f"plant raw {raw_split['plant']:.0f} -> full {full_split['plant']:.0f} us", flush=True)
    return {"raw_rtf": raw, "full_rtf": full, "ratio": ratio, "raw_cpu_us_per_step": raw_cpu,
            "full_cpu_us_per_step": full_cpu, "cpu_ratio": cpu_ratio, "added_cpu_us_per_step": added,
            "raw_cpu_fw_us": raw_split.get("fw"), "raw_cpu_plant_us": raw_split.get("plant"),
            "full_cpu_fw_us": full_split.get("fw"), "full_cpu_plant_us": full_split.get("plant"),
            "mission_sim_s": info["sim_s"], "mission_wall_s": info["wall_s"],
            "reached": info["reached"], "placement": cpu}, recs


def _quartiles(rounds: list[dict], key: str) -> tuple[float, float, float] | None:
    """(first quartile, median, third quartile) of ``key`` over ``rounds`` (None where no round has it)."""
    vals = sorted(r[key] for r in rounds if r.get(key) is not None)
    if not vals:
        return None
    if len(vals) == 1:
        return vals[0], vals[0], vals[0]
    q1, q2, q3 = statistics.quantiles(vals, n=4, method="inclusive")
    return q1, q2, q3


def _median(rounds: list[dict], key: str) -> float | None:
    q = _quartiles(rounds, key)
    return None if q is None else q[1]


def _summary(rounds: list[dict]) -> dict:
    """The medians of every figure of ``rounds`` (one placement), and ``iqr``: key -> [q1, q3]."""
    # a figure is numeric if any round has a number for it (the last round may have None)
    numeric = {k for r in rounds for k, v in r.items() if isinstance(v, float)}
    out = {k: _median(rounds, k) if k in numeric else v for k, v in rounds[-1].items()}
    out["iqr"] = {k: [q[0], q[2]] for k in rounds[-1]
                  if k in numeric and (q := _quartiles(rounds, k)) is not None}
    return out


def _print_summary(cpu: str, rounds: list[dict], out: dict) -> None:
    def f(key: str, fmt: str) -> str:
        q = out["iqr"].get(key)
        if q is None:
            return "n/a"
        return f"{out[key]:{fmt}} [{q[0]:{fmt}}-{q[1]:{fmt}}]"

    print(f"medians [inter-quartile range] of {len(rounds)} rounds, {_where(cpu)} (--cpu {cpu}): "
          f"raw RTF {f('raw_rtf', '.2f')}x, full RTF {f('full_rtf', '.2f')}x, ratio {f('ratio', '.3f')}; "
          f"CPU per step raw {f('raw_cpu_us_per_step', '.0f')} us, "
          f"full {f('full_cpu_us_per_step', '.0f')} us, "
          f"raw/full {f('cpu_ratio', '.3f')}, added {f('added_cpu_us_per_step', '.0f')} us; "
          f"firmware raw {f('raw_cpu_fw_us', '.0f')} -> full "
          f"{f('full_cpu_fw_us', '.0f')} us, plant raw {f('raw_cpu_plant_us', '.0f')} -> full "
          f"{f('full_cpu_plant_us', '.0f')} us", flush=True)


def _placements(text: str) -> list[str] | None:
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    out = [c.strip() for c in text.split(",") if c.strip()]
    ok = all(c in ("auto", "split", "none") or (c.isdigit() and int(c) in cpus) for c in out)
    return out if out and ok else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="last line: one JSON object")
    ap.add_argument("--raw-sim-s", type=float, default=10.0, help="simulated seconds of the raw echo")
    ap.add_argument("--repeat", type=int, default=5, help="rounds of (a) and (b) per placement, the order "
                    "alternating (a, b, then b, a); the medians and inter-quartile ranges are printed last "
                    "(and are the --json figures)")
    ap.add_argument("--controller", default=None)
    ap.add_argument("--cpu", default="auto", help="placement of the lockstep pair, as python -m sitl --cpu: "
                    "auto (both on the idlest CPU, the --speedup max default), split (firmware on the first "
                    "CPU, plant on the last), none (unpinned) or a CPU number; a comma list "
                    "(auto,split,none) measures each, interleaved round by round; (a) and (b) alike")
    ap.add_argument("--echo-firmware", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--echo-plant", nargs="+", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.echo_firmware is not None:
        return echo_firmware(a.echo_firmware)
    if a.echo_plant is not None:
        return echo_plant(int(a.echo_plant[0]), float(a.echo_plant[1]),
                          int(a.echo_plant[2]) if len(a.echo_plant) > 2 else None)
    if a.repeat < 1:
        print(f"python -m sitl.bench: --repeat {a.repeat}: must be >= 1", file=sys.stderr)
        return 2
    places = _placements(a.cpu)
    if places is None:
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        print(f"python -m sitl.bench: --cpu {a.cpu!r}: expected a comma list of auto, split, none or "
              f"CPUs {cpus}", file=sys.stderr)
        return 2
    by_place: dict[str, list[dict]] = {c: [] for c in places}
    recs: list[TaskStatsRecord] = []
    for i in range(a.repeat):
        order = places[i % len(places):] + places[:i % len(places)]
        for cpu in order:
            if a.repeat > 1 or len(places) > 1:
                print(f"-- round {i + 1} of {a.repeat}, --cpu {cpu}", flush=True)
            r, recs = _round(a, cpu, full_first=bool(i % 2))
            by_place[cpu].append(r)
    sums = {c: _summary(rs) for c, rs in by_place.items()}
    for c, rs in by_place.items():
        _print_summary(c, rs, sums[c])
    if recs:
        print("firmware tasks (wall-clock CPU time per run, the last round):")
        print(format_stats(recs))
    if a.json:
        first = places[0]
        print(json.dumps({"cpu": _placement(first)[1], **sums[first],
                          "rounds": [r for rs in by_place.values() for r in rs],
                          "placements": sums,
                          "tasks": {r.name: {"mean_us": r.mean_us, "p99_us": r.p99_us, "max_us": r.max_us,
                                             "runs": r.run_count, "overruns": r.overrun_count}
                                    for r in recs}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
