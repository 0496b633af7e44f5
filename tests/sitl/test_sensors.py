"""Sensor models (sitl/sensors.py) and their path into the firmware: determinism, rates, latency,
noise levels, quantisation, and the same RawSensors through the UDP decode and the in-memory HAL."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

import mavlink_defs
from firmware_py.hal import HilSensorInput, MemorySensorInput
from sitl.plant_proc import ADAMA_HOME, HilPacketBuilder
from sitl.sensors import GPS_M8, ImuSpec, SensorFaults, SensorModel, profile
from sitl.sensors import profile as sensor_profile

D = mavlink_defs.load_dialect()
LEVEL = dict(pos_ned_m=(1.0, -2.0, -3.0), vel_ned_m_s=(0.5, 0.0, -0.1), quat_wxyz=(1.0, 0.0, 0.0, 0.0),
             rates_body_rad_s=(0.0, 0.0, 0.0), specific_force_body_m_s2=(0.0, 0.0, -9.8))


def _frames(name: str, n: int, seed: int = 0, **truth):
    m = SensorModel(profile(name), ADAMA_HOME, seed=seed)
    kw = dict(LEVEL, **truth)
    return [m.step(k * 2500, **kw) for k in range(n)]


def test_ideal_has_no_model_and_unknown_profile_is_refused():
    assert profile("ideal") is None
    with pytest.raises(ValueError, match="unknown sensor profile"):
        profile("lidar")


def test_seeded_and_deterministic():
    a, b, c = _frames("gps", 400, seed=1), _frames("gps", 400, seed=1), _frames("gps", 400, seed=2)
    assert a == b
    assert a != c


def test_rates_latency_and_fields_updated():
    fr = _frames("mocap", 400)  # 1 s
    mag_baro = [f for f in fr if f.fields_updated & 0x1C0]
    assert len(mag_baro) == 50  # no diff_pressure:
    assert all(f.fields_updated == 0x1FFF - 0x400 for f in mag_baro)
    assert all(f.fields_updated == 0x3F for f in fr if f not in mag_baro)
    od = [f for f in fr if f.odom is not None]
    assert len(od) == 99  # 100 Hz, the first one 10 ms late
    assert all(f.time_us - f.odom[0] == 10_000 for f in od)  # stamped with the capture time
    # 2 s: every 100 ms once 150 ms of latency have passed
    g = [f for f in _frames("gps", 800) if f.gps is not None]
    assert len(g) == 18 and all(f.time_us - f.gps[0] == int(GPS_M8.latency_s * 1e6) for f in g)
    assert all(f.gps[1] == 3 and f.gps[10] == GPS_M8.satellites for f in g)
    assert {f.gps[1] for f in _frames("rtk", 400) if f.gps is not None} == {6}


def test_imu_noise_quantisation_and_saturation():
    spec = ImuSpec()
    fr = _frames("gps", 4000)
    gx = [f.gyro[0] for f in fr]
    mean = sum(gx) / len(gx)
    sd = math.sqrt(sum((v - mean) ** 2 for v in gx) / len(gx))
    expect = spec.gyro_noise_density_rad_s_rthz * math.sqrt(400.0)
    assert 0.8 * expect < sd < 1.25 * expect, (sd, expect)
    assert all(abs(v / spec.gyro_lsb_rad_s - round(v / spec.gyro_lsb_rad_s)) < 1e-3 for v in gx[:50])
    # a truth spinning at 100 rad/s about the vertical and accelerating up at 1000 m/s^2
    m = SensorModel(profile("gps"), ADAMA_HOME, seed=0)
    sat = []
    for k in range(3):
        t = k * 0.0025
        a = 100.0 * t
        q = (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))
        sat.append(m.step(k * 2500, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, -1000.0 * t),
                          quat_wxyz=q, rates_body_rad_s=(0.0, 0.0, 100.0),
                          specific_force_body_m_s2=(0.0, 0.0, -1000.0)))
    assert all(abs(f.gyro[2] - spec.gyro_range_rad_s) < 1e-5 for f in sat)
    assert all(abs(f.accel[2] + spec.accel_range_m_s2) < 1e-3 for f in sat)


def test_imu_samples_are_interval_means_and_see_a_step_change():
    """A tilted vehicle levelled and stopped within one IMU interval (the plant's former ground
    contact did it within one physics step); the instantaneous rates say nothing of it, the IMU's
    interval means (delta angle, delta velocity) do."""
    m = SensorModel(profile("gps"), ADAMA_HOME, seed=0)
    tilt = math.radians(5.0)
    q_tilt = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)
    kw = dict(pos_ned_m=(0.0, 0.0, 0.0), rates_body_rad_s=(0.0, 0.0, 0.0),
              specific_force_body_m_s2=(0.0, 0.0, -9.8))
    a = m.step(0, vel_ned_m_s=(0.0, 0.0, 0.5), quat_wxyz=q_tilt, **kw)
    b = m.step(2500, vel_ned_m_s=(0.0, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0), **kw)
    assert abs(a.gyro[0]) < 0.05  # nothing turning yet: noise and bias only
    assert abs(b.gyro[0] * 0.0025 + tilt) < 0.002, b.gyro  # the -5 deg of the snap, over 2.5 ms
    assert b.accel[2] < -9.8 - 150.0  # the 0.5 m/s stop within 2.5 ms: -200 m/s^2 more "up"
    inst = SensorModel(replace(profile("gps"), imu=ImuSpec(mean_over_interval=False)), ADAMA_HOME, seed=0)
    inst.step(0, vel_ned_m_s=(0.0, 0.0, 0.5), quat_wxyz=q_tilt, **kw)
    c = inst.step(2500, vel_ned_m_s=(0.0, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0), **kw)
    assert abs(c.gyro[0]) < 0.05 and abs(c.accel[2] + 9.8) < 0.5  # the old model: blind to it


def test_gps_error_is_time_correlated_and_inside_its_bounds():
    fr = [f for f in _frames("gps", 40 * 600) if f.gps is not None]  # 60 s
    from firmware_py.lib.geo import LocalFrame

    lf = LocalFrame(*ADAMA_HOME)
    err = [lf.to_ned(f.gps[2] * 1e-7, f.gps[3] * 1e-7, f.gps[4] * 1e-3)[0] - 1.0 for f in fr]
    steps = [abs(b - a) for a, b in zip(err, err[1:])]
    assert max(abs(e) for e in err) < 5.0 * math.hypot(GPS_M8.gm_sigma_ne_m, GPS_M8.white_ne_m)
    # successive fixes differ by the white part, far less than the correlated error itself
    assert sum(steps) / len(steps) < 0.5 * GPS_M8.gm_sigma_ne_m


@pytest.mark.parametrize("name", ["mocap", "gps"])
def test_same_raw_sensors_over_udp_decode_and_in_memory(name):
    """The plant's datagram decoded by the SITL HAL equals what the in-memory HAL builds."""
    mav = D.MAVLink(None, srcSystem=1, srcComponent=200)
    parser = D.MAVLink(None)
    parser.robust_parsing = True
    builder = HilPacketBuilder(mav, ADAMA_HOME)
    hil, mem = HilSensorInput(ADAMA_HOME, raw=True), MemorySensorInput(ADAMA_HOME)
    n_gps = n_mocap = n_imu2 = 0
    for fr in _frames(name, 200, seed=4, quat_wxyz=(0.99, 0.1, -0.05, 0.08)):
        trig = None
        for m in parser.parse_buffer(builder.build_raw(fr)):
            t = hil.update(m)
            trig = t if t is not None else trig
        assert trig == fr.time_us
        mem.put_fields(fr.time_us, fr.accel, fr.gyro, fr.mag, fr.abs_pressure_hpa, fr.fields_updated, fr.gps,
                       fr.odom, fr.imu2)
        a, b = hil.sample(), mem.sample()
        assert a == b
        n_gps += a.gps is not None
        n_mocap += a.mocap is not None
        n_imu2 += a.imu2 is not None
        assert (a.imu2 is not None) == (fr.imu2 is not None)
        assert a.mag_gauss is not None and a.baro_alt_m is not None if fr.time_us % 20_000 == 0 else True
    assert (n_gps > 0) == (name == "gps") and (n_mocap > 0) == (name == "mocap")
    assert n_imu2 == 25  # the second IMU at 50 Hz: every 8th of 200 steps
    # the truth messages are ignored in raw mode
    hq = D.MAVLink_hil_state_quaternion_message(0, (1, 0, 0, 0), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert hil.update(parser.parse_buffer(hq.pack(mav))[0]) is None and hil.truth_ignored == 1


def _study_flight(sensors: str, mass: float):
    from sitl.sim import SimConfig, run

    return run(SimConfig(controller="asmc", mass_kg=mass, sensors=sensors, segment_s=8.0)).metrics


@pytest.mark.slow  # a whole (shortened) flight
def test_mocap_flight_lifts_off_cleanly_learns_its_mass_and_tracks():
    """Through the sensor models and the fusion estimator (no truth), shortened thesis trajectory."""
    m = _study_flight("mocap", 0.5)
    assert m["lifted_off"] and m["true_liftoff_s"] is not None
    assert m["true_liftoff_s"] <= m["ref_start_s"] < m["true_liftoff_s"] + 0.1  # not on the ground
    assert abs(m["mass_hat_at_liftoff_kg"] - 0.5) < 0.05
    assert max(m["peak_error_m"].values()) < 0.02, m["peak_error_m"]  # of the true position


#: waypoints (north, east) [m] of the mission flights below; () = take off and land at home
MISSION_WAYPOINTS_M = ((6.0, 0.0), (6.0, 6.0))


def _mission_touchdown_to_disarm_s(sensors: str, seed: int = 1,
                                   waypoints=MISSION_WAYPOINTS_M) -> tuple[float, float, float]:
    """In-process AUTO mission (takeoff 2.5 m, ``waypoints``, land at LAND_SPEED 1 m/s) on
    ``sensors``; returns (the simulated seconds from the plant's touchdown to the disarm, the
    highest true altitude after touchdown: a bounce, the largest spread of the four rotor speeds
    from 0.2 s after touchdown [rad/s])."""
    from firmware_py.lib.geo import LocalFrame
    from ground_station.missionfile import MissionItem
    from sitl.plant import Plant, VehicleParams
    from sitl.sim import InProcessSitl

    h = ADAMA_HOME
    frame = LocalFrame(*h)

    def item(seq, fr, cmd, x, y, z, p2=0.0):
        return MissionItem(seq=seq, frame=fr, command=cmd, current=0, autocontinue=1, param1=0.0, param2=p2,
                           param3=0.0, param4=math.nan, x=x, y=y, z=z)

    items = [item(0, 0, 16, h[0], h[1], h[2]), item(1, 3, 22, h[0], h[1], 2.5)]
    for n_m, e_m in waypoints:
        lat, lon, _ = frame.to_global(n_m, e_m, 0.0)
        items.append(item(len(items), 3, 16, round(lat, 7), round(lon, 7), 2.5, p2=0.5))
    items.append(item(len(items), 3, 21, items[-1].x, items[-1].y, 0.0))
    plant = Plant(VehicleParams.for_mass(0.5), physics_hz=1200)
    sim = InProcessSitl(plant, params={"MIS_SPEED_M_S": 5.0, "MIS_ACC_M_S2": 2.5, "MIS_VZ_M_S": 2.0,
                                       "LAND_SPEED": 1.0}, sensors=sensors, seed=seed)
    sim.run_s(0.1)
    assert sim.run_s(5.0, until=lambda: getattr(sim.stack.estimator, "ready", True))
    assert sim.upload_mission(items) == D.MAV_MISSION_ACCEPTED
    assert sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == D.MAV_RESULT_ACCEPTED
    sim.run_s(0.5)
    assert sim.command(D.MAV_CMD_DO_SET_MODE, 1.0, 3.0).result == D.MAV_RESULT_ACCEPTED
    v = sim.vehicle
    t_touchdown_s = None
    bounce_m = spread_rad_s = 0.0
    while v.armed and sim.now_s() < 120.0:
        sim.step()
        st = plant.state()
        if v.nav.descending_final and st.on_ground and t_touchdown_s is None:
            t_touchdown_s = sim.now_s()
        if t_touchdown_s is not None:
            bounce_m = max(bounce_m, -st.pos_ned_m[2])
            if sim.now_s() > t_touchdown_s + 0.2:  # the rotors' lag after the ground contact stage
                spread_rad_s = max(spread_rad_s, max(st.omega_rad_s) - min(st.omega_rad_s))
    assert t_touchdown_s is not None, "no touchdown in the final descent"
    assert not v.armed, f"still armed {sim.now_s() - t_touchdown_s:.1f} s after touchdown"
    return sim.now_s() - t_touchdown_s, bounce_m, spread_rad_s


@pytest.mark.slow  # six short mission flights (~1-2 s each)
def test_missions_disarm_a_second_after_a_1_m_s_touchdown_without_a_bounce():
    """Issue 10, then the 1 m/s touchdown on mocap: the estimate sank through the ground at
    touchdown (vision gated out) and the vehicle flew away; later it hopped up to 6 cm and
    disarmed 1.2-5.1 s after touchdown (seeds 1-5 of the two-waypoint mission; 1.3-3.7 s and
    3.7 cm on these take-off-and-land ones): at the thrust floor the attitude setpoint tilted to
    35 deg and the mixer raised the collective to hold it. With the ground-contact stage (level
    setpoint): LAND_DET_S (1 s) plus the estimate's settling after the clipped stop, every seed,
    and the vehicle stays on the ground."""
    for sensors, seed in (("ideal", 1), ("mocap", 1), ("mocap", 2), ("mocap", 3), ("mocap", 4), ("mocap", 5)):
        delay_s, bounce_m, spread_rad_s = _mission_touchdown_to_disarm_s(sensors, seed, waypoints=())
        assert 1.0 <= delay_s < 1.5, (sensors, seed, delay_s)
        assert bounce_m < 0.002, (sensors, seed, bounce_m)
        assert spread_rad_s < 40.0, (sensors, seed, spread_rad_s)  # on the ground: no torque to hold


@pytest.mark.slow  # a whole mission flight
def test_gps_mission_disarms_within_seconds_of_touchdown():
    """Issue 10, gps profile: the altitude estimate at touchdown differs by ~1 m from the one at
    lift-off, and the final descent's reference used to stop 0.5 m below that lift-off ground: the
    vehicle hopped 0.8 m after touchdown and disarmed 34 s later. The reference now stays 0.5 m
    below the estimate (navigator), and the detector's limits clear the gps estimate's noise
    (2.9 s here: the velocity error the clipped touchdown stop leaves decays over ~2 s,
    docs/sensors.md "Touchdown and the landed detector")."""
    delay_s, bounce_m, spread_rad_s = _mission_touchdown_to_disarm_s("gps", seed=0)
    assert delay_s < 5.0, delay_s
    assert bounce_m < 0.01, bounce_m
    # the attitude integrals and torque estimates reset at ground contact: before, the torque
    # observer's touchdown estimate (the ground's torque) was held, rotors 165/109/35/108 rad/s
    assert spread_rad_s < 40.0, spread_rad_s


def test_arming_waits_for_the_estimator_and_estimator_status_says_why():
    """Issue 10 item 4: with the modelled sensors, arming is refused with "PreArm: estimator not
    ready" while no position source has been fused (mocap's ODOMETRY withheld at the HAL), and
    ESTIMATOR_STATUS (1 Hz) shows attitude but no position; once vision arrives, both turn."""
    from sitl.plant import Plant, VehicleParams
    from sitl.sim import InProcessSitl

    sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors="mocap")
    sim.sample_filter = lambda fr: fr._replace(odom=None)
    sim.run_s(1.5)
    a = sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    sim.poll_gcs()
    assert a.result == D.MAV_RESULT_FAILED and not sim.vehicle.armed
    texts = [m.text for _, m in sim.received if m.get_type() == "STATUSTEXT"]
    assert "PreArm: estimator not ready" in texts
    es = [m for _, m in sim.received if m.get_type() == "ESTIMATOR_STATUS"]
    assert es and es[-1].flags & D.ESTIMATOR_ATTITUDE and not es[-1].flags & D.ESTIMATOR_POS_HORIZ_REL
    # ArduPilot's EKF_STATUS_REPORT (MAVProxy's EKF indicator) says the same
    ek = [m for _, m in sim.received if m.get_type() == "EKF_STATUS_REPORT"]
    assert ek and ek[-1].flags == D.EKF_ATTITUDE, ek[-1].flags if ek else None
    sim.sample_filter = None
    n0 = len(sim.received)
    sim.run_s(1.5)
    sim.poll_gcs()
    es = [m for _, m in sim.received[n0:] if m.get_type() == "ESTIMATOR_STATUS"]
    want = (D.ESTIMATOR_ATTITUDE | D.ESTIMATOR_POS_HORIZ_REL | D.ESTIMATOR_VELOCITY_VERT
            | D.ESTIMATOR_POS_VERT_ABS)
    assert es and es[-1].flags & want == want and es[-1].pos_horiz_ratio < 1.0
    assert es[-1].pos_horiz_accuracy < 0.01
    ek = [m for _, m in sim.received[n0:] if m.get_type() == "EKF_STATUS_REPORT"]
    want = D.EKF_ATTITUDE | D.EKF_POS_HORIZ_REL | D.EKF_VELOCITY_VERT | D.EKF_POS_VERT_ABS
    assert ek and ek[-1].flags & want == want
    assert not ek[-1].flags & (D.EKF_CONST_POS_MODE | D.EKF_UNINITIALIZED)
    # the "variances" are the square roots of the test ratios ESTIMATOR_STATUS reports
    assert 0.0 < ek[-1].pos_horiz_variance < 1.0 and 0.0 < ek[-1].pos_vert_variance < 1.0
    assert sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == D.MAV_RESULT_ACCEPTED


