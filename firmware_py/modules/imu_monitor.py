"""IMU monitor: do the board's two IMUs agree (a pre-arm check, as ArduPilot's and PX4's), and how
much does the board vibrate (the VIBRATION message)?

A board with two IMUs (``sitl.sensors``: the second one arrives as HIL_SENSOR ``id`` 1, PX4's
multi-IMU field, at a lower rate) can tell a damaged, miscalibrated or badly mounted IMU from a
good one only by comparing them. ArduPilot refuses to arm with "Accels inconsistent" when an
accelerometer differs from the primary by more than ``ARMING_ACCTHRESH`` (0.75 m/s^2 by default)
and with "Gyros inconsistent" beyond 5 deg/s; PX4's pre-arm IMU check (``COM_ARM_IMU_ACC`` /
``COM_ARM_IMU_GYR``) compares a low-passed difference in the same way.

Here each second-IMU sample is compared with the primary's sample of the same step (both see the
same body motion, so the difference is the two sensors' errors: noise, turn-on bias, bias walk, a
fault; the simulated vibration is the same on both, one board). As PX4 does, the per-axis difference
is low-passed (``d <- (1 - a) d + a x`` with a = 0.05 per sample: a time constant of 20 samples, 0.4
s at 50 Hz), so that the sensors' noise does not trip it; unlike PX4 the filter starts at the first
difference, not at zero, so a faulty IMU is refused from its first sample. ArduPilot also requires
10 s of agreement before arming; that is not done here: issue 10 asks for arming within 5 s of a
start, and the filter already holds a failure for about 0.2 s after the IMUs agree again. With one
IMU (the ideal profile, or a simulator that sends only ``id`` 0) there is nothing to compare and the
check does not apply, as in PX4 with one IMU. The estimator flies on IMU 1 only: no IMU switch in
flight.

Vibration (:class:`ImuMonitor` ``vibe_step``, every IMU sample of the modelled profiles), as
ArduPilot computes the VIBRATION message that MAVProxy and Mission Planner show: per axis, the
accelerometer's "floor" is low-passed at 5 Hz, the square of the sample's distance from it at
2 Hz, and the level is the square root [m/s^2] (ArduPilot calls < 30 good, > 60 bad); the
clipping counts are the samples of each IMU with an axis at the range limit (the modelled
BMI088's +-24 g, ``ACCEL_RANGE_M_S2``: fixed, so another simulator's IMU with a smaller range
never shows clipping; ArduPilot takes the driver's range). The filters' time step is
1 / ATT_RATE_HZ, which must equal the lockstep rate (``--rate-hz``, 400 Hz by default, as for the
control laws). Not sent with ``ideal`` (no IMU model).

Plain floats; consistency once per second-IMU sample, vibration a few multiply-adds per step.
"""

from __future__ import annotations

import math

#: gyro difference limit [rad/s] (ArduPilot's fixed 5 deg/s)
GYRO_LIMIT_RAD_S = math.radians(5.0)
#: low-pass weight of a new difference sample (PX4's sensors module uses the same 0.95 / 0.05)
ALPHA = 0.05
#: a second IMU that published and then fell silent for this long is a fault [us]
SILENT_US = 1_000_000
#: accelerometer range of the modelled IMU (BMI088 at +-24 g, as PX4 configures it; sitl.sensors)
ACCEL_RANGE_M_S2 = 24.0 * 9.80665
VIBE_FLOOR_HZ = 5.0  # ArduPilot's vibration floor filter
VIBE_HZ = 2.0  # ... and vibration filter


