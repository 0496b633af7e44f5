"""The fusion estimator (firmware_py/modules/estimator.py) on the modelled sensors of sitl/sensors.py:
convergence, delayed-measurement handling, innovation gating, gyro-bias estimation."""

from __future__ import annotations

import math

import pytest

from firmware_py.hal import MemorySensorInput
from firmware_py.lib.rotation import quat_from_euler_zyx, quat_to_euler_zyx, rotate_ned_to_body
from firmware_py.modules.estimator import FusionEstimator, FusionParams, make_estimator
from firmware_py.topics import RawSensors
from sitl.plant_proc import ADAMA_HOME
from sitl.sensors import SensorFaults, SensorModel, profile

STEP_US = 2500


def _fly(name: str, seconds: float, truth, *, seed: int = 0, tamper=None, gyro_bias=None,
         start_s: float = 0.0, home=ADAMA_HOME, faults=None, params=None):
    """Feed the estimator the sensor model's frames of the truth ``truth(t) -> (pos, vel, quat)``
    (constant-velocity motion: specific force = -g up; or ``(pos, vel, quat, acc_ned)``: the
    specific force is acc - g); yields (t, truth, estimate). ``start_s``:
    the sensors run from 0, the HAL and the estimator see them from then on (a firmware started
    on a plant already running); ``home`` None: the HAL takes it from the first GPS fix;
    ``gyro_bias`` (t_s, rad/s about x): a plant-side bias step (``SensorFaults``)."""
    if gyro_bias:
        faults = SensorFaults(gyro_bias_step=(gyro_bias[0], (gyro_bias[1], 0.0, 0.0)))
    model = SensorModel(profile(name), ADAMA_HOME, seed=seed, faults=faults)
    hal = MemorySensorInput(home)
    est = FusionEstimator(params)
    start_us = int(round(start_s * 1e6))
    for k in range(int(seconds * 400)):
        t_us = k * STEP_US
        t = t_us * 1e-6
        pos, vel, q, *acc = truth(t)
        a = acc[0] if acc else (0.0, 0.0, 0.0)
        rates = (0.0, 0.0, 0.0)
        fr = model.step(t_us, pos_ned_m=pos, vel_ned_m_s=vel, quat_wxyz=q, rates_body_rad_s=rates,
                        specific_force_body_m_s2=rotate_ned_to_body(q, (a[0], a[1], a[2] - 9.8)))
        if t_us < start_us:
            continue
        hal.put_fields(fr.time_us, fr.accel, fr.gyro, fr.mag, fr.abs_pressure_hpa, fr.fields_updated, fr.gps,
                       fr.odom)
        raw = hal.sample()
        if tamper is not None:
            raw = tamper(t, raw)
        st = est.update(raw, (0.0, 0.0, 0.0, 0.0))
        yield t, (pos, vel, q), st, est


def _att_err(q, st) -> float:
    r, p, y = quat_to_euler_zyx(q)
    e = st.euler_rad
    return max(abs(e[0] - r), abs(e[1] - p), abs(math.remainder(e[2] - y, 2 * math.pi)))


def test_mocap_static_converges_and_is_ready():
    q = quat_from_euler_zyx(0.02, -0.01, 0.3)
    worst_pos = worst_att = 0.0
    t_ready = None
    for t, (pos, _, _), st, est in _fly("mocap", 6.0, lambda t: ((0.5, -1.0, 0.0), (0.0, 0.0, 0.0), q)):
        if t_ready is None and est.ready:
            t_ready = t
        if t > 3.0:
            worst_pos = max(worst_pos, *(abs(a - b) for a, b in zip(st.pos_ned_m, pos)))
            worst_att = max(worst_att, _att_err(q, st))
    assert t_ready is not None and t_ready < 0.1
    assert worst_pos < 0.003, worst_pos
    assert worst_att < 0.002, worst_att


def test_delayed_vision_is_fused_at_its_time():
    """Moving at 2 m/s, the 10 ms old mocap pose would lag 2 cm if fused as if it were now."""
    q = (1.0, 0.0, 0.0, 0.0)
    worst = 0.0
    for t, (pos, _, _), st, _ in _fly("mocap", 4.0, lambda t: ((2.0 * t, 0.0, -1.0), (2.0, 0.0, 0.0), q)):
        if t > 2.0:
            worst = max(worst, abs(st.pos_ned_m[0] - pos[0]))
    assert worst < 0.006, worst