@pytest.mark.slow
def test_gps_flight_into_the_ground_holds_the_adaptation_and_recovers() -> None:
    """The thesis trajectory on gps, 0.36 kg, seed 736159: the estimate flew the vehicle into the
    ground 2 s after lift-off; the observers learnt the ground's reaction and it flipped and flew
    away (1.7 km) at the next lift-off. With the adaptation held during the contact it recovers
    (1.5 m peak: the GPS's own error). One case of a chaotic set: which gps flights are lost moves
    with upstream changes; docs/control.md "Ground contact in flight" has the campaign figures."""
    from sitl.sim import SimConfig, run

    # flown as then: from the ground (no takeoff climb) on the GPS height, the case's conditions
    r = run(SimConfig(mass_kg=0.358, seed=736159, sensors="gps", segment_s=20.0, takeoff_m=0.0,
                      params=(("EKF_HGT_REF", 1.0),)))
    assert r.metrics["peak_error_3d_m"] < 3.0, r.metrics["peak_error_3d_m"]


@pytest.mark.slow
def test_light_gps_flight_takes_off_clear_of_the_ground() -> None:
    """The thesis trajectory on gps, 0.155 kg, seed 266252 (a robustness case): flown from the
    ground it hopped in and out of ground contact at 1-3 mm height and flipped (12.6 m). With the
    baro height, the lift-off anchoring and the 0.5 m takeoff climb it tracks within the GPS's
    own error (0.55 m measured with the default gains that follow the fixes, gps_gain_gm_fraction
    0.5; 0.44 m with the gains on the receiver's model)."""
    from sitl.sim import SimConfig, run

    r = run(SimConfig(mass_kg=0.155, seed=266252, sensors="gps", segment_s=20.0))
    assert r.metrics["lifted_off"]
    assert r.metrics["peak_error_3d_m"] < 1.5, r.metrics["peak_error_3d_m"]
    assert r.metrics["peak_error_m"]["z"] < 0.4, r.metrics["peak_error_m"]


