"""Ground station against each autopilot profile: scripted ArduCopter / PX4 / project doubles over
real loopback UDP (tests/gs_autopilot_double.py), the semantic mission comparison, and `fly`
through a 30 %-each-way lossy link (tests/gs_lossy_link.py)."""

from __future__ import annotations

import io
import json
import math
import socket
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from gs_autopilot_double import ScriptedAutopilot
from gs_lossy_link import LossyLink

from ground_station import cli
from ground_station.mission_compare import compare_missions
from ground_station.missionfile import MissionItem, read_wpl
from ground_station.profiles import ARDUCOPTER, ASMC, PX4, detect

HOME = (-35.363261, 149.165230, 584.09)


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def write_mission(path: Path, *, ending: str = "land", waypoints: int = 2) -> Path:
    lat, lon, alt = HOME
    rows = [(0, 0, 16, 0, 0, lat, lon, alt), (1, 3, 22, 0, 0, 0, 0, 10.0)]
    for k in range(waypoints):
        rows.append((len(rows), 6, 16, 0, 1.0, lat + 0.0002 * (k + 1), lon + 0.0001652299 * (k % 2), 10.0))
    rows.append(
        (len(rows), 3, 21, 0, 0, 0, 0, 0.0) if ending == "land" else (len(rows), 3, 20, 0, 0, 0, 0, 0.0)
    )
    text = "QGC WPL 110\n" + "".join(
        f"{i}\t0\t{fr}\t{c}\t{p1}\t{p2}\t0\t0\t{x:.7f}\t{y:.10f}\t{z}\t1\n"
        for i, fr, c, p1, p2, x, y, z in rows
    )
    path.write_text(text)
    return path


def item(seq=1, frame=6, command=16, x=-35.3630, y=149.1652299, z=10.0, **kw) -> MissionItem:
    p = dict(param1=0.0, param2=0.0, param3=0.0, param4=0.0)
    p.update(kw)
    return MissionItem(seq=seq, frame=frame, command=command, current=0, autocontinue=1, x=x, y=y, z=z, **p)


@pytest.fixture
def autopilot(request):
    port = free_udp_port()
    ap = ScriptedAutopilot(request.param, port)
    ap.gcs_port = port
    yield ap
    ap.close()