class ImuMonitor:
    """``update(raw)`` on a step's :class:`~firmware_py.topics.RawSensors` that carries a
    second-IMU sample; ``failure(now_us, accel_limit_m_s2)``: a pre-arm reason, or None
    (consistent, or only one IMU); ``vibe_step(accel_m_s2)`` on every primary IMU sample;
    ``vibration_m_s2`` and ``clipping`` for the VIBRATION message."""

    def __init__(self, rate_hz: float = 400.0) -> None:
        dt = 1.0 / rate_hz
        self._k_floor = dt / (dt + 1.0 / (2.0 * math.pi * VIBE_FLOOR_HZ))
        self._k_vibe = dt / (dt + 1.0 / (2.0 * math.pi * VIBE_HZ))
        self.vibe_samples = 0
        self._floor = [0.0, 0.0, 0.0]
        self._vibe2 = [0.0, 0.0, 0.0]  # low-passed squared distance from the floor [m^2/s^4]
        self.clipping = [0, 0]  # samples with an axis at the range limit, IMU 1 and IMU 2
        self.samples = 0  # second-IMU samples compared
        self.accel_diff = [0.0, 0.0, 0.0]  # low-passed a2 - a1 [m/s^2], body FRD
        self.gyro_diff = [0.0, 0.0, 0.0]  # low-passed w2 - w1 [rad/s]
        self.last_us: int | None = None  # last comparison

    @property
    def accel_diff_m_s2(self) -> float:
        a = self.accel_diff
        return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])

    @property
    def gyro_diff_rad_s(self) -> float:
        g = self.gyro_diff
        return math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])

    @property
    def vibration_m_s2(self) -> tuple[float, float, float]:
        v = self._vibe2
        return (math.sqrt(v[0]), math.sqrt(v[1]), math.sqrt(v[2]))

    def vibe_step(self, accel_m_s2) -> None:
        """One primary IMU sample: the vibration filters and its clipping count."""
        fl, v2, kf, kv = self._floor, self._vibe2, self._k_floor, self._k_vibe
        if not self.vibe_samples:
            fl[0], fl[1], fl[2] = accel_m_s2[0], accel_m_s2[1], accel_m_s2[2]
        self.vibe_samples += 1
        lim = ACCEL_RANGE_M_S2 * 0.999
        clip = False
        for i in range(3):
            a = accel_m_s2[i]
            fl[i] += kf * (a - fl[i])
            e = a - fl[i]
            v2[i] += kv * (e * e - v2[i])
            clip = clip or a >= lim or a <= -lim
        if clip:
            self.clipping[0] += 1

    def update(self, raw) -> None:
        imu2 = raw.imu2
        if imu2 is None:
            return
        (a2, g2), a1, g1 = imu2, raw.accel_m_s2, raw.gyro_rad_s
        lim = ACCEL_RANGE_M_S2 * 0.999
        if any(a >= lim or a <= -lim for a in a2):
            self.clipping[1] += 1
        k = ALPHA if self.samples else 1.0  # the first difference initialises the filter
        da, dg = self.accel_diff, self.gyro_diff
        for i in range(3):
            da[i] += k * (a2[i] - a1[i] - da[i])
            dg[i] += k * (g2[i] - g1[i] - dg[i])
        self.samples += 1
        self.last_us = raw.time_us

    def failure(self, now_us: int, accel_limit_m_s2: float = 0.75) -> str | None:
        """Why the IMUs do not count as consistent now (None: they do, or there is one IMU);
        ``accel_limit_m_s2`` = ARMING_ACCTHRESH."""
        if self.last_us is None:
            return None  # one IMU: nothing to compare
        if now_us - self.last_us > SILENT_US:
            return "IMU 2 silent"  # it published before: a second IMU that stopped is a fault
        da, lim = self.accel_diff_m_s2, accel_limit_m_s2
        if da > lim:
            return f"Accels inconsistent ({da:.2f} m/s^2 > {lim:.2f})"
        dg = self.gyro_diff_rad_s
        if dg > GYRO_LIMIT_RAD_S:
            return f"Gyros inconsistent ({math.degrees(dg):.1f} deg/s > {math.degrees(GYRO_LIMIT_RAD_S):.0f})"
        return None
