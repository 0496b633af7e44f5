"""``python -m sitl.soak [--sim-minutes 30] [--seed 0] [--json]``: missions back to back through one SITL.

A benchmark script (prints figures; no assertions): one ``python -m sitl --speedup max``; a
pymavlink ground station repeats, until the simulated time reaches ``--sim-minutes``: upload a
new seeded random mission (takeoff, 2-4 waypoints within 15 m, land) with the ground station's
mission client, download it and compare it semantically (``ground_station.mission_compare``:
exact within the storage quantisation), arm, AUTO, wait for the automatic disarm after landing.

It stops early, says why and exits with code 1 when the vehicle refuses to arm ("arming refused:
PreArm: battery low (8 %)": the reason is the vehicle's STATUSTEXT, and the simulated clock is
checked to be still running) or when simulated time really stops (no advance in ATTITUDE's
time_boot_ms for :data:`STALL_WALL_S` wall seconds of listening: a lockstep stall). The
simulated battery is ``--battery-mah`` (default 100 Ah, so it outlasts 30 minutes of missions;
with the firmware's default 5 Ah, seed 0, the 51st arm is refused at 1558 s simulated, 18 % left:
"arming refused: PreArm: battery low (18 %)" -- issue 9's "stall" at 1557.4 s).

Printed per mission and at the end: missions flown / exact / completed, the firmware's and the
plant's resident memory (``/proc/PID/status`` VmRSS) at the first and the last mission and their
ratio, and the firmware's task overruns from TASK_STATS (a cumulative count; also as a rate per
simulated minute over the first and the second half of the missions), so memory growth or a
growing overrun rate shows. Overruns are CPU-time budget misses of this machine's Python, so they
depend on the load of the machine. ``--json``: the last line is one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mavlink_defs
from firmware_py.lib.geo import LocalFrame
from ground_station.mission_client import download_mission, upload_mission
from ground_station.mission_compare import compare_missions
from ground_station.missionfile import MissionItem
from ground_station.profiles import ASMC
from sitl.__main__ import free_udp_port, parse_child_pids
from sitl.plant_proc import ADAMA_HOME

D = mavlink_defs.load_dialect()
NAN = math.nan
STALL_WALL_S = 5.0  # no simulated-time advance for this long (wall, listening) = lockstep stalled


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def random_mission(rng: random.Random) -> list[MissionItem]:
    frame = LocalFrame(*ADAMA_HOME)
    h = ADAMA_HOME
    alt = rng.uniform(2.0, 5.0)

    def item(seq, fr, cmd, x, y, z, p2=0.0):
        return MissionItem(seq=seq, frame=fr, command=cmd, current=0, autocontinue=1, param1=0.0, param2=p2,
                           param3=0.0, param4=NAN, x=x, y=y, z=z)

    items = [item(0, 0, 16, h[0], h[1], h[2]), item(1, 3, 22, h[0], h[1], alt)]
    for _ in range(rng.randint(2, 4)):
        lat, lon, _ = frame.to_global(rng.uniform(-15, 15), rng.uniform(-15, 15), 0.0)
        items.append(item(len(items), 3, 16, round(lat, 7), round(lon, 7), alt, p2=0.5))
    lat, lon = items[-1].x, items[-1].y
    items.append(item(len(items), 3, 21, lat, lon, 0.0))
    return items


class Gcs:
    def __init__(self, port: int) -> None:
        self.conn = mavlink_defs.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                                    source_component=190)
        self.sim_ms = 0
        self.overruns: dict[str, int] = {}
        self.armed = False
        self.prearm_text = ""  # the vehicle's last "PreArm: ..." STATUSTEXT
        self._hb = 0.0

    def pump(self, timeout_s: float = 0.05):
        now = time.monotonic()
        if now - self._hb > 0.5:
            self._hb = now
            self.conn.mav.heartbeat_send(D.MAV_TYPE_GCS, D.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = self.conn.recv_match(blocking=True, timeout=timeout_s)
        out = []
        while m is not None:
            t = m.get_type()
            if t == "ATTITUDE":
                self.sim_ms = m.time_boot_ms
            elif t == "TASK_STATS":
                self.overruns[m.name] = m.overrun_count
            elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.armed = bool(m.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED)
            elif t == "STATUSTEXT" and m.text.startswith("PreArm:"):
                self.prearm_text = m.text
            out.append(m)
            m = self.conn.recv_match(blocking=False)
        return out

    def command(self, cmd: int, *p: float, timeout_s: float = 5.0) -> int:
        params = [*p, *([0.0] * (7 - len(p)))]
        for _ in range(3):
            self.conn.mav.command_long_send(1, 1, cmd, 0, *params)
            end = time.monotonic() + timeout_s / 3
            while time.monotonic() < end:
                for m in self.pump():
                    if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                        return int(m.result)
        raise RuntimeError(f"no COMMAND_ACK for {cmd}")

    def sim_advance_s(self, wall_s: float) -> float:
        """Listen for ``wall_s`` wall seconds; simulated seconds that passed meanwhile (ATTITUDE).
        The soak's clock moves only while it listens (the mission client discards telemetry), so a
        stall is judged here, never from the clock read between two missions."""
        t0_ms = self.sim_ms
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            self.pump()
        return (self.sim_ms - t0_ms) / 1000.0


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m sitl.soak", description=__doc__.split("\n")[0])
    ap.add_argument("--sim-minutes", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--battery-mah", type=float, default=100000.0,
                    help="simulated battery capacity BATT_CAPACITY, mAh (default 100000: outlasts the soak)")
    ap.add_argument("--json", action="store_true")
    return ap.parse_args(argv)


def _fly_one(gcs: Gcs, rng: random.Random, number: int, pids: list[int]) -> tuple[dict, str | None]:
    """Upload, compare, arm and fly one random mission in AUTO; (its row, why the soak stops or None)."""
    items = random_mission(rng)
    upload_mission(gcs.conn, items)
    exact = compare_missions(items, download_mission(gcs.conn), ASMC).same
    t0 = gcs.sim_ms
    gcs.prearm_text = ""
    stopped = arm_result = mode_result = None
    try:
        arm_result = gcs.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        mode_result = gcs.command(D.MAV_CMD_DO_SET_MODE, 1.0, 3.0) if arm_result == 0 else None
    except RuntimeError as e:  # no answer at all: the clock check below says whether it runs
        stopped = str(e)
    ok_auto = mode_result == 0
    if stopped is not None:
        pass
    elif arm_result != 0:
        stopped = f"arming refused: {gcs.prearm_text or f'COMMAND_ACK result {arm_result}'}"
    elif not ok_auto:
        stopped = f"AUTO refused: COMMAND_ACK result {mode_result}"
    end = time.monotonic() + 300.0
    last_ms, last_change = gcs.sim_ms, time.monotonic()
    while ok_auto and time.monotonic() < end:
        gcs.pump()
        if not gcs.armed and gcs.sim_ms - t0 > 3000:
            break
        if gcs.sim_ms != last_ms:
            last_ms, last_change = gcs.sim_ms, time.monotonic()
        elif time.monotonic() - last_change > STALL_WALL_S:
            stopped = f"simulated time stopped at {gcs.sim_ms / 1000.0:.1f} s: lockstep stalled"
            break
    row = {"mission": number, "items": len(items), "exact": exact,
           "completed": ok_auto and not gcs.armed, "flight_s": (gcs.sim_ms - t0) / 1000.0,
           "sim_time_s": gcs.sim_ms / 1000.0, "firmware_rss_kib": rss_kib(pids[0]),
           "plant_rss_kib": rss_kib(pids[1]), "overruns": sum(gcs.overruns.values())}
    print(f"mission {row['mission']:3d}: {row['items']} items, exact {exact}, completed "
          f"{row['completed']}, {row['flight_s']:.1f} s flight, sim {row['sim_time_s']:.0f} s, "
          f"RSS firmware {row['firmware_rss_kib']} KiB plant {row['plant_rss_kib']} KiB, "
          f"task overruns {row['overruns']}", flush=True)
    return row, stopped


def _explain_stop(gcs: Gcs, stopped: str, n_rows: int, err_path: Path) -> str:
    """Print why the soak ended early (is the simulated clock still running? the SITL's last words
    on a stall); returns ``stopped`` with the clock's state added."""
    if "stalled" not in stopped:  # a refusal: is the simulated clock still running?
        adv_s = gcs.sim_advance_s(2.0)
        clock = (f"simulated time still running ({adv_s:.1f} s in 2 s wall)" if adv_s > 0.0 else
                 f"and simulated time stopped at {gcs.sim_ms / 1000.0:.1f} s: lockstep stalled")
        stopped += f"; {clock}"
    print(f"soak: stopped at {gcs.sim_ms / 1000.0:.1f} s simulated after {n_rows} missions: "
          f"{stopped}", flush=True)
    if "stalled" in stopped:
        err = err_path.read_text()
        if "time frozen" not in err and "sensor timeout" not in err:
            # the plant says "time frozen" within 1 s of an unanswered step, the firmware
            # "sensor timeout" within 0.5 s without one: neither did, so the lockstep may
            # have run while this process heard no telemetry (starved, or its link lost)
            print("soak: neither the plant nor the firmware reported a freeze", flush=True)
        print(f"SITL stderr ({err_path}):\n" + "\n".join(err.splitlines()[-12:]), flush=True)
    return stopped


