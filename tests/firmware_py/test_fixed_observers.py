"""The fixed-point ASMC's observers against the float ones (docs/fixed-point.md, "Observers").

Golden one-step tests: both implementations get the same Q-representable inputs and state; every
output is checked against the per-step bound (O1)-(O7) of the doc (the formulas below are those).
Then the float tests' scenarios (tests/firmware_py/test_asmc_robust.py) flown by both.
"""

from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest

from firmware_py.lib.control import asmc as fl
from firmware_py.lib.control import asmc_fixed as af
from firmware_py.lib.control import asmc_fixed_obs as ob
from firmware_py.lib.control import fixed as fx
from firmware_py.lib.control import make_controller
from firmware_py.topics import PositionReference, SaturationFlags, VehicleState

L16, L20, L24, L27, L30 = (2.0 ** -q for q in (16, 20, 24, 27, 30))
GQ = 2.0 ** -25  # 1/2 LSB of Q24 (gains)
DTQ = 2.0 ** -32  # 1/2 LSB of Q31 (dt)


def q(x: float, n: int) -> float:
    return fx.from_q(fx.to_q(x, n), n)


def _ctl(order: int = 0):
    """The fixed-point controller (0: its default torque-observer order, else that order)."""
    c = af.AsmcFixedController(design_mass_kg=0.5)
    if order:
        c.set_params(replace(c.p, obs=replace(c.p.obs, att_dist_order=order)))
    return c, c.p, c.q


def _vs(t=0.0, eul=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), gyro=0.0, vel=(0, 0, 0)):
    return VehicleState(time_s=t, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=vel, euler_rad=eul,
                        euler_rate_rad_s=rates, accel_ned_m_s2=acc, rotor_gyro_rad_s=gyro)