def run(args: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# --------------------------------------------------------------------------- profiles, comparison
def test_profile_detection_from_heartbeat_and_autopilot_version() -> None:
    class Av:
        flight_custom_version = list(b"asmcpy\0\0")

    class Other:
        flight_custom_version = b"4.7.0dev"

    assert detect(3, 2, Av()) is ASMC
    assert detect(3, 2, Other()) is ARDUCOPTER and detect(3, 2, None) is ARDUCOPTER
    assert detect(12, 2, None) is PX4
    assert PX4.mode("AUTO").custom_mode == (4 << 16) | (4 << 24) and PX4.mode("AUTO").set_params == (1, 4, 4)
    assert ARDUCOPTER.to_si("land_speed", {"LAND_SPEED": 50.0}) == pytest.approx(0.5)
    assert ASMC.to_si("land_speed", {"LAND_SPEED": 0.5}) == pytest.approx(0.5)
    assert ARDUCOPTER.to_si("wp_radius", {"WPNAV_RADIUS": 200.0}) == pytest.approx(2.0)


def test_comparison_accepts_equivalences_and_catches_real_differences() -> None:
    home = item(seq=0, frame=0, x=HOME[0], y=HOME[1], z=584.0900268554688)
    sent = [home, item(param2=1.0), item(seq=2, command=21, frame=3, x=0.0, y=0.0, z=0.0, param4=math.nan)]
    stored = [
        item(seq=0, frame=0, x=HOME[0], y=HOME[1], z=584.09),  # cm altitude, home
        item(frame=3, param2=0.0),  # INT twin, ignored acceptance radius
        item(seq=2, command=21, frame=3, x=0.0, y=0.0, z=0.0, param4=1.0),
    ]
    cmp = compare_missions(sent, stored, ARDUCOPTER)
    assert cmp.same, cmp.differences
    assert len(cmp.notes) >= 3
    # float32 longitude (the legacy MISSION_ITEM): 0.5 m at 149 deg is a real difference
    lossy = list(stored)
    lossy[1] = item(frame=3, y=149.1652352)
    cmp = compare_missions(sent, lossy, ARDUCOPTER)
    assert not cmp.same and "position" in cmp.differences[0]
    # 2 cm of altitude, another command, a missing item: real
    assert not compare_missions(sent, [stored[0], item(frame=3, z=10.02), stored[2]], ARDUCOPTER).same
    assert not compare_missions(sent, [stored[0], item(frame=3, command=19), stored[2]], ARDUCOPTER).same
    assert not compare_missions(sent, stored[:2], ARDUCOPTER).same
    # the project's firmware uses the acceptance radius: a changed param2 is real there
    assert not compare_missions(sent[1:2], [item(param2=0.0)], ASMC).same
    # absolute vs relative altitude is real
    assert not compare_missions(sent[1:2], [item(frame=0, param2=1.0)], ASMC).same


# --------------------------------------------------------------------------- the doubles
@pytest.mark.parametrize("autopilot", ["arducopter"], indirect=True)
def test_arducopter_upload_answers_legacy_request_with_int_and_download_is_exact(
    autopilot: ScriptedAutopilot, tmp_path: Path, capsys
) -> None:
    f = write_mission(tmp_path / "m.waypoints")
    conn = f"udpin:127.0.0.1:{autopilot.gcs_port}"
    code, out, err = run(["upload", str(f), "--connect", conn, "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["autopilot"] == "arducopter"
    assert autopilot.legacy_items == 0 and "MISSION_ITEM_INT" in autopilot.received
    sent = read_wpl(f)
    assert autopilot.items[2]["y"] == round(sent[2].y * 1e7)  # degE7 exact: 149.1652299 stays
    back = tmp_path / "back.waypoints"
    code, _out, err = run(["download", str(back), "--connect", conn], capsys)
    assert code == 0, err
    assert compare_missions(sent, read_wpl(back), ARDUCOPTER).same
    assert "MISSION_REQUEST_INT" in autopilot.received


def _upload_to_booting(kind: str, tmp_path: Path, capsys, boot_s: float = 60.0):
    """`upload` to a scripted `kind` that refuses MISSION_COUNT for `boot_s`; the double (closed),
    exit code, stdout, stderr and the command's wall time."""
    port = free_udp_port()
    ap = ScriptedAutopilot(kind, port, boot_s=boot_s)
    try:
        f = write_mission(tmp_path / "m.waypoints")
        t0 = time.monotonic()
        code, out, err = run(["upload", str(f), "--connect", f"udpin:127.0.0.1:{port}"], capsys)
        return ap, code, out, err, time.monotonic() - t0
    finally:
        ap.close()


def test_a_lost_final_ack_is_settled_by_a_download_not_reported_as_arducopters_refusal(
    tmp_path: Path, capsys
) -> None:
    """The vehicle took the plan but its MISSION_ACK(ACCEPTED) was lost: the re-sent last item meets
    ArduCopter's MISSION_ACK(MAV_MISSION_ERROR) for an item outside an upload. That is no refusal:
    the upload downloads at once (one re-send, no 20 silent time-outs) and succeeds."""
    port = free_udp_port()
    ap = ScriptedAutopilot("arducopter", port)
    ap.final_acks_to_drop = 1
    try:
        f = write_mission(tmp_path / "m.waypoints")
        code, out, err = run(["upload", str(f), "--connect", f"udpin:127.0.0.1:{port}"], capsys)
        assert code == 0, err
        assert "final MISSION_ACK lost" in out + err and "MAV_MISSION_ERROR" in out + err
        n = len(read_wpl(f))
        assert len(ap.items) == n and ap.final_acks_to_drop == 0
        assert ap.received.count("MISSION_ITEM_INT") == n + 1  # the last item re-sent once
        assert ap.received.count("MISSION_REQUEST_INT") == n  # the verifying download
    finally:
        ap.close()


def _upload_to_a_faulty_arducopter(tmp_path: Path, capsys, waypoints: int, **faults):
    """Upload a mission of ``waypoints`` to a scripted ArduCopter with ``faults`` (its test knobs,
    e.g. requests_to_drop); the upload must succeed and the vehicle hold the plan exactly (home,
    item 0, is its own). Returns the (closed) double and the plan."""
    port = free_udp_port()
    ap = ScriptedAutopilot("arducopter", port)
    for k, v in faults.items():
        setattr(ap, k, v)
    try:
        f = write_mission(tmp_path / "m.waypoints", waypoints=waypoints)
        code, _out, err = run(["upload", str(f), "--connect", f"udpin:127.0.0.1:{port}", "-q"], capsys)
        assert code == 0, err
        plan = read_wpl(f)
        assert len(ap.items) == len(plan)
        assert [it["x"] for it in ap.items[1:]] == [round(it.x * 1e7) for it in plan[1:]]
    finally:
        ap.close()
    return ap, plan


def test_a_lost_request_costs_one_round_trip_not_arducopters_one_second_re_request(
    tmp_path: Path, capsys
) -> None:
    """ArduCopter's request for item 3 is lost: the re-sent item 2 meets INVALID_SEQUENCE and
    nothing else (ArduCopter re-requests only 1 s later). The upload takes that ACK as the request
    for item 3 and goes on at once: the double's 1-s timer never fires."""
    ap, _plan = _upload_to_a_faulty_arducopter(tmp_path, capsys, 4, requests_to_drop={3})
    assert not ap.requests_to_drop and ap.timer_rerequests == 0


def test_a_stale_invalid_sequence_leads_the_upload_ahead_by_a_bounded_number_of_items(
    tmp_path: Path, capsys
) -> None:
    """Both copies of item 3 are lost and a stale INVALID_SEQUENCE (the answer to an earlier
    duplicate) arrives while the upload waits on the re-send: it may guess ahead, but never more
    than GUESS_AHEAD + 1 items past the vehicle's request (ArduCopter refuses every item but the
    one it waits for with the same ACK, so the copies of a guessed item mislead it again); the
    vehicle's 1-s re-request brings the upload back (review12 M3: the upload ran on to the last
    item, 28 items ahead, and sat at "last item re-sent")."""
    from ground_station.mission_client import GUESS_AHEAD

    ap, _plan = _upload_to_a_faulty_arducopter(tmp_path, capsys, 7, item_copies_to_drop={3: 2},
                                               stale_ack_on_copy=(3, 2))
    assert ap.item_copies[3] >= 3 and 1 <= ap.max_items_ahead <= GUESS_AHEAD + 1 < 6
    assert ap.timer_rerequests >= 1  # the vehicle's own re-request of item 3 brought it back


def test_a_lost_first_request_re_sends_the_count_and_the_upload_goes_on(tmp_path: Path, capsys) -> None:
    """The request for item 0 is lost: the count is re-sent (no item sent yet, nothing to guess
    from) and the vehicle's answer to it carries the upload on (a review fix crashed here once:
    the guess bound compared the item not yet sent)."""
    ap, _plan = _upload_to_a_faulty_arducopter(tmp_path, capsys, 3, requests_to_drop={0})
    assert not ap.requests_to_drop and ap.received.count("MISSION_COUNT") >= 2


def test_identify_times_the_link_so_the_upload_starts_with_a_measured_time_out() -> None:
    from ground_station.link import Vehicle
    from ground_station.mission_client import ITEM_TIMEOUT_S, MIN_TIMEOUT_S, round_trip
    from ground_station.output import Out

    port = free_udp_port()
    ap = ScriptedAutopilot("arducopter", port)
    v = Vehicle(f"udpin:127.0.0.1:{port}", baud=115200, timeout_s=5.0, out=Out(json=False, quiet=True))
    try:
        v.wait_vehicle()
        assert round_trip(v.master).samples == 0
        v.identify()
        rt = round_trip(v.master)
        assert v.autopilot_version is not None and rt.samples == 1
        assert rt.timeout_s(ITEM_TIMEOUT_S, MIN_TIMEOUT_S) < ITEM_TIMEOUT_S  # not the unmeasured 250 ms
    finally:
        v.close()
        ap.close()


def test_upload_to_a_booting_arducopter_waits_until_it_takes_the_mission(tmp_path: Path, capsys) -> None:
    """ArduCopter refuses MISSION_COUNT with NO_SPACE ("Only 0 items are supported") until its
    mission storage is up; the upload is re-tried with a note that quotes the vehicle."""
    port = free_udp_port()
    ap = ScriptedAutopilot("arducopter", port, boot_s=2.5)
    try:
        f = write_mission(tmp_path / "m.waypoints")
        code, out, err = run(["upload", str(f), "--connect", f"udpin:127.0.0.1:{port}"], capsys)
        assert code == 0, err
        assert ap.count_refusals >= 1 and len(ap.items) == len(read_wpl(f))
        notes = [ln for ln in (out + err).splitlines() if "may still be booting" in ln]
        assert notes and "MAV_MISSION_NO_SPACE" in notes[0]
        assert "Only 0 items are supported" in out + err
    finally:
        ap.close()


def test_no_space_from_the_project_firmware_is_final_at_once(tmp_path: Path, capsys) -> None:
    """Only ArduCopter's boot is waited out: the project firmware's NO_SPACE (a mission too long)
    is an error at once, without the boot grace's re-tries."""
    ap, code, out, err, took_s = _upload_to_booting("asmc", tmp_path, capsys)
    assert code == 4 and ap.count_refusals == 1
    assert took_s < 5.0  # identify (<= 2 s) + one refusal, no 15 s of re-tries
    assert "MAV_MISSION_NO_SPACE" in err.strip().splitlines()[-1] and "booting" not in out + err


@pytest.mark.slow
def test_fly_a_booting_arducopter_arms_in_guided_once_it_has_a_position(tmp_path: Path, capsys) -> None:
    """ArduCopter fresh from boot: STABILIZE, mission storage not up for 1.5 s, no position for
    4 s. `fly` must not arm in STABILIZE (AUTO would then be refused for want of a position): it
    waits out the refused GUIDED and flies."""
    port = free_udp_port()
    ap = ScriptedAutopilot("arducopter", port, boot_s=1.5, position_s=4.0, start_mode="STABILIZE")
    try:
        f = write_mission(tmp_path / "m.waypoints")
        code, out, err = run(["fly", str(f), "--connect", f"udpin:127.0.0.1:{port}", "--log",
                              str(tmp_path / "f.tlog"), "--json"], capsys)
        assert code == 0, err
        assert json.loads(out)["summary"]["completed"]
        assert ap.count_refusals >= 1 and ap.flights == 1 and ap.armed_in == ["GUIDED"]
        assert ap.received.count("COMMAND_LONG") >= 3  # GUIDED re-tried while it had no position
    finally:
        ap.close()


def test_upload_refused_past_the_boot_grace_is_one_line_with_the_vehicles_reason(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    from ground_station import clients

    monkeypatch.setattr(clients, "BOOT_GRACE_S", 2.0)
    ap, code, _out, err, took_s = _upload_to_booting("arducopter", tmp_path, capsys)
    assert code == 4  # EXIT_REFUSED
    assert took_s < 10.0
    last = err.strip().splitlines()[-1]
    assert "MAV_MISSION_NO_SPACE" in last and '"Only 0 items are supported"' in last
    assert ap.items == []


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["arducopter"], indirect=True)
def test_arducopter_fly_twice_land_then_rtl_with_report(
    autopilot: ScriptedAutopilot, tmp_path: Path, capsys
) -> None:
    conn = f"udpin:127.0.0.1:{autopilot.gcs_port}"
    for k, ending in enumerate(("land", "land", "rtl")):
        f = write_mission(tmp_path / f"m{k}.waypoints", ending=ending)
        t0 = time.monotonic()
        code, out, err = run(
            [
                "fly",
                str(f),
                "--connect",
                conn,
                "--log",
                str(tmp_path / f"f{k}.tlog"),
                "--report",
                str(tmp_path / f"r{k}"),
                "--json",
            ],
            capsys,
        )
        assert code == 0, err
        assert time.monotonic() - t0 < 20.0
        s = json.loads(out)["summary"]
        assert s["autopilot"] == "ArduCopter" and s["completed"]
        assert s["reference"]["acceptance_radius_m"] == pytest.approx(2.0)  # WPNAV_RADIUS 200 cm
        assert "cross_track_error" in s and s["tracking_error"] == {}
        wp = [w for w in s["waypoints"] if w["command"] == "NAV_WAYPOINT"]
        misses = [(w["seq"], w["miss_distance_m"], w["started"], w["reached"]) for w in wp]
        assert wp and all(w["within_acceptance_radius"] for w in wp), (k, misses, s["reached_events"])
        md = (tmp_path / f"r{k}" / "summary.md").read_text()
        assert "ArduCopter" in md and "min-jerk" not in md
    assert autopilot.flights == 3
    assert autopilot.arm_refusals == 0  # it switched to GUIDED itself after the AUTO landing


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4"], indirect=True)
def test_px4_fly_uses_main_sub_modes_and_no_home_item(
    autopilot: ScriptedAutopilot, tmp_path: Path, capsys
) -> None:
    conn = f"udpin:127.0.0.1:{autopilot.gcs_port}"
    f = write_mission(tmp_path / "m.waypoints")
    code, out, err = run(
        ["fly", str(f), "--connect", conn, "--log", str(tmp_path / "f.tlog"), "--json"], capsys
    )
    assert code == 0, err
    s = json.loads(out)["summary"]
    assert s["autopilot"] == "PX4 multicopter" and s["completed"]
    assert len(autopilot.items) == len(read_wpl(f)) - 1 and autopilot.items[0]["command"] == 22


@pytest.mark.parametrize("autopilot", ["asmc"], indirect=True)
def test_project_identity_from_autopilot_version(
    autopilot: ScriptedAutopilot, tmp_path: Path, capsys
) -> None:
    f = write_mission(tmp_path / "m.waypoints")
    code, out, err = run(
        ["upload", str(f), "--connect", f"udpin:127.0.0.1:{autopilot.gcs_port}", "--json"], capsys
    )
    assert code == 0, err
    assert json.loads(out)["autopilot"] == "asmc"


def test_unknown_autopilot_profile_is_one_line(capsys) -> None:
    code, _out, err = run(["upload", "x.waypoints", "--autopilot", "inav"], capsys)
    assert code == 2 and err.count("\n") == 1


# --------------------------------------------------------------------------- lossy link
class _PerThreadStderr:
    """sys.stderr that keeps each thread's writes apart (the lossy trials run two at a time)."""

    def __init__(self) -> None:
        self._local = threading.local()

    def begin(self) -> None:
        self._local.buf = io.StringIO()

    def text(self) -> str:
        return self._local.buf.getvalue()

    def write(self, text: str) -> int:
        buf = getattr(self._local, "buf", None)
        return buf.write(text) if buf is not None else len(text)

    def flush(self) -> None:
        pass


def _lossy_trial(trial: int, tmp_path: Path, err: _PerThreadStderr) -> tuple[float, bool, str]:
    """One trial of the lossy floor: the 20-item upload's wall time (inf if it failed), whether
    `fly` completed, and the ground station's last error line of the trial."""
    gcs_port = free_udp_port()
    link = LossyLink(gcs_port, 0.3, seed=trial)
    ap = ScriptedAutopilot("arducopter", link.vehicle_port, speed_m_s=LOSSY_SPEED_M_S)
    err.begin()
    try:
        conn = f"udpin:127.0.0.1:{gcs_port}"
        f20 = write_mission(tmp_path / f"u{trial}.waypoints", waypoints=17)
        t0 = time.monotonic()
        code = cli.main(["upload", str(f20), "--connect", conn, "-q"])
        upload_s = time.monotonic() - t0 if code == 0 else math.inf
        f = write_mission(tmp_path / f"m{trial}.waypoints")
        code = cli.main(["fly", str(f), "--connect", conn, "--log", str(tmp_path / f"f{trial}.tlog"), "-q",
                         "--link-lost-s", "8"])
        return upload_s, code == 0, (err.text().strip().splitlines() or [""])[-1]
    finally:
        ap.close()
        link.close()


#: The scripted vehicle's speed in the lossy trials: a takeoff, two waypoints and a landing in
#: about 2 s of flight. (It was 12 m/s; at 40 m/s the final descent is 0.25 s long, and a flight
#: was lost when its one MISSION_CURRENT naming the LAND was: legs.completed no longer relies on it.)
LOSSY_SPEED_M_S = 40.0


@pytest.mark.slow
def test_fly_through_30_percent_loss_each_way(tmp_path: Path, monkeypatch) -> None:
    """Floor (issue 9): fly completes >= 9 of 10 at 30 % drop both ways; 20-item upload median <= 5 s.
    Each trial has its own port, lossy link (seed = trial) and scripted ArduCopter; two trials run
    at a time (threads), so every upload is timed while another trial loads the same process."""
    err = _PerThreadStderr()
    monkeypatch.setattr(sys, "stderr", err)
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda k: _lossy_trial(k, tmp_path, err), range(10)))
    upload_s = [r[0] for r in results]
    done = sum(r[1] for r in results)
    failed = [(k, r[2]) for k, r in enumerate(results) if not r[1]]
    print(
        f"lossy 30 %: fly {done}/10, 20-item upload median {statistics.median(upload_s):.2f} s, "
        f"max {max(upload_s):.2f} s; failed flights (trial, last line): {failed}", file=sys.__stdout__
    )
    assert done >= 9, failed
    assert statistics.median(upload_s) <= 5.0, upload_s
