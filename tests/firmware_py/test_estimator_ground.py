"""The estimator on the ground (docs/estimation.md, "On the ground"): while the vehicle says it is
landed and the IMU shows it at rest, zero vertical velocity and the held height are fused, so the
lift-off is flown from a height and climb rate that are not centimetres off; a lift-off (the
vehicle accelerating) ends the constraint before the controller declares it."""

from __future__ import annotations

from firmware_py.hal import MemorySensorInput
from firmware_py.lib.rotation import rotate_ned_to_body
from firmware_py.modules.estimator import FusionEstimator, FusionParams
from sitl.plant_proc import ADAMA_HOME
from sitl.sensors import SensorModel, profile

Q0 = (1.0, 0.0, 0.0, 0.0)


def _run(seconds: float, truth, landed, params=None, seed: int = 4):
    """Feed a FusionEstimator the gps profile's sensors of ``truth(t) -> (pos, vel, acc)`` (level),
    telling it ``landed(t)`` each step as the vehicle does; yields (t, truth, state, estimator)."""
    model = SensorModel(profile("gps"), ADAMA_HOME, seed=seed)
    hal = MemorySensorInput(ADAMA_HOME)
    est = FusionEstimator(params)
    for k in range(int(seconds * 400)):
        t_us = k * 2500
        t = t_us * 1e-6
        pos, vel, a = truth(t)
        fr = model.step(t_us, pos_ned_m=pos, vel_ned_m_s=vel, quat_wxyz=Q0, rates_body_rad_s=(0.0, 0.0, 0.0),
                        specific_force_body_m_s2=rotate_ned_to_body(Q0, (a[0], a[1], a[2] - 9.8)))
        hal.put_fields(fr.time_us, fr.accel, fr.gyro, fr.mag, fr.abs_pressure_hpa, fr.fields_updated, fr.gps,
                       fr.odom)
        est.landed = landed(t)
        st = est.update(hal.sample(), (0.0, 0.0, 0.0, 0.0))
        yield t, (pos, vel), st, est


def _rest(t):
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


def _ground_wander(landed: bool, params=None) -> tuple[float, float]:
    """Largest |height change| [m] and |climb rate| [m/s] of the estimate from 3 s to 8 s at rest."""
    z0, dz, vz = None, 0.0, 0.0
    for t, _, st, _e in _run(8.0, _rest, lambda t: landed, params):
        if t >= 3.0:
            z0 = st.pos_ned_m[2] if z0 is None else z0
            dz = max(dz, abs(st.pos_ned_m[2] - z0))
            vz = max(vz, abs(st.vel_ned_m_s[2]))
    return dz, vz


def test_a_landed_vehicle_at_rest_holds_its_height_and_zero_climb():
    dz, vz = _ground_wander(True)
    assert dz < 0.002 and vz < 0.002, (dz, vz)
    dz0, vz0 = _ground_wander(False)  # not told it is landed: the baro's noise in both (as before)
    assert dz0 > 0.01 and vz0 > 0.01, (dz0, vz0)
    dz1, _ = _ground_wander(True, FusionParams(ground_rest_m_s2=0.0))  # the constraint off
    assert dz1 > 0.01, dz1


def test_a_lift_off_ends_the_constraint_before_the_controller_declares_it():
    """At 4 s the thrust passes the weight: the climb acceleration ramps at 10 m/s^3 (a 3 /s
    spool-up gives ~29), and the vehicle still says it is landed throughout (the worst case:
    a controller that never declares it). The climb rate is the accelerometer's, not held at 0."""
    j = 10.0

    def lift(t):
        s = max(0.0, t - 4.0)
        return (0.0, 0.0, -j * s ** 3 / 6.0), (0.0, 0.0, -0.5 * j * s * s), (0.0, 0.0, -j * s)

    released, last = None, None
    for t, truth, st, est in _run(4.2, lift, lambda t: True):
        if t < 4.0:
            assert est.at_rest or t < 1.0 or not est.pos_ok
        elif released is None and not est.at_rest:
            released = t
        last = truth, st
    assert released is not None and released - 4.0 < 0.03, released
    (pos, vel), st = last
    assert abs(st.vel_ned_m_s[2] - vel[2]) < 0.01, (st.vel_ned_m_s[2], vel[2])  # truth -0.2 m/s
    assert abs(st.pos_ned_m[2] - pos[2]) < 0.005, (st.pos_ned_m[2], pos[2])


def test_the_vehicle_tells_the_estimator_it_is_landed_and_lifts_off_from_the_truth():
    """A 2 kg gps flight's spool-up: on the ground the vehicle sets ``landed`` and the constraint is
    fused; at the lift-off it is off, and the height and climb rate the controller declared the
    lift-off with are the truth's within millimetres (before: 41 mm / 11 mm/s off on 2 kg seed 5)."""
    from spool_flight import armed_on_the_ground

    def on_ground(sim):
        est = sim.stack.estimator
        assert est.landed and est.at_rest and est.ground_fused > 0

    sim, _ = armed_on_the_ground(2.0, 5, on_ground=on_ground)
    v, est = sim.vehicle, sim.stack.estimator
    assert sim.run_s(10.0, until=lambda: v.airborne)
    st, tr = sim.stack.state, sim.plant.state()
    assert abs(st.pos_ned_m[2] - tr.pos_ned_m[2]) < 0.005
    assert abs(st.vel_ned_m_s[2] - tr.vel_ned_m_s[2]) < 0.005
    sim.step()
    sim.step()
    assert not est.landed and not est.at_rest


def test_ground_constraint_settings_out_of_range_are_refused():
    """A zero time constant divided by zero in the at-rest filter (review): refused with the name."""
    import pytest

    for name, bad in (("ground_rest_tau_s", 0.0), ("r_ground_vel_m_s", 0.0), ("r_ground_hgt_m", -1.0),
                      ("ground_rest_m_s2", -0.1)):
        with pytest.raises(ValueError, match=name):
            FusionParams(**{name: bad})
    FusionParams(ground_rest_m_s2=0.0)  # 0: the constraint off
