"""SIM_STATE (the plant's truth) through the wire into a FlightRecord, and the estimate-vs-truth
errors the report draws (ground_station.analysis.estimate_vs_truth)."""

from __future__ import annotations

import math

import pytest

import mavlink_defs
from firmware_py.lib.geo import LocalFrame
from firmware_py.lib.rotation import quat_from_euler_zyx
from ground_station.analysis import estimate_vs_truth
from ground_station.record import FlightRecord
from sitl.plant import PlantState
from sitl.plant_proc import ADAMA_HOME, sim_state_bytes

D = mavlink_defs.load_dialect()


def _decode(buf: bytes, mav):
    return mav.parse_buffer(buf)[0]


def test_sim_state_is_recorded_and_compared_with_the_estimate():
    gcs = D.MAVLink(None, srcSystem=255, srcComponent=190)
    veh = D.MAVLink(None, srcSystem=1, srcComponent=1)
    rec = FlightRecord()
    hb = veh.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_GENERIC, 0, 0, 3)
    rec.feed(_decode(hb.pack(veh), gcs))
    plant_mav = D.MAVLink(None, srcSystem=1, srcComponent=200)
    frame = LocalFrame(*ADAMA_HOME)
    for k in range(20):
        t = 0.1 * k
        truth_p, truth_v, truth_e = (1.0 + t, -2.0, -3.0), (1.0, 0.0, 0.1), (0.01, -0.02, 0.5)
        st = PlantState(time_s=t, pos_ned_m=truth_p, vel_ned_m_s=truth_v,
                        quat_wxyz=quat_from_euler_zyx(*truth_e), euler_rad=truth_e,
                        euler_rate_rad_s=(0.0, 0.0, 0.0), rates_body_rad_s=(0.0, 0.0, 0.0),
                        omega_rad_s=(0.0,) * 4, accel_ned_m_s2=(0.0, 0.0, 0.0), on_ground=False)
        ms = int(round(t * 1000))
        # the estimate: 0.3 m north, 0.05 m/s east and 1 deg of roll off the truth
        est = veh.local_position_ned_encode(ms, truth_p[0] + 0.3, truth_p[1], truth_p[2], truth_v[0],
                                            truth_v[1] + 0.05, truth_v[2])
        rec.feed(_decode(est.pack(veh), gcs))
        att = veh.attitude_encode(ms, truth_e[0] + math.radians(1.0), truth_e[1], truth_e[2], 0.0, 0.0, 0.0)
        rec.feed(_decode(att.pack(veh), gcs))
        rec.feed(_decode(sim_state_bytes(plant_mav, st, frame, 9.81), gcs))
    assert len(rec.truth) == 20 and len(rec.lvel) == 20
    evt = estimate_vs_truth(rec, ADAMA_HOME)
    assert evt is not None and len(evt["pos"]) == 20
    rp, rv, ra = evt["rms"]["pos"], evt["rms"]["vel"], evt["rms"]["att"]
    assert rp[0] == pytest.approx(0.3, abs=0.02) and rp[1] < 0.02 and rp[2] < 0.02
    assert rv[1] == pytest.approx(0.05, abs=1e-4) and rv[0] < 1e-4
    assert math.degrees(ra[0]) == pytest.approx(1.0, abs=1e-3) and math.degrees(ra[2]) < 1e-3
    assert estimate_vs_truth(FlightRecord(), ADAMA_HOME) is None  # no SIM_STATE: no figure


def test_ardupilot_simstate_gives_horizontal_position_and_attitude_only():
    """ArduPilot's SITL streams its truth as SIMSTATE (ardupilotmega: lat/lng, attitude; no
    altitude, no velocity) in the vehicle's own stream: the report compares what it has and says
    what it lacks (RMS None in summary.json, "–" in summary.md), instead of NaN or nothing."""
    gcs = D.MAVLink(None, srcSystem=255, srcComponent=190)
    veh = D.MAVLink(None, srcSystem=1, srcComponent=1)
    rec = FlightRecord()
    hb = veh.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3)
    rec.feed(_decode(hb.pack(veh), gcs))
    h = ADAMA_HOME
    home = veh.home_position_encode(int(h[0] * 1e7), int(h[1] * 1e7), int(h[2] * 1e3), 0, 0, 0,
                                    [1.0, 0.0, 0.0, 0.0], 0, 0, 0)
    rec.feed(_decode(home.pack(veh), gcs))
    frame = LocalFrame(*ADAMA_HOME)
    for k in range(40):
        t = 0.1 * k
        n, e = 0.5 * t, 1.0
        ms = int(round(t * 1000))
        glat, glon, galt = frame.to_global(n + 0.2, e, -2.0)  # the estimate: 0.2 m north of the truth
        for m in (veh.local_position_ned_encode(ms, n + 0.2, e, -2.0, 0.5, 0.0, 0.0),
                  veh.global_position_int_encode(ms, int(round(glat * 1e7)), int(round(glon * 1e7)),
                                                 int(round(galt * 1e3)), 2000, 50, 0, 0, 0),
                  veh.attitude_encode(ms, 0.1, 0.0, 0.3, 0.0, 0.0, 0.0)):
            rec.feed(_decode(m.pack(veh), gcs))
        lat, lon, _ = frame.to_global(n, e, -2.0)
        ss = veh.simstate_encode(0.1 - math.radians(2.0), 0.0, 0.3, 0, 0, -9.8, 0, 0, 0,
                                 int(round(lat * 1e7)), int(round(lon * 1e7)))
        rec.feed(_decode(ss.pack(veh), gcs))
    assert rec.truth_source == "SIMSTATE" and len(rec.truth) == 40
    # a log with both truths keeps SIM_STATE's full one (ArduPilot's SITL can send both)
    both = FlightRecord()
    both.feed(_decode(hb.pack(veh), gcs))
    both.feed(_decode(veh.attitude_encode(100, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(veh), gcs))
    both.feed(_decode(ss.pack(veh), gcs))
    sim_state = veh.sim_state_encode(1.0, *(0.0,) * 12, 8.54, 39.27, 1712.0, *(0.0,) * 5)
    for m in (sim_state, ss, sim_state):
        both.feed(_decode(m.pack(veh), gcs))
    assert both.truth_source == "SIM_STATE" and len(both.truth) == 2 and both.truth[0][3] == 1712.0
    evt = estimate_vs_truth(rec, ADAMA_HOME)
    rp, rv, ra = evt["rms"]["pos"], evt["rms"]["vel"], evt["rms"]["att"]
    assert rp[0] == pytest.approx(0.2, abs=0.02) and rp[1] < 0.02 and math.isnan(rp[2])
    assert evt["vel"] == [] and all(math.isnan(x) for x in rv)
    assert math.degrees(ra[0]) == pytest.approx(2.0, abs=1e-3)
    # what summary.json and summary.md say (ground_station.figures / report_estimator)
    from ground_station.figures import _rms_entry
    from ground_station.report_estimator import _truth_lines

    ev = _rms_entry(evt)
    assert ev["position_m"]["up"] is None and ev["velocity_m_s"]["n"] is None
    assert ev["position_m"]["n"] == pytest.approx(0.2, abs=0.02)
    (line,) = _truth_lines({"estimate_vs_truth_rms": ev, "truth_source": rec.truth_source})
    assert line.startswith("Estimate - truth (SIMSTATE) RMS: position n/e/up 0.2") and "/– m" in line
