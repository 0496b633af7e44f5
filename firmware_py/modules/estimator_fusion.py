"""The measurement updates of :class:`~firmware_py.modules.estimator.FusionEstimator`: vision
(motion-capture) pose, GPS position and velocity, barometric height -- each fused at its time of
validity through the estimator's history (``est._delay_index``, ``est._fuse``), gated, and the
persistent-rejection resets. Functions of the estimator they update (as ``modes`` and ``arming``
are of the vehicle); equations and tuning in ``docs/sensors.md``.
"""

from __future__ import annotations

import math
from typing import Any

from firmware_py.lib.rotation import quat_from_euler_zyx, quat_normalize, rotate_body_to_ned

H_POS = (1.0, 0.0, 0.0, 0.0, 0.0)  # vision position
H_GPS = (1.0, 0.0, 0.0, 0.0, 1.0)  # GPS position = p + its correlated error
H_VEL = (0.0, 1.0, 0.0, 0.0, 0.0)
H_BARO = (1.0, 0.0, 0.0, 1.0, 0.0)


NO_AIDING_S = 1.0  # no position source fused for this long: the fake position below
FAKE_POS_R_M = 0.5  # its standard deviation (PX4's EKF2: 0.5 m on the ground; in the air max(1 m,
# EKF2_NOAID_NOISE = 10 m). One value here, so in the air the filter's horizontal sigma stays at a few
# tenths of a metre while the truth drifts: after a loss the estimator failsafe lands the vehicle.)
FAKE_POS_HZ = 10.0
INNOVATION_STALE_S = 1.0  # a source silent this long: its last innovation is not reported (5 missed
# fixes of the slowest source, the 5 Hz RTK GPS; ESTIMATOR_STATUS is streamed at 5 Hz)


def fuse_measurements(est: Any, raw: Any) -> None:
    """Every measurement of the sample ``raw`` (:class:`~firmware_py.topics.RawSensors`)."""
    if raw.mocap is not None:
        _mocap(est, raw.mocap)
    gp = raw.gps
    if gp is not None and gp.fix_type >= 3:
        _gps(est, gp)
    if raw.baro_alt_m is not None and math.isfinite(raw.baro_alt_m):
        _baro(est, -raw.baro_alt_m)
    _no_aiding(est)


GROUND_EVERY = 4  # the ground constraint every 4 IMU steps (100 Hz at 400 Hz)


def ground_constraint(est: Any, acc_d_m_s2: float, dt: float) -> None:
    """On the ground, as PX4's EKF2 and ArduPilot's EKF3 do with their land detectors: while the
    vehicle says it is landed (``est.landed``, not airborne per the controller) and the IMU
    shows it at rest (the bias-corrected vertical acceleration ``acc_d_m_s2 - b``, low-passed
    with ``ground_rest_tau_s``, within ``ground_rest_m_s2`` of zero), fuse on the vertical axis
    v_d = 0 (``r_ground_vel_m_s``) and p_d = the height held since the constraint began
    (``r_ground_hgt_m``), at GROUND_EVERY steps, gated like any measurement. The baro's noise
    and drift on the ground then go into its offset state, not into the height and climb rate
    the lift-off is flown from. A lift-off accelerates the vehicle before the controller declares
    it, which ends the constraint at once (the acceleration test; ``docs/estimation.md``, "On the
    ground"); a rejected height (the vehicle hopped) is held anew where the estimate is."""
    p = est.p
    thr = p.ground_rest_m_s2
    if thr <= 0.0:
        return
    z = est.axes[2]
    est._rest_a += min(1.0, dt / p.ground_rest_tau_s) * (acc_d_m_s2 - z.x[2] - est._rest_a)
    if not est.landed or not est.pos_ok:
        est._ground_z = None
        est.at_rest = False
        return
    est.at_rest = abs(est._rest_a) < thr
    if not est.at_rest:
        return
    if est._ground_z is None:
        est._ground_z = z.x[0]
    if est._k % GROUND_EVERY:
        return
    j = (est._k - 1) % est.buffer_steps
    vel_ok = est._fuse(2, H_VEL, 0.0, p.r_ground_vel_m_s ** 2, j, 0.0, "ground_vel")
    hgt_ok = est._fuse(2, H_POS, est._ground_z, p.r_ground_hgt_m ** 2, j, 0.0, "ground_hgt")
    if not hgt_ok:
        est._ground_z = z.x[0]
    est.ground_fused += int(vel_ok) + int(hgt_ok)  # accepted updates (a rejected one is not counted)


