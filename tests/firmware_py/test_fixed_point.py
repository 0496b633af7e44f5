"""Fixed-point ASMC, mixer and quintic evaluation against the float reference (docs/fixed-point.md).

Golden-model tests feed both implementations the same inputs (values representable in the input
Q-formats, so only the internal arithmetic differs) and check every output against the worst-case
bound derived in the doc (section "Worst-case error per step"; the formulas below are those).
"""

from __future__ import annotations

import ast
import inspect
import itertools
import math
import random
import textwrap

import pytest

from firmware_py.lib.control import asmc as fl
from firmware_py.lib.control import asmc_fixed as af
from firmware_py.lib.control import asmc_fixed_obs as ob
from firmware_py.lib.control import fixed as fx
from firmware_py.lib.control import make_controller
from firmware_py.lib.mixer import Mixer, MixerConfig
from firmware_py.lib.mixer_fixed import FixedMixer
from firmware_py.lib.mixer_lag import FixedRotorLagCompensator
from firmware_py.lib.trajectory import square_trajectory, thesis_trajectory
from firmware_py.lib.trajectory_fixed import FixedQuintic, FixedTrajectory
from firmware_py.topics import AttitudeSetpoint, PositionReference, SaturationFlags, VehicleState

L16 = 2.0 ** -16  # 1 LSB of Q16
L24 = 2.0 ** -24
L28 = 2.0 ** -28
L30 = 2.0 ** -30
GQ = 2.0 ** -25  # worst gain quantisation (1/2 LSB of Q24)
DTQ = 2.0 ** -32  # worst dt quantisation (1/2 LSB of Q31)


def q16(x: float) -> float:
    return fx.from_q(fx.to_q(x, 16), 16)


# --------------------------------------------------------------------------- primitives
def test_primitives_within_stated_bounds():
    rnd = random.Random(5)
    for _ in range(4000):
        x = rnd.randint(1, 1 << 62) >> rnd.randint(0, 61)
        if x <= 0:
            continue
        y, s = fx.recip(x)
        assert abs(y * 2.0 ** -s * x - 1.0) <= fx.RECIP_REL_ERR
        y, s = fx.rsqrt(x)
        assert abs(y * 2.0 ** -s * math.sqrt(x) - 1.0) <= fx.RSQRT_REL_ERR
        r = fx.sqrt_q(x, 32, 16)
        ex = math.sqrt(x * 2.0 ** -32) * 65536.0
        if ex < 2 ** 31:
            assert abs(r - ex) <= ex * fx.RSQRT_REL_ERR + 0.5 + 1e-9
    for _ in range(4000):
        a = fx.to_q(rnd.uniform(-20.0, 20.0), 16)
        s, c = fx.sincos(a)
        b = fx.SINCOS_ERR + abs(a * L16) * fx.SINCOS_ERR_PER_RAD
        assert abs(s * L30 - math.sin(a * L16)) <= b
        assert abs(c * L30 - math.cos(a * L16)) <= b
        yy = rnd.randint(-(1 << 31), (1 << 31) - 1) >> rnd.randint(0, 30)
        xx = rnd.randint(-(1 << 31), (1 << 31) - 1) >> rnd.randint(0, 30)
        if xx or yy:
            assert abs(fx.atan2_q29(yy, xx) * 2.0 ** -29 - math.atan2(yy, xx)) <= fx.ATAN2_ERR
        sq = fx.to_q(rnd.uniform(-1.0, 1.0), 30)
        assert abs(fx.asin_q29(sq) * 2.0 ** -29 - math.asin(sq * L30)) <= fx.ATAN2_ERR + 4 * fx.RSQRT_REL_ERR
    # saturation and rounding of the arithmetic itself
    assert fx.add(fx.INT32_MAX, 5) == fx.INT32_MAX and fx.sub(fx.INT32_MIN, 1) == fx.INT32_MIN
    assert fx.mul(1 << 30, 1 << 30, 16) == fx.INT32_MAX and fx.mul(-(1 << 30), 1 << 30, 16) == fx.INT32_MIN
    assert fx.mul(3, 1, 1) == 2 and fx.mul(-3, 1, 1) == -1 and fx.rshift(5, 2) == 1 and fx.rshift(6, 2) == 2
    with pytest.raises(ValueError, match="Q24"):
        fx.to_q_checked("gain", 200.0, 24)