# --------------------------------------------------------------------------- translation (O1)-(O3)
def test_translation_observer_step_golden():
    c, p, pq = _ctl()
    o, rc = p.obs, c._rc(0.01)
    g, dg = p.pos.g_m_s2, abs(pq.pos.g * L16 - p.pos.g_m_s2)
    b, bm = 1.0 - math.exp(-0.01 / o.tau_dist_s), 1.0 - math.exp(-0.01 / o.tau_mass_s)
    rnd = random.Random(7)
    clipped = 0
    for _ in range(800):
        eul = tuple(q(rnd.choice((0.0, 0.05, -0.4, 0.6)) + rnd.uniform(-0.01, 0.01), 16) for _ in range(2))
        eul += (q(rnd.uniform(-3.1, 3.1), 16),)
        acc = tuple(q(rnd.choice((0.0, 0.3, -2.0, 9.0, -40.0)) + rnd.uniform(-0.1, 0.1), 16)
                    for _ in range(3))
        m0 = q(rnd.choice((0.1, 0.5, 3.0, 6.0)), 27)
        m = q(m0 * rnd.uniform(0.5, 2.0), 27)
        thrust = q(m0 * g * rnd.uniform(0.3, 1.8), 24)
        d0 = tuple(q(rnd.uniform(-0.5, 0.5) * m0 * g, 24) for _ in range(3))
        t_up, a_up = q(thrust * rnd.uniform(0.8, 1.2), 24), q(rnd.uniform(-3.0, 3.0), 16)
        st = fl.TransObsState(d_hat=d0, mass_liftoff_kg=m0, t_up_lp_n=t_up, a_up_lp_m_s2=a_up)
        s1, m1 = fl.translation_observer_step(st, _vs(eul=eul, acc=acc), thrust, m, p.pos, o, 0.01)
        i3 = lambda v, n=24: tuple(fx.to_q(x, n) for x in v)  # noqa: E731
        sq0 = ob.trans_obs_liftoff_q((0, 0), fx.to_q(m0, 27), 0, 0, pq.pos.g, pq.pos.mass_min,
                                     pq.pos.mass_max, pq.obs)
        sq0 = ob.TransObsStateQ(d_hat=i3(d0), t_up=fx.to_q(t_up, 24), a_up=fx.to_q(a_up, 16), lim=sq0.lim,
                                m_lo=sq0.m_lo, m_hi=sq0.m_hi)
        bz = ob.body_z_q(tuple(fx.sincos(fx.to_q(a, 16)) for a in eul))
        s1q, m1q = ob.translation_observer_step_q(sq0, bz, i3(acc, 16), fx.to_q(thrust, 24), fx.to_q(m, 27),
                                                  pq.pos.g, pq.obs, rc.obs)
        # (O1) body axis and thrust along it; filtered T_up and a_up
        e_s = fx.SINCOS_ERR + 3.2 * fx.SINCOS_ERR_PER_RAD
        e_b = 3 * e_s + 2 * L30
        bz_f = fl.body_z_ned(eul)
        b_tup = b * (thrust * e_b + L24 / 2) + L30 / 2 * abs(thrust * bz_f[2] - t_up) + L24 / 2
        b_aup = L30 / 2 * abs(-acc[2] - a_up) + L16 / 2
        assert abs(s1q.t_up * L24 - s1.t_up_lp_n) <= b_tup
        assert abs(s1q.a_up * L16 - s1.a_up_lp_m_s2) <= b_aup
        # (O2) mass: T_up / max(g + a_up, g/2), low-passed, projected onto [0.4, 2.5] m0 within [min, max]
        den = max(g + s1.a_up_lp_m_s2, 0.5 * g)
        m_meas = s1.t_up_lp_n / den
        b_den = b_aup + dg + L16 / 2
        b_meas = b_tup / den + s1.t_up_lp_n * b_den / den ** 2 + m_meas * fx.RECIP_REL_ERR + L27 / 2
        b_m = bm * b_meas + L30 / 2 * abs(m_meas - m) + L27 / 2 + m0 * 2 * GQ + L27
        assert abs(m1q * L27 - m1) <= b_m, (m1q * L27, m1, b_m)
        # (O3) lumped disturbance per axis, projected onto |d| <= 0.6 m0 g
        lim = o.dist_ratio * m0 * g
        b_lim = L24 + o.dist_ratio * m0 * dg + lim * L30
        for i in range(3):
            ai = acc[i] - (g if i == 2 else 0.0)
            meas = m1 * ai + thrust * bz_f[i]
            b_ms = abs(ai) * b_m + (m1 * dg if i == 2 else 0.0) + L24 + thrust * e_b
            b_d = b * b_ms + L30 / 2 * abs(meas - d0[i]) + L24 / 2
            assert abs(s1q.d_hat[i]) <= s1q.lim
            if abs(meas) >= 127.0:  # the Q24 force range (+-128 N) saturates: outside the bound
                continue
            if abs(s1.d_hat[i]) >= lim * (1 - 1e-9):
                clipped += 1
                b_d += b_lim
            assert abs(s1q.d_hat[i] * L24 - s1.d_hat[i]) <= b_d, (i, s1q.d_hat[i] * L24, s1.d_hat[i], b_d)
    assert clipped > 20  # the grid reaches the projection


# --------------------------------------------------------------------------- attitude (O4)-(O7)
def _att_case(rnd, p, pq):
    rates = tuple(q(rnd.choice((0.0, 0.3, -4.0, 12.0)) + rnd.uniform(-0.01, 0.01), 16) for _ in range(3))
    prev = tuple(q(r - rnd.choice((0.0, 0.002, -0.01, 0.05)), 16) for r in rates)
    gyro = q(rnd.choice((0.0, 150.0, -1200.0)), 16)
    k = tuple(q(rnd.choice((0.2, 1.0, 3.5, 12.0)), 24) for _ in range(3))
    jd = (p.att.ixx_kg_m2, p.att.iyy_kg_m2, p.att.izz_kg_m2)
    u = tuple(q(jd[i] * k[i] * rnd.uniform(-30.0, 30.0), 24) for i in range(3))
    d = tuple(q(jd[i] * k[i] * rnd.uniform(-20.0, 20.0), 24) for i in range(3))
    dm = tuple(q(jd[i] * k[i] * rnd.uniform(-20.0, 20.0), 24) for i in range(3))  # order-2 first stage
    fast = tuple(tuple(q(rnd.uniform(-15.0, 15.0), 16) for _ in range(3)) for _ in range(4))
    return rates, prev, gyro, k, u, (d, dm), fast


