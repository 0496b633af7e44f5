"""Unit tests for firmware_py.lib.mixer (thesis eq. 3.44/3.45, saturation priority, flags)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from oracles import mix_reference

from firmware_py.lib.mixer import (
    GEOMETRIES,
    Mixer,
    MixerConfig,
    geometry_factors,
    rotor_gyro_sum_rad_s,
)

B, D, L = 2.9842e-5, 3.2320e-7, 0.5


def test_thesis_matrix_is_eq_3_44_and_inverse_is_eq_3_45():
    m = Mixer()
    expected = [
        [B, B, B, B],
        [B * L, -B * L, -B * L, B * L],
        [B * L, B * L, -B * L, -B * L],
        [-D, D, -D, D],
    ]
    assert np.allclose(m.matrix, expected, rtol=1e-15, atol=0)
    q1, q2, q3 = 1 / (4 * B), 1 / (4 * B * L), 1 / (4 * D)
    eq345 = [
        [q1, q2, q2, -q3],
        [q1, -q2, q2, q3],
        [q1, -q2, -q2, -q3],
        [q1, q2, -q2, q3],
    ]
    assert np.allclose(m.inverse, eq345, rtol=1e-12, atol=0)


@pytest.mark.parametrize("geometry", sorted(GEOMETRIES))
def test_round_trip_unsaturated(geometry):
    cfg = MixerConfig(geometry=geometry, omega_min_rad_s=50.0, omega_max_rad_s=800.0)
    mx = Mixer(cfg)
    rng = np.random.default_rng(10)
    n_checked = 0
    for _ in range(500):
        u = (rng.uniform(3, 15), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.01, 0.01))
        out = mx.mix(*u)
        assert not out.saturated
        assert out.u_achieved == u
        back = mx.unmix(out.omega_sq)
        assert back == pytest.approx(u, rel=1e-9, abs=1e-12)
        assert [w * w for w in out.omega_rad_s] == pytest.approx(out.omega_sq, rel=1e-12)
        n_checked += 1
    assert n_checked == 500


def test_hover_speed_thesis_parameters():
    out = Mixer().mix(0.5 * 9.8, 0.0, 0.0, 0.0)
    assert not out.saturated
    for w in out.omega_rad_s:
        assert w == pytest.approx(math.sqrt(0.5 * 9.8 / (4 * B)), rel=1e-12)
        assert w == pytest.approx(202.6, abs=0.05)
        assert abs(w - 203.0) < 0.5  # the thesis's "about 203 rad/s"


def test_large_yaw_is_reduced_thrust_roll_pitch_kept():
    cfg = MixerConfig(omega_min_rad_s=100.0, omega_max_rad_s=400.0)
    mx = Mixer(cfg)
    u1, u2, u3 = 6.0, 0.05, -0.03
    out = mx.mix(u1, u2, u3, 0.2)
    assert out.sat_yaw and out.saturated
    assert not (out.sat_thrust_upper or out.sat_thrust_lower or out.sat_roll_pitch)
    assert out.u_achieved[:3] == pytest.approx((u1, u2, u3), rel=1e-9, abs=1e-12)
    assert 0.0 < out.u_achieved[3] < 0.2
    # yaw was reduced just enough: some rotor sits at a limit
    lo, hi = cfg.omega_min_rad_s**2, cfg.omega_max_rad_s**2
    assert min(min(abs(w - lo), abs(w - hi)) for w in out.omega_sq) <= 1e-9 * hi
    # negative yaw keeps its sign
    neg = mx.mix(u1, u2, u3, -0.2)
    assert neg.sat_yaw and -0.2 < neg.u_achieved[3] < 0.0


def test_roll_pitch_kept_thrust_boosted_or_cut():
    cfg = MixerConfig(omega_min_rad_s=100.0, omega_max_rad_s=400.0)
    mx = Mixer(cfg)
    b = cfg.b_n_s2
    # low thrust: rotors would go below omega_min -> thrust raised, roll kept
    low = mx.mix(4 * b * 110.0**2, 0.2, 0.0, 0.0)
    assert low.sat_thrust_lower and not low.sat_thrust_upper and not low.sat_roll_pitch
    assert low.u_achieved[0] > 4 * b * 110.0**2
    assert low.u_achieved[1] == pytest.approx(0.2, rel=1e-9)
    assert min(low.omega_rad_s) == pytest.approx(100.0, rel=1e-9)
    # high thrust: rotors would exceed omega_max -> thrust cut, roll kept
    high = mx.mix(4 * b * 390.0**2, 0.0, 0.8, 0.0)
    assert high.sat_thrust_upper and not high.sat_thrust_lower and not high.sat_roll_pitch
    assert high.u_achieved[0] < 4 * b * 390.0**2
    assert high.u_achieved[2] == pytest.approx(0.8, rel=1e-9)
    assert max(high.omega_rad_s) == pytest.approx(400.0, rel=1e-9)
    # with a yaw demand too, yaw is the one that gives way
    hy = mx.mix(4 * b * 390.0**2, 0.0, 0.8, 0.05)
    assert hy.sat_yaw and hy.sat_thrust_upper and hy.u_achieved[2] == pytest.approx(0.8, rel=1e-9)


def test_roll_pitch_scaled_when_infeasible():
    cfg = MixerConfig(omega_min_rad_s=100.0, omega_max_rad_s=400.0)
    mx = Mixer(cfg)
    out = mx.mix(5.0, 10.0, 5.0, 0.0)
    assert out.sat_roll_pitch
    r2, r3 = out.u_achieved[1] / 10.0, out.u_achieved[2] / 5.0
    assert 0.0 < r2 < 1.0 and r2 == pytest.approx(r3, rel=1e-9)  # direction kept
    assert min(out.omega_rad_s) == pytest.approx(100.0, rel=1e-9)
    assert max(out.omega_rad_s) == pytest.approx(400.0, rel=1e-9)


@pytest.mark.parametrize("geometry", sorted(GEOMETRIES))
def test_random_sweep_limits_flags_and_reference(geometry):
    cfg = MixerConfig(geometry=geometry, omega_min_rad_s=120.0, omega_max_rad_s=450.0)
    mx = Mixer(cfg)
    rng = np.random.default_rng(hash(geometry) % 2**32)
    n = 3000
    u = np.column_stack([
        rng.uniform(-3, 30, n), rng.uniform(-4, 4, n), rng.uniform(-4, 4, n), rng.uniform(-0.2, 0.2, n)
    ])
    u[: n // 3, 1:] *= 0.01  # a third near hover-like small torques
    ref = mix_reference(cfg, u)
    lo, hi = cfg.omega_min_rad_s, cfg.omega_max_rad_s
    n_sat = 0
    for i in range(n):
        dem = tuple(float(x) for x in u[i])
        out = mx.mix(*dem)
        assert all(lo <= w <= hi for w in out.omega_rad_s)
        assert all(lo**2 <= w <= hi**2 for w in out.omega_sq)
        flags = (out.sat_thrust_upper, out.sat_thrust_lower, out.sat_roll_pitch, out.sat_yaw)
        assert out.saturated == any(flags)
        assert not (out.sat_thrust_upper and out.sat_thrust_lower)
        ach = out.u_achieved
        assert mx.unmix(out.omega_sq) == pytest.approx(ach, rel=1e-9, abs=1e-9)
        if not out.saturated:
            assert ach == pytest.approx(dem, rel=1e-9, abs=1e-12)
        else:
            n_sat += 1
        if out.sat_thrust_upper:
            assert ach[0] < dem[0]
        if out.sat_thrust_lower:
            assert ach[0] > dem[0]
        if not (out.sat_thrust_upper or out.sat_thrust_lower):
            assert ach[0] == pytest.approx(dem[0], rel=1e-9, abs=1e-9)
        if out.sat_roll_pitch:
            r = math.hypot(ach[1], ach[2]) / math.hypot(dem[1], dem[2])
            assert 0.0 <= r < 1.0
            assert ach[1] == pytest.approx(r * dem[1], abs=1e-9)
            assert ach[2] == pytest.approx(r * dem[2], abs=1e-9)
        else:
            assert ach[1:3] == pytest.approx(dem[1:3], rel=1e-9, abs=1e-9)
        if out.sat_yaw:
            assert abs(ach[3]) < abs(dem[3]) + 1e-12 and ach[3] * math.copysign(1.0, dem[3]) >= -1e-12
        else:
            assert ach[3] == pytest.approx(dem[3], rel=1e-9, abs=1e-12)
        # independent bisection reference
        assert out.omega_sq == pytest.approx(tuple(ref["omega_sq"][i]), rel=1e-8, abs=1e-6 * hi**2)
    assert 0.2 * n < n_sat < 0.95 * n  # the sweep exercised both regimes


def test_gyro_sum_sign():
    omegas = (200.0, 210.0, 220.0, 230.0)
    expected = 200.0 - 210.0 + 220.0 - 230.0  # eq. 3.22
    for name in GEOMETRIES:
        assert rotor_gyro_sum_rad_s(omegas, name) == pytest.approx(expected)
        assert Mixer(MixerConfig(geometry=name)).gyro_sum_rad_s(omegas) == pytest.approx(expected)
    # sign taken from yaw_factor: rotors with yaw_factor -1 spin about +z and count positive
    m = Mixer()
    u_rotor1 = m.unmix((1.0, 0.0, 0.0, 0.0))
    assert u_rotor1[3] < 0.0  # reaction torque of a +z spinning rotor is about -z
    assert rotor_gyro_sum_rad_s((1.0, 0.0, 0.0, 0.0)) == 1.0
    custom = ((1, 1, 1), (-1, 1, -1), (-1, -1, 1), (1, -1, -1))  # mirrored spins
    assert rotor_gyro_sum_rad_s(omegas, custom) == pytest.approx(-expected)


def test_geometry_positions():
    # rotor position x = pitch_factor * l, y = -roll_factor * l
    for name, dist in (("thesis", L * math.sqrt(2)), ("plus", L), ("x", L)):
        for roll, pitch, _ in geometry_factors(name):
            assert math.hypot(pitch * L, -roll * L) == pytest.approx(dist)
    fl = geometry_factors("thesis")[0]
    assert fl[1] > 0 and -fl[0] < 0  # rotor 1 front (x > 0), left (y < 0)
    plus = geometry_factors("plus")
    assert plus[0][:2] == (0.0, 1.0) and plus[1][:2] == (-1.0, 0.0)  # front, right
    # physics: a rotor at (x, y) with thrust F gives roll -y F, pitch +x F
    m = Mixer(MixerConfig(geometry="x"))
    u = m.unmix((1.0, 0.0, 0.0, 0.0))
    x, y = L / math.sqrt(2), -L / math.sqrt(2)  # front-left
    assert u[1] == pytest.approx(-y * B) and u[2] == pytest.approx(x * B)


def test_bad_config_messages():
    with pytest.raises(ValueError, match="unknown name 'hexa'"):
        MixerConfig(geometry="hexa")
    with pytest.raises(ValueError, match="omega_min_rad_s < omega_max_rad_s"):
        MixerConfig(omega_min_rad_s=500.0, omega_max_rad_s=400.0)
    with pytest.raises(ValueError, match="b_n_s2"):
        MixerConfig(b_n_s2=0.0)
    with pytest.raises(ValueError, match="singular"):
        Mixer(MixerConfig(geometry=((1, 1, 1), (1, 1, 1), (-1, -1, -1), (1, -1, 1))))


def test_mix_speeds_is_mix_to_the_bit():
    """The control loop's fast path gives mix()'s speeds and flags, saturated or not."""
    import random

    from firmware_py.lib.mixer import saturation_bits

    rng = random.Random(7)
    for geometry in ("thesis", "plus", "x"):
        mx = Mixer(MixerConfig(geometry=geometry))
        hover = 4.9
        seen = set()
        for _ in range(3000):
            u = (rng.uniform(0.0, 3.0 * hover), rng.gauss(0.0, 0.05), rng.gauss(0.0, 0.05),
                 rng.gauss(0.0, 0.01))
            w, bits = mx.mix_speeds(*u)
            mo = mx.mix(*u)
            assert w == mo.omega_rad_s and bits == saturation_bits(mo)
            seen.add(bits)
        assert 0 in seen and len(seen) > 2  # both paths were exercised