def _figures(rows: list[dict], wall0: float, stopped: str | None) -> dict:
    """The soak's summary figures from its per-mission rows."""
    first, last = rows[0], rows[-1]
    fig = {"missions": len(rows), "exact": sum(r["exact"] for r in rows),
           "completed": sum(r["completed"] for r in rows), "sim_time_s": last["sim_time_s"],
           "wall_time_s": time.monotonic() - wall0,
           "firmware_rss_kib": [first["firmware_rss_kib"], last["firmware_rss_kib"]],
           "firmware_rss_ratio": last["firmware_rss_kib"] / max(first["firmware_rss_kib"], 1),
           "plant_rss_kib": [first["plant_rss_kib"], last["plant_rss_kib"]],
           "plant_rss_ratio": last["plant_rss_kib"] / max(first["plant_rss_kib"], 1),
           "overruns": [first["overruns"], last["overruns"]], "stopped": stopped}
    half = len(rows) // 2
    if half >= 1:  # task overruns per simulated minute, first half of the missions vs second half
        a_s = rows[half - 1]["sim_time_s"] - first["sim_time_s"] + first["flight_s"]
        b_s = last["sim_time_s"] - rows[half - 1]["sim_time_s"]
        fig["overruns_per_min"] = [60.0 * (rows[half - 1]["overruns"]) / max(a_s, 1e-9),
                                   60.0 * (last["overruns"] - rows[half - 1]["overruns"]) / max(b_s, 1e-9)]
    return fig


