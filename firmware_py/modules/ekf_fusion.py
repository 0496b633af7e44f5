"""The measurements of :class:`~firmware_py.modules.ekf.Ekf`: GPS position and velocity, baro
height, compass heading, vision (motion-capture) pose and the no-aiding fake position, each a
sequence of scalar updates with a sparse ``H`` at its time of validity (``Ekf.replay``),
chi-square gated per source, with the initialisations and the persistent-rejection resets.
Equations: ``docs/estimation.md``.
"""

from __future__ import annotations

import math
from typing import Any

from firmware_py.lib.physics import G_M_S2
from firmware_py.lib.rotation import rotate_ned_to_body
from firmware_py.modules import ekf_math as em
from firmware_py.modules.estimator_fusion import INNOVATION_STALE_S, expire_innovations  # noqa: F401 (one rule for both)

NO_AIDING_S = 1.0  # no position source for this long: the held position is fused (as FusionEstimator)
FAKE_POS_R_M = 0.5
FAKE_POS_HZ = 10.0


def queue_measurements(ekf: Any, raw: Any) -> None:
    """Every measurement of ``raw`` queued for the horizon (``Ekf.queue``), at its time of validity."""
    t = raw.time_us
    mc = raw.mocap
    if mc is not None:
        if ekf.queue(mc.time_us, lambda dt, m=mc: _mocap(ekf, m, dt), "mocap"):
            ekf.fused["mocap"] += 1
        ekf.last_pos_fuse_us = t
    gp = raw.gps
    if gp is not None and gp.fix_type >= 3:
        if ekf.queue(gp.time_us, lambda dt, g=gp: _gps(ekf, g, dt), "gps"):
            ekf.fused["gps"] += 1
        ekf.last_pos_fuse_us = t
    if raw.baro_alt_m is not None and math.isfinite(raw.baro_alt_m):
        ekf.queue(t, lambda dt, y=-raw.baro_alt_m: _baro(ekf, y, dt))
    if raw.mag_gauss is not None and mc is None and ekf.fused["mocap"] == 0:
        ekf.queue(t, lambda dt, m=raw.mag_gauss: _mag(ekf, m, dt))
    if _no_aiding(ekf):
        ekf.queue(t, lambda dt, held=ekf.fake_pos_ned_m: _fake_pos(ekf, held))  # held now: aiding may be back


def fuse(ekf: Any, idx: tuple, coef: tuple, nu: float, r: float, which: str, axis: int,
         gate: float | None = None) -> bool:
    """One scalar measurement: innovation ``nu``, row ``H`` (``idx``, ``coef``), variance ``r``;
    gated at ``gate`` standard deviations (``p.gate_sigma``); True if fused."""
    s, k, ph = em.scalar_update(ekf.P, idx, coef, r)
    g = ekf.p.gate_sigma if gate is None else gate
    ratio = nu * nu / (s * g * g)
    ekf.test_ratio[which] = ratio
    ekf.innovation[which, axis] = (nu, s)
    ekf._innov_us[which] = ekf.t_us
    if ratio > 1.0:
        return False
    em.apply_gain(ekf.P, k, ph)
    em.lr_update(ekf.D, idx, coef, k)
    d = [x * nu for x in k]
    ekf.q = em.q_boxplus(ekf.q, d[0], d[1], d[2])
    for i in range(3):
        ekf.v[i] += d[3 + i]
        ekf.pos[i] += d[6 + i]
        ekf.bg[i] += d[9 + i]
        ekf.ba[i] += d[12 + i]
        ekf.e[i] += d[16 + i]
    ekf.c += d[15]
    return True


def _held(ekf: Any, which: str, i: int, ok: bool, limit_s: float) -> bool:
    """Track acceptance of (source, axis); True when rejected for longer than ``limit_s``."""
    key = (which, i)
    now = ekf.t_us
    if ok or key not in ekf._ok_us:
        ekf._ok_us[key] = now
        return False
    if now - ekf._ok_us[key] > limit_s * 1e6:
        ekf._ok_us[key] = now
        return True
    return False