@pytest.mark.parametrize("profile", ["gps", "rtk", "mocap"])
def test_gps_raw_int_is_the_receivers_fix(profile: str) -> None:
    """GPS_RAW_INT carries what the receiver sent (HIL_GPS: fix type, eph/epv, satellites, its
    own position), not the estimate dressed as a perfect fix; without a receiver (mocap), NO_GPS."""
    from sitl.plant import Plant, VehicleParams
    from sitl.sim import InProcessSitl

    sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors=profile)
    sim.run_s(3.0)
    sim.poll_gcs()
    raw = [m for _, m in sim.received if m.get_type() == "GPS_RAW_INT"]
    assert raw
    if profile == "mocap":
        assert raw[-1].fix_type == D.GPS_FIX_TYPE_NO_GPS and raw[-1].satellites_visible == 255
        return
    g = sensor_profile(profile).gps
    m = raw[-1]
    assert (m.fix_type, m.satellites_visible) == (g.fix_type, g.satellites)
    # eph/epv are dilutions of precision (not modelled: unknown); h_acc the reported accuracy [mm]
    assert (m.eph, m.epv) == (65535, 65535)
    assert m.h_acc == 10 * max(1, round(math.hypot(g.gm_sigma_ne_m, g.white_ne_m) * 100))
    est = [m for _, m in sim.received if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    d_m = math.hypot(m.lat - est.lat, (m.lon - est.lon) * math.cos(math.radians(m.lat * 1e-7))) * 0.0111
    assert d_m < 5.0  # the same place within the receiver's error ...
    assert (m.lat, m.lon) != (est.lat, est.lon)  # ... but the fix, not the estimate


def test_arming_is_refused_on_a_2d_gps_fix_and_says_so() -> None:
    """Issue 10 item 4, the GPS pre-arm check: the receiver drops to a 2D fix (at the HAL): arming
    is refused with "PreArm: GPS fix too low" (the estimator, no longer fusing, would say only
    "not ready"), and GPS_RAW_INT shows the fix type; back to 3D, it arms."""
    from sitl.plant import Plant, VehicleParams
    from sitl.sim import InProcessSitl

    sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors="gps")
    assert sim.run_s(5.0, until=lambda: sim.stack.estimator.ready)
    sim.sample_filter = lambda fr: fr if fr.gps is None else fr._replace(gps=(fr.gps[0], 2, *fr.gps[2:]))
    sim.run_s(1.0)
    a = sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    sim.poll_gcs()
    assert a.result == D.MAV_RESULT_FAILED and not sim.vehicle.armed
    texts = [m.text for _, m in sim.received if m.get_type() == "STATUSTEXT"]
    assert "PreArm: GPS fix too low (fix type 2, need 3D)" in texts, texts
    assert [m for _, m in sim.received if m.get_type() == "GPS_RAW_INT"][-1].fix_type == 2
    sim.sample_filter = None
    sim.run_s(1.5)
    assert sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == D.MAV_RESULT_ACCEPTED


