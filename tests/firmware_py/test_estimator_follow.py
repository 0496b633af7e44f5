"""FusionParams.gps_gain_gm_fraction: gains that follow the fixes' correlated drift, with the
estimate's error covariance carried for those gains (``estimator_cov``; docs/sensors.md,
"Following the fixes")."""

from __future__ import annotations

import math

import pytest

from firmware_py.modules.estimator import FusionParams
from tests.firmware_py.test_estimator import _fly

Q0 = (1.0, 0.0, 0.0, 0.0)
ONE_MODEL = FusionParams(gps_gain_gm_fraction=None)  # the gains on the receiver's model


def _rest(t):
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), Q0


def _last(seconds, params, tamper=None, mark_s=None):
    """The last estimate and the estimator (``mark_s``: also the north estimate then)."""
    est = st = None
    mark = None
    for t, _, st, est in _fly("gps", seconds, _rest, params=params, tamper=tamper):  # noqa: B007
        if mark_s is not None and mark is None and t >= mark_s:
            mark = st.pos_ned_m[0]
    return (st, est) if mark_s is None else (st, est, mark)


def test_with_the_gains_own_model_equal_to_the_receivers_the_error_covariance_is_the_rank_two_term():
    """Same model for the gains and the receiver: the estimate is the one-model filter's bit for bit, and
    the Joseph-form error covariance Pt (any gain) equals P + u v^T + v u^T (exact for these gains
    when only the first fix's correlation differs): the resets, the baro start and the updates of
    Pt mirror P's."""
    st0, e0 = _last(8.0, ONE_MODEL)
    st1, e1 = _last(8.0, FusionParams(gps_gain_gm_fraction=0.95))
    assert st1.pos_ned_m == st0.pos_ned_m and st1.vel_ned_m_s == st0.vel_ned_m_s
    for a, a0 in zip(e1.axes[:2], e0.axes[:2]):
        assert a.Pt is not None
        for i in range(5):
            for j in range(5):
                want = a0.cov(i, j)
                assert abs(a.cov(i, j) - want) < 1e-9 * (1.0 + abs(want)), (i, j, a.cov(i, j), want)
    assert e1.axes[2].Pt is None  # baro height: no GPS position on the vertical axis


def _drift(t, raw):
    g = raw.gps
    if g is None or t < 2.0:
        return raw
    d = min(1.0, (t - 2.0) / 20.0)  # the fixes drift 1 m north over 20 s (a receiver's wander)
    p = g.pos_ned_m
    return raw._replace(gps=g._replace(pos_ned_m=(p[0] + d, p[1], p[2])))


@pytest.mark.parametrize("fg", [0.3, 0.0])
def test_following_gains_take_the_drift_and_report_the_correlated_error(fg):
    """gps_gain_gm_fraction 0.3 (and 0, all white: the error covariance must still be opened at
    the first fix, which an error-state sigma of 0 cannot mark): most of a 1 m drift of the
    fixes goes into the position (the one-model gains put about half of it there, 0.51 m, the
    rest in the GPS error state), and the reported sigma still holds the receiver's correlated
    error (0.95 eph = 0.67 m), not the gains' smaller one."""
    st0, _, m0 = _last(24.0, ONE_MODEL, _drift, 2.0)
    st1, e1, m1 = _last(24.0, FusionParams(gps_gain_gm_fraction=fg), _drift, 2.0)
    moved0, moved1 = st0.pos_ned_m[0] - m0, st1.pos_ned_m[0] - m1
    assert moved1 > 0.7 and moved1 > moved0 + 0.3, (moved0, moved1)
    a = e1.axes[0]
    assert 0.55 < math.sqrt(a.cov(0, 0)) < 0.8, a.cov(0, 0)
    assert math.sqrt(a.P[0][0]) < 0.5 * math.sqrt(a.cov(0, 0))


def test_gain_fraction_outside_0_1_is_refused():
    FusionParams(gps_gain_gm_fraction=0.0)
    for bad in (1.0, -0.2):
        with pytest.raises(ValueError, match="gps_gain_gm_fraction"):
            FusionParams(gps_gain_gm_fraction=bad)


def test_estimator_check_refuses_a_bad_fusion_value_in_one_line(capsys):
    from sitl import estimator_check

    assert estimator_check.main(["--fusion", "gps_gain_gm_fraction=1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gps_gain_gm_fraction" in err[0] and "Traceback" not in err[0]
    assert estimator_check.main(["--fusion", "no_such_field=1"]) == 2


def test_estimator_check_seed_lists_and_floor_verdicts(capsys):
    from sitl import estimator_check as ec

    assert ec._seed_range("0-3,7") == [0, 1, 2, 3, 7] and ec._seed_range("13") == [13]
    for bad in ("one-five", "5-3", ""):  # one line, exit 2, no flight
        assert ec.main(["--seeds", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("--seeds:"), err
    ok = {"position": (3.0, 0.9), "velocity": (1.2, 0.95), "est_rms_m": 0.5, "gps_rms_m": 0.6,
          "att_rms_deg": 0.5, "glitch_m": 0.2, "gyro_step_deg": 1.5}
    assert all(ec._verdicts(ok).values()) and len(ec._verdicts(ok)) == 6
    worse = ec._verdicts({**ok, "est_rms_m": 0.61, "position": (9.4, 0.5), "gyro_step_deg": 2.0})
    assert [k for k, v in worse.items() if not v] == ["position NEES", "estimate <= GPS", "gyro step < 2 deg"]
    assert len(ec._verdicts({k: v for k, v in ok.items() if k not in ("glitch_m", "gyro_step_deg")})) == 4
    # no GPS (mocap): nothing to compare the estimate with, no division by zero
    no_gps = ec._verdicts({**ok, "gps_rms_m": 0.0})
    assert "estimate <= GPS" not in no_gps and all(no_gps.values())
    assert math.isnan(ec._ratio({**ok, "gps_rms_m": 0.0}))


def test_the_default_gains_follow_the_fixes_drift():
    """The default (gps_gain_gm_fraction 0.5, issue 10's "estimate RMS <= GPS RMS" on every seed):
    more of a 1 m drift of the fixes goes into the position than with the gains on the receiver's
    model, and the reported sigma is the error covariance's (the receiver's correlated error), not
    the gains' smaller one. Measured: 0.80 m of the drift against 0.51 m; sigma 0.63 m reported,
    0.31 m in the gains' P."""
    assert FusionParams().gps_gain_gm_fraction == 0.5
    st0, _, m0 = _last(24.0, ONE_MODEL, _drift, 2.0)
    st1, e1, m1 = _last(24.0, FusionParams(), _drift, 2.0)
    moved0, moved1 = st0.pos_ned_m[0] - m0, st1.pos_ned_m[0] - m1
    assert moved1 > moved0 + 0.2, (moved0, moved1)
    a = e1.axes[0]
    assert a.Pt is not None and 0.55 < math.sqrt(a.cov(0, 0)) < 0.8, a.cov(0, 0)
    assert math.sqrt(a.P[0][0]) < 0.7 * math.sqrt(a.cov(0, 0))