def _set_pos_from_fix(ekf: Any, i: int, value: float, r: float) -> None:
    """Position ``i`` from a fix of accuracy ``r``: its error is the fix's, e + w (cov(dp, e) =
    -sigma_gm^2), the error state restarted. With ``gps_fix_anchor`` the gains' covariance
    leaves that term out (the estimate's covariance carries it in ``ekf.D``): the gains then
    put the fixes' later drift into ``e``, not into the position (``docs/estimation.md``)."""
    sg = ekf.sig_gm[i]
    ekf.pos[i] = value
    ekf.e[i] = 0.0
    ekf.clear(em.P + i, r * r)
    ekf.clear(em.E + i, sg * sg)
    if ekf.p.gps_fix_anchor:
        u = [0.0] * em.N_STATES
        v = [0.0] * em.N_STATES
        u[em.P + i] = 1.0
        v[em.E + i] = -sg * sg
        ekf.D[i] = [u, v]
    else:
        em.set_cov(ekf.P, em.P + i, em.E + i, -sg * sg)


def _gps(ekf: Any, gp: Any, dt: float) -> None:
    p = ekf.p
    first = not ekf.pos_ok
    if ekf.gps_height is None and first:  # "auto": the first fix decides (RTK fixed: GPS height)
        ekf.gps_height = gp.fix_type >= 6
    gps_hgt = ekf.gps_height is True
    rv = p.r_gps_vel_m_s ** 2
    ok = True
    for i in range(3):
        r = gp.eph_m if i < 2 else gp.epv_m
        ekf.sig_gm[i] = sg = p.gps_gm_fraction * r
        if first:
            ekf.v[i] = gp.vel_ned_m_s[i]
            ekf.clear(em.V + i, rv)
            if i < 2 or gps_hgt:
                _set_pos_from_fix(ekf, i, gp.pos_ned_m[i] - ekf.v[i] * dt, r)
            else:  # baro height: the height origin is where the estimator started (as PX4's EKF)
                ekf.clear(em.P + i, p.r_baro_m ** 2)
                ekf.clear(em.E + i, sg * sg)
            continue
        if i < 2 or gps_hgt:
            nu = gp.pos_ned_m[i] - (ekf.pos[i] + ekf.v[i] * dt + ekf.e[i])
            got = fuse(ekf, (em.P + i, em.E + i), (1.0, 1.0), nu, r * r - sg * sg, "gps_pos", i)
            ok = ok and got
            if _held(ekf, "gps_pos", i, got, p.pos_reset_s):
                _set_pos_from_fix(ekf, i, gp.pos_ned_m[i] - ekf.v[i] * dt, r)
                ekf.mark_reset()
        got = fuse(ekf, (em.V + i,), (1.0,), gp.vel_ned_m_s[i] - ekf.v[i], rv, "gps_vel", i)
        ok = ok and got
        if _held(ekf, "gps_vel", i, got, p.vel_reset_s):
            ekf.v[i] = gp.vel_ned_m_s[i]
            ekf.clear(em.V + i, rv)
            ekf.mark_reset()
    ekf.pos_ok = True
    if not ok:
        ekf.rejected["gps"] += 1


def _baro(ekf: Any, y: float, dt: float) -> None:
    """Barometric height ``y`` = -altitude [m, down] = p_d + c."""
    p = ekf.p
    r2 = p.r_baro_m ** 2
    pd = ekf.pos[2] + ekf.v[2] * dt
    if not ekf.baro_ok:
        if ekf.gps_height is not True:
            if not ekf.pos_ok:
                return  # relative: waits for the position source's first fix
            P = ekf.P  # c = y - p exactly: cov(c, .) = -cov(p_d, .), var(c) = var(p_d) + R
            row = [-x for x in P[em.P + 2]]
            row[em.C] = P[em.P + 2][em.P + 2] + r2
            for i in range(em.N_STATES):
                if i != em.C:
                    em.set_cov(P, i, em.C, row[i])
            em.set_cov(P, em.C, em.C, row[em.C])
            for pair in ekf.D:  # and the anchored split's part of cov(p_d, .)
                if pair is not None:
                    pair[0][em.C], pair[1][em.C] = -pair[0][em.P + 2], -pair[1][em.P + 2]
        ekf.c = y - pd
        ekf.baro_ok = True
        ekf.fused["baro"] += 1
        return
    if not fuse(ekf, (em.P + 2, em.C), (1.0, 1.0), y - (pd + ekf.c), r2, "baro", 2):
        ekf.rejected["baro"] += 1
    ekf.fused["baro"] += 1