# --------------------------------------------------------------------------- axis law
def axis_bounds(e, e_dot, e_int, sigma, g: fl.AxisGains):
    """Doc eq. (A1)-(A3): bounds on e_int, sigma, w of one axis step."""
    b_i = 2.0 ** -29 + abs(e) * DTQ  # rounding of e dt + dt quantisation
    b_s = 2 * 0.5 * L16 + GQ * (abs(e) + abs(e_int)) + g.k0_1_s2 * b_i
    b_w = 3 * 0.5 * L16 + GQ * (abs(e_dot) + abs(e) + abs(sigma)) + g.ks_1_s * b_s
    if g.eps > 0.0:
        b_w += g.eps * (b_s / g.phi + GQ * abs(sigma) + 0.5 * L16) + GQ + 0.5 * L16
    return b_i, b_s, b_w * 1.0000001 + 1e-12


AXIS_GAINS = {
    "xy": fl.default_asmc_params().pos.xy,
    "rp": fl.default_asmc_params().att.rp,
    "eps": fl.AxisGains(k1_1_s=5.5, k0_1_s2=7.25, ks_1_s=2.2, eps=0.8, phi=0.05, int_limit=1.5,
                        gamma_dist=0.7, dist_limit=3.0),
}


@pytest.mark.parametrize("name", sorted(AXIS_GAINS))
def test_axis_step_golden(name):
    g = AXIS_GAINS[name]
    gq = af._gains_q(name, g)
    dt = 0.01
    dtq = fx.to_q(dt, fx.Q_DT)
    vals = (-100.0, -3.0, -0.01, 0.0, 2e-4, 0.5, 40.0)
    ints = (-g.int_limit, -0.3, 0.0, 0.01, g.int_limit)
    n = 0
    for e, ed, acc, ei, integ in itertools.product(vals, vals, (-20.0, 0.0, 3.0), ints, (True, False)):
        e, ed, acc = q16(e), q16(ed), q16(acc)
        ei_q = fx.to_q(ei, fx.Q_INT)
        d_q = fx.to_q(0.4, fx.Q_EST)
        stq = af.AxisStateQ(e_int=ei_q, d_hat=d_q)
        st = fl.AxisState(e_int=ei_q * L28, d_hat=d_q * L24)
        s1, w = fl.axis_step(st, e, ed, acc, g, dt, integ)
        s1q, wq = af.axis_step_q(stq, fx.to_q(e, 16), fx.to_q(ed, 16), fx.to_q(acc, 16), gq, dtq, integ)
        b_i, b_s, b_w = axis_bounds(e, ed, s1.e_int, s1.sigma, g)
        assert abs(s1q.e_int * L28 - s1.e_int) <= b_i
        assert abs(s1q.sigma * L16 - s1.sigma) <= b_s
        assert abs(wq * L16 - w) <= b_w, (e, ed, acc, ei, integ)
        # disturbance adaptation (doc eq. A4)
        d1 = fl.adapt_dist(s1, g, dt)
        d1q = af.adapt_dist_q(s1q, gq, dtq)
        b_d = g.gamma_dist * dt * b_s + GQ * dt * abs(s1.sigma) + dt * 2.0 ** -21 + 0.5 * L24 + abs(
            g.gamma_dist * s1.sigma) * DTQ
        assert abs(d1q.d_hat * L24 - d1.d_hat) <= b_d + 1e-15
        n += 1
    assert n > 1000


# --------------------------------------------------------------------------- position law
def position_case(rnd: random.Random, p: fl.AsmcParams, pq: af.AsmcParamsQ):
    dt = 0.01
    pos = tuple(q16(rnd.choice((0.0, 0.003, -0.2, 2.0, -15.0)) + rnd.uniform(-1e-3, 1e-3)) for _ in range(3))
    vel = tuple(q16(rnd.choice((0.0, 0.05, -1.0, 4.0))) for _ in range(3))
    rpos = tuple(q16(x) for x in (0.0, 0.1, -1.0))
    rvel = tuple(q16(rnd.choice((0.0, 0.2, -0.3))) for _ in range(3))
    racc = tuple(q16(rnd.choice((0.0, 0.05, -0.4, 9.0))) for _ in range(3))
    eul = (q16(rnd.choice((0.0, 0.2, -0.75))), q16(rnd.choice((0.0, -0.3, 0.7))), q16(rnd.uniform(-3, 3)))
    yaw_ref = q16(rnd.choice((0.0, 1.0, -2.9, 3.1)))
    m_q = fx.to_q(rnd.choice((0.1, 0.5, 3.0, 6.0, 9.9)), fx.Q_MASS)
    ds = [fx.to_q(rnd.uniform(-1.0, 1.0), fx.Q_EST) for _ in range(3)]
    eis = [fx.to_q(rnd.uniform(-1.0, 1.0), fx.Q_INT) for _ in range(3)]
    flags = rnd.choice((SaturationFlags(), SaturationFlags(thrust_upper=True),
                        SaturationFlags(thrust_lower=True)))
    st = fl.PositionState(*(fl.AxisState(e_int=eis[i] * L28, d_hat=ds[i] * L24) for i in range(3)),
                          mass_hat_kg=m_q * 2.0 ** -27)
    stq = af.PositionStateQ(*(af.AxisStateQ(e_int=eis[i], d_hat=ds[i]) for i in range(3)), mass_hat=m_q)
    vs = VehicleState(time_s=1.0, pos_ned_m=pos, vel_ned_m_s=vel, euler_rad=eul, euler_rate_rad_s=(0, 0, 0))
    ref = PositionReference(pos_ned_m=rpos, vel_ned_m_s=rvel, acc_ned_m_s2=racc, yaw_rad=yaw_ref)
    s1, out = fl.position_step(st, vs, ref, p.pos, dt, adapt=True, sat_flags=flags)
    iq = lambda v: tuple(fx.to_q(x, 16) for x in v)  # noqa: E731
    s1q, oq = af.position_step_q(stq, iq(pos), iq(vel), iq(rpos), iq(rvel), iq(racc), fx.to_q(yaw_ref, 16),
                                 fx.to_q(eul[0], 16), fx.to_q(eul[1], 16), pq.pos, fx.to_q(dt, fx.Q_DT),
                                 adapt=True, sat_up=flags.thrust_upper, sat_lo=flags.thrust_lower)
    return st, s1, out, s1q, oq, pos, vel, rpos, rvel, racc