def test_gps_glitch_is_rejected_by_the_gate():
    q = (1.0, 0.0, 0.0, 0.0)

    def glitch(t, raw):
        if 20.0 <= t < 25.0 and raw.gps is not None:
            g = raw.gps
            return raw._replace(gps=g._replace(pos_ned_m=(g.pos_ned_m[0] + 20.0, *g.pos_ned_m[1:])))
        return raw

    from types import SimpleNamespace

    from firmware_py.modules import telemetry
    from mavlink_defs import dialect as D

    err_before = err_during = 0.0
    rejected_before = 0
    glitching = []  # EKF_STATUS_REPORT's GPS_GLITCHING flag, per GPS fix
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    for t, (pos, _, _), st, est in _fly("gps", 26.0, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q),
                                        tamper=glitch):
        if est.last_raw.gps is not None and t > 5.0:
            m = telemetry.build("EKF_STATUS_REPORT", SimpleNamespace(estimator=est, mav=mav), t)
            glitching.append((t, bool(m.flags & D.EKF_GPS_GLITCHING)))
        e = abs(st.pos_ned_m[0] - pos[0])
        if 10.0 < t < 20.0:
            err_before = max(err_before, e)
        if t < 20.0:
            rejected_before = est.rejected["gps"]
        elif t >= 20.0:
            err_during = max(err_during, e)
    assert est.rejected["gps"] >= 45 + rejected_before  # every glitched fix (10 Hz x 5 s)
    assert err_during < err_before + 0.5, (err_before, err_during)
    # a glitch on the north axis alone sets GPS_GLITCHING (the ratio of N or E, not of the last axis)
    assert sum(g for t, g in glitching if 20.3 <= t < 25.0) >= 40
    assert not any(g for t, g in glitching if t < 20.0)


def test_gyro_bias_step_is_absorbed():
    q = (1.0, 0.0, 0.0, 0.0)
    errs = []
    est = None
    still = lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q)  # noqa: E731
    for t, _, st, est in _fly("mocap", 20.0, still, gyro_bias=(5.0, 0.05)):  # noqa: B007
        if t > 15.0:
            errs.append(_att_err(q, st))
    assert max(errs) < math.radians(2.0), max(errs)
    assert abs(est.bg[0] - 0.05) < 0.005, est.bg


def test_plant_side_gps_glitch_is_gated_and_a_gyro_bias_step_absorbed_on_gps():
    """Issue 10's fault floors with the faults in the plant's sensor model (``SensorFaults``): a
    20 m GPS jump for 5 s moves the estimate < 0.5 m; a 0.05 rad/s gyro bias step leaves < 2 deg
    of attitude error 10 s later (gps profile: accelerometer tilt and the gyro-bias integral only)."""
    q = (1.0, 0.0, 0.0, 0.0)
    still = lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q)  # noqa: E731
    faults = SensorFaults(gps_glitch=(10.0, 5.0, (20.0, 0.0, 0.0)), gyro_bias_step=(10.0, (0.05, 0.0, 0.0)))
    before = during = 0.0
    late = []
    est = None
    for t, (pos, _, _), st, est in _fly("gps", 21.0, still, faults=faults):  # noqa: B007
        e = abs(st.pos_ned_m[0] - pos[0])
        if 5.0 < t < 10.0:
            before = max(before, e)
        elif 10.0 <= t < 16.0:
            during = max(during, e)
        if t >= 20.0:
            late.append(_att_err(q, st))
    assert est.rejected["gps"] >= 45  # every glitched fix
    assert during < before + 0.5, (before, during)
    assert max(late) < math.radians(2.0), math.degrees(max(late))


def test_persistent_gps_velocity_rejection_resets_the_filter():
    """A filter whose velocity is wrong by 2 m/s (beyond the gate) recovers by a reset, not never."""
    q = (1.0, 0.0, 0.0, 0.0)
    late = []
    for t, (_, vel, _), st, est in _fly("gps", 6.0, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q)):
        if abs(t - 2.0) < 1e-9:
            for s in range(len(est._hist_x[1])):  # corrupt the state and its history alike
                h = est._hist_x[1][s]
                est._hist_x[1][s] = (h[0], h[1] + 2.0, *h[2:])
            est.axes[1].x[1] += 2.0
        if t > 4.5:
            late.append(abs(st.vel_ned_m_s[1] - vel[1]))
    assert est.resets >= 1
    assert max(late) < 0.2, max(late)