def _mag(ekf: Any, m, dt: float) -> None:
    """Compass heading: the field (hard-iron offset removed) rotated into NED by the estimate
    gives the estimate's heading error; ``H`` the yaw's derivative in the body-frame error."""
    p = ekf.p
    w = ekf._w
    q = em.q_boxplus(ekf.q, w[0] * dt, w[1] * dt, w[2] * dt)
    o = p.mag_offset_gauss
    R = em.rot_matrix(q)
    mb = (m[0] - o[0], m[1] - o[1], m[2] - o[2])
    mn = R[0][0] * mb[0] + R[0][1] * mb[1] + R[0][2] * mb[2]
    me = R[1][0] * mb[0] + R[1][1] * mb[1] + R[1][2] * mb[2]
    nu = -math.remainder(math.atan2(me, mn) - ekf._decl, 2.0 * math.pi)
    h2 = R[0][0] ** 2 + R[1][0] ** 2
    if h2 < 0.1:  # near +-90 deg pitch the heading is undefined
        return
    hp = (-R[0][0] * R[2][0] / h2, -R[1][0] * R[2][0] / h2, 1.0)
    coef = tuple(hp[0] * R[0][j] + hp[1] * R[1][j] + hp[2] * R[2][j] for j in range(3))
    if fuse(ekf, (0, 1, 2), coef, nu, p.r_mag_heading_rad ** 2, "mag", 2, p.gate_mag_sigma):
        ekf.fused["mag"] += 1
    else:
        ekf.rejected["mag"] += 1


def _mocap(ekf: Any, mc: Any, dt: float) -> None:
    p = ekf.p
    rp, ra = p.r_mocap_pos_m ** 2, p.r_mocap_att_rad ** 2
    if not ekf.pos_ok:  # the first pose: position and attitude to it, velocity about zero
        for i in range(3):
            ekf.pos[i] = mc.pos_ned_m[i]
            ekf.v[i] = 0.0
            ekf.clear(em.P + i, rp)
            ekf.clear(em.V + i, 1.0)
            ekf.clear(em.TH + i, ra)
        ekf.q = mc.quat_wxyz
        ekf.pos_ok = True
        return
    ok = True
    for i in range(3):
        nu = mc.pos_ned_m[i] - (ekf.pos[i] + ekf.v[i] * dt)
        got = fuse(ekf, (em.P + i,), (1.0,), nu, rp, "mocap", i)
        ok = ok and got
        if _held(ekf, "mocap", i, got, p.mocap_reset_s):
            # millimetre vision rejected for 20 samples: the velocity is wrong (a touchdown stops
            # the vehicle within a physics step): position to it, velocity re-opened about zero
            ekf.pos[i] = mc.pos_ned_m[i] - ekf.v[i] * dt
            ekf.v[i] = 0.0
            ekf.clear(em.P + i, rp)
            ekf.clear(em.V + i, 1.0)
            ekf.mark_reset()
    w = ekf._w
    for i in range(3):
        qp = em.q_boxplus(ekf.q, w[0] * dt, w[1] * dt, w[2] * dt)
        nu = em.q_error(qp, mc.quat_wxyz)[i]
        ok = fuse(ekf, (em.TH + i,), (1.0,), nu, ra, "mocap_att", i) and ok
    if not ok:
        ekf.rejected["mocap"] += 1