def test_position_step_golden():
    p = fl.default_asmc_params(0.5)
    pq = af.quantize_params(p)
    rnd = random.Random(11)
    tilt_hit = 0
    for _ in range(600):
        st, s1, out, s1q, oq, pos, vel, rpos, rvel, racc = position_case(rnd, p, pq)
        m = st.mass_hat_kg
        # per-axis w bound (A3), then force (P1), tilt limit (P2), angles (P3), thrust (P4)
        bw, bs, ws = [], [], []
        for i, (ax, g) in enumerate(((s1.x, p.pos.xy), (s1.y, p.pos.xy), (s1.z, p.pos.z))):
            e, ed = pos[i] - rpos[i], vel[i] - rvel[i]
            _, b_s, b_w = axis_bounds(e, ed, ax.e_int, ax.sigma, g)
            w = racc[i] - g.k1_1_s * ed - g.k0_1_s2 * e - g.ks_1_s * ax.sigma
            bw.append(b_w)
            bs.append(b_s)
            ws.append(w - (p.pos.g_m_s2 if i == 2 else 0.0))
        b_f = max(m * b + 2.0 ** -28 * abs(w) + L16 for b, w in zip(bw, ws))
        fx_, fy_, fz_ = out.force_ned_n
        fh = math.hypot(fx_, fy_)
        fn = math.sqrt(fh * fh + fz_ * fz_)
        b_fh = b_f + fh * (fx.RSQRT_REL_ERR + 2 * L30)
        b_fh += (b_f * math.tan(p.pos.tilt_max_rad) + 0.5 * L16 + abs(fz_) * 2.0 ** -29) + L16
        assert abs(oq.fz * L16 - fz_) <= b_f
        assert abs(oq.fx * L16 - fx_) <= b_fh and abs(oq.fy * L16 - fy_) <= b_fh
        if fh * fh > (abs(fz_) * math.tan(p.pos.tilt_max_rad)) ** 2 * 0.999:
            tilt_hit += 1
        ct2 = math.cos(p.pos.tilt_max_rad) ** 2
        b_u = 2.0 * math.sqrt(2 * b_fh ** 2 + b_f ** 2) / fn + fx.RSQRT_REL_ERR + 2 * L30  # (P3) unit vector
        b_u += 2 * (fx.SINCOS_ERR + 4.0 * fx.SINCOS_ERR_PER_RAD) + 2 * L30  # yaw rotation
        b_ang = b_u / ct2 + fx.ATAN2_ERR + 4 * fx.RSQRT_REL_ERR + 0.5 * L16
        assert abs(oq.roll * L16 - out.roll_rad) <= b_ang
        assert abs(oq.pitch * L16 - out.pitch_rad) <= b_ang
        ct = math.cos(p.pos.tilt_max_rad)
        b_t = (b_f + abs(fz_) * (2 * fx.SINCOS_ERR + fx.RECIP_REL_ERR + 2 * L30) / ct) / ct + 0.5 * L16
        assert abs(oq.thrust * L16 - out.thrust_n) <= b_t
        # mass adaptation (P5)
        b_reg = sum(abs(w) * b_s_ + (abs(a.sigma) + b_s_) * b_w_
                    for w, b_s_, b_w_, a in zip(ws, bs, bw, (s1.x, s1.y, s1.z))) + 0.5 * L16
        reg = abs(s1.x.sigma * ws[0]) + abs(s1.y.sigma * ws[1]) + abs(s1.z.sigma * ws[2])
        b_m = 0.01 * (p.pos.gamma_mass * b_reg + GQ * reg + 2.0 ** -21) + reg * p.pos.gamma_mass * DTQ \
            + 0.5 * 2.0 ** -27
        assert abs(s1q.mass_hat * 2.0 ** -27 - s1.mass_hat_kg) <= b_m
    assert tilt_hit > 20  # the grid reaches the tilt limit


