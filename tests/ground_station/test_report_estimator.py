"""The report's estimator part (innovations.png, summary.json's ``estimator``) and the pairing of
the estimate with the plant's truth (SYSTEM_TIME-stamped SIM_STATE, the estimate interpolated)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

import mavlink_defs
from firmware_py.lib.geo import LocalFrame
from firmware_py.lib.rotation import quat_from_euler_zyx
from ground_station.analysis import estimate_vs_truth
from ground_station.record import FlightRecord, read_log
from sitl.plant import PlantState
from sitl.plant_proc import ADAMA_HOME, SIM_COMPID, SIM_SYSID, sim_state_bytes, truth_time_bytes

D = mavlink_defs.load_dialect()
ROOT = Path(__file__).resolve().parents[2]
TAKEOFF_LAND = ("QGC WPL 110\n0\t0\t0\t16\t0.0\t0.0\t0.0\t0.0\t8.54\t39.27\t1712.0\t1\n"
                "1\t0\t3\t22\t0.0\t0.0\t0.0\t0.0\t8.54\t39.27\t1.0\t1\n"
                "2\t0\t3\t21\t0.0\t0.0\t0.0\t0.0\t8.54\t39.27\t0.0\t1\n")


def _truth(t: float) -> tuple:
    """A truth accelerating north at 1 m/s^2 from 2 m/s, yawing at 0.5 rad/s."""
    return ((2.0 * t + 0.5 * t * t, 0.0, -1.0), (2.0 + t, 0.0, 0.0), (0.0, 0.0, 0.5 * t))


def _synthetic_record(stamp_sender: tuple[int, int]) -> FlightRecord:
    """The estimate equal to the truth, sent at 25 Hz 10 or 30 ms off the truth's 10 Hz; each SIM_STATE
    preceded by a SYSTEM_TIME from ``stamp_sender`` (sysid, compid) carrying the truth's time."""
    gcs = D.MAVLink(None, srcSystem=255, srcComponent=190)
    veh = D.MAVLink(None, srcSystem=1, srcComponent=1)
    plant = D.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
    stamper = D.MAVLink(None, srcSystem=stamp_sender[0], srcComponent=stamp_sender[1])
    frame = LocalFrame(*ADAMA_HOME)
    rec = FlightRecord()

    def feed(buf: bytes) -> None:
        for m in gcs.parse_buffer(buf):
            rec.feed(m)

    feed(veh.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_GENERIC, 0, 0, 3).pack(veh))
    for ms in range(10, 3000, 10):
        t = ms * 1e-3
        if ms % 40 == 10:  # the estimate at 25 Hz: 0.01, 0.05, 0.09, 0.13, ...
            p, v, e = _truth(t)
            feed(veh.local_position_ned_encode(ms, *p, *v).pack(veh))
            feed(veh.attitude_encode(ms, *e, 0.0, 0.0, 0.5).pack(veh))
        if ms % 100 == 0:  # the truth at 10 Hz, after the step's telemetry
            p, v, e = _truth(t)
            st = PlantState(time_s=t, pos_ned_m=p, vel_ned_m_s=v, quat_wxyz=quat_from_euler_zyx(*e),
                            euler_rad=e, euler_rate_rad_s=(0.0, 0.0, 0.5), rates_body_rad_s=(0.0, 0.0, 0.5),
                            omega_rad_s=(0.0,) * 4, accel_ned_m_s2=(1.0, 0.0, 0.0), on_ground=False)
            feed(truth_time_bytes(stamper, ms * 1000))
            feed(sim_state_bytes(plant, st, frame, 9.81))
    return rec