def _print_figures(fig: dict) -> None:
    print(f"soak: {fig['missions']} missions in {fig['sim_time_s'] / 60:.1f} min simulated "
          f"({fig['wall_time_s']:.0f} s wall): exact {fig['exact']}, completed {fig['completed']}; "
          f"RSS firmware {fig['firmware_rss_kib'][0]} -> {fig['firmware_rss_kib'][1]} KiB "
          f"({fig['firmware_rss_ratio']:.3f}x), plant {fig['plant_rss_kib'][0]} -> "
          f"{fig['plant_rss_kib'][1]} KiB "
          f"({fig['plant_rss_ratio']:.3f}x); task overruns {fig['overruns'][0]} -> {fig['overruns'][1]} "
          f"(per simulated minute, first half vs second half of the missions: "
          f"{', '.join(f'{x:.1f}' for x in fig.get('overruns_per_min', []))})")


def main(argv: list[str] | None = None) -> int:
    a = _parse_args(argv)
    rng = random.Random(a.seed)
    port = free_udp_port()
    tmp = Path(tempfile.mkdtemp(prefix="soak_"))
    out = open(tmp / "sitl.out", "w+")  # noqa: SIM115
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "--speedup", "max", "--state-dir",
                             str(tmp / "state"), "--out", f"udpout:127.0.0.1:{port}",
                             "--sensors", "ideal"],  # the soak's figures are of the truth profile
                            stdout=out, stderr=open(tmp / "sitl.err", "w"))  # noqa: SIM115
    gcs = Gcs(port)
    rows: list[dict] = []
    stopped: str | None = None  # why the soak ended before --sim-minutes
    wall0 = time.monotonic()
    try:
        pids = None
        while pids is None:
            out.seek(0)
            pids = parse_child_pids(out.read())
            time.sleep(0.05)
        while gcs.sim_ms == 0:
            gcs.pump()
        fast = (("MIS_SPEED_M_S", 5.0), ("MIS_ACC_M_S2", 2.5), ("MIS_VZ_M_S", 2.0), ("LAND_SPEED", 1.0),
                ("BATT_CAPACITY", a.battery_mah))
        for name, value in fast:
            gcs.conn.mav.param_set_send(1, 1, name.encode(), value, D.MAV_PARAM_TYPE_REAL32)
        while gcs.sim_ms < a.sim_minutes * 60_000 and stopped is None:
            row, stopped = _fly_one(gcs, rng, len(rows) + 1, pids)
            rows.append(row)
        if stopped is not None:
            stopped = _explain_stop(gcs, stopped, len(rows), tmp / "sitl.err")
    finally:
        gcs.conn.close()
        proc.terminate()
        proc.wait(timeout=20)
        out.close()
    if not rows:
        print(f"soak: no mission flown ({stopped or 'zero --sim-minutes'})", file=sys.stderr)
        return 1
    fig = _figures(rows, wall0, stopped)
    _print_figures(fig)
    if a.json:
        print(json.dumps(fig))
    return 0 if stopped is None else 1


if __name__ == "__main__":
    raise SystemExit(main())