# --------------------------------------------------------------------------- attitude law
def test_attitude_step_golden():
    p = fl.default_asmc_params(0.5)
    pq = af.quantize_params(p)
    a = p.att
    rnd = random.Random(3)
    dt = 0.0025
    for _ in range(600):
        eul = tuple(q16(rnd.choice((0.0, 0.01, -0.5, 1.2))) for _ in range(2))
        eul += (q16(rnd.uniform(-3.1, 3.1)),)
        rates = tuple(q16(rnd.choice((0.0, 0.3, -4.0, 12.0))) for _ in range(3))
        gyro = q16(rnd.choice((0.0, 150.0, -1200.0)))
        spa = tuple(q16(rnd.choice((0.0, 0.1, -0.6))) for _ in range(2)) + (q16(rnd.uniform(-3.1, 3.1)),)
        spr = tuple(q16(rnd.choice((0.0, 0.2, -1.5))) for _ in range(3))
        kq = [fx.to_q(rnd.choice((0.2, 1.0, 12.0)), fx.Q_EST) for _ in range(3)]
        dq = [fx.to_q(rnd.uniform(-0.2, 0.2), fx.Q_EST) for _ in range(3)]
        flags = rnd.choice((SaturationFlags(), SaturationFlags(roll_pitch=True), SaturationFlags(yaw=True)))
        st = fl.AttitudeState(*(fl.AxisState(d_hat=d * L24) for d in dq),
                              inertia_scale=tuple(k * L24 for k in kq))
        stq = af.AttitudeStateQ(*(af.AxisStateQ(d_hat=d) for d in dq), kx=kq[0], ky=kq[1], kz=kq[2])
        vs = VehicleState(time_s=0.0, pos_ned_m=(0, 0, 0), vel_ned_m_s=(0, 0, 0), euler_rad=eul,
                          euler_rate_rad_s=rates, rotor_gyro_rad_s=gyro)
        sp = AttitudeSetpoint(roll_rad=spa[0], pitch_rad=spa[1], yaw_rad=spa[2], roll_rate_rad_s=spr[0],
                              pitch_rate_rad_s=spr[1], yaw_rate_rad_s=spr[2])
        s1, u = fl.attitude_step(st, vs, sp, a, dt, adapt=True, sat_flags=flags)
        iq = lambda v: tuple(fx.to_q(x, 16) for x in v)  # noqa: E731
        rp_sat = flags.roll_pitch or flags.thrust_upper
        s1q, uq = af.attitude_step_q(stq, iq(eul), iq(rates), fx.to_q(gyro, 16), iq(spa), iq(spr), pq.att,
                                     fx.to_q(dt, fx.Q_DT), adapt=True, rp_sat=rp_sat,
                                     yaw_sat=flags.yaw or rp_sat)
        js = (a.ixx_kg_m2 * st.inertia_scale[0], a.iyy_kg_m2 * st.inertia_scale[1],
              a.izz_kg_m2 * st.inertia_scale[2])
        b_j = [k * 2.0 ** -31 + 2.0 ** -31 for k in st.inertia_scale]  # (T1)
        err = (eul[0] - spa[0], eul[1] - spa[1], fl.wrap_pi(eul[2] - spa[2]))
        errd = (rates[0] - spr[0], rates[1] - spr[1], rates[2] - spr[2])
        axs = (s1.roll, s1.pitch, s1.yaw)
        gains = (a.rp, a.rp, a.yaw)
        jj = max(abs(js[1] - js[2]), abs(js[2] - js[0]), abs(js[0] - js[1]))
        bj = max(b_j)
        for i in range(3):
            g = gains[i]
            _, _, b_w = axis_bounds(err[i], errd[i], axs[i].e_int, axs[i].sigma, g)
            b_w += g.ks_1_s * 0.5 * L16 if i == 2 else 0.0  # yaw wrap constant (1/2 LSB)
            w = -g.k1_1_s * errd[i] - g.k0_1_s2 * err[i] - g.ks_1_s * axs[i].sigma
            r1, r2 = sorted((abs(rates[0]), abs(rates[1]), abs(rates[2])))[1:]
            b_u = js[i] * b_w + abs(w) * bj + 0.5 * L24  # (T2)
            b_u += (jj * r2 + 2 * bj * r2 + 0.5 * L24) * r1 + 0.5 * L24 * (r1 + 1)  # gyro term
            b_u += (abs(gyro) * 2.0 ** -31 + 0.5 * L24) * r2 + 0.5 * L24 * (1 + r2)  # rotor term
            assert abs(uq[i] * L24 - u[i]) <= b_u, (i, eul, rates, uq[i] * L24, u[i], b_u)
        assert s1q.kx == kq[0]  # gamma_inertia = 0 in the defaults: scale untouched