def test_a_silent_gps_is_no_fix_in_gps_raw_int_and_at_pre_arm() -> None:
    """The receiver stops sending (the HAL gets no HIL_GPS): after 1 s GPS_RAW_INT says NO_FIX
    instead of repeating the last 3D fix, and arming is refused for the GPS, not only for the
    estimator."""
    from sitl.plant import Plant, VehicleParams
    from sitl.sim import InProcessSitl

    sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors="gps")
    assert sim.run_s(5.0, until=lambda: sim.stack.estimator.ready)
    sim.sample_filter = lambda fr: fr._replace(gps=None)
    sim.run_s(0.5)
    sim.poll_gcs()
    assert [m for _, m in sim.received if m.get_type() == "GPS_RAW_INT"][-1].fix_type == D.GPS_FIX_TYPE_3D_FIX
    sim.run_s(1.5)
    sim.poll_gcs()
    n0 = len(sim.received)
    sim.run_s(1.0)
    a = sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    sim.poll_gcs()
    raw = [m for _, m in sim.received[n0:] if m.get_type() == "GPS_RAW_INT"]
    assert raw and all(m.fix_type == D.GPS_FIX_TYPE_NO_FIX and m.lat == 0 for m in raw)
    assert a.result == D.MAV_RESULT_FAILED
    texts = [m.text for _, m in sim.received if m.get_type() == "STATUSTEXT"]
    assert "PreArm: GPS fix too low (fix type 1, need 3D)" in texts, texts


