"""An error-state extended Kalman filter on the raw sensors (EKF_TYPE 2): one filter for
attitude (unit quaternion), velocity, position, gyro bias and accelerometer bias, with the
barometer offset and the GPS receiver's time-correlated position error as states too (19 error
states, :mod:`firmware_py.modules.ekf_math`). Same interface as
:class:`~firmware_py.modules.estimator.FusionEstimator` (``update(raw, omega_cmd) ->
VehicleState``, ``ready``, the attributes telemetry, arming and the failsafe read).

Timing (as PX4's EKF2): the filter (nominal state + covariance) steps on the delta angle / delta
velocity accumulated over ``filter_period_s`` (10 ms, EKF2_PREDICT_US) on a *delayed horizon*: it
runs as far behind the newest IMU sample as the longest measurement latency seen so far, so every
measurement (GPS 150 ms old, vision 10 ms, baro and compass now) is fused in time order at its
time of validity, without re-propagating the covariance. The outputs come from the horizon's
nominal state propagated to now through the buffered deltas and the IMU samples since (an output
predictor without EKF2's complementary correction: the re-propagation is exact).
Measurement models, gating, resets: :mod:`firmware_py.modules.ekf_fusion`. Derivation and tuning:
``docs/estimation.md``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

from firmware_py.lib.physics import G_M_S2
from firmware_py.lib.rotation import euler_rates_zyx, quat_to_euler_zyx, rotate_body_to_ned
from firmware_py.modules import ekf_fusion as fusion
from firmware_py.modules import ekf_math as em
from firmware_py.modules.estimator_fusion import initial_attitude
from firmware_py.topics import GpsSample, RawSensors, VehicleState


@dataclass(frozen=True)
class EkfParams:
    """Tuning of :class:`Ekf` (``docs/estimation.md`` derives each from ``docs/sensors.md``)."""

    gyro_noise_rad_s_rthz: float = 2.44e-4  # BMI088 0.014 deg/s/sqrt(Hz)
    accel_noise_m_s2_rthz: float = 1.72e-3  # BMI088 175 ug/sqrt(Hz)
    gyro_bias_rw_rad_s2_rthz: float = 1e-3  # PX4 EKF2_GYR_B_NOISE (covers drifts beyond the model)
    accel_bias_rw_m_s3_rthz: float = 3e-3  # PX4 EKF2_ACC_B_NOISE
    gyro_bias_init_rad_s: float = 1.75e-3  # turn-on residual, 0.1 deg/s
    accel_bias_init_m_s2: float = 0.05  # turn-on residual, 5 mg
    tilt_init_rad: float = 0.02
    yaw_init_rad: float = 0.05
    baro_drift_m: float = 0.3  # baro Gauss-Markov drift sigma ...
    baro_drift_tau_s: float = 300.0  # ... and time constant: offset random walk 2 sigma^2 / tau
    r_baro_m: float = 0.15
    r_mag_heading_rad: float = 0.02
    declination_deg: float = 2.6  # EKF2_MAG_DECL (from the WMM for home)
    mag_offset_gauss: tuple[float, float, float] = (0.04, -0.025, 0.015)  # compass calibration
    r_mocap_pos_m: float = 0.002
    r_mocap_att_rad: float = 0.002
    gps_gm_fraction: float = 0.95  # share of the GPS's reported accuracy that is time-correlated
    gps_gm_tau_s: float = 60.0
    gps_fix_anchor: bool = True  # gains leave cov(dp, e) of a fix-set position out (docs/estimation.md)
    r_gps_vel_m_s: float = 0.1
    gate_sigma: float = 5.0  # innovation gate of GPS, baro, vision [standard deviations]
    gate_mag_sigma: float = 5.0  # ... of the compass heading
    vel_reset_s: float = 1.0  # GPS velocity rejected this long on an axis -> reset it
    pos_reset_s: float = 7.0  # GPS position rejected this long -> reset (a 5 s glitch stays rejected)
    mocap_reset_s: float = 0.2  # vision position rejected this long -> reset (touchdown)
    clip_tilt_rad: float = 0.3  # a clipped gyro sample adds this (1 sigma) to the attitude variance ...
    clip_vel_m_s: float = 0.5  # ... and this to the velocity's (the contact's snap, see estimation.md)
    clip_relevel_n: int = 10  # after a clip, the mean specific force over this many samples ...
    clip_static_rad_s: float = 6.0  # ... with the rates below this ...
    clip_static_g: float = 0.5  # ... and its norm within this of 1 g is fused as gravity (tilt) ...
    r_relevel_m_s2: float = 0.2  # ... with this standard deviation per axis ...
    r_relevel_per_rad_s: float = 0.25  # ... plus this [m/s^2 per rad/s] of the window's largest rate
    relevel_tilt_rad: float = 0.03  # windows repeat while the tilt sigma is above this ...
    relevel_windows: int = 1  # ... up to this many after a clip (in ground contact the specific force
    # is not gravity alone: more windows pulled a hopping vehicle level)
    gyro_clip_rad_s: float = 0.99 * math.radians(2000.0)
    accel_lpf_hz: float = 20.0  # first-order low-pass on the acceleration output
    filter_period_s: float = 0.01  # covariance / filter step (EKF2_PREDICT_US)
    buffer_s: float = 0.32  # history for delayed measurements (longest latency + margin)
    hgt_ref: str = "auto"  # "baro", "gps" or "auto" (as FusionParams.hgt_ref)


class Ekf:
    """The error-state EKF (see the module docstring). Plain floats; fixed-size history."""

    def __init__(self, params: EkfParams | None = None, rate_hz: float = 400.0) -> None:
        self.p = p = params or EkfParams()
        self.period_steps = max(1, int(round(p.filter_period_s * rate_hz)))
        self.n_rec = max(4, int(math.ceil(p.buffer_s / p.filter_period_s)) + 2)
        self.fake_pos_every = max(1, int(round(rate_hz / fusion.FAKE_POS_HZ)))
        self.expire_every = max(1, int(round(rate_hz / 10.0)))  # stale innovations checked at 10 Hz
        self.state: VehicleState | None = None
        self.last_raw: RawSensors | None = None
        self.last_gps: GpsSample | None = None
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.v = [0.0, 0.0, 0.0]
        self.pos = [0.0, 0.0, 0.0]
        self.bg = [0.0, 0.0, 0.0]
        self.ba = [0.0, 0.0, 0.0]
        self.c = 0.0
        self.e = [0.0, 0.0, 0.0]
        self.sig_gm = [0.0, 0.0, 0.0]
        self.P = self._initial_cov()
        self.D: list = [None, None, None]  # per axis: the fix-anchored split's [u, v] (ekf_math)
        self.att_ok = self.pos_ok = self.baro_ok = False
        self.t_us: int | None = None
        self._acc_d = [0.0] * 6  # delta angle, delta velocity (body, period start) since the last step
        self._acc_t = 0.0
        self._acc_n = 0
        self._clip = False
        self._rl: list | None = None  # after a clip: [n, f sum x, y, z, largest rate, windows, var]
        self.clip_relevels = 0
        self.pending_tilt: list = []  # (time [us], rotation vector): see correct_output_tilt
        self._q_key: tuple = ()
        self._q_diag: list = []
        self._rec_t = [-(1 << 62)] * self.n_rec  # per filter step: time [us], deltas in (angle, velocity)
        self._rec_d: list = [None] * self.n_rec
        self._k = -1  # the newest filter step (now)
        self._kh = -1  # the filter's step (the delayed horizon)
        self.delay_steps = 1  # horizon delay [filter steps]: covers the longest latency seen
        self._queue: list = []  # measurements waiting for the horizon: (time [us], seq, fuse(dt))
        self._seq = 0
        self._out = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # (q, v, p) at step _k
        self._steps = 0
        self._w = (0.0, 0.0, 0.0)  # bias-corrected rates [rad/s]
        self._accel = (0.0, 0.0, 0.0)
        self._decl = math.radians(p.declination_deg)
        self.fused = {"mocap": 0, "gps": 0, "baro": 0, "mag": 0}
        self.rejected = {"mocap": 0, "gps": 0, "baro": 0, "mag": 0}
        self.test_ratio = {"mocap": 0.0, "gps_pos": 0.0, "gps_vel": 0.0, "baro": 0.0, "fake_pos": 0.0,
                           "mag": 0.0}
        self.innovation: dict[tuple[str, int], tuple[float, float]] = {}
        self._innov_us: dict[str, int] = {}
        self.fake_pos_ned_m: tuple[float, float] | None = None
        self.landed = False  # the vehicle's land state (set by the vehicle; no ground constraint here yet)
        self.gps_height: bool | None = {"gps": True, "baro": False}.get(p.hgt_ref)
        self.last_pos_fuse_us: int | None = None
        self.resets = 0
        self.too_old = {"mocap": 0, "gps": 0}
        self.gyro_clips = 0
        self._ok_us: dict[tuple[str, int], int] = {}  # last accepted sample per (source, axis)
        self.axes = tuple(_AxisView(self, i) for i in range(3))

    def _initial_cov(self) -> list:
        p = self.p
        d = ([p.tilt_init_rad ** 2] * 2 + [p.yaw_init_rad ** 2] + [1.0] * 3 + [100.0] * 3
             + [p.gyro_bias_init_rad_s ** 2] * 3 + [p.accel_bias_init_m_s2 ** 2] * 3 + [100.0] + [0.0] * 3)
        P = [[0.0] * em.N_STATES for _ in range(em.N_STATES)]
        for i, x in enumerate(d):
            P[i][i] = x
        return P

    # ------------------------------------------------------------------ flags
    @property
    def converged(self) -> bool:
        """Attitude 1-sigma below 3 deg on every axis and horizontal velocity 1-sigma below 0.5 m/s."""
        P = self.P
        return max(P[0][0], P[1][1], P[2][2]) < 0.0027 and max(P[3][3], P[4][4]) < 0.25

    @property
    def ready(self) -> bool:
        """Attitude initialised, converged, and a position source fused within the last second."""
        return (self.att_ok and self.pos_ok and self.last_pos_fuse_us is not None and self.t_us is not None
                and self.t_us - self.last_pos_fuse_us < 1_000_000 and self.converged)

    # ------------------------------------------------------------------ the delayed horizon
    def queue(self, t_meas_us: int, fn, source: str | None = None) -> bool:
        """Queue the measurement valid at ``t_meas_us``: ``fn(dt)`` fuses it at the horizon step
        ``dt`` [s] before its time. False (counted in ``too_old``) when older than the horizon;
        its latency then widens the horizon (up to ``buffer_s``) for the next ones."""
        lat_steps = int(math.ceil((self.t_us - t_meas_us) * 1e-6 / self.p.filter_period_s - 1e-6)) + 1
        if lat_steps > self.delay_steps:
            self.delay_steps = min(lat_steps, self.n_rec - 2)
        if t_meas_us < self._rec_t[self._kh % self.n_rec]:
            if source is not None:
                self.too_old[source] = self.too_old.get(source, 0) + 1
            return False
        heapq.heappush(self._queue, (t_meas_us, self._seq, fn))
        self._seq += 1
        return True

    def _advance(self) -> bool:
        """Move the horizon up to ``delay_steps`` behind now, fusing the queued measurements at
        their steps; True if any was fused (the outputs must be re-propagated)."""
        fused = False
        n, qu = self.n_rec, self._queue
        while self._k - self._kh > self.delay_steps:
            t_h = self._rec_t[self._kh % n]
            t_next = self._rec_t[(self._kh + 1) % n]
            while qu and qu[0][0] < t_next:
                t_m, _, fn = heapq.heappop(qu)
                fn((t_m - t_h) * 1e-6)
                fused = True
            self._kh += 1
            d, dt, clip = self._rec_d[self._kh % n]
            self.predict(d, dt, clip)
        return fused

    def _propagate_outputs(self, full: bool) -> None:
        """The output state at step ``_k``: the horizon's state through every buffered step
        (``full``), or the last output through the newest step."""
        bg, ba = self.bg, self.ba
        if full:
            q, v, pos = self.q, tuple(self.v), tuple(self.pos)
            k = self._kh
        else:
            (q, v, pos), k = self._out, self._k - 1
        while k < self._k:
            k += 1
            d, dt, _ = self._rec_d[k % self.n_rec]
            q, v, pos = _nominal(q, v, pos, bg, ba, d, dt)
        if full and self.pending_tilt:  # output corrections the horizon has not reached yet
            t_h = self._rec_t[self._kh % self.n_rec]
            self.pending_tilt = [c for c in self.pending_tilt if c[0] > t_h]
            for _, c in self.pending_tilt:
                q = em.q_boxplus(q, *c)
        self._out = (q, v, pos)

    def correct_output_tilt(self, t_us: int, c) -> None:
        """Rotate the output attitude now by ``c`` (body rotation vector [rad]) until the horizon
        fuses the measurement of ``t_us`` that gives the same correction (the re-level)."""
        q, v, pos = self._out
        self._out = (em.q_boxplus(q, *c), v, pos)
        self.pending_tilt.append((t_us, c))

    def cov(self, i: int, j: int) -> float:
        """Element (i, j) of the estimate's error covariance (``P`` plus the anchored split's term)."""
        return self.P[i][j] + em.lr_cov(self.D, i, j)

    def clear(self, i: int, var: float) -> None:
        """Reset state ``i``: its covariance row and column to zero, its variance to ``var``."""
        em.clear_state(self.P, i, var)
        em.lr_clear(self.D, i)

    def mark_reset(self) -> None:
        """A state was reset to a measurement (persistent rejection)."""
        self.resets += 1

    # ------------------------------------------------------------------ prediction
    def _accumulate(self, g, f, dt: float) -> None:
        d = self._acc_d
        hx, hy, hz = d[0] + 0.5 * g[0] * dt, d[1] + 0.5 * g[1] * dt, d[2] + 0.5 * g[2] * dt  # mid-sample
        d[3] += (f[0] + hy * f[2] - hz * f[1]) * dt  # f rotated into the period's start frame
        d[4] += (f[1] + hz * f[0] - hx * f[2]) * dt
        d[5] += (f[2] + hx * f[1] - hy * f[0]) * dt
        d[0] += g[0] * dt
        d[1] += g[1] * dt
        d[2] += g[2] * dt
        self._acc_t += dt
        self._acc_n += 1

    def predict(self, d, dt: float, clipped: bool) -> None:
        """One filter step over ``dt`` with the raw deltas ``d`` (angle, velocity; body)."""
        bg, ba = self.bg, self.ba
        tx, ty, tz = d[0] - bg[0] * dt, d[1] - bg[1] * dt, d[2] - bg[2] * dt
        ux, uy, uz = d[3] - ba[0] * dt, d[4] - ba[1] * dt, d[5] - ba[2] * dt
        R = em.rot_matrix(self.q)
        q, v, pos = _nominal(self.q, self.v, self.pos, bg, ba, d, dt)
        self.q, self.v, self.pos = q, list(v), list(pos)
        key = (dt, clipped, *self.sig_gm)
        if key != self._q_key:
            self._q_key = key
            self._q_diag = self._process_noise(dt, clipped)
        a_gm = self._q_diag[-1]
        for i in range(3):
            self.e[i] *= a_gm
        fa = ((1.0, tz, -ty), (-tz, 1.0, tx), (ty, -tx, 1.0))  # I - [dtheta x]
        fb = tuple((-(r[1] * uz - r[2] * uy), -(r[2] * ux - r[0] * uz), -(r[0] * uy - r[1] * ux)) for r in R)
        fc = tuple((-r[0] * dt, -r[1] * dt, -r[2] * dt) for r in R)
        self.P = em.predict_cov(self.P, fa, fb, fc, dt, a_gm, self._q_diag)
        em.lr_predict(self.D, fa, fb, fc, dt, a_gm)

    def _process_noise(self, dt: float, clipped: bool) -> list:
        """The diagonal of Q over ``dt`` (``docs/estimation.md``), then the GPS error's decay."""
        p = self.p
        a_gm = math.exp(-dt / p.gps_gm_tau_s)
        qt = p.gyro_noise_rad_s_rthz ** 2 * dt + (p.clip_tilt_rad ** 2 if clipped else 0.0)
        qv = p.accel_noise_m_s2_rthz ** 2 * dt + (p.clip_vel_m_s ** 2 if clipped else 0.0)
        qbg = p.gyro_bias_rw_rad_s2_rthz ** 2 * dt
        qba = p.accel_bias_rw_m_s3_rthz ** 2 * dt
        qc = 2.0 * p.baro_drift_m ** 2 / p.baro_drift_tau_s * dt
        qe = [s * s * (1.0 - a_gm * a_gm) for s in self.sig_gm]
        return [qt] * 3 + [qv] * 3 + [0.0] * 3 + [qbg] * 3 + [qba] * 3 + [qc] + qe + [a_gm]

    def _filter_step(self) -> None:
        """A filter period of IMU samples is complete: buffer its deltas, move the horizon."""
        self._k += 1
        j = self._k % self.n_rec
        self._rec_t[j] = self.t_us
        self._rec_d[j] = (tuple(self._acc_d), self._acc_t, self._clip)
        self._acc_d = [0.0] * 6
        self._acc_t = 0.0
        self._acc_n = 0
        self._clip = False
        self._propagate_outputs(self._advance())

    # ------------------------------------------------------------------ the stage
    def update(self, raw: RawSensors, omega_cmd_rad_s: Sequence[float]) -> VehicleState:
        t = raw.time_us
        dt = 0.0025 if self.t_us is None else (t - self.t_us) * 1e-6
        if not 0.0 < dt < 0.1:
            dt = 0.0025 if self.t_us is None or dt <= 0.0 else 0.1
        self.t_us = t
        self.last_raw = raw
        if raw.gps is not None:
            self.last_gps = raw.gps
        g, f = raw.gyro_rad_s, raw.accel_m_s2
        if not self.att_ok:
            self._init_attitude(f, raw.mag_gauss)
        gc = self.p.gyro_clip_rad_s
        if abs(g[0]) >= gc or abs(g[1]) >= gc or abs(g[2]) >= gc:
            self._clip = True
            self.gyro_clips += 1
            # samples, specific-force sum, largest rate, windows, the tilt variance once the horizon
            # has taken in the clip (it is delay_steps behind: the re-level's gain on the outputs)
            pt = max(self.P[0][0], self.P[1][1]) + self.p.clip_tilt_rad ** 2
            self._rl = [0, 0.0, 0.0, 0.0, 0.0, 0, pt]
        elif self._rl is not None:
            fusion.relevel_sample(self, raw)
        bg = self.bg
        self._w = (g[0] - bg[0], g[1] - bg[1], g[2] - bg[2])
        fusion.queue_measurements(self, raw)
        self._accumulate(g, f, dt)
        if self._acc_n >= self.period_steps:
            self._filter_step()
        self._steps += 1
        if self._steps % self.expire_every == 0:
            fusion.expire_innovations(self)
        return self._output(raw, dt, omega_cmd_rad_s)

    def _init_attitude(self, f, mag) -> None:
        self.q = initial_attitude(f, mag, self.p.mag_offset_gauss, self._decl)
        self.att_ok = True
        self._k = self._kh = 0
        self._rec_t[0] = self.t_us
        self._out = (self.q, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def output_now(self):
        """The output state (step ``_k``) propagated with the IMU samples since: the IMU-rate
        output (q, velocity NED, position NED)."""
        q, v, pos = self._out
        return _nominal(q, v, pos, self.bg, self.ba, self._acc_d, self._acc_t)

    def _output(self, raw, dt: float, omega) -> VehicleState:
        q, vel, pos = self.output_now()
        f, ba = raw.accel_m_s2, self.ba
        an, ae, ad = rotate_body_to_ned(q, (f[0] - ba[0], f[1] - ba[1], f[2] - ba[2]))
        am = (an, ae, ad + G_M_S2)
        if self.p.accel_lpf_hz > 0.0:
            a = 1.0 - math.exp(-2.0 * math.pi * self.p.accel_lpf_hz * dt)
            c = self._accel
            am = (c[0] + a * (am[0] - c[0]), c[1] + a * (am[1] - c[1]), c[2] + a * (am[2] - c[2]))
        self._accel = am
        roll, pitch, yaw = quat_to_euler_zyx(q)
        st = VehicleState(
            time_s=raw.time_us * 1e-6, pos_ned_m=pos, vel_ned_m_s=vel, euler_rad=(roll, pitch, yaw),
            euler_rate_rad_s=euler_rates_zyx(roll, pitch, *self._w), rates_body_rad_s=self._w,
            accel_ned_m_s2=am, rotor_gyro_rad_s=omega[0] - omega[1] + omega[2] - omega[3])
        self.state = st
        return st


def _nominal(q, v, pos, bg, ba, d, dt: float):
    """The nominal state (q, v, p) over ``dt`` [s] with the raw deltas ``d`` (angle [rad],
    velocity [m/s] in the body frame at the start) less the biases ``bg``, ``ba``."""
    if dt <= 0.0:
        return q, tuple(v), tuple(pos)
    dn, de, dd = rotate_body_to_ned(q, (d[3] - ba[0] * dt, d[4] - ba[1] * dt, d[5] - ba[2] * dt))
    dd += G_M_S2 * dt
    q = em.q_boxplus(q, d[0] - bg[0] * dt, d[1] - bg[1] * dt, d[2] - bg[2] * dt)
    v0, v1, v2 = v
    p_new = (pos[0] + (v0 + 0.5 * dn) * dt, pos[1] + (v1 + 0.5 * de) * dt, pos[2] + (v2 + 0.5 * dd) * dt)
    return q, (v0 + dn, v1 + de, v2 + dd), p_new


class _AxisView:
    """Per NED axis, the position/velocity block of the covariance as ``FusionEstimator``'s
    ``axes[i].cov`` gives it (0: position, 1: velocity), for telemetry and the checks."""

    __slots__ = ("_ekf", "_i")

    def __init__(self, ekf: Ekf, i: int) -> None:
        self._ekf = ekf
        self._i = i

    def cov(self, a: int, b: int) -> float:
        ia = (em.P if a == 0 else em.V) + self._i
        ib = (em.P if b == 0 else em.V) + self._i
        return self._ekf.cov(ia, ib)