# --------------------------------------------------------------------------- mixer
def mixer_bound(mq: FixedMixer, m: Mixer, u) -> float:
    """Doc eq. (M1): bound on |w^2_fixed - w^2_float| [rad^2/s^2] per rotor."""
    cT, cR, cP, cY = m._cT, m._cR, m._cP, m._cY
    t = [abs(cR[i] * u[1] + cP[i] * u[2]) for i in range(4)]
    y = [abs(cY[i] * u[3]) for i in range(4)]
    ratio = max(cT) / min(cT)
    return 2.0 ** -16 * (3 * max(t) + 2 * max(y)) * ratio + 8 * 2.0 ** -6 + 1e-9 * m._hi


@pytest.mark.parametrize("geometry", ["thesis", "plus", "x"])
def test_mixer_golden(geometry):
    cfg = MixerConfig(geometry=geometry, omega_min_rad_s=50.0, omega_max_rad_s=1000.0)
    m, mq = Mixer(cfg), FixedMixer(cfg)
    rnd = random.Random(7)
    sat = 0
    u1s = (0.0, 0.5, 5.0, 60.0, 119.0, 125.0)
    for u1, _ in itertools.product(u1s, range(60)):
        u = (u1, rnd.uniform(-15, 15) * rnd.random() ** 3, rnd.uniform(-15, 15) * rnd.random() ** 3,
             rnd.uniform(-0.6, 0.6) * rnd.random() ** 2)
        u = (q16(u[0]), *(fx.from_q(fx.to_q(v, 24), 24) for v in u[1:]))
        a, b = m.mix(*u), mq.mix(*u)
        bound = mixer_bound(mq, m, u)
        for i in range(4):
            assert abs(a.omega_sq[i] - b.omega_sq[i]) <= bound
            dw = abs(a.omega_rad_s[i] - b.omega_rad_s[i])
            assert dw <= min(math.sqrt(bound), bound / max(a.omega_rad_s[i], 1e-9)) + L16
        # flags agree unless the demand sits within the bound of a limit
        w_full = [m._cT[i] * u[0] + m._cR[i] * u[1] + m._cP[i] * u[2] + m._cY[i] * u[3] for i in range(4)]
        margin = min(min(abs(w - m._lo), abs(w - m._hi)) for w in w_full)
        if margin > 4 * bound:
            assert (a.sat_thrust_upper, a.sat_thrust_lower, a.sat_roll_pitch, a.sat_yaw, a.saturated) == (
                b.sat_thrust_upper, b.sat_thrust_lower, b.sat_roll_pitch, b.sat_yaw, b.saturated)
        sat += a.saturated
        assert all(math.sqrt(m._lo) - L16 <= w <= 1000.0 + L16 for w in b.omega_rad_s)
    assert sat > 100


# --------------------------------------------------------------------------- trajectory
def test_quintic_eval_golden():
    for tr in (thesis_trajectory(), thesis_trajectory(5.0), square_trajectory()):
        f = FixedTrajectory(tr)
        n = 4000
        for i in range(n + 1):
            t = round((-1.0 + (tr.duration_s + 2.0) * i / n) * 1e6) / 1e6
            s = tr.sample(t)
            p, v, a, yaw, _ = f.sample(t)
            seg = f.segments[min(tr.segment_index(t), len(f.segments) - 1)]
            T = seg.dur_us * 1e-6
            for k in range(3):
                la = 2.0 ** -seg.axes[k].q_a
                # (Q1): position, velocity, acceleration bounds (+ 1 us of time rounding)
                assert abs(p[k] - s.pos_m[k]) <= 6 * la + L16 + 1e-6 * abs(s.vel_m_s[k]) + 1e-12
                assert abs(v[k] - s.vel_m_s[k]) <= (5.5 * la) / T + L16 + 1e-6 * abs(s.acc_m_s2[k]) * 2
                assert abs(a[k] - s.acc_m_s2[k]) <= (4.5 * la) / T ** 2 + L16 + 1e-5
    c = FixedQuintic.from_coeffs((1.0, 0.5, -0.25, 0.125, -0.0625, 0.03125), 2.0)
    pq, vq, aq = c.eval_q(1 << 29)  # t = 1 s
    assert abs(pq * L16 - (1 + 0.5 - 0.25 + 0.125 - 0.0625 + 0.03125)) < 3 * L16
    assert abs(vq * L16 - (0.5 - 0.5 + 0.375 - 0.25 + 0.15625)) < 3 * L16