def _att_bounds(i, st, s1, rates, prev, gyro, k, p, b, bs, dt, kb=0.0, b2=None):
    """(O4)-(O6): bounds on d_hat, and on the high-passed a_h, y_h of axis i (``kb``: the
    projection bound's inertia scale, J_design max(k, kb)). ``b2``: the gain of one stage of the
    order-2 Q filter (None: order 1, gain ``b``); (O4) applies to each stage in turn, the second
    stage's input error being the first's bound."""
    jd = (p.att.ixx_kg_m2, p.att.iyy_kg_m2, p.att.izz_kg_m2)
    js = [jd[j] * k[j] for j in range(3)]
    dj = [(k[j] + 1) * L30 / 2 for j in range(3)]
    alpha = (rates[i] - prev[i]) / dt
    b_al = abs(rates[i] - prev[i]) * L16 / 2 + L16 / 2
    r1, r2 = sorted(abs(r) for r in rates)[1:]
    b_f = 2 * max(dj) * r1 * r2 + L24 / 2 * (r1 + 1) + (abs(gyro) * L30 / 2 + L24 / 2) * r2 + L24 / 2
    ir_om = p.att.rotor_inertia_kg_m2 * gyro
    f = fl_coupling(js, rates, ir_om)
    meas = js[i] * alpha - st.u_applied[i] - f[i]
    b_res = js[i] * b_al + abs(alpha) * dj[i] + L24 / 2 + b_f
    am, ah = p.obs.att_dist_max_rad_s2, p.obs.att_dist_max_hyp_rad_s2
    lim = jd[i] * max(am * k[i], ah * kb)
    b_lim = max(am * (k[i] + 1), ah * (kb + 1)) * L30 / 2 + L24 / 2
    if b2 is not None:  # first stage d_mid, then d_hat from it
        b_m = b2 * b_res + L30 / 2 * abs(meas - st.d_mid[i]) + L24 / 2
        if abs(s1.d_mid[i]) >= lim * (1 - 1e-9):
            b_m += b_lim
        b_d = b2 * b_m + L30 / 2 * abs(s1.d_mid[i] - st.d_hat[i]) + L24 / 2
    else:
        b_d = b * b_res + L30 / 2 * abs(meas - st.d_hat[i]) + L24 / 2
    if abs(s1.d_hat[i]) >= lim * (1 - 1e-9):
        b_d += b_lim
    y = (st.u_applied[i] + f[i]) / jd[i]
    b_y = b_f / jd[i] + abs(st.u_applied[i] + f[i]) * L16 / 2 + L16 / 2
    b_af = b * b_al + L30 / 2 * abs(alpha - st.a_fast[i]) + L16 / 2
    b_yf = b * b_y + L30 / 2 * abs(y - st.y_fast[i]) + L16 / 2
    b_as = bs * b_af + L30 / 2 * abs(s1.a_fast[i] - st.a_slow[i]) + L16 / 2
    b_ys = bs * b_yf + L30 / 2 * abs(s1.y_fast[i] - st.y_slow[i]) + L16 / 2
    return b_d, b_af + b_as, b_yf + b_ys


def fl_coupling(j, rates, ir_om):
    dphi, dth, dpsi = rates
    return ((j[1] - j[2]) * dth * dpsi - ir_om * dth, (j[2] - j[0]) * dphi * dpsi + ir_om * dphi,
            (j[0] - j[1]) * dphi * dth)