@pytest.mark.parametrize("name", ["gps", "mocap"])
def test_started_mid_stream_stays_sane(name):
    """A firmware started on a plant already at t = 4 s, without a home (from the first fix): its
    first delayed measurements are older than anything in the history. They used to be matched
    to an unwritten history slot (a "delay" of ~4.6e12 s): the second GPS fix sent the position
    to ~1e23 m within 0.1 s. They are dropped (``too_old``) and the next ones fused."""
    q = quat_from_euler_zyx(0.01, -0.02, 0.4)
    worst = 0.0
    t_ready = None
    est = None
    tol_m = 3.0 if name == "gps" else 0.01  # gps: home is the first fix, its error included
    for t, (pos, _, _), st, est in _fly(name, 7.0, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q),
                                        start_s=4.0, home=None):
        assert all(math.isfinite(x) for x in (*st.pos_ned_m, *st.vel_ned_m_s, *st.euler_rad)), (t, st)
        worst = max(worst, *(abs(a - b) for a, b in zip(st.pos_ned_m, pos)))
        if t_ready is None and est.ready:
            t_ready = t
    assert worst < tol_m, worst
    assert t_ready is not None and t_ready < 4.5, t_ready
    assert est.too_old[name] >= 1  # the fixes from before the first step were not fused
    assert est.fused[name] > 20


def test_delay_index_searches_only_the_recorded_steps():
    est = FusionEstimator()
    raw = RawSensors(time_us=4_000_000, gyro_rad_s=(0.0, 0.0, 0.0), accel_m_s2=(0.0, 0.0, -9.8),
                     mag_gauss=None, baro_alt_m=None, gps=None, mocap=None)
    for k in range(3):
        est.update(raw._replace(time_us=4_000_000 + k * STEP_US), (0.0, 0.0, 0.0, 0.0))
    assert est._delay_index(3_999_999) is None  # before the first step: no slot (not an unwritten one)
    j, tau_s = est._delay_index(4_000_000)
    assert est._hist_t[j] == 4_000_000 and abs(tau_s - 0.005) < 1e-12
    j, tau_s = est._delay_index(4_003_000)
    assert est._hist_t[j] == 4_002_500 and abs(tau_s - 0.0025) < 1e-12
def test_mocap_touchdown_stop_is_followed_not_gated_out():
    """Issue 10: descending at 1 m/s, the vehicle stops dead at touchdown (the plant's ground
    contact ends the motion within one physics step; the IMU shows no deceleration). The vision
    position then disagrees with the filter beyond its 5-sigma gate within 50 ms; it was rejected
    from then on (the estimate sank through the ground at 1 m/s and the landed detector never
    saw a stop). Persistent rejection must reset the axis: the estimate stops within 0.5 s."""
    q = (1.0, 0.0, 0.0, 0.0)
    t_stop_s = 3.0

    def descent(t):
        z = -3.0 + min(t, t_stop_s)  # NED z: from 3 m up, down at 1 m/s, on the ground at t_stop_s
        return (0.0, 0.0, z), (0.0, 0.0, 1.0 if t < t_stop_s else 0.0), q

    late_vz, late_dz = [], []
    for t, (pos, vel, _), st, est in _fly("mocap", 5.0, descent):  # noqa: B007
        if t > t_stop_s + 0.5:
            late_vz.append(abs(st.vel_ned_m_s[2] - vel[2]))
            late_dz.append(abs(st.pos_ned_m[2] - pos[2]))
    assert est.resets >= 1
    assert max(late_vz) < 0.05, max(late_vz)
    assert max(late_dz) < 0.01, max(late_dz)


def test_gps_correlated_fraction_outside_0_1_is_refused() -> None:
    """At f >= 1 the GPS's white variance r^2 (1 - f^2) would be zero or negative."""
    import pytest

    from firmware_py.modules.estimator import FusionParams

    FusionParams(gps_gm_fraction=0.0)
    for bad in (1.0, 1.2, -0.1):
        with pytest.raises(ValueError, match="gps_gm_fraction"):
            FusionParams(gps_gm_fraction=bad)