def test_truth_stamped_by_its_sender_pairs_with_the_interpolated_estimate():
    rec = _synthetic_record((SIM_SYSID, SIM_COMPID))
    assert rec.truth_stamped == len(rec.truth) == 29
    assert [round(t[0], 3) for t in rec.truth[:2]] == [0.1, 0.2]
    new = estimate_vs_truth(rec, ADAMA_HOME)
    old = estimate_vs_truth(rec, ADAMA_HOME, old_pairing=True)
    # the interpolation between 40 ms samples at 1 m/s^2 is off by a dt^2 / 8 = 0.2 mm at most; the
    # truth's lat_int (1e-7 deg: 11 mm) rounds north by up to 5.6 mm
    assert max(abs(r[0]) for r in new["pos"]) < 0.006 and max(abs(r[0]) for r in new["vel"]) < 1e-5
    assert max(abs(r[2]) for r in new["att"]) < 1e-6  # yaw: the short way round
    # the old pairing (the vehicle's last stamp, 10 or 30 ms early): velocity 1 m/s^2 x 10/30 ms,
    # position (2..4.9 m/s) x 10/30 ms
    assert old["rms"]["pos"][0] > 0.05 and 0.02 < old["rms"]["vel"][0] < 0.025


def test_a_system_time_from_another_sender_does_not_stamp_the_truth():
    rec = _synthetic_record((1, 1))  # the vehicle's SYSTEM_TIME, not the plant's
    assert rec.truth_stamped == 0 and len(rec.truth) == 29
    assert all(t[0] == tv for t, tv in zip(rec.truth, rec.truth_vehicle_t))  # the vehicle's last stamp
    assert [round(t[0], 3) for t in rec.truth[:2]] == [0.09, 0.17]


@pytest.mark.slow
def test_ideal_flight_truth_and_estimate_agree_once_paired_by_the_plant_stamp(tmp_path):
    """With ``ideal`` the estimate is the truth: whatever remains is the pairing's error."""
    from sitl.sim import SimConfig, run_mission

    mission = tmp_path / "tl.waypoints"
    mission.write_text(TAKEOFF_LAND)
    run_mission(SimConfig(trajectory=str(mission), sensors="ideal"), tmp_path / "out")
    rec = read_log(tmp_path / "out" / "flight.tlog")
    assert rec.truth_stamped == len(rec.truth) > 50
    new = estimate_vs_truth(rec, ADAMA_HOME)
    old = estimate_vs_truth(rec, ADAMA_HOME, old_pairing=True)
    assert len(new["pos"]) >= len(rec.truth) - 2
    assert max(max(abs(c) for c in r) for r in new["pos"]) < 1e-3
    assert new["rms"]["vel"][2] < 0.005 and max(new["rms"]["att"]) < 1e-4
    # the old pairing's vertical-velocity error is the flight's (0.0175 m/s since the controller's 1 mm/s
    # lift-off floor, > 0.02 before): asserted at 3x the new pairing's bound
    assert max(max(abs(c) for c in r) for r in old["pos"]) > 0.005 and old["rms"]["vel"][2] > 0.015


