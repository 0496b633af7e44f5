"""The ground station against the real SITL: `python -m sitl` and `python -m ground_station` as a
user runs them, over real UDP on 127.0.0.1.

Each SITL is started as a subprocess (``python -m sitl --speedup max --out udpout:127.0.0.1:PORT
--state-dir DIR``), stopped with SIGTERM in a fixture finalizer, and the finalizer asserts that
it exited 0 and that both of its children (firmware, plant: pids from its first stdout line) are
gone. The flights are module-scoped fixtures that start, fly and stop their own SITL, so at most
one SITL runs at a time (the lockstep pair uses both cores of this machine).

Bounds, and why
---------------
- Tracking error: the float ASMC tracks the min-jerk reference to about a centimetre on this
  mission (measured: 12 mm max, at the lift-off transient; 3 mm RMS). Bound 0.03 m max and
  0.01 m RMS: the fixed-point floor of issue 5 (<= 0.03 m peak on the thesis trajectory), 2.5x
  the measured value for run-to-run and machine variation, and still 16x below the 0.5 m
  acceptance radius, so a report whose reference is mistimed by even 20 ms (4 cm at 2 m/s)
  fails.
- Rebuilt reference vs the vehicle's own (ASMC_STATUS.pos_ref_ned): <= 2 mm. The rebuild uses
  the mission, the logged parameters and the WGS-84 tangent plane; measured 0.2 mm.
- Fixed-point flight: completes like the float one, max tracking error <= 1.5x float + 5 mm.
- Duration: vehicle time from AUTO to disarm, checked against the vehicle's own stamps and its
  heartbeats (1 Hz of vehicle time plus one at each arm/mode/disarm change): their count is
  within [duration - 1.5, duration + 4] (the log's wall span is several times shorter).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from sitl_process import SitlProcess

import mavlink_defs
from ground_station import cli
from ground_station import missionfile as mf

pytestmark = pytest.mark.slow  # starts processes / flies whole missions (make test-fast skips it)

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
THESIS = ROOT / "ground_station" / "missions" / "thesis.waypoints"
THESIS_PLAN = ROOT / "ground_station" / "missions" / "thesis.plan"
FIGURES = (
    "path_3d.png",
    "position.png",
    "tracking_error.png",
    "attitude.png",
    "rotors.png",
    "controller.png",
)
MAX_TRACK_M = 0.03
RMS_TRACK_M = 0.01
REF_GAP_M = 0.002
FLY_TIMEOUT_S = 90.0


# --------------------------------------------------------------------------- SITL process
class Sitl(SitlProcess):
    """The suite's SITL launcher (tests/support/sitl_process.py); ``stop()`` also asserts exit 0."""

    def stop(self) -> tuple[int, str, str]:
        rc, out, err = super().stop()
        assert rc == 0, f"python -m sitl exited {rc}: {err[-500:]}"
        return rc, out, err


@contextmanager
def running_sitl(tmp: Path, *extra: str, sensors: str | None = "ideal"):
    tmp.mkdir(parents=True, exist_ok=True)
    s = Sitl(tmp, *extra, sensors=sensors)
    try:
        yield s
    finally:
        s.stop()


@pytest.fixture
def sitl(tmp_path: Path):
    """One idle SITL for a test; terminated (and its children checked) in the finalizer."""
    with running_sitl(tmp_path / "sitl") as s:
        yield s


def gcs(args: list[str], capsys) -> tuple[int, str, str]:
    """The ground station's CLI in this process (same code as `python -m ground_station`)."""
    capsys.readouterr()
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- flights
def fly(tmp: Path, *sitl_args: str, report: bool, sensors: str | None = "ideal",
        fly_args: tuple[str, ...] = ()) -> dict:
    """Start a SITL, fly the thesis mission with `python -m ground_station fly`, stop the SITL
    (``sensors``: the profile; None: ``python -m sitl``'s default; ``fly_args``: more options of
    `fly`)."""
    log = tmp / "flight.tlog"
    rep = tmp / "report"
    with running_sitl(tmp / "sitl", *sitl_args, sensors=sensors) as s:
        cmd = [
            PY,
            "-m",
            "ground_station",
            "fly",
            str(THESIS),
            "--log",
            str(log),
            "--connect",
            s.connect,
            "--timeout",
            "20",
            "--json",
            *fly_args,
        ]
        if report:
            cmd += ["--report", str(rep)]
        t0 = time.monotonic()
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=FLY_TIMEOUT_S)
        wall_s = time.monotonic() - t0
    result = json.loads(p.stdout.strip().splitlines()[-1]) if p.stdout.strip() else {}
    return {
        "rc": p.returncode,
        "stdout": p.stdout,
        "stderr": p.stderr,
        "result": result,
        "log": log,
        "report": rep,
        "wall_s": wall_s,
    }