@pytest.mark.parametrize("hgt_ref", ["baro", "gps"])
def test_baro_height_reference_ignores_a_wandering_gps_height(hgt_ref):
    """The vehicle at rest; from 5 s the GPS height creeps up 1 m over 10 s (as its correlated
    error does over a minute). With the baro as height reference (the default, EKF_HGT_REF 0) the
    height estimate stays with the baro (its start is the height origin); with GPS height fused
    it follows the creep part of the way."""
    q = (1.0, 0.0, 0.0, 0.0)

    def creep(t, raw):
        if t >= 5.0 and raw.gps is not None:
            g = raw.gps
            dz = -min(1.0, 0.1 * (t - 5.0))
            return raw._replace(gps=g._replace(pos_ned_m=(*g.pos_ned_m[:2], g.pos_ned_m[2] + dz)))
        return raw

    z0 = None
    dz_max = 0.0
    for t, _, st, _est in _fly("gps", 16.0, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q), tamper=creep,
                              params=FusionParams(hgt_ref=hgt_ref)):
        if z0 is None and t >= 4.0:
            z0 = st.pos_ned_m[2]
        if z0 is not None:
            dz_max = max(dz_max, abs(st.pos_ned_m[2] - z0))
    if hgt_ref == "baro":
        assert abs(z0) < 0.1, z0  # the origin's height is where the estimator started
        assert dz_max < 0.1, dz_max
    else:
        assert dz_max > 0.2, dz_max


def test_height_reference_is_validated():
    with pytest.raises(ValueError, match="hgt_ref"):
        FusionParams(hgt_ref="lidar")
    with pytest.raises(ValueError, match="EKF_HGT_REF"):
        make_estimator("fusion", 400.0, 3)
    assert make_estimator("fusion", 400.0, 1).p.hgt_ref == "gps"
    assert make_estimator("fusion", 400.0).p.hgt_ref == "auto"


@pytest.mark.parametrize(("name", "want"), [("gps", False), ("rtk", True), ("mocap", None)])
def test_auto_height_reference_follows_the_first_fix(name, want):
    """EKF_HGT_REF 2 (the default): GPS height with an RTK-fixed first fix (centimetres, against the
    baro's 0.25 m drift), the baro with a plain 3-D fix; no GPS (mocap): the baro path."""
    q = (1.0, 0.0, 0.0, 0.0)
    ests = [e for _t, _, _st, e in _fly(name, 2.0, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q))]
    assert ests[-1].gps_height is want


def test_error_covariance_term_is_the_joseph_form_of_the_same_gains():
    """``_Axis.cov`` = P + u v^T + v u^T must be the error covariance of the estimate when the
    first fix's error is the error state's (cov(p, e) = -sigma^2), propagated with the gains of P:
    checked against the full Joseph form P_t <- (I - K H) P_t (I - K H)^T + K R K^T on a sequence
    of predictions and GPS position / velocity / fake-position updates."""
    from firmware_py.modules.estimator import _Axis
    from firmware_py.modules.estimator_fusion import H_GPS, H_POS, H_VEL

    a = _Axis()
    a.sig_gm = 0.67
    a.P = [[0.5, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.1, 0.0, 0.0],
           [0.0, 0.0, 0.0, 100.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.45]]
    a.correlate_fix()
    pt = [row[:] for row in a.P]
    pt[0][4] = pt[4][0] = -a.sig_gm ** 2

    def mat(A, B):
        return [[sum(A[i][k] * B[k][j] for k in range(5)) for j in range(5)] for i in range(5)]

    def tr(A):
        return [list(r) for r in zip(*A)]

    dt, a_gm = 0.01, math.exp(-0.01 / 60.0)
    F = [[1, dt, -dt * dt / 2, 0, 0], [0, 1, -dt, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, a_gm]]
    Q = [[0.0] * 5 for _ in range(5)]
    Q[1][1], Q[2][2], Q[3][3] = 2e-3 * dt, 1e-6 * dt, 4e-4 * dt
    Q[4][4] = a.sig_gm ** 2 * (1 - a_gm ** 2)
    for k in range(300):
        a.predict_cov(dt, 2e-3, 1e-6, 4e-4, a_gm)
        pt = [[x + y for x, y in zip(r, q)] for r, q in zip(mat(mat(F, pt), tr(F)), Q)]
        if k % 10 == 0:
            for H, R in ((H_GPS, 0.05), (H_VEL, 0.01), (H_POS, 0.25)):
                K, _S, PH = a.gain(H, R)
                a.update_cov(K, PH, H)
                IKH = [[(1.0 if i == j else 0.0) - K[i] * H[j] for j in range(5)] for i in range(5)]
                pt = mat(mat(IKH, pt), tr(IKH))
                pt = [[pt[i][j] + K[i] * R * K[j] for j in range(5)] for i in range(5)]
            if k == 0:  # the term matters: after the first fix the gains' P is over-confident
                assert a.cov(0, 0) > 1.3 * a.P[0][0], (a.cov(0, 0), a.P[0][0])
    for i in range(5):
        for j in range(5):
            assert abs(a.cov(i, j) - pt[i][j]) < 1e-9 * (1.0 + abs(pt[i][j])), (i, j, a.cov(i, j), pt[i][j])