@pytest.mark.parametrize("fault, text, injected", [
    ({"imu2_accel_bias_m_s2": (0.0, 1.2, 0.0)}, "PreArm: Accels inconsistent (", 1.2),
    ({"imu2_gyro_bias_rad_s": (0.0, 0.0, 0.12)}, "PreArm: Gyros inconsistent (", math.degrees(0.12)),
])
def test_arming_is_refused_while_the_two_imus_disagree(fault, text, injected) -> None:
    """Issue 10 item 4, IMU consistency: the plant's second IMU (HIL_SENSOR id 1) reads 1.2 m/s^2
    or 6.9 deg/s off the first (as ArduPilot SITL's SIM_ACC2_BIAS / SIM_GYR2_BIAS): arming is
    refused with ArduPilot's reason; once it agrees again (the low-passed difference below the
    limit), the vehicle arms."""
    from sitl.plant import Plant, VehicleParams
    from sitl.sim import InProcessSitl

    sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors="gps")
    sim.sensor_model.faults = SensorFaults(**fault)
    assert sim.run_s(5.0, until=lambda: sim.stack.estimator.ready)
    a = sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    sim.poll_gcs()
    assert a.result == D.MAV_RESULT_FAILED and not sim.vehicle.armed
    texts = [m.text for _, m in sim.received if m.get_type() == "STATUSTEXT" and m.text.startswith(text)]
    assert texts, [m.text for _, m in sim.received if m.get_type() == "STATUSTEXT"]
    seen = float(texts[-1][len(text):].split()[0])  # the difference it saw: the fault + both IMUs' errors
    assert abs(seen - injected) < 0.25 * injected, texts
    assert abs(sim.stack.imu_monitor.samples - sim.t_us * 50e-6) <= 2  # 50 Hz since the start
    sim.sensor_model.faults = None
    sim.run_s(0.05)  # the filtered difference decays over ~0.2-0.4 s (imu_monitor.ALPHA)
    assert sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == D.MAV_RESULT_FAILED
    sim.run_s(1.0)
    assert sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == D.MAV_RESULT_ACCEPTED


