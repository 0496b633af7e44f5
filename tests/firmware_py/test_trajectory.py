"""Unit tests for firmware_py.lib.trajectory (minimum-jerk quintics, thesis §4.1)."""

from __future__ import annotations

import math
import random

import pytest
from oracles import quintic_coeffs_matrix

from firmware_py.lib.trajectory import (
    PEAK_ACC_FACTOR,
    PEAK_VEL_FACTOR,
    MinJerkTrajectory,
    TrajectorySample,
    eval_quintic,
    min_duration_s,
    quintic_coeffs,
    square_trajectory,
    thesis_trajectory,
)


def _rel_close(a: float, b: float, rel: float = 1e-9, abs_: float = 1e-9) -> bool:
    return abs(a - b) <= max(rel * max(abs(a), abs(b)), abs_)


def _random_bc(rng: random.Random):
    return (
        rng.uniform(-10, 10), rng.uniform(-3, 3), rng.uniform(-2, 2),
        rng.uniform(-10, 10), rng.uniform(-3, 3), rng.uniform(-2, 2),
        rng.uniform(0.2, 20.0),
    )


def test_quintic_general_boundary_conditions():
    rng = random.Random(1)
    for _ in range(200):
        p0, v0, a0, p1, v1, a1, T = _random_bc(rng)
        c = quintic_coeffs(p0, v0, a0, p1, v1, a1, T)
        s0 = eval_quintic(c, 0.0, T)
        s1 = eval_quintic(c, T, T)
        scale = 1.0 + abs(p0) + abs(p1)
        assert s0[0] == pytest.approx(p0, abs=1e-9 * scale)
        assert s0[1] == pytest.approx(v0, abs=1e-9 * scale)
        assert s0[2] == pytest.approx(a0, abs=1e-9 * scale)
        assert s1[0] == pytest.approx(p1, abs=1e-9 * scale)
        assert s1[1] == pytest.approx(v1, abs=1e-9 * scale)
        assert s1[2] == pytest.approx(a1, abs=1e-9 * scale)


def test_closed_form_matches_thesis_matrix_solution():
    rng = random.Random(2)
    for _ in range(200):
        bc = _random_bc(rng)
        c = quintic_coeffs(*bc)
        ref = quintic_coeffs_matrix(*bc)
        T = bc[-1]
        for k in range(6):
            # compare each term's contribution over [0, T] rather than raw coefficients
            assert abs(c[k] - ref[k]) * T**k <= 1e-9 * (1.0 + abs(bc[0]) + abs(bc[3]))


def test_rest_to_rest_is_thesis_closed_form():
    a, b, T = -1.5, 3.25, 7.0
    c = quintic_coeffs(a, 0.0, 0.0, b, 0.0, 0.0, T)
    for i in range(101):
        t = T * i / 100
        s = t / T
        p, v, acc, j = eval_quintic(c, t, T)
        h = b - a
        assert p == pytest.approx(a + h * (10 * s**3 - 15 * s**4 + 6 * s**5), abs=1e-12)
        assert v == pytest.approx(h / T * (30 * s**2 - 60 * s**3 + 30 * s**4), abs=1e-12)
        assert acc == pytest.approx(h / T**2 * (60 * s - 180 * s**2 + 120 * s**3), abs=1e-12)
        assert j == pytest.approx(h / T**3 * (60 - 360 * s + 360 * s**2), abs=1e-12)


def test_eval_quintic_clamps_and_holds_end_state():
    c = quintic_coeffs(0.0, 1.0, 0.5, 2.0, -0.5, 0.25, 3.0)
    assert eval_quintic(c, 10.0, 3.0) == eval_quintic(c, 3.0, 3.0)
    assert eval_quintic(c, -1.0, 3.0) == eval_quintic(c, 0.0, 3.0)
    p, v, a, _ = eval_quintic(c, 99.0, 3.0)
    assert (p, v, a) == pytest.approx((2.0, -0.5, 0.25), abs=1e-12)


