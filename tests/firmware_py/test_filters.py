"""lib/filters.py's biquad low-pass and modules/rate_filter.py (INS_GYRO_FILTER / INS_ACCEL_FILTER)."""

from __future__ import annotations

import math

import pytest

from firmware_py.lib.filters import LowPass2p
from firmware_py.modules.rate_filter import RateFilter, make_rate_filter
from firmware_py.topics import VehicleState


def _gain(fs: float, fc: float, f: float) -> float:
    lp = LowPass2p(fs, fc)
    lp.reset(0.0)
    out = [lp.apply(math.sin(2.0 * math.pi * f * k / fs)) for k in range(int(fs * 4))]
    return max(abs(x) for x in out[int(fs * 2):])


def test_butterworth_response():
    assert abs(_gain(400.0, 20.0, 0.5) - 1.0) < 1e-3  # unity at DC
    assert abs(_gain(400.0, 20.0, 20.0) - 1.0 / math.sqrt(2.0)) < 1e-3  # -3 dB at the cutoff
    assert _gain(400.0, 20.0, 80.0) < 0.06  # -40 dB/decade: (20/80)^2 = 0.0625, a little less (warping)
    lp = LowPass2p(400.0, 20.0)
    assert abs(lp.apply(3.0) - 3.0) < 1e-12 and abs(lp.apply(3.0) - 3.0) < 1e-12  # settled at its first input
    with pytest.raises(ValueError, match="cutoff"):
        LowPass2p(400.0, 200.0)


def test_rate_filter_off_and_consistent_euler_rates():
    assert make_rate_filter(400.0, 0.0, 0.0) is None
    assert make_rate_filter(50.0, 40.0, 0.0).gyro[0].b0 == LowPass2p(50.0, 22.5).b0  # cutoff lowered
    f = RateFilter(400.0, 20.0, 20.0)
    roll, pitch = 0.3, -0.2
    s = VehicleState(0.0, (0.0,) * 3, (0.0,) * 3, (roll, pitch, 0.1), (0.0,) * 3, (0.1, -0.2, 0.3),
                     (0.0, 0.0, 1.0))
    for _ in range(400):  # a constant input: the filter passes it, the Euler rates follow eq. ZYX
        out = f.apply(s)
    p, q, r = out.rates_body_rad_s
    assert max(abs(a - b) for a, b in zip(out.rates_body_rad_s, s.rates_body_rad_s)) < 1e-9
    assert abs(out.accel_ned_m_s2[2] - 1.0) < 1e-9
    phi_dot = p + (q * math.sin(roll) + r * math.cos(roll)) * math.tan(pitch)
    psi_dot = (q * math.sin(roll) + r * math.cos(roll)) / math.cos(pitch)
    assert abs(out.euler_rate_rad_s[0] - phi_dot) < 1e-9 and abs(out.euler_rate_rad_s[2] - psi_dot) < 1e-9
    noisy = [f.apply(VehicleState(0.0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3,
                                  (math.sin(2 * math.pi * 100 * k / 400), 0.0, 0.0))) for k in range(800)]
    assert max(abs(x.rates_body_rad_s[0]) for x in noisy[400:]) < 0.05  # a 100 Hz tone, 20 Hz cutoff