def _no_aiding(est: Any) -> None:
    """Without GPS or vision for NO_AIDING_S, the horizontal velocity integrates the accelerometer
    (and its tilt error) unbounded: 3-4 m/s within 20 s after a GPS outage, so a landed vehicle
    was never "landed". As PX4's EKF2 does then, fuse the horizontal position held at the loss
    (a fake position, FAKE_POS_R_M, FAKE_POS_HZ): the velocity estimate stays near zero. The fake
    fixes do not count as a position source (``last_pos_fuse_us`` unchanged, so ``ready`` and the
    estimator failsafe still see the loss); the horizontal sigma, however, is held at the fake
    noise's level (see FAKE_POS_R_M), more than the filter knows."""
    last = est.last_pos_fuse_us
    if last is None or not est.pos_ok or est.t_us - last < NO_AIDING_S * 1e6:
        est.fake_pos_ned_m = None
        return
    if est.fake_pos_ned_m is None:
        est.fake_pos_ned_m = (est.axes[0].x[0], est.axes[1].x[0])
    if est._k % est.fake_pos_every:  # FAKE_POS_HZ at the IMU rate
        return
    j = (est._k - 1) % est.buffer_steps
    for i in (0, 1):
        est._fuse(i, H_POS, est.fake_pos_ned_m[i], FAKE_POS_R_M ** 2, j, 0.0, "fake_pos")


def _mocap(est: Any, mc: Any) -> None:
    p = est.p
    if not est.pos_ok:
        reset_position(est, mc.pos_ned_m, None)
        est.q = quat_normalize(mc.quat_wxyz)
        for s in range(len(est._hist_q)):
            est._hist_q[s] = est.q
    di = est._delay_index(mc.time_us)
    if di is None:
        est.too_old["mocap"] += 1
        return
    j, tau = di
    ok = True
    now = est.t_us
    r2 = p.r_mocap_pos_m ** 2
    for i in range(3):
        if est._fuse(i, H_POS, mc.pos_ned_m[i], r2, j, tau, "mocap"):
            est._mocap_ok_us[i] = now
            continue
        ok = False
        if now - est._mocap_ok_us[i] > p.mocap_reset_s * 1e6:
            # millimetre vision rejected for 20 samples: the filter's velocity is wrong (a
            # touchdown stops the vehicle within one physics step; the IMU does not see it).
            # Position to the measurement, velocity re-opened about zero.
            reset_axis(est, i, 0, mc.pos_ned_m[i], r2)
            reset_axis(est, i, 1, 0.0, 1.0)
            est._mocap_ok_us[i] = now
    est._vision_attitude(mc, j)
    est.fused["mocap"] += 1
    if not ok:
        est.rejected["mocap"] += 1
    est.last_pos_fuse_us = est.t_us


def _gps(est: Any, gp: Any) -> None:
    p = est.p
    if est.gps_height is None and not est.pos_ok:  # "auto": this first fix decides
        est.gps_height = gp.fix_type >= 6  # RTK fixed: centimetre height, better than the baro's drift
    gps_hgt = est.gps_height is True
    first = not est.pos_ok  # the position is set from this fix (its error: the fix's)
    if first:
        h2, v2 = gp.eph_m ** 2, gp.epv_m ** 2
        pos = gp.pos_ned_m
        if not gps_hgt:  # baro height: the height origin is where the estimator starts (as PX4's
            pos, v2 = (pos[0], pos[1], 0.0), p.r_baro_m ** 2  # EKF origin), not the fix's
        reset_position(est, pos, gp.vel_ned_m_s, (h2, h2, v2))
    di = est._delay_index(gp.time_us)
    if di is None:
        est.too_old["gps"] += 1
        return
    j, tau = di
    ok = True
    now = est.t_us
    rv = p.r_gps_vel_m_s ** 2
    for i in range(3):
        if i < 2 or gps_hgt:  # with the baro as height reference, GPS velocity only
            ok = _gps_pos(est, i, gp, j, tau, now, first) and ok
        if est._fuse(i, H_VEL, gp.vel_ned_m_s[i], rv, j, tau, "gps_vel"):
            est._gps_vel_ok_us[i] = now
        else:
            ok = False
            if now - est._gps_vel_ok_us[i] > p.vel_reset_s * 1e6:
                reset_axis(est, i, 1, gp.vel_ned_m_s[i], rv)
                est._gps_vel_ok_us[i] = now
    est.fused["gps"] += 1
    if not ok:
        est.rejected["gps"] += 1
    est.last_pos_fuse_us = est.t_us