def test_jerk_is_derivative_of_acceleration():
    rng = random.Random(3)
    for _ in range(20):
        bc = _random_bc(rng)
        T = bc[-1]
        c = quintic_coeffs(*bc)
        h = 1e-5 * T
        for i in range(1, 10):
            t = T * i / 10
            fd_j = (eval_quintic(c, t + h, T)[2] - eval_quintic(c, t - h, T)[2]) / (2 * h)
            fd_a = (eval_quintic(c, t + h, T)[1] - eval_quintic(c, t - h, T)[1]) / (2 * h)
            _, _, a, j = eval_quintic(c, t, T)
            assert fd_j == pytest.approx(j, rel=1e-5, abs=1e-6)
            assert fd_a == pytest.approx(a, rel=1e-5, abs=1e-6)


def test_trajectory_jerk_matches_finite_difference():
    tr = thesis_trajectory(segment_s=5.0)
    h = 1e-5
    for t in (0.7, 3.3, 6.1, 9.9, 13.2):
        s0, s1, s = tr.sample(t - h), tr.sample(t + h), tr.sample(t)
        for k in range(3):
            assert (s1.acc_m_s2[k] - s0.acc_m_s2[k]) / (2 * h) == pytest.approx(s.jerk_m_s3[k], rel=1e-5,
                                                                                  abs=1e-7)
            assert (s1.pos_m[k] - s0.pos_m[k]) / (2 * h) == pytest.approx(s.vel_m_s[k], rel=1e-6, abs=1e-8)


def _boundary_continuity(tr: MinJerkTrajectory):
    times = tr.segment_times_s
    for tb in times[1:-1]:
        eps = 1e-7 * (1.0 + abs(tb))
        before, after = tr.sample(tb - eps), tr.sample(tb + eps)
        for k in range(3):
            assert after.pos_m[k] == pytest.approx(before.pos_m[k], abs=1e-6)
            assert after.vel_m_s[k] == pytest.approx(before.vel_m_s[k], abs=1e-5)
            assert after.acc_m_s2[k] == pytest.approx(before.acc_m_s2[k], abs=1e-4)
        assert after.yaw_rad == pytest.approx(before.yaw_rad, abs=1e-6)


def test_multi_segment_continuity_rest_to_rest_and_with_velocities():
    wps = [(0, 0, 0), (1, 2, 3), (-1, 0.5, 2), (4, -2, 0)]
    tr = MinJerkTrajectory(wps, durations_s=[2.0, 3.0, 1.5], yaw_rad=[0.0, 1.0, -0.5, 2.0])
    _boundary_continuity(tr)
    for i, wp in enumerate(wps):
        s = tr.sample(tr.segment_times_s[i])
        assert s.pos_m == pytest.approx(wp, abs=1e-9)
        assert s.vel_m_s == pytest.approx((0, 0, 0), abs=1e-9)
    vels = [(0, 0, 0), (0.5, -0.2, 0.1), (0.3, 0.3, -0.4), (0, 0, 0)]
    accs = [(0, 0, 0), (0.1, 0.0, -0.1), (0.0, 0.2, 0.0), (0, 0, 0)]
    tr2 = MinJerkTrajectory(wps, durations_s=[2.0, 3.0, 1.5], velocities_m_s=vels, accelerations_m_s2=accs)
    _boundary_continuity(tr2)
    for i in (1, 2):
        s = tr2.sample(tr2.segment_times_s[i])
        assert s.vel_m_s == pytest.approx(vels[i], abs=1e-9)
        assert s.acc_m_s2 == pytest.approx(accs[i], abs=1e-9)


def _dense_peaks_norm(tr: MinJerkTrajectory, n: int = 20000):
    pv = pa = 0.0
    t0, t1 = tr.t0_s, tr.t_end_s
    for i in range(n + 1):
        s = tr.sample(t0 + (t1 - t0) * i / n)
        pv = max(pv, math.hypot(*s.vel_m_s))
        pa = max(pa, math.hypot(*s.acc_m_s2))
    return pv, pa


def test_min_duration_closed_form_and_limits_3d():
    assert min_duration_s(3.0, 1.0, 10.0) == pytest.approx(1.875 * 3.0)
    assert min_duration_s(3.0, 100.0, 1.0) == pytest.approx(math.sqrt(5.7735026919 * 3.0))
    assert min_duration_s(0.0, 1.0, 1.0, t_min_s=0.25) == 0.25
    assert min_duration_s(-2.0, 1.0, 1.0) == min_duration_s(2.0, 1.0, 1.0)
    wps = [(0, 0, 0), (3, 4, 0), (3, 4, 0.5), (0, 0, 10)]
    for v_max, a_max in ((1.0, 5.0), (5.0, 0.3), (2.0, 1.0)):
        tr = MinJerkTrajectory(wps, v_max_m_s=v_max, a_max_m_s2=a_max)
        pv, pa = _dense_peaks_norm(tr)
        assert pv <= v_max * (1 + 1e-9)
        assert pa <= a_max * (1 + 1e-9)
        # minimal: the binding limit is (nearly) reached on the longest leg
        assert max(pv / v_max, pa / a_max) > 0.999