def test_gps_position_sigma_carries_the_receivers_correlated_error():
    """At rest on gps, the 1-sigma horizontal position the estimator reports (ESTIMATOR_STATUS)
    is the receiver's unobservable correlated error (sigma_e = 0.95 eph = 0.67 m), not the
    ~0.45 m of the gains' covariance (the horizontal errors were 0.45-1.5 m RMS against it)."""
    q = (1.0, 0.0, 0.0, 0.0)
    est = None
    for _t, _, _st, est in _fly("gps", 10.0, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q)):  # noqa: B007
        pass
    sig = math.sqrt(est.axes[0].cov(0, 0))
    assert 0.6 < sig < 0.75, sig
    assert math.sqrt(est.axes[0].P[0][0]) < 0.5


def test_first_baro_sample_is_not_fused_twice():
    """The first baro sample sets the baro offset c = y - p with var(p + c) = R exactly; fusing the
    same sample again halved that variance (a sample counted twice)."""
    q = (1.0, 0.0, 0.0, 0.0)
    for _t, _, _st, est in _fly("gps", 0.5, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q)):
        if est.baro_ok:
            P = est.axes[2].P
            var_pc = P[0][0] + P[3][3] + 2.0 * P[0][3]  # the baro row H = [1, 0, 0, 1, 0]
            assert abs(var_pc - est.p.r_baro_m ** 2) < 1e-9, var_pc
            assert est.fused["baro"] == 1
            return
    raise AssertionError("no baro sample fused")


def test_a_stopped_source_no_longer_reports_its_last_test_ratio():
    """GPS stops at 5 s: a second later its test ratios read 0 and its innovations are gone (NaN
    in ESTIMATOR_INNOVATIONS), not the last fix's values repeated as if current."""
    from types import SimpleNamespace

    from firmware_py.modules.telemetry import _ratio

    q = (1.0, 0.0, 0.0, 0.0)
    seen = {}
    cut = lambda t, raw: raw._replace(gps=None) if t >= 5.0 else raw  # noqa: E731
    for t, _, _st, est in _fly("gps", 6.5, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q), tamper=cut):
        if 4.9 < t < 5.0:
            seen["before"] = (("gps_pos", 0) in est.innovation, est.test_ratio["gps_vel"])
        if 5.5 < t < 5.6:
            seen["half"] = ("gps_pos", 0) in est.innovation
    assert seen["before"][0] and seen["before"][1] > 0.0
    assert seen["half"]  # within INNOVATION_STALE_S it is still the latest
    assert not any(k[0].startswith("gps") for k in est.innovation), est.innovation
    assert est.test_ratio["gps_pos"] == 0.0 and est.test_ratio["gps_vel"] == 0.0
    assert ("baro", 2) in est.innovation  # the baro goes on
    assert _ratio(SimpleNamespace(innovation=est.innovation, p=est.p, test_ratio=est.test_ratio),
                  ("mocap", "gps_pos"), (0, 1)) == 0.0


def _one_clipped_gyro_sample(profile: str, t_clip_s: float, t_end_s: float, t_after_s: float, detect: bool):
    """At rest on ``profile`` for ``t_end_s``, one gyro sample at the +-2000 deg/s range limit about
    x at ``t_clip_s``; returns (the attitude error [rad] at the last sample after ``t_after_s``, the
    estimator). ``detect``
    False: clip detection off (``gyro_clip_rad_s`` infinite)."""
    q = (1.0, 0.0, 0.0, 0.0)
    rng = math.radians(2000.0)

    def clip(t, raw):
        if abs(t - t_clip_s) < 1e-9:
            return raw._replace(gyro_rad_s=(rng, *raw.gyro_rad_s[1:]))
        return raw

    params = FusionParams() if detect else FusionParams(gyro_clip_rad_s=math.inf)
    after = est = None
    for t, _, st, est in _fly(profile, t_end_s, lambda t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), q),  # noqa: B007 (the last one is returned)
                              tamper=clip, params=params):
        if t > t_after_s:
            after = _att_err(q, st)
    return after, est