def _gps_pos(est: Any, i: int, gp: Any, j: int, tau: float, now: int, first: bool) -> bool:
    """GPS position on axis ``i`` (error state ``e``: its correlated part); reset after
    ``pos_reset_s`` of rejection. False when rejected. ``first``: the position was set from this
    fix (the estimate's error covariance then carries cov(p, e) = -sigma_e^2)."""
    r = gp.eph_m if i < 2 else gp.epv_m
    _gm_sigma(est, i, r)
    if first:
        est.axes[i].correlate_fix()
    rw = r * r - est.axes[i].sig_gm ** 2  # the white part of the reported accuracy
    if est._fuse(i, H_GPS, gp.pos_ned_m[i], rw, j, tau, "gps_pos"):
        est._gps_pos_ok_us[i] = now
        return True
    if now - est._gps_pos_ok_us[i] > est.p.pos_reset_s * 1e6:
        reset_axis(est, i, 0, gp.pos_ned_m[i] + tau * gp.vel_ned_m_s[i], r * r)
        est.axes[i].correlate_fix()  # the position is the fix's again, with its correlated error
        est._gps_pos_ok_us[i] = now
    return False


def _baro(est: Any, y: float) -> None:
    """Barometric height ``y`` = -altitude [m, down] (``-h_baro = p + c``)."""
    p = est.p
    z = est.axes[2]
    if not est.baro_ok:
        set_cov = est.gps_height is not True
        if set_cov:
            if not est.pos_ok:
                return  # the baro is relative: it waits for the position source's first fix
            # c = y - p exactly: cov(c, s) = -cov(p, s), var(c) = var(p) + R (the baro then carries
            # the height's changes, the first fix its absolute level)
            for P, _ in z.mats():
                for m in range(5):
                    if m != 3:
                        P[3][m] = P[m][3] = -P[0][m]
                P[3][3] = P[0][0] + p.r_baro_m ** 2
        z.x[3] = y - z.x[0]
        hx = est._hist_x[2]
        for s in range(len(hx)):
            h = hx[s]
            hx[s] = (h[0], h[1], h[2], z.x[3], h[4])
        est.baro_ok = True
        if set_cov:  # this sample is in c and its covariance already: fusing it too counted it twice
            est.fused["baro"] += 1
            return
    j = (est._k - 1) % est.buffer_steps
    if not est._fuse(2, H_BARO, y, p.r_baro_m ** 2, j, 0.0, "baro"):
        est.rejected["baro"] += 1
    est.fused["baro"] += 1


def expire_innovations(est: Any) -> None:
    """A source not processed for INNOVATION_STALE_S (it stopped: GPS outage, vision lost) no
    longer reports its last test ratio and innovation as if current (ESTIMATOR_STATUS reads 0
    for it, ESTIMATOR_INNOVATIONS NaN, as for a source never fused)."""
    old = est.t_us - int(INNOVATION_STALE_S * 1e6)
    for which, t in est._innov_us.items():
        if t < old:
            est.test_ratio[which] = 0.0
            for i in range(3):
                est.innovation.pop((which, i), None)


def reset_position(est: Any, pos, vel, var_m2=(1.0, 1.0, 1.0)) -> None:
    """The first fix: position (and velocity) to it, their variances to ``var_m2`` / 1 m^2/s^2."""
    for i in range(3):
        a = est.axes[i]
        a.x[0] = pos[i]
        a.x[1] = vel[i] if vel is not None else 0.0
        for P, _ in a.mats():
            for k in (0, 1):  # rows and columns cleared: the prior's p-v covariance (2.1 m^2/s from
                for m in range(5):  # 100 m^2 / 10 m^2/s^2) with unit variances is not positive definite
                    P[k][m] = P[m][k] = 0.0
            P[0][0] = var_m2[i]
            P[1][1] = 1.0
        a.clear_cov_rows((0, 1))
        hx = est._hist_x[i]
        for s in range(len(hx)):
            h = hx[s]
            hx[s] = (a.x[0], a.x[1], h[2], h[3], h[4])
    est.pos_ok = True


def _gm_sigma(est: Any, axis: int, acc_m: float) -> None:
    """The correlated part of a fix's 1-sigma accuracy ``acc_m`` (``gps_gm_fraction``); the
    first fix opens the error state's variance to it."""
    a = est.axes[axis]
    f = est.p.gps_gm_fraction
    fg = est.p.gps_gain_gm_fraction
    s = (f if fg is None else fg) * acc_m
    # the first fix (with its own gain model: Pt not yet opened, so a gain fraction of 0 works too)
    if (a.sig_gm == 0.0) if fg is None else (a.Pt is None):
        a.P[4][4] = s * s
        if fg is not None:  # the gains' own model: the error covariance from here on (Pt = P so far)
            a.Pt = [row[:] for row in a.P]
            a.Pt[4][4] = (f * acc_m) ** 2
    a.sig_gm = s
    a.sig_t = f * acc_m