def _learn_bound(k, ah, yh, b_ah, b_yh, o, dt):
    """(O7): bound on the inertia-scale step, given the bounds on a_h and y_h."""
    nu2 = o.excite_min_rad_s2 ** 2
    err = yh - k * ah
    gh = ah / (ah * ah + nu2)
    b_err = b_yh + k * b_ah + L16 / 2
    b_gh = b_ah / nu2 + abs(gh) * fx.RECIP_REL_ERR + L30
    b_ratio = abs(gh) * b_err + abs(err) * b_gh + L20 / 2
    rate = o.gamma_inertia_1_s * err * gh
    b_rate = o.gamma_inertia_1_s * b_ratio + L20 / 2 + GQ * abs(err * gh)
    return dt * b_rate + abs(rate) * DTQ + L24 / 2


@pytest.mark.parametrize("order", [1, 2])
def test_attitude_observer_step_golden(order):
    c, p, pq = _ctl(order)
    o, dt = p.obs, 0.0025
    rc = c._rc(dt)
    b, bs = 1.0 - math.exp(-dt / o.tau_att_dist_s), 1.0 - math.exp(-dt / o.tau_excite_s)
    assert o.att_dist_order == order and pq.obs.att_dist_order == order
    b2 = 1.0 - math.exp(-dt / (o.tau_att_dist_s / 2)) if order == 2 else None  # one stage of order 2
    rnd = random.Random(13)
    learnt = clipped = 0
    for _ in range(600):
        rates, prev, gyro, k, u, (d, dm), fast = _att_case(rnd, p, pq)
        learn, started = rnd.random() < 0.8, rnd.random() < 0.7
        kb = 0.0 if rnd.random() < 0.5 else fx.to_q(rnd.uniform(0.1, 12.0), 24) * L24  # bound's scale
        st = fl.AttObsState(d_hat=d, rate_prev=prev, u_applied=u, a_fast=fast[0], a_slow=fast[1],
                            y_fast=fast[2], y_slow=fast[3], hp_started=started, d_mid=dm)
        s1, k1 = fl.attitude_observer_step(st, _vs(rates=rates, gyro=gyro), k, p.att, o, dt, learn,
                                           bound_scale=kb)
        i3 = lambda v, n: tuple(fx.to_q(x, n) for x in v)  # noqa: E731
        sq = ob.AttObsStateQ(d_hat=i3(d, 24), rate_prev=i3(prev, 16), u_applied=i3(u, 24),
                             a_fast=i3(fast[0], 16), a_slow=i3(fast[1], 16), y_fast=i3(fast[2], 16),
                             y_slow=i3(fast[3], 16), hp_started=started, d_mid=i3(dm, 24))
        a = pq.att
        ir_om = fx.mul(a.rotor_inertia, fx.to_q(gyro, 16), 22)
        s1q, k1q = ob.attitude_observer_step_q(sq, i3(rates, 16), ir_om, i3(k, 24), (a.ixx, a.iyy, a.izz),
                                               pq.obs, rc.obs, rc.inv_dt, rc.dt, a.k_min, a.k_max, learn,
                                               fx.to_q(kb, 24))
        # the first learning step restarts the high-passes at the operating point (both)
        st_b = st._replace(a_slow=st.a_fast, y_slow=st.y_fast) if learn and not started else st
        assert s1q.hp_started == s1.hp_started == (started or learn)
        for i in range(3):
            b_d, b_ah, b_yh = _att_bounds(i, st_b, s1, rates, prev, gyro, k, p, b, bs, dt, kb, b2)
            box = p.att.ixx_kg_m2 * max(o.att_dist_max_rad_s2 * k[i], o.att_dist_max_hyp_rad_s2 * kb)
            clipped += max(abs(s1.d_hat[i]), abs(s1.d_mid[i])) >= box * (1 - 1e-9) and i < 2
            assert abs(s1q.d_hat[i] * L24 - s1.d_hat[i]) <= b_d, (i, s1q.d_hat[i] * L24, s1.d_hat[i], b_d)
            ah, yh = s1.a_fast[i] - s1.a_slow[i], s1.y_fast[i] - s1.y_slow[i]
            ahq = (s1q.a_fast[i] - s1q.a_slow[i]) * L16
            yhq = (s1q.y_fast[i] - s1q.y_slow[i]) * L16
            assert abs(ahq - ah) <= b_ah and abs(yhq - yh) <= b_yh
            em = o.excite_min_rad_s2
            r, b_r = yh / ah, (b_yh + abs(yh / ah) * b_ah) / max(abs(ah) - b_ah, 1e-9)
            lo, hi = p.att.inertia_min_ratio, p.att.inertia_max_ratio
            margins = (abs(abs(ah) - em) - b_ah, abs(abs(yh) - em) - b_yh, abs(r - lo) - b_r,
                       abs(r - hi) - b_r)
            if min(margins) <= 0.0:
                continue  # the float and the integer gate may decide differently inside the bound
            b_k = _learn_bound(k[i], ah, yh, b_ah, b_yh, o, dt)
            if k1[i] != k[i]:
                learnt += 1
            assert abs(k1q[i] * L24 - k1[i]) <= b_k, (i, k1q[i] * L24, k1[i], b_k)
    assert learnt > 50 and clipped > 10  # the grid exercises the learning and the projection


