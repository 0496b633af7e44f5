"""The landed detector (firmware_py/modules/commander.py: LandDetector), conditions one by one:
a vehicle on the ground with the estimate's noise of the gps profile is landed after LAND_DET_S;
a fast vertical or horizontal estimate, a rotating body, or a falling vehicle (low thrust and
the acceleration of a free fall, whatever the velocity estimate says) is not."""

from __future__ import annotations

import math
import random

from firmware_py.lib.physics import G_M_S2
from firmware_py.modules.commander import LandDetector

HOVER_N = 4.9
STEP_S = 0.02  # the mission task's rate, 50 Hz


def _run(seconds: float, *, vz=0.0, vxy=0.0, accel_down=0.0, rate_rad_s=0.0, thrust_n=0.9, noise=None,
         hold_s: float = 1.0) -> tuple[float | None, LandDetector]:
    """Feed the detector ``seconds`` of constant inputs (plus ``noise(rng) -> (dvz, dvxy, da)``);
    returns (the time it said landed or None, the detector)."""
    det = LandDetector()
    rng = random.Random(0)
    for k in range(int(round(seconds / STEP_S)) + 1):
        t = k * STEP_S
        dvz, dvxy, da = noise(rng) if noise is not None else (0.0, 0.0, 0.0)
        if det.update(t, active=True, vel_ned_m_s=(vxy + dvxy, 0.0, vz + dvz),
                      accel_down_m_s2=accel_down + da, rates_body_rad_s=(rate_rad_s, 0.0, 0.0),
                      thrust_n=thrust_n, hover_n=HOVER_N, thr_frac=0.7, hold_s=hold_s, g_m_s2=G_M_S2):
            return t, det
    return None, det


def _gps_like(rng: random.Random) -> tuple[float, float, float]:
    # the largest on-ground excursions measured in an in-process gps mission (seed 0): |vz| 0.19 m/s,
    # horizontal 1.0 m/s, |a_z| 0.14 m/s^2
    return rng.uniform(-0.19, 0.19), rng.uniform(0.0, 1.0), rng.uniform(-0.14, 0.14)


def test_on_the_ground_with_gps_noise_is_landed_after_the_hold_time():
    t, det = _run(3.0, noise=_gps_like)
    assert t is not None and abs(t - 1.0) < 1e-9 and det.blocker == ""


def test_thrust_speed_rotation_and_a_fall_each_block_it():
    assert _run(3.0, thrust_n=0.75 * HOVER_N)[1].blocker == "thrust"
    assert _run(3.0, vz=0.3)[1].blocker == "vertical speed"
    assert _run(3.0, vxy=1.6)[1].blocker == "horizontal speed"
    assert _run(3.0, rate_rad_s=math.radians(25.0))[1].blocker == "rotation"
    # low thrust in the air: the vehicle accelerates down at >= (1 - 0.7) g; a velocity estimate that
    # wrongly says "at rest" must not make it landed
    t, det = _run(3.0, accel_down=0.3 * G_M_S2)
    assert t is None and det.blocker == "acceleration"


def test_one_outlier_restarts_the_hold():
    det = LandDetector()
    kw = dict(active=True, vel_ned_m_s=(0.0, 0.0, 0.0), accel_down_m_s2=0.0, rates_body_rad_s=(0.0, 0.0, 0.0),
              thrust_n=0.9, hover_n=HOVER_N, thr_frac=0.7, hold_s=1.0, g_m_s2=G_M_S2)
    assert not det.update(0.0, **kw)
    assert not det.update(0.9, **{**kw, "vel_ned_m_s": (0.0, 0.0, 0.5)})
    assert not det.update(1.0, **kw) and not det.update(1.9, **kw)
    assert det.update(2.0, **kw)


def test_a_non_finite_estimate_never_counts_as_landed():
    nan = float("nan")
    for kw in ({"vz": nan}, {"accel_down": nan}, {"rate_rad_s": float("inf")}, {"thrust_n": nan}):
        t, det = _run(3.0, **kw)
        assert t is None and det.blocker == "non-finite input", kw


# ------------------------------------------------------------------ ground contact in flight
def _contact_states(n: int, *, roll_rad: float, p_rad_s: float):
    from firmware_py.topics import VehicleState

    return [VehicleState(time_s=k * 0.02, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
                         euler_rad=(roll_rad, 0.0, 0.0), euler_rate_rad_s=(p_rad_s, 0.0, 0.0),
                         rates_body_rad_s=(p_rad_s, 0.0, 0.0)) for k in range(n)]


def test_ground_contact_in_flight_needs_a_held_attitude_error_without_rotation() -> None:
    from firmware_py.modules.commander import CONTACT_SAMPLES, GroundContactMonitor

    sp = math.radians(17.0)  # the gps fly-away: 17 deg roll commanded, the ground holds it level
    m = GroundContactMonitor()
    out = [m.update(airborne=True, roll_sp_rad=sp, pitch_sp_rad=0.0, state=s)
           for s in _contact_states(6, roll_rad=0.0, p_rad_s=0.0)]
    assert out == [k + 1 >= CONTACT_SAMPLES for k in range(6)] and m.contacts == 1
    # in the air the same error comes with the vehicle rotating towards the setpoint: no contact
    m = GroundContactMonitor()
    assert not any(m.update(airborne=True, roll_sp_rad=sp, pitch_sp_rad=0.0, state=s)
                   for s in _contact_states(6, roll_rad=0.0, p_rad_s=1.5))
    # a small error (ordinary tracking) or the vehicle not airborne (spool-up on the ground): none
    assert not any(m.update(airborne=True, roll_sp_rad=math.radians(5.0), pitch_sp_rad=0.0, state=s)
                   for s in _contact_states(6, roll_rad=0.0, p_rad_s=0.0))
    assert not any(m.update(airborne=False, roll_sp_rad=sp, pitch_sp_rad=0.0, state=s)
                   for s in _contact_states(6, roll_rad=0.0, p_rad_s=0.0))
    assert m.contacts == 0
    # one sample of rotation ends an episode; a new one counts again
    m = GroundContactMonitor()
    seq = (_contact_states(3, roll_rad=0.0, p_rad_s=0.0) + _contact_states(1, roll_rad=0.0, p_rad_s=1.0)
           + _contact_states(3, roll_rad=0.0, p_rad_s=0.0))
    out = [m.update(airborne=True, roll_sp_rad=sp, pitch_sp_rad=0.0, state=s) for s in seq]
    assert out == [False, True, True, False, False, True, True] and m.contacts == 2



def test_ground_contact_is_low_thrust_in_the_final_descent_only():
    """The first stage (levels the attitude setpoint): low thrust while the detector is armed; the
    thrust at the boundary, or low thrust outside a final descent, is no contact."""
    kw = dict(hover_n=HOVER_N, thr_frac=0.7)
    assert LandDetector.ground_contact(active=True, thrust_n=0.05, **kw)
    assert LandDetector.ground_contact(active=True, thrust_n=0.69 * HOVER_N, **kw)
    assert not LandDetector.ground_contact(active=True, thrust_n=0.7 * HOVER_N, **kw)
    assert not LandDetector.ground_contact(active=False, thrust_n=0.05, **kw)
    assert not LandDetector.ground_contact(active=True, thrust_n=math.nan, **kw)