def test_xy_state_step_golden():
    """``xy_state_step_q`` and ``xy_model_acc_q`` against the float law (asmc.xy_state_step and
    ``(d_hat - T b_z) / m_hat``) on random inputs: within a few Q16 LSB."""
    rnd = random.Random(11)
    L16 = 2.0 ** -16
    rc = af.rate_constants(fl.default_asmc_params(0.5, observers=fl.ObserverParams()), 0.01)
    gain = 1.0 - math.exp(-0.01 * fl.AsmcParams.xy_state_bw_1_s)
    assert rc.xy_state_gain == fx.to_q(gain, fx.Q_UNIT)
    for _ in range(300):
        m = rnd.uniform(0.05, 8.0)
        d = (rnd.uniform(-3, 3), rnd.uniform(-3, 3), rnd.uniform(-3, 3))
        t = rnd.uniform(0.1, 80.0)
        bz = (rnd.uniform(-0.5, 0.5), rnd.uniform(-0.5, 0.5), 0.8)
        acc = ((d[0] - t * bz[0]) / m, (d[1] - t * bz[1]) / m)
        aq = af.xy_model_acc_q(tuple(fx.to_q(v, fx.Q_EST) for v in d), fx.to_q(t, fx.Q_EST),
                               tuple(fx.to_q(v, fx.Q_UNIT) for v in bz), fx.to_q(m, fx.Q_MASS))
        for k in range(2):
            assert abs(aq[k] * L16 - acc[k]) <= 1e-6 * abs(acc[k]) + 4e-7 * (1 + t) / m + 2 * L16, (aq, acc)
        acc = (max(-30.0, min(30.0, acc[0])), max(-30.0, min(30.0, acc[1])))
        pv = tuple(rnd.uniform(-50, 50) for _ in range(2)) + tuple(rnd.uniform(-5, 5) for _ in range(2))
        pos = tuple(v + rnd.gauss(0, 0.05) for v in pv[:2]) + (0.0,)
        vel = tuple(v + rnd.gauss(0, 0.05) for v in pv[2:]) + (0.0,)
        want = fl.xy_state_step(pv, pos, vel, acc, 0.01, gain)
        q16 = [fx.to_q(v, fx.Q_KIN) for v in pv]
        got = af.xy_state_step_q(tuple(q16), tuple(fx.to_q(v, fx.Q_KIN) for v in pos),
                                 tuple(fx.to_q(v, fx.Q_KIN) for v in vel),
                                 tuple(fx.to_q(v, fx.Q_KIN) for v in acc), rc.dt, rc.xy_state_gain)
        for g_, w_ in zip(got, want):
            assert abs(g_ * L16 - w_) <= 4 * L16, (got, want)


# --------------------------------------------------------------------------- no float in the hot path
HOT_PATH = [
    fx.sat32, fx.rshift, fx.add, fx.sub, fx.mul, fx.clamp, fx.recip, fx._rsqrt_parts, fx.rsqrt, fx.sqrt_q,
    fx.wrap_pi_q16, fx._sc_poly, fx.sincos, fx.atan2_q29, fx.asin_q29,
    af.axis_step_q, af.adapt_dist_q, af.attitude_from_force_q, af.position_step_q, af.attitude_step_q,
    af.AsmcFixedController._position_int, af.AsmcFixedController._liftoff,
    af.AsmcFixedController._attitude_int, af.AsmcFixedController._set_sp,
    af.AsmcFixedController._spool_int, af.AsmcFixedController._observe_int,
    af.AsmcFixedController._att_observe_int, af._with_d, af._us_diff, af.xy_model_acc_q, af.xy_state_step_q,
    af.xy_state_int, af.min_jerk_unit_q, af.takeoff_reference_q, af.lean_boosted_att_q,
    ob.lp_q, ob.body_z_q, ob.trans_obs_liftoff_q, ob.translation_observer_step_q, ob.inertia_learn_q,
    ob._att_obs_axis_q, ob._admissible, ob.coupling_q, ob.attitude_observer_step_q, ob.applied_torque_q,
    ob.inertia_prior_q,
    ob.LiftoffTestQ._thresholds, ob.LiftoffTestQ.step,
    FixedMixer.mix_q, FixedMixer._thrust_interval, FixedMixer._output, FixedQuintic.eval_q,
    FixedRotorLagCompensator.loss_q, FixedRotorLagCompensator.update_q,
]


@pytest.mark.parametrize("fn", HOT_PATH, ids=lambda f: f.__qualname__)
def test_hot_path_has_no_float_syntax(fn):
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    for node in ast.walk(tree):
        assert not (isinstance(node, ast.Constant) and isinstance(node.value, float)), "float literal"
        assert not (isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Div, ast.Pow))), "division/pow"
        assert not (isinstance(node, ast.AugAssign) and isinstance(node.op, ast.Div)), "true division"
        if isinstance(node, ast.Name):
            assert node.id not in ("float", "math", "round"), f"uses {node.id}"
        if isinstance(node, ast.Attribute):
            assert not (isinstance(node.value, ast.Name) and node.value.id == "math"), "uses math"