# --------------------------------------------------------------------------- scenarios (float tests)
def test_translation_observer_scenario_as_the_float():
    # test_asmc_robust's: true 0.75 kg, level, 7 N of thrust and a 0.2 N north wind, 6 s
    c, p, pq = _ctl()
    rc = c._rc(0.01)
    m_true, thrust, g = 0.75, 7.0, 9.8
    acc = (0.2 / m_true, 0.0, g - thrust / m_true)
    st, m = fl.TransObsState(mass_liftoff_kg=0.5), 0.5
    sq = ob.trans_obs_liftoff_q((0, 0), fx.to_q(0.5, 27), 0, 0, pq.pos.g, pq.pos.mass_min, pq.pos.mass_max,
                                pq.obs)
    mq, bz = fx.to_q(0.5, 27), ob.body_z_q(((0, 1 << 30),) * 3)
    accq = tuple(fx.to_q(a, 16) for a in acc)
    for _ in range(600):
        st, m = fl.translation_observer_step(st, _vs(acc=acc), thrust, m, p.pos, p.obs, 0.01)
        sq, mq = ob.translation_observer_step_q(sq, bz, accq, fx.to_q(thrust, 24), mq, pq.pos.g, pq.obs,
                                                rc.obs)
    assert m == pytest.approx(m_true, rel=0.02) and mq * L27 == pytest.approx(m, abs=1e-5)
    for i in range(3):  # 0.05 % of the wind: the mass difference times |a - g| (9.3 m/s^2 on z)
        assert sq.d_hat[i] * L24 == pytest.approx(st.d_hat[i], abs=1e-4)


