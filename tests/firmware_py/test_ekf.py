"""The error-state EKF (``firmware_py.modules.ekf``, EKF_TYPE 2): convergence and consistency at
rest, gyro-bias learning, delayed fusion, gating; one gps study flight on it."""

from __future__ import annotations

import math

import pytest

from firmware_py.hal import MemorySensorInput
from firmware_py.lib.rotation import quat_from_euler_zyx, rotate_ned_to_body
from firmware_py.modules import ekf_math as em
from firmware_py.modules.ekf import Ekf, EkfParams
from firmware_py.modules.estimator import FusionEstimator, FusionParams, make_estimator
from firmware_py.topics import GpsSample, RawSensors
from sitl.plant_proc import ADAMA_HOME
from sitl.sensors import SensorModel, profile

STEP_US = 2500
OMEGA = (0.0, 0.0, 0.0, 0.0)


def _model_fly(name: str, seconds: float, q, *, seed: int = 0):
    """The sensor model's frames of a vehicle at rest with attitude ``q`` through the in-memory
    HAL into an Ekf; yields (t, estimate, ekf)."""
    model = SensorModel(profile(name), ADAMA_HOME, seed=seed)
    hal = MemorySensorInput(ADAMA_HOME)
    ekf = Ekf()
    f = rotate_ned_to_body(q, (0.0, 0.0, -9.8))
    for k in range(int(seconds * 400)):
        fr = model.step(k * STEP_US, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0), quat_wxyz=q,
                        rates_body_rad_s=(0.0, 0.0, 0.0), specific_force_body_m_s2=f)
        hal.put_fields(fr.time_us, fr.accel, fr.gyro, fr.mag, fr.abs_pressure_hpa, fr.fields_updated, fr.gps,
                       fr.odom)
        st = ekf.update(hal.sample(), OMEGA)
        yield k * STEP_US * 1e-6, st, ekf


def _ideal_fly(seconds: float, *, gyro_bias=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), latency_s=0.15,
               tamper=None, ekf=None):
    """Noise-free sensors of a level vehicle (yaw 0) moving at constant velocity ``vel`` from the
    origin: gyro = ``gyro_bias``, GPS at 10 Hz with ``latency_s``, baro and compass at 50 Hz.
    ``tamper(t, gps) -> gps`` edits a fix. Yields (t, truth position, estimate, ekf)."""
    ekf = ekf or Ekf()
    dec = math.radians(2.6)
    off = EkfParams().mag_offset_gauss
    mag = (0.355 * math.cos(dec) + off[0], 0.355 * math.sin(dec) + off[1], 0.045 + off[2])
    lat_us = int(round(latency_s * 1e6))
    for k in range(int(seconds * 400)):
        t_us = k * STEP_US
        t = t_us * 1e-6
        pos = tuple(v * t for v in vel)
        gps = None
        if k % 40 == 0 and t_us >= lat_us:
            tv = (t_us - lat_us) * 1e-6
            gps = GpsSample(t_us - lat_us, tuple(v * tv for v in vel), vel, 0.71, 1.22, 3, 14)
            if tamper is not None:
                gps = tamper(t, gps)
        raw = RawSensors(t_us, gyro_bias, (0.0, 0.0, -9.8), mag if k % 8 == 0 else None,
                         -pos[2] + 100.0 if k % 8 == 0 else None, gps, None)
        st = ekf.update(raw, OMEGA)
        yield t, pos, st, ekf


