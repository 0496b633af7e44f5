"""The lift-off kick (docs/estimation.md, "Limitations"): the controller declares lift-off inside a
position step and runs its law in that step, before the navigator's mission-rate update sees
``airborne``. A reference held from arming made the estimate's wander on the ground (GPS:
decimetres over a heavy vehicle's spool-up) that step's position error; with a filter that follows
its fixes more (``gps_gain_gm_fraction`` 0.5) it lost 4 of 30 gps flights. While a procedure waits
for lift-off its horizontal reference is now the estimate of the position step itself."""

from __future__ import annotations

import pytest

from firmware_py.lib.trajectory import thesis_trajectory
from firmware_py.modules.navigator import Navigator, NavLimits, TrajectoryFollower

LIMITS = NavLimits(speed_m_s=2.0, acc_m_s2=2.0, vz_m_s=1.0, land_speed_m_s=0.5, land_alt_slow_m=1.0,
                   land_undershoot_m=0.3, rtl_alt_m=10.0)


def _nav() -> Navigator:
    return Navigator(lambda: LIMITS)


def test_follow_reference_on_the_ground_is_the_estimate_and_the_track_starts_there():
    nav = _nav()
    nav.follow(1.0, TrajectoryFollower(thesis_trajectory(20.0), offset_ned_m=(-0.9, -0.6, 0.0)), False)
    z0 = nav.reference(1.0).pos_ned_m[2]
    est = (-0.9, -0.6, -0.01)
    for k in range(60):  # 6 s of spool-up while the estimate drifts 0.3 m north, 0.18 m east
        est = (-0.9 + 0.005 * k, -0.6 - 0.003 * k, -0.01)
        ref = nav.reference(1.0 + 0.1 * k, est).pos_ned_m
        assert (ref[0], ref[1]) == pytest.approx(est[:2], abs=1e-12)
        assert ref[2] == z0  # the height: the trajectory's
    lift = est
    nav.update(7.01, (lift[0] + 0.004, lift[1] - 0.003, -0.02), True)  # the mission step after lift-off
    assert nav.stage == "track"
    ref = nav.reference(7.01).pos_ned_m  # the trajectory starts where the lift-off step flew, no second step
    assert (ref[0], ref[1]) == pytest.approx(lift[:2], abs=1e-12)


def test_takeoff_reference_on_the_ground_is_the_estimate_and_the_climb_starts_there():
    nav = _nav()
    nav.takeoff(1.0, (0.4, -0.2, 0.0), 1.0, False)
    assert nav.reference(1.0).pos_ned_m == (0.4, -0.2, 0.0)
    p = nav.reference(5.0, (0.7, -0.5, 0.02)).pos_ned_m
    assert p == pytest.approx((0.7, -0.5, 0.0), abs=1e-12)  # the ground height held, not the estimate's
    nav.update(5.01, (0.71, -0.52, -0.01), True)  # the mission step after lift-off
    assert nav.stage == "climb"
    assert nav.reference(5.01).pos_ned_m == pytest.approx((0.7, -0.5, -0.01), abs=1e-12)
    assert nav.segment.end_ned_m == pytest.approx((0.7, -0.5, -1.0), abs=1e-12)


def test_an_airborne_reference_ignores_the_estimate():
    nav = _nav()
    nav.follow(1.0, TrajectoryFollower(thesis_trajectory(20.0)), True)
    p = nav.reference(1.5).pos_ned_m
    assert nav.reference(1.5, (3.0, 4.0, -1.0)).pos_ned_m == p


def test_the_lift_off_step_flies_the_estimate_on_gps():
    """In the firmware: at the position step that declares lift-off, the reference's horizontal
    position is the estimate the law sees (before: the one from arming, 61 mm away on this flight).
    Cheap (~0.6 s: the estimator's start and the spool-up of one flight, not the flight)."""
    from spool_flight import armed_on_the_ground

    sim, e = armed_on_the_ground(2.0, 3)
    v = sim.vehicle
    fc, seen = v.fc, []
    fly = fc.position

    def position(state, ref, dt_s):
        was = fc.airborne
        fly(state, ref, dt_s)
        if not was and fc.airborne:
            seen.append((state.pos_ned_m, ref.pos_ned_m, e))

    fc.position = position
    assert sim.run_s(10.0, until=lambda: bool(seen))
    est, ref, at_arming = seen[0]
    assert abs(ref[0] - est[0]) < 1e-9 and abs(ref[1] - est[1]) < 1e-9
    assert max(abs(est[0] - at_arming[0]), abs(est[1] - at_arming[1])) > 1e-3  # the wander the fix absorbs


def test_once_the_controller_is_airborne_the_estimate_no_longer_anchors_the_reference():
    """The review's LOW: the navigator leaves its lift-off stage at its next mission-rate update,
    so up to one more position step ran after the declaration with the reference re-anchored at
    the estimate. The vehicle's position task stops passing the estimate once the controller is
    airborne: a position step between the declaration and the navigator's update flies the
    reference of the lift-off step, whatever the estimate then reads (here 0.1 m off)."""
    from dataclasses import replace

    from sitl.sim import SimConfig, _study_sitl, flight_trajectory

    cfg = SimConfig(mass_kg=2.0, seed=3, sensors="gps", segment_s=20.0)
    traj = flight_trajectory(cfg)
    sim = _study_sitl(cfg, traj)
    sim.step()
    assert sim.run_s(cfg.ready_timeout_s, until=lambda: sim.stack.estimator.ready)
    v = sim.vehicle
    assert v.arm()[0]
    v.fly_trajectory(traj, (0.0, 0.0, 0.0))
    fc, refs, after = v.fc, [], []
    fly = fc.position

    def position(state, ref, dt_s):
        was = fc.airborne
        fly(state, ref, dt_s)
        refs.append(ref.pos_ned_m)
        if not was and fc.airborne and not after:  # the declaring step: the next one, before the update
            assert v.nav.wants_liftoff
            p = state.pos_ned_m
            after.append(refs[-1])
            moved = replace(state, pos_ned_m=(p[0] + 0.1, p[1] - 0.1, p[2]))
            v.task_position(moved, state.time_s + 0.01, dt_s)
            after.append(refs[-1])

    fc.position = position
    assert sim.run_s(10.0, until=lambda: bool(after))
    at_liftoff, next_step = after
    assert next_step[:2] == at_liftoff[:2]