def test_a_second_imu_that_falls_silent_refuses_arming() -> None:
    from sitl.plant import Plant, VehicleParams
    from sitl.sim import InProcessSitl

    sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors="mocap")
    assert sim.run_s(5.0, until=lambda: sim.stack.estimator.ready)
    assert sim.stack.imu_monitor.samples > 0 and sim.stack.imu_monitor.failure(sim.t_us) is None
    sim.sample_filter = lambda fr: fr._replace(imu2=None)
    sim.run_s(1.5)
    a = sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    sim.poll_gcs()
    assert a.result == D.MAV_RESULT_FAILED
    assert "PreArm: IMU 2 silent" in [m.text for _, m in sim.received if m.get_type() == "STATUSTEXT"]


def _vib_frames(vib_m_s2: float, w_rad_s: float, n: int = 400, rotors: int = 4):
    m = SensorModel(profile("gps", vib_m_s2), ADAMA_HOME, seed=5)
    w = (w_rad_s,) * rotors + (0.0,) * (4 - rotors)
    return [m.step(k * 2500, rotor_rad_s=w, **LEVEL) for k in range(n)]


def test_rotor_vibration_is_a_tone_at_the_rotor_speed_growing_with_its_square():
    """sitl.sensors.VibrationSpec: in-plane at the rotor frequency, vertical at the blade pass
    (twice it), the amplitude with (w / 1000 rad/s)^2; off (0) the IMU draws exactly as before."""
    import numpy as np

    assert _vib_frames(0.0, 500.0) == _frames("gps", 400, seed=5)  # no vibration: bit-identical
    quiet = np.array([f.accel for f in _frames("gps", 400, seed=5)])
    loud = np.array([f.accel for f in _vib_frames(40.0, 500.0)]) - quiet
    half = np.array([f.accel for f in _vib_frames(40.0, 250.0)]) - quiet
    freqs = np.fft.rfftfreq(400, 1.0 / 400.0)
    for axis, harmonic in ((0, 1), (1, 1), (2, 2)):
        spec = np.abs(np.fft.rfft(loud[:, axis]))
        assert abs(freqs[int(np.argmax(spec))] - harmonic * 500.0 / (2 * math.pi)) < 1.5, axis
    rms_loud, rms_half = np.sqrt((loud ** 2).mean()), np.sqrt((half ** 2).mean())
    # four rotors of 40 * 0.25 = 10 m/s^2 each, in random phase: a few m/s^2, less than all four in phase
    assert 1.0 < rms_loud < 4 * 10.0
    assert abs(rms_half / rms_loud - 0.25) < 0.05  # (250 / 500)^2
    # one rotor at the reference speed (1000 rad/s): each component's amplitude is the spec's,
    # A in the plane and on the blade pass, 0.05 A rad/s rocking (to the sensors' LSB)
    one = _vib_frames(8.0, 1000.0, rotors=1)
    da = np.array([f.accel for f in one]) - quiet
    dg = np.array([f.gyro for f in one]) - np.array([f.gyro for f in _frames("gps", 400, seed=5)])
    lsb_a, lsb_g = ImuSpec().accel_lsb_m_s2, ImuSpec().gyro_lsb_rad_s
    for k in range(3):
        assert 8.0 * 0.97 < np.abs(da[:, k]).max() < 8.0 + 2 * lsb_a, k
    for k in range(2):
        assert 0.4 * 0.97 < np.abs(dg[:, k]).max() < 0.4 + 2 * lsb_g, k
    assert np.abs(dg[:, 2]).max() <= 2 * lsb_g  # no yaw rocking
    with pytest.raises(ValueError, match="vibration"):
        profile("ideal", 3.0)
    with pytest.raises(ValueError, match="vibration"):
        profile("gps", float("nan"))