class TInt(int):
    """int that refuses float operands and keeps its type through arithmetic (tracing)."""

    n_ops = 0

    def _wrap(self, other, op):
        if not isinstance(other, int) or isinstance(other, bool) and False:
            raise TypeError(f"non-int operand {other!r} in {op}")
        TInt.n_ops += 1
        return TInt(getattr(int, op)(int(self), int(other)))

    def __add__(self, o): return self._wrap(o, "__add__")  # noqa: E704
    def __radd__(self, o): return self._wrap(o, "__radd__")  # noqa: E704
    def __sub__(self, o): return self._wrap(o, "__sub__")  # noqa: E704
    def __rsub__(self, o): return self._wrap(o, "__rsub__")  # noqa: E704
    def __mul__(self, o): return self._wrap(o, "__mul__")  # noqa: E704
    def __rmul__(self, o): return self._wrap(o, "__rmul__")  # noqa: E704
    def __rshift__(self, o): return self._wrap(o, "__rshift__")  # noqa: E704
    def __rrshift__(self, o): return self._wrap(o, "__rrshift__")  # noqa: E704
    def __lshift__(self, o): return self._wrap(o, "__lshift__")  # noqa: E704
    def __rlshift__(self, o): return self._wrap(o, "__rlshift__")  # noqa: E704
    def __and__(self, o): return self._wrap(o, "__and__")  # noqa: E704
    def __rand__(self, o): return self._wrap(o, "__rand__")  # noqa: E704
    def __or__(self, o): return self._wrap(o, "__or__")  # noqa: E704
    def __ror__(self, o): return self._wrap(o, "__ror__")  # noqa: E704
    def __neg__(self): return TInt(-int(self))  # noqa: E704

    def __truediv__(self, o):
        raise TypeError("true division in the integer hot path")

    __rtruediv__ = __floordiv__ = __rfloordiv__ = __mod__ = __rmod__ = __pow__ = __rpow__ = __truediv__

    def __float__(self):
        raise TypeError("float conversion in the integer hot path")