@pytest.fixture(scope="module")
def float_flight(tmp_path_factory) -> dict:
    return fly(tmp_path_factory.mktemp("float"), report=True)


@pytest.fixture(scope="module")
def fixed_flight(tmp_path_factory) -> dict:
    return fly(tmp_path_factory.mktemp("fixed"), "--controller", "asmc_fixed", report=False)


def log_facts(log: Path) -> dict:
    """What the vehicle itself said, read from the .tlog with pymavlink (not with our report)."""
    conn = mavlink_defs.mavlink_connection(str(log), robust_parsing=True)
    reached: list[int] = []
    t_vehicle = None
    t_auto = t_disarm = None
    hb_times: list[float] = []
    controller_ids: set[int] = set()
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            if m.get_srcSystem() != 1:
                continue
            typ = m.get_type()
            if typ in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
                t_vehicle = m.time_boot_ms * 1e-3
            elif typ in ("ASMC_STATUS", "ROTOR_STATUS"):
                t_vehicle = m.time_usec * 1e-6
            if typ == "ASMC_STATUS":
                controller_ids.add(m.controller_id)
            if typ == "MISSION_ITEM_REACHED" and (not reached or reached[-1] != m.seq):
                reached.append(m.seq)
            if typ == "HEARTBEAT" and t_vehicle is not None:
                armed = bool(m.base_mode & 128)
                hb_times.append(t_vehicle)
                if t_auto is None and armed and m.custom_mode == 3:
                    t_auto = t_vehicle
                if t_auto is not None and t_disarm is None and not armed:
                    t_disarm = t_vehicle
    finally:
        conn.close()
    return {
        "reached": reached,
        "t_auto": t_auto,
        "t_disarm": t_disarm,
        "controller_ids": controller_ids,
        "heartbeats_in_flight": sum(
            1 for t in hb_times if t_auto is not None and t_disarm is not None and t_auto < t <= t_disarm
        ),
    }


def check_flight(fl: dict) -> dict:
    assert fl["rc"] == 0, fl["stderr"][-2000:]
    s = fl["result"]["summary"]
    facts = log_facts(fl["log"])
    items = mf.read_wpl(THESIS)
    nav_seqs = list(range(1, len(items)))
    assert facts["reached"] == nav_seqs  # the vehicle reached every item, in order
    assert [e["seq"] for e in s["reached_events"]] == facts["reached"]
    assert s["completed"] is True
    for w in s["waypoints"]:
        assert w["reached"], w
        if w["acceptance_radius_m"] is not None:
            assert w["miss_distance_m"] <= w["acceptance_radius_m"], w
            assert w["distance_at_reached_m"] <= w["acceptance_radius_m"], w
        else:  # LAND: on the landing point
            assert w["miss_distance_m"] < 0.1, w
    te = s["tracking_error"]
    assert te["samples"] > 300  # 25 Hz over ~25 s of flight
    assert te["max_m"] < MAX_TRACK_M and te["rms_m"] < RMS_TRACK_M, te
    for axis in ("north", "east", "up"):
        assert te[f"max_abs_{axis}_m"] <= te["max_m"] + 1e-12
        assert te[f"rms_{axis}_m"] <= te[f"max_abs_{axis}_m"] + 1e-12
    assert s["reference_vs_vehicle_reference"]["samples"] > 300
    assert s["reference_vs_vehicle_reference_max_m"] < REF_GAP_M
    # duration in vehicle time: AUTO to disarm, as the vehicle's own stamps and heartbeats say
    assert s["duration_s"] == pytest.approx(facts["t_disarm"] - facts["t_auto"], abs=0.15)
    # 1 Hz heartbeats of vehicle time, plus one sent at once on each mode/arm/disarm change
    assert s["duration_s"] - 1.5 <= facts["heartbeats_in_flight"] <= s["duration_s"] + 4.0
    assert s["home_from"] == "HOME_POSITION"
    return {"summary": s, "facts": facts}