@pytest.mark.slow
def test_thesis_mission_on_gps_with_rotor_vibration_completes() -> None:
    """30 m/s^2 at full rotor speed (1.2 m/s^2 per rotor at the 0.5 kg hover): the gps mission
    flies and lands as without it (docs/sensors.md "Vibration": at 100 m/s^2 it lands but does not
    disarm)."""
    from sitl.sim import SimConfig, run

    r = run(SimConfig(trajectory="ground_station/missions/thesis.waypoints", sensors="gps", seed=1,
                      vibration_m_s2=30.0))
    assert r.metrics["completed"], r.metrics
    assert r.metrics["peak_error_3d_m"] < 3.0, r.metrics["peak_error_3d_m"]


@pytest.mark.heavy  # started first under xdist (tests/conftest.py)
@pytest.mark.slow  # two study flights
@pytest.mark.parametrize("controller", ["asmc", "asmc_fixed"])
def test_a_vibrating_vehicle_is_not_declared_airborne_on_the_ground(controller: str) -> None:
    """30 m/s^2 of rotor vibration, no accelerometer filter: since the estimator's ground
    constraint the climb-rate estimate is quiet at idle, so the lift-off test learnt thresholds
    at their floors, and the vibration, growing with the rotor speed squared, passed them during
    the spool-up: lift-off declared 1.3 s before the true one, the mass learnt 0.19 kg on a 0.5
    kg vehicle (review). The test's noise level now follows the spool-up while both signals stay
    inside their thresholds (``liftoff_noise_tau_s``), float and fixed point alike."""
    from sitl.sim import SimConfig, run

    m = run(SimConfig(sensors="gps", seed=1, vibration_m_s2=30.0, controller=controller)).metrics
    assert m["lifted_off"]
    assert abs(m["mass_hat_at_liftoff_kg"] - 0.5) < 0.1 * 0.5, m["mass_hat_at_liftoff_kg"]