def test_min_duration_general_boundary_velocities():
    rng = random.Random(4)
    for _ in range(25):
        d = rng.uniform(-5, 5)
        v_max, a_max = rng.uniform(0.5, 3), rng.uniform(0.3, 3)
        v0, v1 = rng.uniform(-0.9, 0.9) * v_max, rng.uniform(-0.9, 0.9) * v_max
        T = min_duration_s(d, v_max, a_max, v0=v0, v1=v1)
        c = quintic_coeffs(0.0, v0, 0.0, d, v1, 0.0, T)
        pv = max(abs(eval_quintic(c, T * i / 20000, T)[1]) for i in range(20001))
        pa = max(abs(eval_quintic(c, T * i / 20000, T)[2]) for i in range(20001))
        assert pv <= v_max * (1 + 1e-9)
        assert pa <= a_max * (1 + 1e-9)
        # slightly shorter must violate a limit, unless we sit on a lower bound of T
        lower = max(0.1, abs(d) / v_max, abs(v1 - v0) / a_max)
        if T > lower * (1 + 1e-6):
            Ts = T * (1 - 1e-4)
            cs = quintic_coeffs(0.0, v0, 0.0, d, v1, 0.0, Ts)
            pvs = max(abs(eval_quintic(cs, Ts * i / 20000, Ts)[1]) for i in range(20001))
            pas = max(abs(eval_quintic(cs, Ts * i / 20000, Ts)[2]) for i in range(20001))
            assert pvs > v_max or pas > a_max
    with pytest.raises(ValueError, match="boundary speed"):
        min_duration_s(1.0, 1.0, 1.0, v0=2.0)