def reset_axis(est: Any, axis: int, k: int, value: float, var: float) -> None:
    """Persistent rejection (the filter, not the sensor, is wrong): state ``k`` (0 position, 1
    velocity) of ``axis`` set to the measurement, its covariance row/column cleared to ``var``,
    the accelerometer-bias variance re-opened; the history is shifted alike."""
    a = est.axes[axis]
    d = value - a.x[k]
    a.x[k] = value
    for P, sig in a.mats():
        for m in range(5):
            P[k][m] = P[m][k] = 0.0
            P[2][m] = P[m][2] = 0.0
        P[k][k] = var
        P[2][2] = 0.01
        if k == 0:  # a position reset also restarts the GPS error state
            for m in range(5):
                P[4][m] = P[m][4] = 0.0
            P[4][4] = sig * sig
    a.clear_cov_rows((k, 2))
    de = 0.0
    if k == 0:
        de = -a.x[4]
        a.x[4] = 0.0
        a.clear_cov_rows((4,))
    hx = est._hist_x[axis]
    for s in range(len(hx)):
        h = list(hx[s])
        h[k] += d
        h[4] += de
        hx[s] = tuple(h)
    est.resets += 1


def acc_from_gps(est: Any, g: Any) -> None:
    """The estimator ``est``'s acceleration compensation of the tilt correction (ArduPilot's
    DCM and PX4's attitude_estimator_q, ATT_ACC_COMP, do the same): the vehicle's acceleration from GPS
    velocities ``acc_comp_window_s`` apart (the newest fix against the oldest in that window of
    a 16-fix ring), shrunk towards zero by ``acc_comp_dead_m_s2`` so that the difference's noise
    does not tilt a vehicle at rest, so that a sustained acceleration is not read as a tilt. Its
    lag (the fix's latency plus half the window) is a fraction of a second, short beside the
    tilt correction's 1 / kp_acc = 2 s."""
    p = est.p
    est._gps_vel_last_us = g.time_us
    hist, n = est._gps_vel_hist, len(est._gps_vel_hist)
    hist[est._gps_vel_k % n] = (g.time_us, g.vel_ned_m_s)
    est._gps_vel_k += 1
    if p.acc_comp_window_s <= 0.0 or g.fix_type < 3:
        est.acc_kin_ned = None
        return
    old = None
    for back in range(1, min(n, est._gps_vel_k)):
        h = hist[(est._gps_vel_k - 1 - back) % n]
        if g.time_us - h[0] > p.acc_comp_window_s * 1e6 + 1e3:
            break
        old = h
    if old is None or g.time_us - old[0] < 0.5 * p.acc_comp_window_s * 1e6:
        est.acc_kin_ned = None  # fixes too sparse for a derivative
        return
    dt = (g.time_us - old[0]) * 1e-6
    v, v0 = g.vel_ned_m_s, old[1]
    an, ae, ad = (v[0] - v0[0]) / dt, (v[1] - v0[1]) / dt, (v[2] - v0[2]) / dt
    dh, dv = p.acc_comp_dead_m_s2
    ah = math.hypot(an, ae)
    kh = max(0.0, 1.0 - dh / ah) if ah > 0.0 else 0.0
    ad = math.copysign(max(0.0, abs(ad) - dv), ad)
    est.acc_kin_ned = (kh * an, kh * ae, ad)


def initial_attitude(f, mag, mag_offset_gauss, declination_rad: float):
    """The attitude quaternion (w, x, y, z) of a vehicle at rest: roll and pitch from the specific
    force ``f`` [m/s^2, body FRD], yaw from the magnetometer ``mag`` [gauss] less its hard-iron
    offset and the declination (0 without a magnetometer)."""
    fx, fy, fz = f
    roll = math.atan2(-fy, -fz)
    pitch = math.atan2(fx, math.sqrt(fy * fy + fz * fz))
    yaw = 0.0
    if mag is not None:
        o = mag_offset_gauss
        m = (mag[0] - o[0], mag[1] - o[1], mag[2] - o[2])
        mn, me, _ = rotate_body_to_ned(quat_from_euler_zyx(roll, pitch, 0.0), m)
        yaw = declination_rad - math.atan2(me, mn)
    return quat_from_euler_zyx(roll, pitch, yaw)