def test_vibration_message_shows_the_rotor_vibration() -> None:
    """VIBRATION (ArduPilot's levels, MAVProxy's and Mission Planner's vibe display) with the
    modelled sensors: armed at the idle spin (60 rad/s), the board's vibration level rises with
    the plant's rotor vibration; with ideal no VIBRATION is sent (no IMU model)."""
    from dataclasses import replace as dc_replace

    from sitl.plant import Plant, VehicleParams
    from sitl.sensors import VibrationSpec
    from sitl.sim import InProcessSitl

    levels = {}
    for amp in (0.0, 1000.0):  # at 60 rad/s: (60 / 1000)^2 = 0.36 % -> 3.6 m/s^2 per rotor
        sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors="gps")
        if amp:
            sim.sensor_model.profile = dc_replace(sim.sensor_model.profile,
                                                  vibration=VibrationSpec(amp, 0.05 * amp))
        assert sim.run_s(5.0, until=lambda: sim.stack.estimator.ready)  # noqa: B023
        assert sim.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == D.MAV_RESULT_ACCEPTED
        n0 = len(sim.received)
        sim.run_s(3.0)
        sim.poll_gcs()
        vib = [m for _, m in sim.received[n0:] if m.get_type() == "VIBRATION"]
        assert len(vib) >= 5  # 2 Hz
        levels[amp] = max(vib[-1].vibration_x, vib[-1].vibration_y, vib[-1].vibration_z)
        assert vib[-1].clipping_0 == 0 and vib[-1].time_usec > 0
    assert levels[0.0] < 0.2 and levels[1000.0] > 1.0, levels
    sim = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200), sensors="ideal")
    sim.run_s(2.0)
    sim.poll_gcs()
    assert not [m for _, m in sim.received if m.get_type() == "VIBRATION"]


@pytest.mark.slow
def test_a_vibrating_vehicle_disarms_after_landing_with_the_accel_filter() -> None:
    """Rotor vibration of 100 m/s^2 at full speed (4 m/s^2 per rotor at the 0.5 kg hover) on the
    gps mission: unfiltered, the landed detector's rotation and acceleration conditions never hold
    together for LAND_DET_S after touchdown (docs/sensors.md "Rotor vibration"); with
    INS_ACCEL_FILTER 20 Hz (ArduCopter's default) the vehicle lands and disarms as without
    vibration."""
    from sitl.sim import SimConfig, run

    r = run(SimConfig(trajectory="ground_station/missions/thesis.waypoints", sensors="gps", seed=1,
                      vibration_m_s2=100.0, params=(("INS_ACCEL_FILTER", 20.0),)))
    assert r.metrics["completed"], r.metrics
    assert r.metrics["peak_error_3d_m"] < 3.0, r.metrics["peak_error_3d_m"]


def test_a_second_hil_sensor_that_is_not_an_imu_is_not_compared() -> None:
    """PX4's HIL_SENSOR ``id`` numbers instances per sensor type: an ``id`` 1 with only the mag
    bits (a second magnetometer from another simulator) is not a second IMU; its zero accel
    would read as "Accels inconsistent" forever."""
    mav = D.MAVLink(None, srcSystem=1, srcComponent=200)
    parser = D.MAVLink(None)
    hil = HilSensorInput(ADAMA_HOME, raw=True)
    mag2 = D.MAVLink_hil_sensor_message(2500, 0, 0, 0, 0, 0, 0, 0.2, 0.0, 0.4, 0, 0, 0, 0, 0x1C0, 1)
    imu = D.MAVLink_hil_sensor_message(2500, 0.0, 0.0, -9.8, 0, 0, 0, 0.2, 0.0, 0.4, 1013.0, 0, 0, 15.0,
                                       0x3F, 0)
    for m in parser.parse_buffer(mag2.pack(mav) + imu.pack(mav)):
        hil.update(m)
    assert hil.sample().imu2 is None and abs(hil.sample().accel_m_s2[2] + 9.8) < 1e-6
    imu2 = D.MAVLink_hil_sensor_message(5000, 0.1, 0.0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x3F, 1)
    imu = D.MAVLink_hil_sensor_message(5000, 0.0, 0.0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x3F, 0)
    for m in parser.parse_buffer(imu2.pack(mav) + imu.pack(mav)):
        hil.update(m)
    assert hil.sample().imu2 is not None and abs(hil.sample().imu2[0][0] - 0.1) < 1e-6
