"""The state-estimate stage: sensor sample in, :class:`VehicleState` out.

Pipeline position (``docs/architecture.md``)::

    HAL sensors --SensorSample--> estimator --VehicleState--> navigator / control --> mixer --> HAL motors

Two estimators, chosen by the sensor profile (``docs/sensors.md``): with ``ideal`` this stage
is a pass-through of the simulator's ideal state (what the PX4 simulator
interface calls the "ground truth" messages: HIL_STATE_QUATERNION + LOCAL_POSITION_NED +
HIL_SENSOR's accelerometer): it only changes representation (quaternion -> ZYX Euler angles,
body rates -> Euler-angle rates, specific force body FRD -> acceleration NED). Every HAL (the UDP
HIL link of SITL, the in-memory HAL of ``sitl.sim``) hands it the same :class:`SensorSample`, so
the controllers see bit-identical inputs in both. With the modelled sensors (``mocap``, ``gps``,
``rtk``) :class:`FusionEstimator` replaces it behind the same interface and works on
:class:`~firmware_py.topics.RawSensors` (IMU, mag, baro, GPS, vision) only.

Rotor gyro term: the firmware has no rotor speed sensor, so Omega = w1 - w2 + w3 - w4 (thesis
eq. 3.22) is formed from the last *commanded* rotor speeds, as the motor HAL reports them back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from firmware_py.lib.physics import G_M_S2
from firmware_py.lib.rotation import (
    euler_rates_zyx,
    quat_to_euler_zyx,
    rotate_body_to_ned,
    rotate_ned_to_body,
)
from firmware_py.lib.rotation import quat_normalize as _qnorm
from firmware_py.modules import estimator_cov as _cov
from firmware_py.modules import estimator_fusion as fusion
from firmware_py.topics import GpsSample, RawSensors, SensorSample, VehicleState


class PassThroughEstimator:
    """Ideal-state estimator (see the module docstring): sample -> VehicleState."""

    def __init__(self) -> None:
        self.state: VehicleState | None = None
        self.landed = False  # the vehicle's land state (unused: the truth needs no constraint)

    def update(self, sample: SensorSample, omega_cmd_rad_s: Sequence[float]) -> VehicleState:
        roll, pitch, yaw = quat_to_euler_zyx(sample.quat_wxyz)
        p, q, r = sample.rates_body_rad_s
        euler_rate = euler_rates_zyx(roll, pitch, p, q, r)
        f = sample.specific_force_body_m_s2
        if f is not None:
            ax, ay, az = rotate_body_to_ned(sample.quat_wxyz, f)
            acc = (ax, ay, az + G_M_S2)
        else:
            acc = (0.0, 0.0, 0.0)
        o = omega_cmd_rad_s
        st = VehicleState(
            time_s=sample.time_us * 1e-6, pos_ned_m=sample.pos_ned_m, vel_ned_m_s=sample.vel_ned_m_s,
            euler_rad=(roll, pitch, yaw), euler_rate_rad_s=euler_rate, rates_body_rad_s=(p, q, r),
            accel_ned_m_s2=acc, rotor_gyro_rad_s=o[0] - o[1] + o[2] - o[3],
        )
        self.state = st
        return st


# ============================================================================ the fusion estimator
HGT_REFS = ("baro", "gps", "auto")  # EKF_HGT_REF 0, 1 (PX4's EKF2_HGT_REF numbering), 2 (ours; PX4's 2
# is a range finder, which this project has not): GPS height when the first fix is RTK fixed, else baro


@dataclass(frozen=True)
class FusionParams:
    """Tuning of :class:`FusionEstimator` (``docs/sensors.md`` derives and explains each)."""

    kp_acc: float = 0.5  # tilt correction from the accelerometer [rad/s per unit error]
    acc_gate_g: float = 0.15  # accelerometer tilt correction fades out as | |f| - g | -> this * g
    # GPS-velocity acceleration compensation of the tilt correction: dv/dt over this baseline [s] (0: off)
    acc_comp_window_s: float = 0.5
    # ... shrunk towards 0 by this [m/s^2] (horizontal norm, vertical): ~1 sigma of the difference's
    # noise (GPS velocity white noise 0.05 / 0.08 m/s: 0.14 / 0.23 m/s^2 over 0.5 s)
    acc_comp_dead_m_s2: tuple[float, float] = (0.15, 0.25)
    # ... and only this high above where the estimator started [m]: near the ground, lift-off hops
    # and touchdowns change the acceleration faster than the compensation's ~0.4 s lag follows
    acc_comp_min_height_m: float = 0.3
    k_mag: float = 0.02  # heading correction per magnetometer sample (fraction of the error)
    k_ev_att: float = 0.1  # attitude correction per vision sample
    ki_gyro: float = 0.15  # gyro-bias integral gain from the accelerometer [1/s^2 per unit error]
    ki_gyro_mag: float = 0.05  # ... from the magnetometer heading
    ki_gyro_ev: float = 3.0  # ... from vision attitude (per 100 Hz sample: ki * 0.01 s)
    gyro_clip_rad_s: float = 0.99 * math.radians(2000.0)  # a sample this large is clipped (BMI088 at
    # PX4's +-2000 deg/s range): the rotation beyond the range in that step is lost
    clip_relevel_n: int = 10  # after a clip, the accelerometer over this many samples ...
    clip_static_rad_s: float = 3.0  # ... re-levels the tilt if the rates stay below this ...
    clip_static_g: float = 0.5  # ... and the specific force within this of 1 g (not in free fall)
    declination_deg: float = 2.6  # EKF2_MAG_DECL (from the WMM for home)
    mag_offset_gauss: tuple[float, float, float] = (0.04, -0.025, 0.015)  # compass calibration
    q_accel_m2_s3: float = 2e-3  # horizontal acceleration process noise density (IMU noise + tilt error x g)
    q_accel_d_m2_s3: float = 2e-5  # ... vertical (IMU noise; a tilt error enters to second order only)
    q_accel_bias_m2_s5: float = 1e-6  # accelerometer-bias random walk
    q_baro_bias_m2_s: float = 4e-4  # baro offset random walk
    r_mocap_pos_m: float = 0.002
    gps_gm_fraction: float = 0.95  # share of the GPS's reported accuracy (eph/epv) that is time-correlated
    # ... the share the *gains* treat as correlated (None: gps_gm_fraction). Smaller: the position
    # follows the fixes' drift; the reported covariance still holds the whole correlated error
    # (estimator_cov: the estimate's error covariance for these gains under gps_gm_fraction).
    # 0.5: "estimate RMS <= GPS RMS" on every seed (issue 10), as EKF2 follows its GPS; the true
    # position then wanders with the fixes (docs/estimation.md, "Following the fixes by default")
    gps_gain_gm_fraction: float | None = 0.5
    gps_gm_tau_s: float = 60.0  # ... its correlation time (the Gauss-Markov error state)
    r_gps_vel_m_s: float = 0.1
    vel_reset_s: float = 1.0  # GPS velocity rejected this long on an axis -> reset that axis to it
    pos_reset_s: float = 7.0  # GPS position rejected this long -> reset (a 5 s glitch stays rejected)
    mocap_reset_s: float = 0.2  # vision position rejected this long on an axis -> reset it (touchdown)
    r_baro_m: float = 0.15
    gate_sigma: float = 5.0  # innovation gate, in standard deviations
    rate_lpf_hz: float = 0.0  # first-order low-pass on the rate outputs (0 = off)
    accel_lpf_hz: float = 20.0  # ... on the acceleration output
    buffer_s: float = 0.32  # history for delayed measurements (longest sensor latency + margin)
    hgt_ref: str = "auto"  # height reference (EKF_HGT_REF): "baro" (GPS height not fused), "gps" or
    # "auto" (decided at the first GPS fix: GPS height with RTK fixed, fix_type 6, else baro)
    # on the ground (the vehicle's land state, ``landed``, and the IMU at rest): zero vertical
    # velocity and the height held at touchdown fused (estimator_fusion.ground_constraint)
    ground_rest_m_s2: float = 0.1  # at rest: |vertical acceleration, bias-corrected, low-passed| < this
    # (0: the constraint off)
    ground_rest_tau_s: float = 0.01  # ... that low-pass's time constant [s]
    r_ground_vel_m_s: float = 0.01  # the zero vertical velocity's standard deviation
    r_ground_hgt_m: float = 0.005  # the held height's standard deviation

    def __post_init__(self) -> None:
        if not 0.0 <= self.gps_gm_fraction < 1.0:  # the white part r^2 (1 - f^2) must stay positive
            raise ValueError(f"gps_gm_fraction {self.gps_gm_fraction}: want 0 <= f < 1")
        g = self.gps_gain_gm_fraction
        if g is not None and not 0.0 <= g < 1.0:
            raise ValueError(f"gps_gain_gm_fraction {g}: want 0 <= f < 1 (or None)")
        if self.hgt_ref not in HGT_REFS:
            raise ValueError(f"hgt_ref {self.hgt_ref!r}: want one of {', '.join(HGT_REFS)}")
        if not self.ground_rest_m_s2 >= 0.0:
            raise ValueError(f"ground_rest_m_s2 {self.ground_rest_m_s2}: want >= 0 (0: no ground constraint)")
        for name in ("ground_rest_tau_s", "r_ground_vel_m_s", "r_ground_hgt_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} {getattr(self, name)}: want > 0")


class _Axis:
    """One NED axis of the translational filter: x = [p, v, b_acc, c_baro, e_gps], 5x5 covariance
    (``e_gps``: the GPS receiver's time-correlated position error, a first-order Gauss-Markov
    process; ``sig_gm`` its standard deviation, taken from the receiver's reported accuracy).

    ``P`` is the covariance the gains are computed from. The error covariance of the estimate is
    ``P + u v^T + v u^T`` (:meth:`cov`): ``P`` leaves out that a position set from a GPS fix has
    the fix's correlated error (cov(p, e) = -sigma_e^2, carried by ``u``, ``v``), and the
    difference between the two covariances of one set of gains K evolves as
    ``D <- F D F^T`` and ``D <- (I - K H) D (I - K H)^T`` (the Joseph form's R and Q cancel), which
    keeps it of rank 2: ``u <- F u``, ``u <- u - K (H u)``, and ``v`` alike
    (``docs/sensors.md``, "Position covariance").

    ``Pt`` (None unless the gains use their own GPS error model, ``gps_gain_gm_fraction``): the
    estimate's error covariance carried exactly for these gains (``estimator_cov``); ``sig_t``
    the receiver model's correlated sigma. :meth:`cov` is then ``Pt``."""

    __slots__ = ("x", "P", "sig_gm", "u", "v", "corr", "Pt", "sig_t")

    def __init__(self) -> None:
        self.x = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.P = [[100.0, 0.0, 0.0, 0.0, 0.0], [0.0, 10.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.1, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 100.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
        self.sig_gm = 0.0
        self.u = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.corr = False  # u, v ever set (no GPS: never; the hot path skips them)
        self.Pt: list[list[float]] | None = None
        self.sig_t = 0.0

    def mats(self):
        """(matrix, its GPS correlated sigma) of every covariance a reset must change alike."""
        return ((self.P, self.sig_gm),) if self.Pt is None else ((self.P, self.sig_gm), (self.Pt, self.sig_t))

    def cov(self, i: int, j: int) -> float:
        """Element (i, j) of the estimate's error covariance (see the class docstring)."""
        if self.Pt is not None:
            return self.Pt[i][j]
        u, v = self.u, self.v
        return self.P[i][j] + u[i] * v[j] + v[i] * u[j]

    def correlate_fix(self) -> None:
        """The position was just set from a GPS fix and the error state restarted: the position's
        error is the fix's correlated error (cov(p, e) = -sigma_e^2), which ``P`` leaves out."""
        self.u = [1.0, 0.0, 0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0, 0.0, -self.sig_gm * self.sig_gm]
        self.corr = True
        Pt = self.Pt
        if Pt is not None:
            Pt[0][4] = Pt[4][0] = -self.sig_t * self.sig_t

    def clear_cov_rows(self, rows) -> None:
        """The difference term's rows/columns ``rows`` cleared (as a reset clears ``P``'s)."""
        for k in rows:
            self.u[k] = 0.0
            self.v[k] = 0.0

    def predict_cov(self, dt: float, qa: float, qb: float, qc: float, a_gm: float) -> None:
        """P <- F P F^T + Q, F = [[1, dt, -dt^2/2, 0, 0], [0, 1, -dt, 0, 0], [0, 0, 1, 0, 0],
        [0, 0, 0, 1, 0], [0, 0, 0, 0, a_gm]], a_gm = exp(-dt / tau_gm)."""
        s2 = self.sig_gm * self.sig_gm
        self.P = _cov.predict(self.P, dt, qa, qb, qc, a_gm, s2 * (1.0 - a_gm * a_gm))
        if self.Pt is not None:
            st2 = self.sig_t * self.sig_t
            self.Pt = _cov.predict(self.Pt, dt, qa, qb, qc, a_gm, st2 * (1.0 - a_gm * a_gm))
        h = 0.5 * dt * dt
        for w in (self.u, self.v) if self.corr else ():
            w[0] += dt * w[1] - h * w[2]
            w[1] -= dt * w[2]
            w[4] *= a_gm

    def gain(self, H: tuple[float, ...], R: float):
        """(K, S, PH) of a scalar measurement with row H and variance R."""
        P = self.P
        PH = [P[i][0] * H[0] + P[i][1] * H[1] + P[i][2] * H[2] + P[i][3] * H[3] + P[i][4] * H[4]
              for i in range(5)]
        S = H[0] * PH[0] + H[1] * PH[1] + H[2] * PH[2] + H[3] * PH[3] + H[4] * PH[4] + R
        return [v / S for v in PH], S, PH

    def update_cov(self, K, PH, H, r_true: float = 0.0) -> None:
        """P after the scalar update (K, PH = P H^T, H); ``Pt`` by the Joseph form with the true
        measurement variance ``r_true``."""
        if self.Pt is not None:
            _cov.joseph(self.Pt, K, H, r_true)
        for w in (self.u, self.v) if self.corr else ():
            hw = H[0] * w[0] + H[1] * w[1] + H[2] * w[2] + H[3] * w[3] + H[4] * w[4]
            if hw != 0.0:
                for i in range(5):
                    w[i] -= K[i] * hw
        P = self.P
        for i in range(5):
            Ki = K[i]
            row = P[i]
            for j in range(5):
                row[j] -= Ki * PH[j]


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)



def _qrot(q, rx: float, ry: float, rz: float):
    """q composed with the body-frame rotation vector (rx, ry, rz) (first order, renormalised)."""
    return _qnorm(_qmul(q, (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)))


def _clip_relevel(est: Any, f, g) -> None:
    """A clipped gyro sample (the plant's ground contact snaps a tilted vehicle level within a
    physics step, faster than the gyro's range) leaves an unknown tilt error the slow
    accelerometer correction takes seconds to remove. If the vehicle is quasi-static over the
    next ``clip_relevel_n`` samples (rates low, not in free fall), the tilt is corrected at
    once by the angle between the mean measured and the mean estimated "up" over them (the
    accelerometer correction of ``_attitude`` at gain 1; yaw untouched). With vision, which
    measures the attitude itself, its first capture after the clip corrects the whole error
    instead (``_vision_attitude``)."""
    p = est.p
    gc = p.gyro_clip_rad_s
    if abs(g[0]) >= gc or abs(g[1]) >= gc or abs(g[2]) >= gc:
        est.gyro_clips += 1
        if est.fused["mocap"]:  # vision measures the attitude itself: its next capture resets it
            est._clip_vision_us = est.t_us
            return
        est._clip_n, est._clip_f, est._clip_v, est._clip_w = 1, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0
        return
    if est._clip_n == 0:
        return
    sf, sv = est._clip_f, est._clip_v
    v = rotate_ned_to_body(est.q, (0.0, 0.0, -1.0))  # estimated "up"
    for i in range(3):
        sf[i] += f[i]
        sv[i] += v[i]
    est._clip_w = max(est._clip_w, abs(g[0]), abs(g[1]), abs(g[2]))
    if est._clip_n < p.clip_relevel_n:
        est._clip_n += 1
        return
    est._clip_n = 0
    fn = math.sqrt(sf[0] ** 2 + sf[1] ** 2 + sf[2] ** 2) / p.clip_relevel_n
    vn = math.sqrt(sv[0] ** 2 + sv[1] ** 2 + sv[2] ** 2)
    if est._clip_w >= p.clip_static_rad_s or abs(fn - G_M_S2) >= p.clip_static_g * G_M_S2 or vn < 1e-6:
        return
    u = [x / (fn * p.clip_relevel_n) for x in sf]
    w = [x / vn for x in sv]
    cx, cy, cz = u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]
    sn = math.sqrt(cx * cx + cy * cy + cz * cz)
    if sn < 1e-9:
        return
    k = math.atan2(sn, u[0] * w[0] + u[1] * w[1] + u[2] * w[2]) / sn
    est.q = _qrot(est.q, k * cx, k * cy, k * cz)
    est.clip_relevels += 1


class FusionEstimator:
    """Estimator on the raw sensors (:class:`~firmware_py.topics.RawSensors`) of the non-ideal
    sensor profiles; the same interface as :class:`PassThroughEstimator`. Plain floats and
    ``math``; fixed-size state and history (no growth on the hot path).

    Attitude: a Mahony-type nonlinear complementary filter on the unit quaternion with gyro-bias
    integral (accelerometer tilt, magnetometer heading, vision attitude). Position and velocity:
    per NED axis a 5-state Kalman filter [p, v, accelerometer bias, baro offset, GPS correlated
    error] driven by the accelerometer rotated into NED, fusing vision position, GPS position and
    velocity and the barometer at their time of validity (history buffer, correction propagated
    to now). Decoupled filters, not a full EKF (no attitude/translation cross-covariance).
    Equations: ``docs/sensors.md``.
    """

    def __init__(self, params: FusionParams | None = None, rate_hz: float = 400.0) -> None:
        self.p = params or FusionParams()
        self.buffer_steps = max(8, int(math.ceil(self.p.buffer_s * rate_hz)))
        self.fake_pos_every = max(1, int(round(rate_hz / fusion.FAKE_POS_HZ)))  # IMU steps (no aiding)
        self.state: VehicleState | None = None
        self.last_raw: RawSensors | None = None
        self.last_gps: GpsSample | None = None  # the last fix received (GPS_RAW_INT, pre-arm)
        # the vehicle's acceleration NED [m/s^2] from GPS velocity differences (low-passed), for the
        # tilt correction; None without a recent fix (then gravity alone is the reference)
        self.acc_kin_ned: tuple[float, float, float] | None = None
        self._gps_vel_hist: list[tuple[int, tuple[float, float, float]] | None] = [None] * 16  # ring
        self._gps_vel_k = 0
        self._gps_vel_last_us = 0
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.bg = [0.0, 0.0, 0.0]
        self.axes = (_Axis(), _Axis(), _Axis())
        self.att_ok = False
        self.pos_ok = False
        self.baro_ok = False
        self.t_us: int | None = None
        n = self.buffer_steps
        self._hist_t = [-(1 << 62)] * n
        self._hist_q = [self.q] * n
        self._hist_x = [[(0.0, 0.0, 0.0, 0.0, 0.0)] * n for _ in range(3)]
        self._k = 0
        self._rates = (0.0, 0.0, 0.0)
        self._acc = (0.0, 0.0, 0.0)
        dec = math.radians(self.p.declination_deg)
        self._decl = dec
        self.fused = {"mocap": 0, "gps": 0, "baro": 0, "mag": 0}
        self.rejected = {"mocap": 0, "gps": 0, "baro": 0}
        self.test_ratio = {"mocap": 0.0, "gps_pos": 0.0, "gps_vel": 0.0, "baro": 0.0, "fake_pos": 0.0}
        self.fake_pos_ned_m: tuple[float, float] | None = None  # held (north, east) without aiding
        # GPS height fused? None: "auto" and no fix yet (the baro path meanwhile)
        self.gps_height: bool | None = {"gps": True, "baro": False}.get(self.p.hgt_ref)
        # the last innovation [m or m/s] and its variance S per (source, axis): ESTIMATOR_INNOVATIONS
        self.innovation: dict[tuple[str, int], tuple[float, float]] = {}
        self._innov_us: dict[str, int] = {}  # when each source's innovation was last computed
        self.last_pos_fuse_us: int | None = None
        self.resets = 0
        self._gps_vel_ok_us = [0, 0, 0]  # last accepted GPS velocity / position per axis
        self._gps_pos_ok_us = [0, 0, 0]
        self.too_old = {"mocap": 0, "gps": 0}  # older than the history: not fused
        self._mocap_ok_us = [0, 0, 0]  # last accepted vision position per axis
        self.gyro_clips = 0  # gyro samples at the range limit
        self.clip_relevels = 0  # tilt re-levelled after a clip
        self._clip_n = 0  # samples accumulated since a clip (0: none pending)
        self._clip_f = [0.0, 0.0, 0.0]  # their specific-force sum [m/s^2]
        self._clip_v = [0.0, 0.0, 0.0]  # ... and estimated-up sum (body)
        self._clip_w = 0.0  # their largest rate [rad/s]
        self._clip_vision_us: int | None = None  # with vision: the last clip not yet corrected
        # the vehicle's land state (PX4's vehicle_land_detected.landed): set by the vehicle every
        # step, True while it is not airborne; False until told (no ground constraint unasked)
        self.landed = False
        self.at_rest = False  # landed and the IMU at rest: the ground constraint fused
        self._rest_a = 0.0  # the vertical acceleration's low-pass [m/s^2, down]
        self._ground_z: float | None = None  # the height held on the ground [m, down]
        self.ground_fused = 0  # ground-constraint updates fused and accepted by the gate

    # ------------------------------------------------------------------ readiness
    @property
    def ready(self) -> bool:
        """Attitude initialised and a position source fused within the last second."""
        return (self.att_ok and self.pos_ok and self.last_pos_fuse_us is not None and self.t_us is not None
                and self.t_us - self.last_pos_fuse_us < 1_000_000)

    # ------------------------------------------------------------------ attitude
    def _init_attitude(self, f, mag) -> None:
        self.q = fusion.initial_attitude(f, mag, self.p.mag_offset_gauss, self._decl)
        self.att_ok = True

    def _attitude(self, raw, dt: float) -> tuple[float, float, float]:
        p = self.p
        q = self.q
        f = raw.accel_m_s2
        g = raw.gyro_rad_s
        bg = self.bg
        ex = ey = ez = 0.0
        fn = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        ak = self.acc_kin_ned
        if ak is None or self.axes[2].x[0] > -p.acc_comp_min_height_m:
            f_ref, fr = (0.0, 0.0, -1.0), G_M_S2  # at rest or unaccelerated: gravity alone
        else:  # the specific force the vehicle's acceleration predicts, a - g (NED)
            f_ref = (ak[0], ak[1], ak[2] - G_M_S2)
            fr = math.sqrt(f_ref[0] * f_ref[0] + f_ref[1] * f_ref[1] + f_ref[2] * f_ref[2])
            f_ref = (f_ref[0] / fr, f_ref[1] / fr, f_ref[2] / fr)
        dev = abs(fn - fr) / (p.acc_gate_g * G_M_S2)
        if fn > 1e-3 and dev < 1.0:
            w = 1.0 - dev
            inv = 1.0 / fn
            ux, uy, uz = f[0] * inv, f[1] * inv, f[2] * inv  # measured specific force direction
            vx, vy, vz = rotate_ned_to_body(q, f_ref)  # ... the estimate's
            ex, ey, ez = w * (uy * vz - uz * vy), w * (uz * vx - ux * vz), w * (ux * vy - uy * vx)
        ki = p.ki_gyro * dt
        bg[0] -= ki * ex
        bg[1] -= ki * ey
        bg[2] -= ki * ez
        wx, wy, wz = g[0] - bg[0], g[1] - bg[1], g[2] - bg[2]
        kp = p.kp_acc
        q = _qrot(q, (wx + kp * ex) * dt, (wy + kp * ey) * dt, (wz + kp * ez) * dt)
        if raw.mag_gauss is not None:
            o = p.mag_offset_gauss
            m = raw.mag_gauss
            mn, me, _ = rotate_body_to_ned(q, (m[0] - o[0], m[1] - o[1], m[2] - o[2]))
            d = math.remainder(math.atan2(me, mn) - self._decl, 2.0 * math.pi)  # = yaw_hat - yaw
            if raw.mocap is None and self.fused["mocap"] == 0:  # vision gives heading when present
                cx, cy, cz = rotate_ned_to_body(q, (0.0, 0.0, -d))
                q = _qrot(q, p.k_mag * cx, p.k_mag * cy, p.k_mag * cz)
                kb = p.ki_gyro_mag * 0.02  # 50 Hz samples
                bg[0] -= kb * cx
                bg[1] -= kb * cy
                bg[2] -= kb * cz
                self.fused["mag"] += 1
        self.q = q
        return wx, wy, wz

    def _vision_attitude(self, mc, j: int) -> None:
        """Vision attitude at the measurement's time (history index j): rotate the estimate now
        by a fraction of the error then, and integrate it into the gyro bias."""
        qe = self._hist_q[j]
        qi = (qe[0], -qe[1], -qe[2], -qe[3])
        e = _qmul(qi, mc.quat_wxyz)
        s = 2.0 if e[0] >= 0.0 else -2.0
        ex, ey, ez = s * e[1], s * e[2], s * e[3]
        k = self.p.k_ev_att
        cv = self._clip_vision_us
        if cv is not None and mc.time_us >= cv:  # the first capture since a clipped gyro sample:
            self._clip_vision_us = None  # the whole error at once, none of it is gyro bias
            self.q = _qrot(self.q, ex, ey, ez)
            n, i = self.buffer_steps, (self._k - 1) % self.buffer_steps
            while i != j:  # the history since the capture alike: the next captures see no error twice
                self._hist_q[i] = _qrot(self._hist_q[i], ex, ey, ez)
                i = (i - 1) % n
            self.clip_relevels += 1
            return
        self.q = _qrot(self.q, k * ex, k * ey, k * ez)
        kb = self.p.ki_gyro_ev * 0.01
        self.bg[0] -= kb * ex
        self.bg[1] -= kb * ey
        self.bg[2] -= kb * ez

    # ------------------------------------------------------------------ translation
    def _delay_index(self, t_meas_us: int) -> tuple[int, float] | None:
        """History slot of the step at (or just before) ``t_meas_us`` and the time from it to now;
        None when the measurement is older than every recorded step (counted in ``too_old``).

        Only the slots written so far are searched: right after a start the buffer holds fewer
        than ``buffer_steps`` steps, and a measurement from before the first one (a GPS fix with
        150 ms latency when the estimator starts on a stream already running) must not be
        matched to an unwritten slot, whose "time" would make the delay ~4.6e12 s."""
        n = self.buffer_steps
        k = self._k - 1  # the current step's slot
        for back in range(min(n, self._k)):
            j = (k - back) % n
            if self._hist_t[j] <= t_meas_us:
                return j, (self.t_us - self._hist_t[j]) * 1e-6
        return None

    def _fuse(self, axis: int, H, z: float, R: float, j: int, tau: float, which: str) -> bool:
        a = self.axes[axis]
        xh = self._hist_x[axis][j]
        nu = z - (H[0] * xh[0] + H[1] * xh[1] + H[2] * xh[2] + H[3] * xh[3] + H[4] * xh[4])
        K, S, PH = a.gain(H, R)
        ratio = nu * nu / (S * self.p.gate_sigma ** 2)
        self.test_ratio[which] = ratio
        self.innovation[which, axis] = (nu, S)
        self._innov_us[which] = self.t_us
        if ratio > 1.0:
            return False
        d0, d1, d2, d3, d4 = K[0] * nu, K[1] * nu, K[2] * nu, K[3] * nu, K[4] * nu
        x = a.x
        x[0] += d0 + tau * d1 - 0.5 * tau * tau * d2
        x[1] += d1 - tau * d2
        x[2] += d2
        x[3] += d3
        x[4] += d4  # its decay over the delay (< 0.3 %) neglected
        # the history from the measurement's time to now sees the same correction
        n = self.buffer_steps
        hx = self._hist_x[axis]
        t_now = self.t_us
        k = self._k - 1
        back = 0
        while True:
            i = (k - back) % n
            ti = (t_now - self._hist_t[i]) * 1e-6
            tt = tau - ti
            h = hx[i]
            hx[i] = (h[0] + d0 + tt * d1 - 0.5 * tt * tt * d2, h[1] + d1 - tt * d2, h[2] + d2, h[3] + d3,
                     h[4] + d4)
            if i == j or back >= n - 1:
                break
            back += 1
        if a.Pt is not None:
            R = R + a.sig_gm * a.sig_gm - a.sig_t * a.sig_t if which == "gps_pos" else R
        a.update_cov(K, PH, H, R)
        return True

    def _translation(self, raw, acc_ned, dt: float) -> None:
        p = self.p
        axes = self.axes
        h = 0.5 * dt * dt
        for i in range(3):
            x = axes[i].x
            u = acc_ned[i] - x[2]
            x[0] += x[1] * dt + u * h
            x[1] += u * dt
        if self._k % 4 == 0:  # covariance (and the GPS error's decay) at 100 Hz (4 IMU steps)
            a_gm = math.exp(-4.0 * dt / p.gps_gm_tau_s)
            for i, a in enumerate(axes):
                a.x[4] *= a_gm
                qa = p.q_accel_m2_s3 if i < 2 else p.q_accel_d_m2_s3
                a.predict_cov(4.0 * dt, qa, p.q_accel_bias_m2_s5, p.q_baro_bias_m2_s, a_gm)

    def _record(self) -> None:
        n = self.buffer_steps
        j = self._k % n
        self._hist_t[j] = self.t_us
        self._hist_q[j] = self.q
        for i in range(3):
            x = self.axes[i].x
            self._hist_x[i][j] = (x[0], x[1], x[2], x[3], x[4])
        self._k += 1

    # ------------------------------------------------------------------ the stage
    def update(self, raw: RawSensors, omega_cmd_rad_s: Sequence[float]) -> VehicleState:
        p = self.p
        t = raw.time_us
        dt = 0.0025 if self.t_us is None else (t - self.t_us) * 1e-6
        if not 0.0 < dt < 0.1:
            dt = 0.0025 if self.t_us is None or dt <= 0.0 else 0.1
        self.t_us = t
        self.last_raw = raw  # for tools comparing with the truth (sitl.estimator_check)
        if raw.gps is not None:
            self.last_gps = raw.gps
            fusion.acc_from_gps(self, raw.gps)
        elif self.acc_kin_ned is not None and t - self._gps_vel_last_us > 1_000_000:
            self.acc_kin_ned = None  # no fix for 1 s: gravity alone again
        if not self.att_ok:
            self._init_attitude(raw.accel_m_s2, raw.mag_gauss)
        _clip_relevel(self, raw.accel_m_s2, raw.gyro_rad_s)
        wx, wy, wz = self._attitude(raw, dt)
        f = raw.accel_m_s2
        an, ae, ad = rotate_body_to_ned(self.q, f)
        acc_ned = (an, ae, ad + G_M_S2)
        self._translation(raw, acc_ned, dt)
        self._record()
        fusion.fuse_measurements(self, raw)
        fusion.ground_constraint(self, acc_ned[2], dt)
        if self._k % 40 == 0:  # 10 Hz
            fusion.expire_innovations(self)
        # outputs
        if p.rate_lpf_hz > 0.0:
            a = 1.0 - math.exp(-2.0 * math.pi * p.rate_lpf_hz * dt)
            r = self._rates
            self._rates = (r[0] + a * (wx - r[0]), r[1] + a * (wy - r[1]), r[2] + a * (wz - r[2]))
        else:
            self._rates = (wx, wy, wz)
        ax = self.axes
        am = (acc_ned[0] - ax[0].x[2], acc_ned[1] - ax[1].x[2], acc_ned[2] - ax[2].x[2])
        if p.accel_lpf_hz > 0.0:
            a = 1.0 - math.exp(-2.0 * math.pi * p.accel_lpf_hz * dt)
            c = self._acc
            self._acc = (c[0] + a * (am[0] - c[0]), c[1] + a * (am[1] - c[1]), c[2] + a * (am[2] - c[2]))
        else:
            self._acc = am
        roll, pitch, yaw = quat_to_euler_zyx(self.q)
        o = omega_cmd_rad_s
        st = VehicleState(
            time_s=t * 1e-6, pos_ned_m=(ax[0].x[0], ax[1].x[0], ax[2].x[0]),
            vel_ned_m_s=(ax[0].x[1], ax[1].x[1], ax[2].x[1]), euler_rad=(roll, pitch, yaw),
            euler_rate_rad_s=euler_rates_zyx(roll, pitch, *self._rates), rates_body_rad_s=self._rates,
            accel_ned_m_s2=self._acc, rotor_gyro_rad_s=o[0] - o[1] + o[2] - o[3])
        self.state = st
        return st


def make_estimator(kind: str, rate_hz: float = 400.0, hgt_ref: int = 2, ekf_type: int = 1):
    """``passthrough`` (the ideal profile: the simulator's truth) or ``fusion`` (raw sensors; its
    history covers its latency at the lockstep rate ``rate_hz``; ``hgt_ref``: EKF_HGT_REF;
    ``ekf_type``: EKF_TYPE, 1 :class:`FusionEstimator`, 2 the error-state EKF
    :class:`~firmware_py.modules.ekf.Ekf`)."""
    if kind == "passthrough":
        return PassThroughEstimator()
    if kind == "fusion":
        if not 0 <= hgt_ref < len(HGT_REFS):
            raise ValueError(f"EKF_HGT_REF {hgt_ref}: want 0 (baro), 1 (gps) or 2 (auto)")
        if ekf_type == 2:
            from firmware_py.modules.ekf import Ekf, EkfParams

            return Ekf(EkfParams(hgt_ref=HGT_REFS[hgt_ref]), rate_hz=rate_hz)
        if ekf_type != 1:
            raise ValueError(f"EKF_TYPE {ekf_type}: want 1 (complementary + Kalman) or 2 (EKF)")
        return FusionEstimator(FusionParams(hgt_ref=HGT_REFS[hgt_ref]), rate_hz=rate_hz)
    raise ValueError(f"unknown estimator {kind!r} (passthrough|fusion)")
