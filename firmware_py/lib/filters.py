"""Digital filters for sensor data (plain floats).

:class:`LowPass2p` is the second-order Butterworth low-pass of the bilinear transform with
pre-warped cutoff (the textbook biquad, e.g. R. Bristow-Johnson's "Audio EQ cookbook" with
Q = 1/sqrt(2)); ArduPilot's ``LowPassFilter2p`` and PX4's ``LowPassFilter2p`` filter gyro and
accelerometer data with this filter (``INS_GYRO_FILTER`` / ``IMU_GYRO_CUTOFF``). Direct form II
transposed; unity gain at DC; the first sample initialises the state to a steady state at that
value (no start-up transient).
"""

from __future__ import annotations

import math


class LowPass2p:
    """Second-order Butterworth low-pass at ``cutoff_hz`` for samples at ``sample_hz``."""

    def __init__(self, sample_hz: float, cutoff_hz: float) -> None:
        if not (sample_hz > 0.0 and 0.0 < cutoff_hz < 0.5 * sample_hz):
            raise ValueError(f"low-pass cutoff {cutoff_hz!r} Hz must be in (0, {0.5 * sample_hz:g}) Hz "
                             f"(half the {sample_hz:g} Hz sample rate)")
        k = math.tan(math.pi * cutoff_hz / sample_hz)
        q = 1.0 / math.sqrt(2.0)
        norm = 1.0 / (1.0 + k / q + k * k)
        self.b0 = k * k * norm
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (k * k - 1.0) * norm
        self.a2 = (1.0 - k / q + k * k) * norm
        self._z1 = 0.0
        self._z2 = 0.0
        self._started = False

    def reset(self, x: float) -> None:
        """Steady state at ``x`` (the output is ``x`` until the input changes)."""
        self._z1 = x * (1.0 - self.b0)
        self._z2 = x * (self.b2 - self.a2)
        self._started = True

    def apply(self, x: float) -> float:
        if not self._started:
            self.reset(x)
        y = self.b0 * x + self._z1
        self._z1 = self.b1 * x - self.a1 * y + self._z2
        self._z2 = self.b2 * x - self.a2 * y
        return y