def _all_ints(obj, where="") -> int:
    """Walk a (dataclass/tuple) value; every leaf must be an int (not float); returns #TInt leaves."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return 0
    if isinstance(obj, int):
        return int(type(obj) is TInt)
    if isinstance(obj, (tuple, list)):
        return sum(_all_ints(v, where) for v in obj)
    if hasattr(obj, "__dataclass_fields__"):
        return sum(_all_ints(getattr(obj, k), f"{where}.{k}") for k in obj.__dataclass_fields__)
    raise AssertionError(f"non-int value {obj!r} at {where}")


def test_integer_core_runs_on_traced_ints():
    """Spool -> lift-off -> flying, inner and outer loop, on TInt inputs and state."""
    ctl = af.AsmcFixedController(design_mass_kg=0.5)
    rc = ctl._rc(0.01)
    rci = ctl._rc(0.0025)
    T = TInt
    t3 = lambda a, b, c: (T(a), T(b), T(c))  # noqa: E731
    ctl.start()
    ctl.spool_thrust = T(fx.to_q(3.0, 24))  # a lift-off mass inside the clamps: every estimate traced
    ctl.thrust_est = T(0)
    zero = t3(0, 0, 0)
    for k in range(55):  # spool, past the lift-off test's 0.5 s warm-up (noise on the ground)
        n = t3(0, 0, 30 * (k % 3) - 30)
        ctl._position_int(zero, n, n, t3(0, 0, 0), zero, zero, zero, T(0), T(0), T(k * 10000), rc)
    assert ctl.phase == "spool" and type(ctl.spool_thrust) is TInt and type(ctl.lift.ms_a) is TInt
    climb = t3(0, 0, -fx.to_q(0.1, 16))
    for k in range(3):
        ctl._position_int(t3(0, 0, -50), climb, t3(300, -200, -fx.to_q(2.0, 16)), t3(0, 0, 0), zero, zero,
                          zero, T(0), T(0), T(560000 + 10000 * k), rc)
    assert ctl.phase == "flying"
    for k in range(40):
        pos = t3(655 * k, -300, -65536 + 100 * k)
        vel = t3(3000, -2000, 1000)
        ctl._position_int(pos, vel, t3(500, -300, -200), t3(3000, -2000, 1000), t3(0, 655, -65536),
                          t3(1000, 0, -500), t3(100, -50, 20), T(6553), T(100), T(600000 + 10000 * k), rc)
        for j in range(4):
            u = ctl._attitude_int(t3(3000, -2000, 6000), t3(1000 + 3000 * j, -500 * j, 100), T(5 * 65536),
                                  T(602500 + 10000 * k + 2500 * j), rci)
            assert _all_ints(u) == 3
        if k == 20:
            ctl.sat = SaturationFlags(thrust_upper=True, roll_pitch=True)
    assert TInt.n_ops > 10000
    assert _all_ints(ctl.pos_state) >= 7 and _all_ints(ctl.att_state) >= 6
    assert _all_ints(ctl.sp_q) == 7
    assert _all_ints(ctl.tobs) == 8 and _all_ints(ctl.aobs) >= 18
    # the mixer and the quintic evaluation, too
    mq = FixedMixer()
    demands = ((T(4 << 16), T(1 << 20), T(-(1 << 19)), T(1 << 14)),
               (T(120 << 16), T(3 << 24), T(0), T(1 << 22)))
    for u in demands:
        o = mq.mix_q(*u)
        assert _all_ints((o.omega, o.omega_sq, o.u_achieved)) == 12
    # the rotor-lag thrust compensation in front of the mixer, fed the mixer's speeds
    lag = FixedRotorLagCompensator(0.02, mq.config.b_n_s2)
    lag.set_period(0.0025)
    lag._aq = T(lag._aq)  # the configuration-time gain, as a traced int
    for k in range(30):
        o = mq.mix_q(T(4 << 16) + lag.loss_q(), T((1 << 20) if (k // 5) % 2 else -(1 << 20)), T(0), T(0))
        lag.update_q(o.omega)
    loss = lag.loss_q()
    assert type(loss) is TInt and loss > 0 and _all_ints((lag._m1, lag._m2)) == 8
    seg = FixedTrajectory(thesis_trajectory()).segments[1]
    assert _all_ints(seg.axes[0].eval_q(seg.tau_q(T(45_000_000)))) == 3
    with pytest.raises(TypeError):
        af.axis_step_q(af.AxisStateQ(), T(1), 0.5, T(0), ctl.q.pos.xy, T(1 << 20), True)


# --------------------------------------------------------------------------- controller glue
def test_make_controller_and_param_validation():
    c = make_controller("asmc_fixed", 0.5)
    assert isinstance(c, af.AsmcFixedController) and c.name == "asmc_fixed" and not c.airborne
    c6 = make_controller("asmc_fixed", 6.0)
    assert abs(c6.internals()["mass_hat_kg"] - 6.0) < 1e-7
    bad = fl.default_asmc_params()
    rp = fl.AxisGains(k1_1_s=300.0, k0_1_s2=1.0, ks_1_s=1.0)
    bad = fl.AsmcParams(pos=bad.pos, att=fl.AttitudeParams(rp=rp, yaw=bad.att.yaw), design_mass_kg=0.5)
    with pytest.raises(ValueError, match="att.rp.k1_1_s"):
        af.AsmcFixedController(params=bad)


def test_gains_follow_float_params():
    p = fl.default_asmc_params(0.5)
    q = af.quantize_params(p)
    assert q.pos.xy.k1 == fx.to_q(p.pos.xy.k1_1_s, 24) and q.att.rp.k0 == fx.to_q(p.att.rp.k0_1_s2, 24)
    assert q.pos.gamma_mass == fx.to_q(p.pos.gamma_mass, 24)


# --------------------------------------------------------------------------- flights
@pytest.mark.heavy  # started first under xdist (tests/conftest.py)
@pytest.mark.slow
@pytest.mark.parametrize("mass_kg", [0.1, 6.0])
def test_thesis_flight_fixed_vs_float(mass_kg):
    """The whole thesis flight, wind 0.1 N, the fixed-point controller against the float one.

    sitl.sim builds the whole integer chain when the controller is asmc_fixed: integer reference
    (FixedTrajectory) -> integer ASMC -> integer mixer; at 6 kg it must fly without saturating."""
    from sitl.sim import SimConfig, run

    wind = (0.1, 0.1, 0.1)
    # the same laws (observers, in-flight learning, robust lift-off) in float: the default asmc
    rf = run(SimConfig(controller="asmc", mass_kg=mass_kg, wind_n=wind)).metrics
    rq = run(SimConfig(controller="asmc_fixed", mass_kg=mass_kg, wind_n=wind)).metrics
    assert rq["lifted_off"] and rf["lifted_off"]
    assert not rq["saturated"]
    pf = max(rf["peak_error_m"].values())
    pq = max(rq["peak_error_m"].values())
    assert pq <= 0.03
    assert pq <= 1.5 * pf, (pq, pf)
    for ax in ("x", "y", "z"):
        assert rq["peak_error_m"][ax] <= 1.5 * rf["peak_error_m"][ax] + 1e-4