def test_attitude_observer_scenario_as_the_float():
    # test_asmc_robust's: 3x the design inertia about x, 1 Hz torque square wave + 0.01 N m
    c, p, pq = _ctl()
    dt = 1.0 / 400.0
    rc, a = c._rc(dt), pq.att
    j_true = 3.0 * p.att.ixx_kg_m2
    rate, st, k = 0.0, fl.AttObsState(), (1.0, 1.0, 1.0)
    sq, kq = ob.AttObsStateQ(), (1 << 24,) * 3
    for n in range(4000):
        u = 0.05 * math.copysign(1.0, math.sin(2.0 * math.pi * n * dt))
        rate += (u + 0.01) / j_true * dt
        st = st._replace(u_applied=(u, 0.0, 0.0))
        st, k = fl.attitude_observer_step(st, _vs(rates=(rate, 0.0, 0.0)), k, p.att, p.obs, dt, learn=True)
        sq = replace(sq, u_applied=(fx.to_q(u, 24), 0, 0))
        sq, kq = ob.attitude_observer_step_q(sq, (fx.to_q(rate, 16), 0, 0), 0, kq, (a.ixx, a.iyy, a.izz),
                                             pq.obs, rc.obs, rc.inv_dt, rc.dt, a.k_min, a.k_max, True)
    assert k[0] == pytest.approx(3.0, rel=0.1)
    assert kq[0] * L24 == pytest.approx(k[0], abs=1e-4) and kq[1] == kq[2] == 1 << 24  # dead zone
    assert sq.d_hat[0] * L24 == pytest.approx(st.d_hat[0], abs=1e-5)


def _spool(ctl, seconds, noise, seed=1, climb_from=None):
    rnd = random.Random(seed)
    ref = PositionReference(pos_ned_m=(0.0, 0.0, 0.0))
    ctl.start()
    v = 0.0
    for k in range(int(seconds * 100)):
        def w(s):
            return tuple(rnd.gauss(0, s) for _ in range(3)) if noise else (0.0, 0.0, 0.0)
        up = climb_from is not None and k >= climb_from
        acc = (0.0, 0.0, -1.0) if up else w(0.1)
        st = VehicleState(time_s=k * 0.01, pos_ned_m=w(0.01), vel_ned_m_s=(0.0, 0.0, -v) if up else w(0.02),
                          euler_rad=w(0.002), euler_rate_rad_s=w(0.01), accel_ned_m_s2=acc)
        ctl.update_position(st, ref, 0.01)
        v += 0.01 if up else 0.0
        if ctl.airborne:
            return k * 0.01
    return None


def test_liftoff_test_as_the_float():
    # a noisy ground never lifts off (thrust grows past any weight in 8 s); a real climb at 0.5 s
    # is declared at the same step by both; the old test (ASMC_OBS_EN = 0) fires on the noise
    for seed in range(2):
        assert _spool(make_controller("asmc_fixed", 0.5), 8.0, True, seed) is None
    t_fl = _spool(make_controller("asmc", 0.5), 1.0, False, climb_from=50)
    t_fx = _spool(make_controller("asmc_fixed", 0.5), 1.0, False, climb_from=50)
    assert t_fl is not None and t_fx == t_fl
    old = make_controller("asmc_fixed", 0.5)
    old.apply_tuning(fl.AsmcTuning(obs_enabled=0.0))
    assert not old.q.obs.enabled and old.q.pos.gamma_mass == fx.to_q(fl.AsmcTuning().gamma_mass_kg_s3_m2, 24)
    assert _spool(old, 8.0, True) is not None
    c = make_controller("asmc_fixed", 0.5)
    assert c.q.obs.enabled and c.q.pos.gamma_mass == 0  # the sigma-gradient mass law is off with them


def _spool_seq(ctl, seq):
    """0.6 s on a still ground, then the (climb rate, climb acceleration) samples of ``seq``;
    returns the index of the sample that declares lift-off (None: not declared)."""
    ref = PositionReference(pos_ned_m=(0.0, 0.0, 0.0))
    ctl.start()
    for k in range(60 + len(seq)):
        v, a = seq[k - 60] if k >= 60 else (0.0, 0.0)
        z3 = (0.0, 0.0, 0.0)
        st = VehicleState(time_s=k * 0.01, pos_ned_m=z3, vel_ned_m_s=(0.0, 0.0, -v), euler_rad=z3,
                          euler_rate_rad_s=z3, accel_ned_m_s2=(0.0, 0.0, -a))
        ctl.update_position(st, ref, 0.01)
        if ctl.airborne:
            return k - 60
    return None