def _inv3(m):
    a, b, c = m[0]
    d, e, f = m[1]
    g, h, i = m[2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return [[(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
            [(f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det],
            [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det]]


def _nees3(err, P, i0):
    inv = _inv3([[P[i0 + r][i0 + c] for c in range(3)] for r in range(3)])
    return sum(err[r] * inv[r][c] * err[c] for r in range(3) for c in range(3))


def test_static_vehicle_converges_and_its_nees_is_consistent():
    q = quat_from_euler_zyx(0.03, -0.02, 0.5)
    t_ready = None
    nees_att, nees_vel = [], []
    for t, st, ekf in _model_fly("gps", 20.0, q):  # noqa: B007
        if t_ready is None and ekf.ready:
            t_ready = t
        if t > 5.0 and round(t * 400) % 40 == 0:  # 10 Hz
            e = em.q_error(ekf.q, q)  # body-frame error, true = est (x) Exp(e)
            nees_att.append(_nees3(e, ekf.P, em.TH))
            nees_vel.append(_nees3([-v for v in ekf.v], ekf.P, em.V))
    assert t_ready is not None and t_ready < 5.0, t_ready  # issue 10: ready within 5 s
    for name, xs in (("attitude", nees_att), ("velocity", nees_vel)):
        avg = sum(xs) / len(xs)
        assert 0.2158 < avg < 9.348, (name, avg)  # inside the single-sample 95 % chi2(3) interval
    sigma = math.sqrt(sum(ekf.P[6 + i][6 + i] for i in range(3)))
    assert math.dist(st.pos_ned_m, (0.0, 0.0, 0.0)) < 3.0 * sigma


def test_a_known_gyro_bias_is_learned():
    bias = (0.01, -0.008, 0.005)
    for _t, _pos, st, ekf in _ideal_fly(40.0, gyro_bias=bias):  # noqa: B007
        pass
    for i in range(3):
        assert abs(ekf.bg[i] - bias[i]) < 0.2 * abs(bias[i]), (ekf.bg, bias)
    assert max(abs(a) for a in st.euler_rad) < math.radians(0.5), st.euler_rad


def test_a_delayed_fix_is_fused_at_its_time():
    """At 2 m/s north the 150 ms old fix is 0.3 m behind: fused at its time of validity its
    innovation is ~0 and the estimate follows the truth; a filter taking it as "now" lags."""
    worst = worst_nu = 0.0
    for t, pos, st, ekf in _ideal_fly(10.0, vel=(2.0, 0.0, 0.0)):
        if t > 3.0:
            worst = max(worst, abs(st.pos_ned_m[0] - pos[0]))
            worst_nu = max(worst_nu, abs(ekf.innovation["gps_pos", 0][0]))
    assert worst < 0.02, worst
    assert worst_nu < 0.02, worst_nu
    assert ekf.delay_steps == 16 and ekf._k - ekf._kh == 16  # the horizon: 150 ms + one period behind
    # the same fixes stamped as if valid when received: the estimate lags (the test can fail)
    worst_now = 0.0
    for t, pos, st, _ekf in _ideal_fly(10.0, vel=(2.0, 0.0, 0.0),
                                       tamper=lambda t, g: g._replace(time_us=int(round(t * 1e6)))):
        if t > 3.0:
            worst_now = max(worst_now, abs(st.pos_ned_m[0] - pos[0]))
    assert worst_now > 0.1, worst_now


def test_the_gate_rejects_a_20_m_jump():
    def jump(t, g):
        return g._replace(pos_ned_m=(g.pos_ned_m[0] + 20.0, *g.pos_ned_m[1:])) if 15.0 <= t < 20.0 else g

    worst = 0.0
    rejected0 = None
    for t, pos, st, ekf in _ideal_fly(21.0, tamper=jump):
        if t < 15.0:
            rejected0 = ekf.rejected["gps"]
        else:
            worst = max(worst, abs(st.pos_ned_m[0] - pos[0]))
    assert ekf.rejected["gps"] - rejected0 >= 48, ekf.rejected  # every glitched fix (10 Hz x 5 s)
    assert worst < 0.3, worst
    assert ekf.resets == 0


def test_a_drift_of_the_fixes_goes_into_the_gps_error_state_as_in_fusion_estimator():
    """The fixes drift 0.05 m/s (the receiver's correlated error) while the vehicle is at rest and
    GPS velocity says so. With the exact cov(dp, e) = -sigma_gm^2 of a fix-set position the EKF
    moved its position by half the drift (0.52 m of 1 m), FusionEstimator by a third (0.33 m):
    every gps study flight tracked worse on the EKF (the flight is relative to where the vehicle
    believed it started). Anchored (``gps_fix_anchor``) its gains are FusionEstimator's, and the
    estimate's covariance still carries the term (``Ekf.cov``), so it covers the error."""
    def drift(t, g):
        return g._replace(pos_ned_m=(g.pos_ned_m[0] + 0.05 * max(0.0, t - 2.0), *g.pos_ned_m[1:]))

    moved = {}
    ekf = Ekf()
    # FusionEstimator with its gains on the receiver's model, as the EKF's (not its default since
    # gps_gain_gm_fraction 0.5 made it follow the fixes more)
    one_model = FusionEstimator(FusionParams(gps_gain_gm_fraction=None))
    for name, est in (("ekf", ekf), ("fusion", one_model)):
        *_, (_t, _pos, last, _e) = _ideal_fly(22.0, tamper=drift, ekf=est)
        moved[name] = last.pos_ned_m[0]
    assert 0.2 < moved["ekf"] < 0.4 and abs(moved["ekf"] - moved["fusion"]) < 0.03, moved
    i = em.P + 0
    assert ekf.cov(i, i) > 1.5 * ekf.P[i][i]  # the gains' covariance leaves the fix's error out ...
    assert moved["ekf"] < 2.0 * math.sqrt(ekf.axes[0].cov(0, 0))  # ... the reported one has it


def test_gps_back_within_the_horizon_of_a_queued_fake_position():
    """GPS lost for 1.5 s (the held position is fused from 1 s on, queued for the delayed horizon),
    then back: the first fix clears the no-aiding phase before the horizon reaches the last
    queued fake position, which read the cleared position then (a TypeError on EKF_TYPE 2, found
    with it as the default by test_arming_is_refused_on_a_2d_gps_fix_and_says_so)."""
    def outage(t, g):
        return None if 5.0 <= t < 6.5 else g

    worst = 0.0
    ekf = Ekf()
    for t, pos, st, _e in _ideal_fly(8.0, tamper=outage, ekf=ekf):
        if t >= 6.0:
            worst = max(worst, abs(st.pos_ned_m[0] - pos[0]), abs(st.pos_ned_m[1] - pos[1]))
    assert ekf.fake_pos_ned_m is None and ekf.ready
    assert worst < 0.3, worst


def test_ekf_type_selects_the_estimator():
    assert isinstance(make_estimator("fusion", 400.0, 2, 2), Ekf)
    assert isinstance(make_estimator("fusion", 400.0, 2, 1), FusionEstimator)
    with pytest.raises(ValueError, match="EKF_TYPE 3"):
        make_estimator("fusion", 400.0, 2, 3)


def test_structured_covariance_prediction_equals_the_dense_product():
    import random

    rng = random.Random(1)
    n = em.N_STATES
    a = [[rng.gauss(0, 1) for _ in range(n)] for _ in range(n)]
    P = [[sum(a[i][k] * a[j][k] for k in range(n)) for j in range(n)] for i in range(n)]
    fa = tuple(tuple(rng.gauss(0, 1) for _ in range(3)) for _ in range(3))
    fb = tuple(tuple(rng.gauss(0, 1) for _ in range(3)) for _ in range(3))
    fc = tuple(tuple(rng.gauss(0, 1) for _ in range(3)) for _ in range(3))
    dt, a_gm = 0.01, 0.9
    F = [[float(i == j) for j in range(n)] for i in range(n)]
    for i in range(3):
        for j in range(3):
            F[i][j] = fa[i][j]
            F[3 + i][j] = fb[i][j]
            F[3 + i][12 + j] = fc[i][j]
        F[i][9 + i] = -dt
        F[6 + i][3 + i] = dt
        F[16 + i][16 + i] = a_gm
    q = [0.1 * i for i in range(n)]
    got = em.predict_cov(P, fa, fb, fc, dt, a_gm, q)
    FP = [[sum(F[i][k] * P[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
    want = [[sum(FP[i][k] * F[j][k] for k in range(n)) + (q[i] if i == j else 0.0) for j in range(n)]
            for i in range(n)]
    assert max(abs(got[i][j] - want[i][j]) for i in range(n) for j in range(n)) < 1e-9


@pytest.mark.slow
def test_a_gps_study_flight_on_the_ekf_completes():
    from sitl import sim as simmod

    r = simmod.run(simmod.SimConfig(sensors="gps", mass_kg=0.5, seed=0, segment_s=20.0,
                                    params=(("EKF_TYPE", 2.0),)))
    assert r.metrics["peak_error_3d_m"] < 3.0, r.metrics["peak_error_3d_m"]