@pytest.mark.parametrize("relevel", [True, False])
def test_a_clipped_gyro_sample_is_followed_by_a_relevel(relevel):
    """At rest, one gyro sample reads the range limit about x (as when the plant's contact snaps a
    tilted vehicle level faster than the gyro's +-2000 deg/s): the estimate turns 5 deg that did not
    happen. The accelerometer over the next 25 ms re-levels it (< 0.5 deg 50 ms later); without the
    re-level (clip detection off) the error stays above 4 deg."""
    after, est = _one_clipped_gyro_sample("gps", 3.0, 3.06, 3.05, relevel)
    if relevel:
        assert est.gyro_clips == 1 and est.clip_relevels == 1
        assert after < math.radians(0.5), math.degrees(after)
    else:
        assert after > math.radians(4.0), math.degrees(after)


@pytest.mark.parametrize("reset", [True, False])
def test_with_vision_a_clipped_gyro_sample_is_corrected_by_the_next_capture(reset):
    """mocap at rest, one gyro sample at the range limit: the first vision capture after it
    corrects the whole 5 deg at once (< 0.3 deg 25 ms later); at the usual tenth per capture
    (clip detection off) more than 2.5 deg remain then."""
    after, est = _one_clipped_gyro_sample("mocap", 2.0, 2.03, 2.024, reset)
    if reset:
        assert est.gyro_clips == 1 and est.clip_relevels == 1
        assert after < math.radians(0.3), math.degrees(after)
    else:
        assert after > math.radians(2.5), math.degrees(after)


@pytest.mark.parametrize("window_s", [0.5, 0.0])
def test_sustained_acceleration_is_not_read_as_a_tilt(window_s):
    """A vehicle that accelerates north, ramping to 1.5 m/s^2 in 0.5 s and holding it for 7.5 s,
    pitched nose down to match (8.7 deg: its thrust along body -z gives the acceleration), 2 m up: the
    accelerometer's specific force then points 8.7 deg away from "up". With the acceleration from
    GPS velocity differences (over acc_comp_window_s 0.5 s, the default) the tilt estimate holds it within
    1.5 deg over the last 3 s (1.12 deg measured: the 0.15 m/s^2 noise dead zone takes 10 % off the
    acceleration); without it (0) it is pulled towards level, 10.6 deg off. (The gyro reads no
    rotation here: the tilt is learnt from the accelerometer alone.)"""
    acc, ramp_s = 1.5, 0.5
    pitch = -math.atan2(acc, 9.8)

    def truth(t):
        u = t - 5.0
        if u <= 0.0:  # on the ground until 1 s, then a 2 s climb to 2 m (the compensation needs 0.3 m)
            c = min(max(t - 1.0, 0.0), 2.0) * math.pi / 2.0
            w = math.pi / 2.0 if 0.0 < c < math.pi else 0.0
            pos, vel, a_d = (0.0, 0.0, -1.0 + math.cos(c)), (0.0, 0.0, -w * math.sin(c)), -w * w * math.cos(c)
            return pos, vel, quat_from_euler_zyx(0.0, 0.0, 0.0), (0.0, 0.0, a_d)
        if u < ramp_s:
            a, v, p = acc * u / ramp_s, acc * u * u / (2 * ramp_s), acc * u ** 3 / (6 * ramp_s)
        else:
            w = u - ramp_s
            a, v = acc, acc * ramp_s / 2 + acc * w
            p = acc * ramp_s ** 2 / 6 + acc * ramp_s / 2 * w + 0.5 * acc * w * w
        q = quat_from_euler_zyx(0.0, -math.atan2(a, 9.8), 0.0)
        return (p, 0.0, -2.0), (v, 0.0, 0.0), q, (a, 0.0, 0.0)

    worst = 0.0
    for t, _tr, st, _est in _fly("gps", 13.0, truth, params=FusionParams(acc_comp_window_s=window_s)):
        if t >= 10.0:  # the last 3 s of the acceleration
            worst = max(worst, abs(st.euler_rad[1] - pitch))
    print(f"acc_comp_window_s {window_s}: worst tilt error {math.degrees(worst):.2f} deg")
    if window_s > 0.0:
        assert math.degrees(worst) < 1.5, math.degrees(worst)
    else:
        assert math.degrees(worst) > 5.0, math.degrees(worst)