def test_liftoff_test_decides_on_the_float_step_near_its_threshold():
    # the 5.35 kg weak-rotor flight's climb (robustness campaign, seed 288459): the float's filtered
    # climb rate passes the 3 mm/s threshold by 1e-6 m/s, a fifteenth of a Q16 LSB; with the test's
    # signals in Q16 the integer test declared lift-off one outer step (10 ms) later
    seq = [(0.0, 0.0), (0.000373591, 0.0748638), (0.00172314, 0.173848), (0.00406295, 0.272692),
           (0.0074, 0.37), (0.0115, 0.47)]
    # (the flight was flown with a 3 mm/s floor, the default then; the floor is 1 mm/s now)
    def at_3_mm_s(name):
        c = make_controller(name, 0.5)
        c.set_params(replace(c.p, obs=replace(c.p.obs, liftoff_climb_m_s=0.003)))
        return c

    flt = at_3_mm_s("asmc")
    k_fl = _spool_seq(flt, seq)
    assert k_fl == 3 and 0.0 < flt._lo_v - 0.003 < 2.0 ** -16
    assert _spool_seq(at_3_mm_s("asmc_fixed"), seq) == k_fl


def test_observers_freeze_on_saturation_and_ground_contact():
    c = make_controller("asmc_fixed", 0.5)
    assert _spool(c, 1.0, False, climb_from=50) is not None
    ref = PositionReference(pos_ned_m=(0.0, 0.0, -1.0))
    moving = _vs(t=1.0, eul=(0.02, -0.01, 0.1), rates=(0.5, -0.3, 0.1), acc=(0.3, -0.2, -0.5),
                 vel=(0, 0, -0.1))
    for flags, hold in ((SaturationFlags(thrust_upper=True), False), (SaturationFlags(), True)):
        for j in range(3):  # let the observers move first
            c.sat, c.hold_adaptation = SaturationFlags(), False
            c.update_position(_vs(t=1.0 + 0.01 * j, acc=(0.1 * j, 0.0, -0.1)), ref, 0.01)
            c.update_attitude(_vs(t=1.0 + 0.01 * j, rates=(0.1 * j, 0.0, 0.0)), 0.0025)
        before = c.internals()
        c.notify_saturation(flags)
        c.hold_adaptation = hold
        for j in range(5):
            c.update_position(moving, ref, 0.01)
            c.update_attitude(replace(moving, time_s=1.1 + 0.0025 * j,
                                      euler_rate_rad_s=(0.5 + 0.1 * j, -0.3, 0.1)), 0.0025)
        after = c.internals()
        assert after["d_hat"] == before["d_hat"] and after["mass_hat_kg"] == before["mass_hat_kg"]
        assert after["inertia_scale"] == before["inertia_scale"]
    # only yaw saturated: roll and pitch got what was asked, their torque estimates keep running
    before = c.internals()
    c.notify_saturation(SaturationFlags(yaw=True))
    c.hold_adaptation = False
    for j in range(5):
        c.update_attitude(replace(moving, time_s=1.15 + 0.0025 * j,
                                  euler_rate_rad_s=(0.5 + 0.1 * j, -0.3 - 0.1 * j, 0.1 + 0.1 * j)), 0.0025)
    after = c.internals()
    assert after["d_hat"][3] != before["d_hat"][3] and after["d_hat"][4] != before["d_hat"][4]
    assert after["d_hat"][5] == before["d_hat"][5] and after["inertia_scale"] == before["inertia_scale"]
    c.notify_saturation(SaturationFlags())  # released: the same steps move them again
    c.hold_adaptation = False
    for j in range(5):
        c.update_position(moving, ref, 0.01)
        c.update_attitude(replace(moving, time_s=1.2 + 0.0025 * j,
                                  euler_rate_rad_s=(0.5 + 0.1 * j, -0.3, 0.1)), 0.0025)
    moved = c.internals()
    assert moved["d_hat"][0] != after["d_hat"][0] and moved["d_hat"][3] != after["d_hat"][3]
    assert moved["mass_hat_kg"] != after["mass_hat_kg"]