def relevel_sample(ekf: Any, raw: Any) -> None:
    """After a clipped gyro sample (the plant's ground contact snaps a tilted vehicle level faster
    than the gyro's range) the attitude variance is opened (``clip_tilt_rad``); if the vehicle is
    quasi-static over the next ``clip_relevel_n`` samples, their mean specific force is fused as
    gravity, a measurement of the tilt (as ``FusionEstimator``'s re-level, here through the gain)."""
    p = ekf.p
    rl = ekf._rl
    f, g = raw.accel_m_s2, raw.gyro_rad_s
    rl[0] += 1
    rl[1] += f[0]
    rl[2] += f[1]
    rl[3] += f[2]
    rl[4] = max(rl[4], abs(g[0]), abs(g[1]), abs(g[2]))
    if rl[0] < p.clip_relevel_n:
        return
    n = rl[0]
    fm = (rl[1] / n, rl[2] / n, rl[3] / n)
    fn = math.sqrt(fm[0] ** 2 + fm[1] ** 2 + fm[2] ** 2)
    if rl[4] < p.clip_static_rad_s and abs(fn - G_M_S2) < p.clip_static_g * G_M_S2:
        r = p.r_relevel_m_s2 + p.r_relevel_per_rad_s * rl[4]  # rotation: centripetal, tangential
        if ekf.queue(raw.time_us, lambda dt: _gravity(ekf, fm, r)):
            rg2 = (r / G_M_S2) ** 2
            _output_relevel(ekf, raw.time_us, fm, fn, rl[6] / (rl[6] + rg2))
            rl[6] = rl[6] * rg2 / (rl[6] + rg2)
    more = rl[5] + 1 < p.relevel_windows and rl[6] > p.relevel_tilt_rad ** 2
    ekf._rl = [0, 0.0, 0.0, 0.0, 0.0, rl[5] + 1, rl[6]] if more else None


def _output_relevel(ekf: Any, t_us: int, fm, fn: float, gain: float) -> None:
    """The re-level's correction at once on the outputs (the horizon fuses it ``delay_steps``
    later): the rotation taking the measured "up" to the output's, times ``gain`` (the filter's
    ``P_tilt / (P_tilt + (r / g)^2)``)."""
    q = ekf.output_now()[0]
    u = rotate_ned_to_body(q, (0.0, 0.0, -1.0))
    f = (fm[0] / fn, fm[1] / fn, fm[2] / fn)
    ax = (f[1] * u[2] - f[2] * u[1], f[2] * u[0] - f[0] * u[2], f[0] * u[1] - f[1] * u[0])
    sn = math.sqrt(ax[0] ** 2 + ax[1] ** 2 + ax[2] ** 2)
    if sn < 1e-9:
        return
    k = gain * math.atan2(sn, f[0] * u[0] + f[1] * u[1] + f[2] * u[2]) / sn
    ekf.correct_output_tilt(t_us, (k * ax[0], k * ax[1], k * ax[2]))


def _gravity(ekf: Any, fm, r: float) -> None:
    """The mean specific force ``fm`` (body) of a quasi-static vehicle, standard deviation ``r``:
    h = R^T (0, 0, -g) + b_a, H = [u x] on dtheta (u = R^T (0, 0, -g)) and I on b_a."""
    r2 = r * r
    for i in range(3):
        u = rotate_ned_to_body(ekf.q, (0.0, 0.0, -G_M_S2))
        ux = ((0.0, -u[2], u[1]), (u[2], 0.0, -u[0]), (-u[1], u[0], 0.0))[i]
        nu = fm[i] - (u[i] + ekf.ba[i])
        fuse(ekf, (0, 1, 2, em.BA + i), (*ux, 1.0), nu, r2, "relevel", i)
    ekf.clip_relevels += 1


def _no_aiding(ekf: Any) -> bool:
    """No GPS or vision for NO_AIDING_S: fuse the horizontal position held at the loss (as
    ``estimator_fusion._no_aiding`` and PX4's EKF2 do) at FAKE_POS_HZ; True when one is due now."""
    last = ekf.last_pos_fuse_us
    if last is None or not ekf.pos_ok or ekf.t_us - last < NO_AIDING_S * 1e6:
        ekf.fake_pos_ned_m = None
        return False
    if ekf.fake_pos_ned_m is None:
        ekf.fake_pos_ned_m = (ekf.pos[0], ekf.pos[1])
    return ekf._steps % ekf.fake_pos_every == 0


def _fake_pos(ekf: Any, held) -> None:
    """The held horizontal position ``held`` (taken when queued: by the time the horizon fuses it,
    a fix may have ended the no-aiding phase and cleared ``fake_pos_ned_m``)."""
    for i in (0, 1):
        nu = held[i] - ekf.pos[i]
        fuse(ekf, (em.P + i,), (1.0,), nu, FAKE_POS_R_M ** 2, "fake_pos", i)
