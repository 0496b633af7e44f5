"""IMU consistency: do the board's two IMUs agree? (a pre-arm check, as ArduPilot's and PX4's)

A board with two IMUs (``sitl.sensors``: the second one arrives as HIL_SENSOR ``id`` 1, PX4's
multi-IMU field, at a lower rate) can tell a damaged, miscalibrated or badly mounted IMU from a
good one only by comparing them. ArduPilot refuses to arm with "Accels inconsistent" when an
accelerometer differs from the primary by more than ``ARMING_ACCTHRESH`` (0.75 m/s^2 by default)
and with "Gyros inconsistent" beyond 5 deg/s; PX4's pre-arm IMU check (``COM_ARM_IMU_ACC`` /
``COM_ARM_IMU_GYR``) compares a low-passed difference in the same way.

Here each second-IMU sample is compared with the primary's sample of the same step (both see the
same body motion, so the difference is the two sensors' errors: noise, turn-on bias, bias walk,
a fault). As PX4 does, the per-axis difference is low-passed (``d <- (1 - a) d + a x`` with
a = 0.05 per sample: a time constant of 20 samples, 0.4 s at 50 Hz), so that noise and vibration
do not trip it; unlike PX4 the filter starts at the first difference, not at zero, so a faulty
IMU is refused from its first sample. ArduPilot also requires 10 s of agreement before arming;
that is not done here: issue 10 asks for arming within 5 s of a start, and the filter already
holds a failure for about 0.2 s after the IMUs agree again. With one IMU (the ideal profile, or a
simulator that sends only ``id`` 0) there is nothing to compare and the check does not apply, as
in PX4 with one IMU. The estimator flies on IMU 1 only: no IMU switch in flight.

Plain floats; one update per second-IMU sample, nothing on the other steps.
"""

from __future__ import annotations

import math

#: gyro difference limit [rad/s] (ArduPilot's fixed 5 deg/s)
GYRO_LIMIT_RAD_S = math.radians(5.0)
#: low-pass weight of a new difference sample (PX4's sensors module uses the same 0.95 / 0.05)
ALPHA = 0.05
#: a second IMU that published and then fell silent for this long is a fault [us]
SILENT_US = 1_000_000


class ImuConsistency:
    """``update(raw, accel_limit_m_s2)`` on a step's :class:`~firmware_py.topics.RawSensors` that
    carries a second-IMU sample; ``failure(now_us)``: a pre-arm reason, or None (consistent, or
    only one IMU)."""

    def __init__(self) -> None:
        self.samples = 0  # second-IMU samples compared
        self.accel_diff = [0.0, 0.0, 0.0]  # low-passed a2 - a1 [m/s^2], body FRD
        self.gyro_diff = [0.0, 0.0, 0.0]  # low-passed w2 - w1 [rad/s]
        self.last_us: int | None = None  # last comparison
        self.accel_limit_m_s2 = 0.75

    @property
    def accel_diff_m_s2(self) -> float:
        a = self.accel_diff
        return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])

    @property
    def gyro_diff_rad_s(self) -> float:
        g = self.gyro_diff
        return math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])

    def update(self, raw, accel_limit_m_s2: float = 0.75) -> None:
        imu2 = raw.imu2
        if imu2 is None:
            return
        (a2, g2), a1, g1 = imu2, raw.accel_m_s2, raw.gyro_rad_s
        k = ALPHA if self.samples else 1.0  # the first difference initialises the filter
        da, dg = self.accel_diff, self.gyro_diff
        for i in range(3):
            da[i] += k * (a2[i] - a1[i] - da[i])
            dg[i] += k * (g2[i] - g1[i] - dg[i])
        self.samples += 1
        self.last_us = raw.time_us
        self.accel_limit_m_s2 = accel_limit_m_s2

    def failure(self, now_us: int) -> str | None:
        """Why the IMUs do not count as consistent now (None: they do, or there is one IMU)."""
        if self.last_us is None:
            return None  # one IMU: nothing to compare
        if now_us - self.last_us > SILENT_US:
            return "IMU 2 silent"  # it published before: a second IMU that stopped is a fault
        da, lim = self.accel_diff_m_s2, self.accel_limit_m_s2
        if da > lim:
            return f"Accels inconsistent ({da:.2f} m/s^2 > {lim:.2f})"
        dg = self.gyro_diff_rad_s
        if dg > GYRO_LIMIT_RAD_S:
            return f"Gyros inconsistent ({math.degrees(dg):.1f} deg/s > {math.degrees(GYRO_LIMIT_RAD_S):.0f})"
        return None