def test_admissible_sample_gate_is_the_float_condition():
    # k_min a^2 <= a y <= k_max a^2 on Q16 values: the integer test is exact (no rounding)
    rnd = random.Random(4)
    lo, hi = fx.to_q(0.1, 24), fx.to_q(20.0, 24)
    hits = [0, 0]
    for _ in range(4000):
        a = rnd.choice((-1, 1)) * rnd.randint(1 << 17, 1 << 26)
        y = int(a * rnd.choice((0.1, 20.0, -1.0)) + rnd.randint(-3, 3)) if rnd.random() < 0.3 \
            else rnd.randint(-(1 << 30), 1 << 30)
        ah, yh, kl, kh = a * L16, y * L16, lo * L24, hi * L24
        want = kl * ah * ah <= ah * yh <= kh * ah * ah
        assert ob._admissible(a, y, lo, hi) == want, (a, y)
        hits[want] += 1
    assert min(hits) > 500


def test_observer_param_validation():
    p = fl.default_asmc_params(0.5, observers=fl.ObserverParams(inertia_prior_exp=0.3))
    with pytest.raises(ValueError, match="inertia_prior_exp"):
        af.AsmcFixedController(params=p)
    p = fl.default_asmc_params(0.5, observers=fl.ObserverParams(excite_min_rad_s2=0.0))
    with pytest.raises(ValueError, match="excite_min"):
        af.AsmcFixedController(params=p)
    # every exponent the integer prior supports, against the float (m_hat / m_design)^p
    for half in (0, 1, 2):
        r = fx.to_q(3.7, 24)
        assert ob.inertia_prior_q(r, half) * L24 == pytest.approx(3.7 ** (half / 2), abs=2 * L24)


def _wobble(ctl, flags: SaturationFlags, t0_s: float, steps: int) -> None:
    """Inner steps of a 4 Hz roll/pitch wobble (alpha ~25 rad/s^2, above the learning's dead zone)
    under the mixer flags ``flags``; the outer loop every fourth step."""
    ref = PositionReference(pos_ned_m=(0.0, 0.0, -1.0))
    ctl.notify_saturation(flags)
    for j in range(steps):
        t = t0_s + 0.0025 * j
        r, e = math.sin(8.0 * math.pi * t), 0.1 * math.cos(8.0 * math.pi * t)
        st = _vs(t=t, eul=(e, -e, 0.0), rates=(r, -r, 0.5 * r))
        if j % 4 == 0:
            ctl.update_position(st, ref, 0.01)
        ctl.update_attitude(st, 0.0025)


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_yaw_saturation_alone_keeps_roll_pitch_inertia_learning(name):
    # only yaw reduced by the mixer: roll and pitch got their torques, so their inertia scales learn
    # as without saturation; yaw's is held (before sat12 all three were held: the 2 s / 6 kg
    # aggressive flight kept a 3.4x inertia under-estimate through its yaw saturation and ran away)
    import copy
    c = make_controller(name, 0.5)
    t_up = _spool(c, 1.0, False, climb_from=50)
    assert t_up is not None
    _wobble(c, SaturationFlags(), t_up + 0.01, 80)  # past the learning delay
    k0 = c.internals()["inertia_scale"]
    free, yaw_sat = copy.deepcopy(c), copy.deepcopy(c)
    _wobble(free, SaturationFlags(), t_up + 0.21, 200)
    _wobble(yaw_sat, SaturationFlags(yaw=True), t_up + 0.21, 200)
    kf, ks = free.internals()["inertia_scale"], yaw_sat.internals()["inertia_scale"]
    for i in (0, 1):
        assert ks[i] > 1.2 * k0[i] and ks[i] == pytest.approx(kf[i], rel=1e-3)
    assert ks[2] == k0[2]