def test_peak_factors():
    c = quintic_coeffs(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
    pv = max(abs(eval_quintic(c, i / 100000)[1]) for i in range(100001))
    pa = max(abs(eval_quintic(c, i / 100000)[2]) for i in range(100001))
    assert pv == pytest.approx(PEAK_VEL_FACTOR, rel=1e-9)
    assert pa == pytest.approx(PEAK_ACC_FACTOR, rel=1e-8)
    assert PEAK_ACC_FACTOR == pytest.approx(5.7735, abs=1e-4)


def test_sample_random_order_equals_monotonic():
    tr = square_trajectory(segment_s=3.0)
    ts = [-1.0 + i * 0.0137 for i in range(1300)]
    mono = [tr.sample(t) for t in ts]
    rng = random.Random(5)
    order = list(range(len(ts)))
    rng.shuffle(order)
    fresh = square_trajectory(segment_s=3.0)
    for i in order:
        assert fresh.sample(ts[i]) == mono[i]


def test_hold_outside_time_range_and_t0():
    tr = MinJerkTrajectory([(1, 2, 3), (4, 5, 6)], durations_s=[2.0], t0_s=100.0)
    assert tr.duration_s == 2.0 and tr.t_end_s == 102.0
    assert tr.segment_times_s == (100.0, 102.0)
    before = tr.sample(50.0)
    assert before.pos_m == pytest.approx((1, 2, 3)) and before.jerk_m_s3 == (0.0, 0.0, 0.0)
    after = tr.sample(1e6)
    assert after.pos_m == pytest.approx((4, 5, 6)) and after.vel_m_s == pytest.approx((0, 0, 0))
    assert after.jerk_m_s3 == (0.0, 0.0, 0.0)
    assert tr.end_sample.pos_m == pytest.approx((4, 5, 6))
    assert isinstance(tr.end_sample, TrajectorySample)
    mid = tr.sample(101.0)
    assert mid.pos_m == pytest.approx((2.5, 3.5, 4.5))
    assert mid.vel_m_s[0] == pytest.approx(1.875 * 3 / 2.0)


def test_thesis_and_square_references():
    tr = thesis_trajectory()
    assert tr.segment_times_s == (0.0, 40.0, 80.0, 120.0)
    expected = [(0, 0, 0), (4, 1, 1), (2, -3, 2), (-2, 0, 4)]
    for t, wp in zip(tr.segment_times_s, expected, strict=True):
        assert tr.sample(t).pos_m == pytest.approx(wp, abs=1e-9)
    assert tr.sample(60.0).pos_m[2] == pytest.approx(1.5)  # altitude positive up, mid-segment
    sq = square_trajectory(segment_s=4.0, side_m=3.0, altitude_m=1.5)
    assert sq.waypoints_m == ((0, 0, 0), (0, 0, 1.5), (3, 0, 1.5), (3, 3, 1.5), (0, 3, 1.5), (0, 0, 1.5))
    assert sq.duration_s == pytest.approx(20.0)
    assert len(square_trajectory(open_side=True).waypoints_m) == 5


def test_yaw_shortest_turn():
    tr = MinJerkTrajectory([(0, 0, 0), (1, 0, 0)], durations_s=[1.0], yaw_rad=[3.0, -3.0])
    assert tr.end_sample.yaw_rad == pytest.approx(3.0 + (2 * math.pi - 6.0))
    tr2 = MinJerkTrajectory([(0, 0, 0), (1, 0, 0)], durations_s=[1.0], yaw_rad=[3.0, -3.0],
                            yaw_shortest=False)
    assert tr2.end_sample.yaw_rad == pytest.approx(-3.0)
    assert tr2.sample(0.5).yaw_rate_rad_s == pytest.approx(-6.0 * 1.875)


def test_bad_input_messages():
    with pytest.raises(ValueError, match="waypoint 1"):
        MinJerkTrajectory([(0, 0, 0), (1, 2)], durations_s=[1.0])
    with pytest.raises(ValueError, match="at least 2 waypoints"):
        MinJerkTrajectory([(0, 0, 0)], durations_s=[])
    with pytest.raises(ValueError, match="durations_s has 1 entries, expected 2"):
        MinJerkTrajectory([(0, 0, 0), (1, 0, 0), (2, 0, 0)], durations_s=[1.0])
    with pytest.raises(ValueError, match=r"durations_s\[0\]"):
        MinJerkTrajectory([(0, 0, 0), (1, 0, 0)], durations_s=[0.0])
    with pytest.raises(ValueError, match="v_max_m_s and a_max_m_s2"):
        MinJerkTrajectory([(0, 0, 0), (1, 0, 0)])
    with pytest.raises(ValueError, match="segment 0 ends"):
        MinJerkTrajectory.from_segments([(0, 0, 0), (2, 0, 0)], [(1, 0, 0), (3, 0, 0)], [1.0, 1.0])
    with pytest.raises(ValueError, match="duration_s must be finite"):
        quintic_coeffs(0, 0, 0, 1, 0, 0, float("nan"))


def test_real_roots_cubic_matches_numpy():
    """The navigator's plain-float cubic solver against numpy.roots on random and degenerate cubics."""
    import random

    import numpy as np

    from firmware_py.lib.trajectory import real_roots_cubic

    rng = random.Random(7)
    cases = [(1.0, -6.0, 11.0, -6.0), (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, -3.0, 2.0), (0.0, 0.0, 2.0, -1.0),
             (1.0, -3.0, 3.0, -1.0), (2.0, 0.0, 1.0, 5.0)]
    cases += [tuple(rng.uniform(-10, 10) for _ in range(4)) for _ in range(300)]
    for a, b, c, d in cases:
        got = sorted(real_roots_cubic(a, b, c, d))
        coeffs = [a, b, c, d]
        while coeffs and coeffs[0] == 0.0:
            coeffs.pop(0)
        want = sorted(float(r.real) for r in np.roots(coeffs) if abs(r.imag) <= 1e-6 * (1 + abs(r.real)))
        for w in want:  # every real root found
            assert min(abs(g - w) for g in got) < 1e-5 * (1 + abs(w)), (a, b, c, d, got, want)
        for g in got:  # and each one found is a root
            assert abs(((a * g + b) * g + c) * g + d) < 1e-6 * (1 + abs(a) + abs(b) + abs(c) + abs(d)) * (
                1 + abs(g) ** 3), (a, b, c, d, g)
