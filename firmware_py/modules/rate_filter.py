"""Gyro and accelerometer low-pass on the state the controllers fly on (off by default).

As ArduPilot's ``INS_GYRO_FILTER`` / ``INS_ACCEL_FILTER`` and PX4's ``IMU_GYRO_CUTOFF`` /
``IMU_ACCEL_CUTOFF``: a second-order Butterworth low-pass (``lib/filters.py``) at the IMU rate on
the body rates and the acceleration of the estimator's :class:`~firmware_py.topics.VehicleState`,
between the estimator and everything that reads the state (control laws, the landed detector,
telemetry). The Euler-angle rates are recomputed from the filtered body rates (ZYX kinematics),
so the controllers see one consistent set. The estimator itself keeps the raw samples (as PX4's
EKF2 integrates the unfiltered delta angles).

Off (cutoff 0) by default here, unlike ArduCopter's 20 Hz: every figure of the thesis study and
the campaigns was measured without it, and a low-pass adds phase lag to the attitude loop
(at a 20 Hz cutoff about 4 deg at 1 Hz and 21 deg at 5 Hz). Its use is for
vibrating vehicles (``--vibration``, docs/sensors.md "Rotor vibration").
"""

from __future__ import annotations

from firmware_py.lib.filters import LowPass2p
from firmware_py.lib.rotation import euler_rates_zyx
from firmware_py.topics import VehicleState


class RateFilter:
    """Filters a :class:`VehicleState`'s body rates (``gyro_hz``) and acceleration (``accel_hz``)
    per axis at ``sample_hz``; a cutoff of 0 leaves that quantity as it is."""

    def __init__(self, sample_hz: float, gyro_hz: float, accel_hz: float) -> None:
        self.gyro = [LowPass2p(sample_hz, gyro_hz) for _ in range(3)] if gyro_hz > 0.0 else None
        self.accel = [LowPass2p(sample_hz, accel_hz) for _ in range(3)] if accel_hz > 0.0 else None

    def apply(self, s: VehicleState) -> VehicleState:
        rates, euler_rate, acc = s.rates_body_rad_s, s.euler_rate_rad_s, s.accel_ned_m_s2
        g = self.gyro
        if g is not None:
            p, q, r = (g[0].apply(rates[0]), g[1].apply(rates[1]), g[2].apply(rates[2]))
            rates = (p, q, r)
            euler_rate = euler_rates_zyx(s.euler_rad[0], s.euler_rad[1], p, q, r)
        a = self.accel
        if a is not None:
            acc = (a[0].apply(acc[0]), a[1].apply(acc[1]), a[2].apply(acc[2]))
        return VehicleState(s.time_s, s.pos_ned_m, s.vel_ned_m_s, s.euler_rad, euler_rate, rates, acc,
                            s.rotor_gyro_rad_s)


def make_rate_filter(sample_hz: float, gyro_hz: float, accel_hz: float) -> RateFilter | None:
    """The filter of the parameters ``INS_GYRO_FILTER`` / ``INS_ACCEL_FILTER``, None when both are 0.
    A cutoff at or above 0.45 of the sample rate (a low ATT_RATE_HZ) is lowered to it."""
    if gyro_hz <= 0.0 and accel_hz <= 0.0:
        return None
    top = 0.45 * sample_hz
    return RateFilter(sample_hz, min(gyro_hz, top), min(accel_hz, top))