@pytest.mark.slow
def test_gps_flight_report_draws_innovations_and_test_ratios(tmp_path):
    """A takeoff-and-land on ``gps`` (seed 0, 12 s simulated): innovations.png and the summary's
    numbers, checked against the log's messages themselves; a consistent estimator rejects little
    (0 % of ESTIMATOR_STATUS samples over 1 on main 3d44d45; seed 1 then rejected 13 %, GPS
    velocity from 11.5 s, around the touchdown)."""
    from ground_station.report import write_report

    mission = tmp_path / "tl.waypoints"
    mission.write_text(TAKEOFF_LAND)
    r = subprocess.run([sys.executable, "-m", "sitl.sim", "--mission", str(mission), "--sensors", "gps",
                        "--seed", "0", "--out", str(tmp_path / "fl")], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert "sim: completed" in r.stdout, r.stdout + r.stderr  # exit 1: "DIVERGED" (GPS-sized errors)
    rec = read_log(tmp_path / "fl" / "flight.tlog")
    s = write_report(rec, tmp_path / "rep")
    png = tmp_path / "rep" / "innovations.png"
    assert "innovations.png" in s["figures"] and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    # VIBRATION (the firmware's IMU monitor): small levels without rotor vibration, no clipping
    vib = summary["vibration"]
    assert "vibration.png" in s["figures"] and vib["samples"] >= 10 and vib["clipping"] == [0, 0, 0]
    assert 0.0 < max(vib["median_m_s2"].values()) < 0.5 and max(vib["max_m_s2"].values()) < 30.0, vib
    est = summary["estimator"]
    assert est["gate_sigma"] == 5.0 and set(est["innovations"]) == {"gps_pos", "gps_vel", "baro"}
    assert set(est["innovations"]["gps_vel"]) == {"north", "east", "down"}
    fixes = rec.innovations[-1]["gps_count"]
    for key, unit, worst in (("gps_pos", "m", 1.0), ("gps_vel", "m_s", 0.5), ("baro", "m", 0.5)):
        for k, (axis, st) in enumerate(est["innovations"][key].items()):
            assert 0.0 < st[f"rms_{unit}"] < worst, (key, axis, st)
            assert math.isfinite(st["nis_mean"]) and st["outside_gate_fraction"] <= 0.05, (key, axis, st)
            if key == "gps_vel":  # one sample per fix, none twice; the RMS of those samples
                assert 0.8 * len(rec.innovations) <= st["samples"] <= fixes, (key, st["samples"], fixes)
                nu, last = [], None
                for row in rec.innovations:
                    if row["gps_count"] != last and math.isfinite(row["gps_vel_innov"][k]):
                        nu.append(row["gps_vel_innov"][k])
                    last = row["gps_count"]
                assert st["rms_m_s"] == pytest.approx(math.sqrt(sum(x * x for x in nu) / len(nu)), rel=1e-9)
    for name, st in est["test_ratios"].items():
        vals = [e[name] for e in rec.est_status]
        assert st["samples"] == len(vals) > 50 and st["max"] == max(vals), (name, st)
        assert st["over_1_fraction"] == sum(v > 1.0 for v in vals) / len(vals) <= 0.05, (name, st)
    # ESTIMATOR_STATUS's ratios are the innovations' of the same step: horizontal = max(N, E)
    inn_at = {round(r["t"], 3): r for r in rec.innovations}
    both = [(e, inn_at[round(e["t"], 3)]) for e in rec.est_status if round(e["t"], 3) in inn_at]
    assert len(both) >= 8  # the two streams meet on a step now and then (their schedules drift by a step)
    for e, i in both:
        tr = [n * n / (v * 25.0) for n, v in zip(i["gps_pos_innov"][:2], i["gps_pos_innov_var"][:2])]
        assert e["pos_horiz_ratio"] == pytest.approx(max(tr), rel=1e-3, abs=1e-7)
    assert "Estimator: innovation RMS GPS position" in (tmp_path / "rep" / "summary.md").read_text()
    assert s["estimate_vs_truth_pairing"]["truth_rows"] == rec.truth_stamped > 20


def test_plant_sim_state_datagram_carries_its_stamp_through_a_pymavlink_udpin():
    """``sitl.plant_proc --sim-state udpout:...``: one datagram SYSTEM_TIME + SIM_STATE, which a
    pymavlink ``udpin`` (MAVProxy, a recorder) decodes as two messages, in order."""
    import socket

    from sitl.plant_proc import SimStateOut

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    conn = mavlink_defs.mavlink_connection(f"udpin:127.0.0.1:{port}")
    out = SimStateOut(f"udpout:127.0.0.1:{port}", ADAMA_HOME, D)
    try:
        p, v, e = _truth(1.25)
        st = PlantState(time_s=1.25, pos_ned_m=p, vel_ned_m_s=v, quat_wxyz=quat_from_euler_zyx(*e),
                        euler_rad=e, euler_rate_rad_s=(0.0, 0.0, 0.0), rates_body_rad_s=(0.0, 0.0, 0.0),
                        omega_rad_s=(0.0,) * 4, accel_ned_m_s2=(0.0, 0.0, 0.0), on_ground=False)
        out.maybe_send(st, 1_250_000, 9.81)
        out.maybe_send(st, 1_252_500, 9.81)  # same 100 ms period: nothing
        got = [conn.recv_match(blocking=True, timeout=2.0) for _ in range(2)]
        assert conn.recv_match(blocking=True, timeout=0.2) is None
    finally:
        out.close()
        conn.close()
    assert [m.get_type() for m in got] == ["SYSTEM_TIME", "SIM_STATE"]
    rec = FlightRecord()
    for m in got:
        rec.feed(m)
    assert rec.truth_stamped == 1 and rec.truth[0][0] == 1.25
