"""The IMU-consistency monitor (firmware_py/modules/imu_monitor.py) on hand-made samples."""

from __future__ import annotations

import math

from firmware_py.modules.imu_monitor import ImuMonitor
from firmware_py.topics import RawSensors

F1, W1 = (0.1, -0.2, -9.8), (0.01, 0.02, -0.01)


def _raw(t_us: int, a2=F1, w2=W1, imu2=True) -> RawSensors:
    return RawSensors(time_us=t_us, gyro_rad_s=W1, accel_m_s2=F1, mag_gauss=None, baro_alt_m=None,
                      gps=None, mocap=None, imu2=(a2, w2) if imu2 else None)


def _feed(mon: ImuMonitor, t0_us: int, t1_us: int, **kw) -> None:
    for t in range(t0_us, t1_us, 20_000):  # 50 Hz
        mon.update(_raw(t, **kw))


def test_one_imu_is_not_checked():
    mon = ImuMonitor()
    for t in range(0, 2_000_000, 2500):
        mon.update(_raw(t, imu2=False))
    assert mon.failure(2_000_000) is None and mon.samples == 0


def test_agreeing_imus_pass_from_the_first_sample():
    mon = ImuMonitor()
    a2 = (F1[0] + 0.3, F1[1] - 0.3, F1[2] + 0.3)  # 0.52 m/s^2 apart: within 0.75
    w2 = (W1[0] + 0.05, W1[1], W1[2])  # 2.9 deg/s: within 5
    _feed(mon, 0, 20_000, a2=a2, w2=w2)
    assert mon.samples == 1 and mon.failure(20_000) is None
    assert math.isclose(mon.accel_diff_m_s2, math.sqrt(3 * 0.09), rel_tol=1e-9)
    assert math.isclose(mon.gyro_diff_rad_s, 0.05, rel_tol=1e-9)


def test_accels_apart_are_refused_at_once_and_released_by_the_filter():
    mon = ImuMonitor()
    _feed(mon, 0, 20_000, a2=(F1[0] + 1.0, F1[1], F1[2]))  # one sample: refused already
    assert mon.failure(20_000) == "Accels inconsistent (1.00 m/s^2 > 0.75)"
    assert mon.failure(20_000, 1.5) is None  # ARMING_ACCTHRESH raised above the difference
    _feed(mon, 20_000, 2_000_000, a2=(F1[0] + 1.0, F1[1], F1[2]))
    _feed(mon, 2_000_000, 2_100_000)  # agreeing again: 5 samples, 0.95^5 = 0.77 of 1.0 left
    assert mon.failure(2_100_000).startswith("Accels inconsistent (0.77")
    _feed(mon, 2_100_000, 2_200_000)  # 10 samples: 0.60
    assert mon.failure(2_200_000) is None
    # a noisy but unbiased second IMU: the filter keeps the noise well below the limit
    rng = __import__("random").Random(1)
    for t in range(2_200_000, 4_200_000, 20_000):
        mon.update(_raw(t, a2=tuple(f + rng.gauss(0.0, 0.5) for f in F1)))
    assert mon.failure(4_200_000) is None and mon.accel_diff_m_s2 < 0.5


def test_gyros_apart_and_a_silent_second_imu():
    mon = ImuMonitor()
    _feed(mon, 0, 2_000_000, w2=(W1[0], W1[1] + math.radians(6.0), W1[2]))
    assert mon.failure(2_000_000) == "Gyros inconsistent (6.0 deg/s > 5)"
    assert mon.failure(2_000_000 + 980_000) is not None and mon.failure(3_100_000) == "IMU 2 silent"


def test_vibration_levels_are_the_rms_of_a_tone_and_clipping_is_counted():
    mon = ImuMonitor(400.0)
    for _ in range(2000):  # 5 s of a still IMU
        mon.vibe_step(F1)
    assert max(mon.vibration_m_s2) < 1e-9 and mon.clipping == [0, 0]
    amp, f_hz = 3.0, 40.0
    for k in range(2000, 4000):  # 5 s of a 40 Hz tone on x
        s = amp * math.sin(2.0 * math.pi * f_hz * k / 400.0)
        mon.vibe_step((F1[0] + s, F1[1], F1[2]))
    vx, vy, vz = mon.vibration_m_s2
    assert abs(vx - amp / math.sqrt(2.0)) < 0.15 * amp / math.sqrt(2.0), vx  # the tone's RMS
    assert vy < 1e-9 and vz < 1e-9
    mon.vibe_step((F1[0], F1[1], -24.0 * 9.80665))  # at the range limit: one clipped sample
    mon.update(_raw(0, a2=(0.0, 240.0, 0.0)))
    assert mon.clipping == [1, 1]