# --------------------------------------------------------------------------- tests
def test_fly_log_report_thesis_mission(float_flight: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import numpy as np

    got = check_flight(float_flight)
    s = got["summary"]
    assert got["facts"]["controller_ids"] == {0}  # asmc
    # the summary `fly` prints without --json: numbers, not dashes
    from ground_station.report import summary_lines

    printed = "\n".join(summary_lines(s))
    assert "–" not in printed and "COMPLETED" in printed, printed
    rep = float_flight["report"]
    for name in FIGURES:
        data = (rep / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
        img = mpimg.imread(rep / name)
        assert img.shape[0] >= 500 and img.shape[1] >= 800, (name, img.shape)
        ink = (img[..., :3].mean(axis=2) < 0.6).mean()  # fraction of dark pixels: lines, text
        assert 0.005 < ink < 0.5, (name, ink)
        assert np.unique(img[..., :3].reshape(-1, 3), axis=0).shape[0] > 50, name
    disk = json.loads((rep / "summary.json").read_text())
    assert disk["figures"] == list(FIGURES) and disk["figures_skipped"] == []
    assert disk["tracking_error"]["max_m"] == pytest.approx(s["tracking_error"]["max_m"])
    md = (rep / "summary.md").read_text()
    assert "**completed**" in md
    rows = [ln for ln in md.split("## Waypoints")[1].splitlines() if ln[:3].strip("| ").isdigit()]
    assert len(rows) == 5
    for ln in rows:  # miss distance and distance at reached: numbers, not dashes
        cells = [c.strip() for c in ln.strip().strip("|").split("|")]
        assert float(cells[4]) >= 0.0 and float(cells[6]) >= 0.0, ln
    # the log is standard: pymavlink's own mavlogdump reads it
    dump = subprocess.run(
        [PY, "-m", "pymavlink.tools.mavlogdump", "--types", "MISSION_ITEM_REACHED", str(float_flight["log"])],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert dump.returncode == 0 and dump.stdout.count("MISSION_ITEM_REACHED") >= 5, dump.stderr
    # the same report again from the log alone (`report LOG --out DIR`) gives the same numbers
    p = subprocess.run(
        [
            PY,
            "-m",
            "ground_station",
            "report",
            str(float_flight["log"]),
            "--out",
            str(rep.parent / "again"),
            "--json",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0, p.stderr
    again = json.loads(p.stdout.strip().splitlines()[-1])["summary"]
    assert again["tracking_error"]["max_m"] == pytest.approx(s["tracking_error"]["max_m"], abs=1e-9)
    assert again["duration_s"] == pytest.approx(s["duration_s"], abs=1e-9)


def test_default_profile_gps_flies_the_thesis_mission(tmp_path: Path) -> None:
    """`python -m sitl` as a user starts it (no --sensors: the gps profile, as ArduPilot's and PX4's
    SITL fly on a simulated GPS) and `ground_station fly`: arming waits for the estimator, the
    mission completes, the vehicle reports its estimator (ESTIMATOR_STATUS, ESTIMATOR_INNOVATIONS:
    sent only when it flies on modelled sensors) and the report draws the innovations. The plant's
    truth (``--sim-state``) reaches `fly` on its own link (``--truth``), as `make run` does: the
    log holds SIM_STATE and the report compares the estimate with it."""
    from sitl.__main__ import free_udp_port

    port = free_udp_port()
    fl = fly(tmp_path, "--sim-state", f"udpout:127.0.0.1:{port}", report=True, sensors=None,
             fly_args=("--truth", f"udpin:127.0.0.1:{port}"))
    assert fl["rc"] == 0, fl["stderr"][-2000:]
    s = fl["result"]["summary"]
    assert s["completed"] is True, s
    assert all(w["reached"] for w in s["waypoints"]), s["waypoints"]
    # the estimate follows the reference (the truth is the GPS's business: docs/sensors.md)
    assert s["tracking_error"]["max_m"] < 0.5, s["tracking_error"]
    conn = mavlink_defs.mavlink_connection(str(fl["log"]), robust_parsing=True)
    types: set[str] = set()
    while (m := conn.recv_msg()) is not None:
        types.add(m.get_type())
    conn.close()
    assert {"ESTIMATOR_STATUS", "ESTIMATOR_INNOVATIONS", "EKF_STATUS_REPORT", "SIM_STATE",
            "VIBRATION"} <= types
    assert (fl["report"] / "innovations.png").stat().st_size > 20_000
    # estimate vs truth: within the GPS's metre-level error, and not trivially zero
    assert (fl["report"] / "estimate_vs_truth.png").stat().st_size > 20_000
    rms = s["estimate_vs_truth_rms"]["position_m"]
    assert 0.0 < max(rms.values()) < 3.0, rms
    assert s["estimate_vs_truth_pairing"]["truth_rows"] > 100


def test_fixed_point_controller_flies_the_mission_like_float(float_flight: dict, fixed_flight: dict) -> None:
    fl = check_flight(float_flight)
    fx = check_flight(fixed_flight)
    assert fx["facts"]["controller_ids"] == {3}  # asmc_fixed
    f_max = fl["summary"]["tracking_error"]["max_m"]
    x_max = fx["summary"]["tracking_error"]["max_m"]
    assert x_max <= 1.5 * f_max + 0.005, (x_max, f_max)

    # same mission, same reference: from lift-off to disarm the flights take the same vehicle time
    # (to the landing detector), and so does the spool-up before lift-off (both controllers get the
    # firmware's spool parameters; the fixed-point one re-quantises them).
    def airborne_s(s: dict) -> float:
        return s["mission_end_t_s"] - s["reference"]["segments"][0]["t0_s"]

    def spool_s(s: dict) -> float:
        return s["reference"]["segments"][0]["t0_s"] - s["mission_start_t_s"]

    assert airborne_s(fx["summary"]) == pytest.approx(airborne_s(fl["summary"]), abs=0.5)
    assert 0.0 < spool_s(fl["summary"]) < 8.0
    assert spool_s(fx["summary"]) == pytest.approx(spool_s(fl["summary"]), abs=0.3)


def _items_equal(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        why = cli.same_item(x, y)
        assert why is None, f"item {x.seq}: {why}"


def test_upload_download_round_trip_wpl_and_plan(sitl: Sitl, tmp_path: Path, capsys) -> None:
    c = ["--connect", sitl.connect, "--timeout", "20", "-q"]
    # WPL up, WPL and .plan down
    code, _o, err = gcs(["upload", str(THESIS), *c], capsys)
    assert code == 0, err
    code, _o, err = gcs(["download", str(tmp_path / "down.waypoints"), *c], capsys)
    assert code == 0, err
    _items_equal(mf.read_wpl(THESIS), mf.read_wpl(tmp_path / "down.waypoints"))
    code, _o, err = gcs(["download", str(tmp_path / "down.plan"), *c], capsys)
    assert code == 0, err
    items, home = mf.read_plan(tmp_path / "down.plan")
    _items_equal(mf.read_wpl(THESIS), mf.with_home(items, home))
    # the bundled .plan up and down
    code, _o, err = gcs(["upload", str(THESIS_PLAN), *c], capsys)
    assert code == 0, err
    code, _o, err = gcs(["download", str(tmp_path / "down2.plan"), *c], capsys)
    assert code == 0, err
    a_items, a_home = mf.read_plan(THESIS_PLAN)
    b_items, b_home = mf.read_plan(tmp_path / "down2.plan")
    assert b_home == pytest.approx(a_home)
    _items_equal(mf.with_home(a_items, a_home), mf.with_home(b_items, b_home))


def qgc_plan(path: Path) -> dict:
    """A .plan as QGroundControl writes it for an ArduCopter: plannedHomePosition, a takeoff and
    waypoints whose unused params are null (QGC's NaN), geoFence and rallyPoints sections."""
    home = [8.54, 39.27, 1712.0]

    def item(n, cmd, params):
        return {
            "AMSLAltAboveTerrain": None,
            "Altitude": params[6],
            "AltitudeMode": 1,
            "autoContinue": True,
            "command": cmd,
            "doJumpId": n,
            "frame": 3,
            "params": params,
            "type": "SimpleItem",
        }

    plan = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 3,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": [
                item(1, 22, [0, 0, 0, None, 8.54, 39.27, 3]),
                item(2, 16, [0, 0, 0, None, 8.54004, 39.27002, 3]),
                item(3, 16, [2, 0.8, 0, None, 8.53998, 39.27003, 5]),
                item(4, 21, [0, 0, 0, None, 8.53998, 39.27003, 0]),
            ],
            "plannedHomePosition": home,
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    path.write_text(json.dumps(plan, indent=4))
    return plan


def test_qgc_plan_round_trip_home_and_nan_params(sitl: Sitl, tmp_path: Path, capsys) -> None:
    c = ["--connect", sitl.connect, "--timeout", "20", "-q"]
    src = tmp_path / "qgc.plan"
    plan = qgc_plan(src)
    items, home = mf.read_plan(src)
    assert home == tuple(plan["mission"]["plannedHomePosition"])
    assert all(math.isnan(it.param4) for it in items)  # null -> NaN
    code, _o, err = gcs(["upload", str(src), *c], capsys)
    assert code == 0, err
    code, _o, err = gcs(["download", str(tmp_path / "back.plan"), *c], capsys)
    assert code == 0, err
    b_items, b_home = mf.read_plan(tmp_path / "back.plan")
    assert b_home == pytest.approx(home)
    _items_equal(items, b_items)  # NaN survives the vehicle (float32 NaN) and the file (null)
    assert all(math.isnan(it.param4) for it in b_items)
    back = json.loads((tmp_path / "back.plan").read_text())
    assert [it["params"][3] for it in back["mission"]["items"]] == [None] * 4
    # the vehicle took home as item 0 (ArduPilot convention)
    code, _o, err = gcs(["download", str(tmp_path / "back.waypoints"), *c], capsys)
    assert code == 0, err
    w = mf.read_wpl(tmp_path / "back.waypoints")
    assert (w[0].x, w[0].y, w[0].z) == pytest.approx(home) and len(w) == len(items) + 1


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("3\t0\t3\t16\t0\t0\t0\t0\t95.0\t39.27\t2.0\t1", "lat"),  # latitude out of range
        ("3\t0\t3\t16\t0\t0\t0\t0\tnan\t39.27\t2.0\t1", "nan"),  # NaN coordinate
        ("3\t0\t3\t999\t0\t0\t0\t0\t8.54\t39.27\t2.0\t1", "999"),  # a command the vehicle lacks
    ],
)
def test_bad_waypoint_is_refused_and_the_vehicle_keeps_its_mission(
    sitl: Sitl, tmp_path: Path, capsys, line: str, reason: str
) -> None:
    c = ["--connect", sitl.connect, "--timeout", "20", "-q"]
    code, _o, err = gcs(["upload", str(THESIS), *c], capsys)
    assert code == 0, err
    code, _o, err = gcs(["download", str(tmp_path / "before.waypoints"), *c], capsys)
    assert code == 0, err
    lines = THESIS.read_text().splitlines()
    bad = tmp_path / "bad.waypoints"
    bad.write_text("\n".join([*lines[:4], line, *lines[5:]]) + "\n")  # replaces item 3 (file line 5)
    code, out, err = gcs(["upload", str(bad), *c], capsys)
    assert code == cli.EXIT_USAGE
    assert len(err.strip().splitlines()) == 1 and str(bad) in err and reason in err.lower(), err
    assert "line 5" in err or "item 3" in err, err
    code, _o, err = gcs(["download", str(tmp_path / "after.waypoints"), *c], capsys)
    assert code == 0, err
    _items_equal(mf.read_wpl(tmp_path / "before.waypoints"), mf.read_wpl(tmp_path / "after.waypoints"))
