"""Seeded, deterministic sensor models of the plant side: what a real board would measure.

Profiles (``--sensors``): ``ideal`` (no model: the truth messages as before, the thesis
replication), ``mocap`` (IMU, baro, mag + motion-capture pose), ``gps`` (IMU, baro, mag + a
u-blox M8-class GPS), ``rtk`` (the same with an RTK-fixed receiver). Every parameter and where
it comes from: ``docs/sensors.md``.

:class:`SensorModel` is stepped once per lockstep step with the plant's truth and returns a
:class:`SensorFrames`: exactly the field values of that step's HIL_SENSOR, HIL_GPS (when a fix is
due) and ODOMETRY (when a pose is due), already as the wire carries them (floats rounded to
float32, GPS fields as integers). The plant process packs them (``HilPacketBuilder.build_raw``),
the in-process simulator hands them to ``MemorySensorInput.put_fields``; both decode with
``firmware_py.hal.hil_decode``, so a flight is the same to the bit either way.

Determinism: every sensor has its own ``random.Random`` seeded from a string of ``seed`` and its
name (string seeds are hashed with SHA-512, independent of PYTHONHASHSEED), and draws the same
numbers in the same order at every step whether or not it publishes then, so the sequence
depends only on the seed and the step count. Latency: the model keeps a ring buffer of the truth
and publishes the sample of ``latency`` ago, stamped with that (validity) time.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import NamedTuple

from firmware_py.hal.memory import f32_round
from firmware_py.lib.geo import LocalFrame
from firmware_py.lib.physics import G_M_S2

D2R = math.pi / 180.0
_SPIN = (1.0, -1.0, 1.0, -1.0)  # rotor spin directions (thesis eq. 3.22: w1 - w2 + w3 - w4)
G0 = 9.80665  # standard gravity, for g / mg units of datasheets
PROFILES = ("ideal", "mocap", "gps", "rtk")


@dataclass(frozen=True)
class ImuSpec:
    """Bosch BMI088 (Pixhawk 6C/4, CUAV): gyro 0.014 deg/s/sqrt(Hz), +-2000 deg/s, 16 bit;
    accel 175 ug/sqrt(Hz) (at +-3 g; we use it at +-24 g as PX4 configures it), 16 bit."""

    gyro_noise_density_rad_s_rthz: float = 0.014 * D2R
    gyro_bias_walk_rad_s2_rthz: float = 4.0e-5  # rate random walk (chosen; see docs/sensors.md)
    gyro_turn_on_bias_rad_s: float = 0.1 * D2R  # 1-sigma residual after boot calibration
    gyro_range_rad_s: float = 2000.0 * D2R
    gyro_lsb_rad_s: float = 2000.0 * D2R / 32768.0
    accel_noise_density_m_s2_rthz: float = 175e-6 * G0
    accel_bias_walk_m_s3_rthz: float = 4.0e-4  # chosen
    accel_turn_on_bias_m_s2: float = 5e-3 * G0  # 1-sigma residual (datasheet offset +-20 mg)
    accel_range_m_s2: float = 24.0 * G0
    accel_lsb_m_s2: float = 24.0 * G0 / 32768.0
    #: each sample is the mean over its interval (delta angle / delta velocity of the truth over
    #: the last step, as the sensor's output filter and PX4's integrator see it), not the
    #: instantaneous truth: a rotation or a velocity change within one step (the plant's ground
    #: contact levels the vehicle and stops it within one physics step) shows in the IMU
    mean_over_interval: bool = True


@dataclass(frozen=True)
class VibrationSpec:
    """Rotor-driven vibration of the board (chosen, not from a datasheet; off unless asked for,
    in the spirit of ArduPilot SITL's motor-driven vibration, ``SIM_VIB_MOT_*``). Each rotor adds,
    with its speed w, its spin direction d (+1 rotors 1 and 3, -1 rotors 2 and 4: the thesis's
    Omega = w1 - w2 + w3 - w4) and angle phi (advancing by w dt), an in-plane imbalance acceleration
    ``accel_m_s2 (w / w_ref)^2 (cos phi, d sin phi)`` (once per revolution: the imbalance force
    turns with the rotor), a vertical blade-pass acceleration ``accel_m_s2 (w / w_ref)^2 d sin 2 phi``
    (two blades) and a rocking rate ``gyro_rad_s (w / w_ref)^2 (d sin phi, cos phi, 0)``, w_ref = the
    airframe's top rotor speed
    (``firmware_py.lib.airframe``, 1000 rad/s). At the thesis airframe's hover speeds (91 rad/s at
    0.1 kg, 203 at 0.5 kg, 703 at 6 kg) that is 0.8 %, 4 % and 49 % of the amplitude: heavier
    vehicles spin faster and shake more. Sampled at the IMU rate, the blade-pass tone of a heavy
    vehicle (2 w = 1400 rad/s = 224 Hz) aliases, as real vibration does on an unfiltered IMU."""

    accel_m_s2: float = 0.0
    gyro_rad_s: float = 0.0
    ref_rad_s: float = 1000.0


@dataclass(frozen=True)
class BaroSpec:
    """TE MS5611 (most Pixhawks): RMS noise 0.012 mbar at OSR 4096; drift Gauss-Markov (chosen)."""

    rate_hz: float = 50.0
    noise_hpa: float = 0.012
    drift_sigma_hpa: float = 0.03  # ~0.3 m
    drift_tau_s: float = 300.0


@dataclass(frozen=True)
class MagSpec:
    """Magnetometer, 50 Hz: noise 3 mG (HMC5883L-class noise floor 2 mG, rounded up), field of
    Adama (total ~0.36 G, weak dip), declination 2.6 deg E, a hard-iron offset in the body."""

    rate_hz: float = 50.0
    noise_gauss: float = 0.003
    horizontal_gauss: float = 0.355
    down_gauss: float = 0.045
    declination_deg: float = 2.6
    hard_iron_gauss: tuple[float, float, float] = (0.04, -0.025, 0.015)


@dataclass(frozen=True)
class GpsSpec:
    """Receiver: latency, rate, Gauss-Markov error + white noise, reported eph/epv/fix/sats."""

    rate_hz: float = 10.0
    latency_s: float = 0.150
    gm_sigma_ne_m: float = 0.7
    gm_sigma_d_m: float = 1.2
    gm_tau_s: float = 60.0
    white_ne_m: float = 0.1
    white_d_m: float = 0.2
    vel_white_ne_m_s: float = 0.05
    vel_white_d_m_s: float = 0.08
    fix_type: int = 3
    satellites: int = 14


GPS_M8 = GpsSpec()
#: u-blox ZED-F9P class, RTK fixed: 1 cm + 1 ppm CEP horizontal; 5 Hz; shorter latency.
GPS_RTK = GpsSpec(rate_hz=5.0, latency_s=0.100, gm_sigma_ne_m=0.01, gm_sigma_d_m=0.015, gm_tau_s=60.0,
                  white_ne_m=0.005, white_d_m=0.01, vel_white_ne_m_s=0.03, vel_white_d_m_s=0.05,
                  fix_type=6, satellites=24)


@dataclass(frozen=True)
class MocapSpec:
    """Motion capture (Vicon/OptiTrack class): 100 Hz, 10 ms latency, 1 mm and 0.5 mrad noise."""

    rate_hz: float = 100.0
    latency_s: float = 0.010
    pos_noise_m: float = 0.001
    att_noise_rad: float = 0.0005


@dataclass(frozen=True)
class SensorFaults:
    """Plant-side sensor faults (issue 10's robustness checks), times in seconds of sensor time.

    ``gyro_bias_step``: (t_s, (bx, by, bz) rad/s) -- from t_s on, the gyro reads this much more
    (on top of its modelled bias). ``gps_glitch``: (t_s, duration_s, (dn, de, dd) m) -- the fixes
    describing [t_s, t_s + duration_s) are off by this much in position (a multipath jump; the
    velocity stays right, as a receiver's Doppler velocity does). ``gps_outage``: (t_s,
    duration_s) -- no fix describes [t_s, t_s + duration_s) (the receiver lost its satellites)."""

    gyro_bias_step: tuple[float, tuple[float, float, float]] | None = None
    gps_glitch: tuple[float, float, tuple[float, float, float]] | None = None
    gps_outage: tuple[float, float] | None = None
    #: the second IMU reads this much more from the start (a miscalibrated or damaged IMU; ArduPilot
    #: SITL's SIM_ACC2_BIAS / SIM_GYR2_BIAS): accel m/s^2, gyro rad/s, body FRD
    imu2_accel_bias_m_s2: tuple[float, float, float] | None = None
    imu2_gyro_bias_rad_s: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class SensorProfile:
    name: str
    imu: ImuSpec = field(default_factory=ImuSpec)
    #: a second IMU of the same type on the board (ArduPilot's SITL models two or three), for the
    #: firmware's IMU-consistency pre-arm check; sent as HIL_SENSOR ``id`` 1 at this rate [Hz]
    #: (its own noise, turn-on bias and bias walk; a monitor, the estimator flies on IMU 1); 0: none
    imu2_rate_hz: float = 50.0
    #: rotor-driven vibration on both IMUs (same board), None: none
    vibration: VibrationSpec | None = None
    baro: BaroSpec = field(default_factory=BaroSpec)
    mag: MagSpec = field(default_factory=MagSpec)
    gps: GpsSpec | None = None
    mocap: MocapSpec | None = None


def profile(name: str, vibration_m_s2: float = 0.0) -> SensorProfile | None:
    """The named profile (None for ``ideal``: no sensor model, the truth messages), with rotor
    vibration of ``vibration_m_s2`` at full rotor speed (:class:`VibrationSpec`; the rocking
    rate 0.05 rad/s per m/s^2, chosen) when it is > 0."""
    if not (math.isfinite(vibration_m_s2) and vibration_m_s2 >= 0.0):
        raise ValueError(f"vibration must be a finite amplitude >= 0 m/s^2, got {vibration_m_s2!r}")
    prof = _profile(name)
    if prof is None:
        if vibration_m_s2 > 0.0:
            raise ValueError("vibration needs a sensor profile (mocap|gps|rtk), not ideal")
        return None
    if vibration_m_s2 > 0.0:
        from dataclasses import replace

        prof = replace(prof, vibration=VibrationSpec(vibration_m_s2, 0.05 * vibration_m_s2))
    return prof


def _profile(name: str) -> SensorProfile | None:
    if name == "ideal":
        return None
    if name == "mocap":
        return SensorProfile("mocap", mocap=MocapSpec())
    if name == "gps":
        return SensorProfile("gps", gps=GPS_M8)
    if name == "rtk":
        return SensorProfile("rtk", gps=GPS_RTK)
    raise ValueError(f"unknown sensor profile {name!r} ({'|'.join(PROFILES)})")


class SensorFrames(NamedTuple):
    """One step's wire values: HIL_SENSOR (float32-rounded), HIL_GPS fields (or None), ODOMETRY
    fields (or None). ``gps`` = (time_us, fix, lat_e7, lon_e7, alt_mm, eph_cm, epv_cm, vn, ve, vd
    [cm/s], satellites); ``odom`` = (time_us, x, y, z, (qw, qx, qy, qz))."""

    time_us: int
    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    mag: tuple[float, float, float]
    abs_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float
    fields_updated: int
    gps: tuple | None
    odom: tuple | None
    #: the second IMU's (xacc, yacc, zacc [m/s^2], xgyro, ygyro, zgyro [rad/s]), body FRD, float32,
    #: when it publishes this step
    imu2: tuple | None = None


def _quant(v: float, lsb: float, rng: float) -> float:
    v = round(v / lsb) * lsb
    return rng if v > rng else (-rng if v < -rng else v)


def _i16(v: float) -> int:
    i = int(round(v))
    return 32767 if i > 32767 else (-32768 if i < -32768 else i)


def _rotvec_quat(q, rx: float, ry: float, rz: float):
    """q (body->NED) composed with a small body-frame rotation (rx, ry, rz) [rad]."""
    w, x, y, z = q
    a, b, c = 0.5 * rx, 0.5 * ry, 0.5 * rz
    d = 1.0
    n = (w * d - x * a - y * b - z * c, w * a + x * d + y * c - z * b, w * b - x * c + y * d + z * a,
         w * c + x * b - y * a + z * d)
    s = 1.0 / math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2] + n[3] * n[3])
    return (n[0] * s, n[1] * s, n[2] * s, n[3] * s)


def isa_pressure_hpa(alt_m: float) -> float:
    """ISA troposphere; 0 hPa from 44.3 km up (a diverged flight: no complex numbers)."""
    return 1013.25 * max(0.0, 1.0 - 2.25577e-5 * alt_m) ** 5.25588


def isa_altitude_m(p_hpa: float) -> float:
    return (1.0 - (p_hpa / 1013.25) ** (1.0 / 5.25588)) / 2.25577e-5


class SensorModel:
    """Stepped once per lockstep step (see the module docstring)."""

    def __init__(self, prof: SensorProfile, home: tuple[float, float, float], *, seed: int = 0,
                 rate_hz: int = 400, faults: SensorFaults | None = None) -> None:
        self.profile = prof
        self.faults = faults
        self.frame = LocalFrame(*home)
        self.dt = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self.k = 0
        mk = lambda name: random.Random(f"asmc-sensors/{seed}/{name}")  # noqa: E731
        self._r_imu, self._r_baro, self._r_mag = mk("imu"), mk("baro"), mk("mag")
        self._r_gps, self._r_mocap = mk("gps"), mk("mocap")
        im = prof.imu
        self._gyro_bias = [self._r_imu.gauss(0.0, im.gyro_turn_on_bias_rad_s) for _ in range(3)]
        self._accel_bias = [self._r_imu.gauss(0.0, im.accel_turn_on_bias_m_s2) for _ in range(3)]
        sq = math.sqrt(rate_hz)
        self._g_sig = im.gyro_noise_density_rad_s_rthz * sq  # sigma_d = N / sqrt(dt)
        self._a_sig = im.accel_noise_density_m_s2_rthz * sq
        sdt = math.sqrt(self.dt)
        self._g_walk = im.gyro_bias_walk_rad_s2_rthz * sdt
        self._a_walk = im.accel_bias_walk_m_s3_rthz * sdt
        b = prof.baro
        steps = lambda hz: max(1, int(round(rate_hz / hz)))  # noqa: E731
        lag = lambda s: int(round(s * rate_hz))  # noqa: E731
        self.baro_every = steps(b.rate_hz)
        self.mag_every = steps(prof.mag.rate_hz)
        g = prof.gps
        self.gps_every, self.gps_lag = (steps(g.rate_hz), lag(g.latency_s)) if g is not None else (0, 0)
        mc = prof.mocap
        self.mocap_every, self.mocap_lag = (0, 0)
        if mc is not None:
            self.mocap_every, self.mocap_lag = steps(mc.rate_hz), lag(mc.latency_s)
        self._baro_a = math.exp(-self.dt * self.baro_every / b.drift_tau_s)
        self._baro_drift = self._r_baro.gauss(0.0, b.drift_sigma_hpa)
        m = prof.mag
        dec = m.declination_deg * D2R
        self.mag_ned = (m.horizontal_gauss * math.cos(dec), m.horizontal_gauss * math.sin(dec), m.down_gauss)
        self._last_mag = (0.0, 0.0, 0.0)
        self._last_baro = (0.0, 0.0, 0.0)
        self._init_imu2(seed)
        # rotor angles [rad] (vibration): random start from their own stream (rotors are not in phase)
        rv = random.Random(f"asmc-sensors/{seed}/vibration")
        self._vib_phase = [rv.uniform(0.0, 2.0 * math.pi) for _ in range(4)]
        self._gps_err = [0.0, 0.0, 0.0]
        if g is not None:
            sig = (g.gm_sigma_ne_m, g.gm_sigma_ne_m, g.gm_sigma_d_m)
            self._gps_err = [self._r_gps.gauss(0.0, s) for s in sig]
            self._gps_a = math.exp(-self.dt * self.gps_every / g.gm_tau_s)
        lat = max(self.gps_lag, self.mocap_lag)
        self._hist_n = lat + 1
        self._hist: list = [None] * self._hist_n  # truth (time_us, pos, vel, quat) ring buffer
        self._prev_vq = None  # last step's (velocity, attitude) for the interval means

    def _init_imu2(self, seed: int) -> None:
        """The second IMU: the same specification, its own random stream (so IMU 1 and every
        other sensor draw exactly what they drew without it), turn-on bias and bias walk. It is
        sampled every ``imu2_every`` steps; its bias walks in one draw per sample with the
        variance of that many steps (the same random walk at the sampling instants)."""
        prof, im = self.profile, self.profile.imu
        self.imu2_every = (max(1, int(round(self.rate_hz / prof.imu2_rate_hz)))
                           if prof.imu2_rate_hz > 0.0 else 0)
        self._r_imu2 = random.Random(f"asmc-sensors/{seed}/imu2")
        r = self._r_imu2
        self._gyro2_bias = [r.gauss(0.0, im.gyro_turn_on_bias_rad_s) for _ in range(3)]
        self._accel2_bias = [r.gauss(0.0, im.accel_turn_on_bias_m_s2) for _ in range(3)]
        n = math.sqrt(max(1, self.imu2_every))
        self._g2_walk, self._a2_walk = self._g_walk * n, self._a_walk * n

    def _vibration(self, rotor_rad_s) -> tuple[float, ...]:
        """This step's vibration (accel xyz [m/s^2], gyro xyz [rad/s]) from the rotor speeds
        (:class:`VibrationSpec`); the rotor angles advance by w dt."""
        vs = self.profile.vibration
        ax = ay = az = gx = gy = 0.0
        ph, dt, inv = self._vib_phase, self.dt, 1.0 / (vs.ref_rad_s * vs.ref_rad_s)
        for i in range(4):
            w = rotor_rad_s[i]
            ph[i] = math.fmod(ph[i] + w * dt, 2.0 * math.pi)
            s = w * w * inv
            c, sn = math.cos(ph[i]), _SPIN[i] * math.sin(ph[i])
            ax += s * c
            ay += s * sn
            az += s * 2.0 * sn * c  # sin 2 phi
            gx += s * sn
            gy += s * c
        a, g = vs.accel_m_s2, vs.gyro_rad_s
        return (a * ax, a * ay, a * az, g * gx, g * gy, 0.0)

    def _imu2(self, k: int, rates_body_rad_s, specific_force_body_m_s2):
        """The second IMU's wire values this step (float32), or None when it does not publish."""
        if not self.imu2_every or k % self.imu2_every:
            return None
        im, r, f = self.profile.imu, self._r_imu2, self.faults
        gb, ab = self._gyro2_bias, self._accel2_bias
        fa = f.imu2_accel_bias_m_s2 if f is not None and f.imu2_accel_bias_m_s2 is not None else (0.0,) * 3
        fg = f.imu2_gyro_bias_rad_s if f is not None and f.imu2_gyro_bias_rad_s is not None else (0.0,) * 3
        acc, gyro = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]  # the inputs carry the vibration already
        for i in range(3):
            gb[i] += self._g2_walk * r.gauss(0.0, 1.0)
            ab[i] += self._a2_walk * r.gauss(0.0, 1.0)
            gyro[i] = _quant(rates_body_rad_s[i] + gb[i] + fg[i] + self._g_sig * r.gauss(0.0, 1.0),
                             im.gyro_lsb_rad_s, im.gyro_range_rad_s)
            acc[i] = _quant(specific_force_body_m_s2[i] + ab[i] + fa[i] + self._a_sig * r.gauss(0.0, 1.0),
                            im.accel_lsb_m_s2, im.accel_range_m_s2)
        return f32_round((*acc, *gyro))

    # ------------------------------------------------------------------ one step
    def _interval_means(self, vel_ned_m_s, quat_wxyz, rates_body_rad_s, specific_force_body_m_s2, g_m_s2):
        """(body rates, specific force) as means over the last step: the rotation from the last
        step's attitude to this one's over dt, and R^T (dv/dt - g). The first step: the truth now."""
        from firmware_py.lib.rotation import rotate_ned_to_body

        prev = self._prev_vq
        self._prev_vq = (tuple(vel_ned_m_s), tuple(quat_wxyz))
        if prev is None:
            return rates_body_rad_s, specific_force_body_m_s2
        (v0, q0), q1, inv = prev, quat_wxyz, 1.0 / self.dt
        # body-frame rotation q0^-1 q1 as a rotation vector (exact angle, shortest way)
        w = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]
        x = q0[0] * q1[1] - q0[1] * q1[0] - q0[2] * q1[3] + q0[3] * q1[2]
        y = q0[0] * q1[2] + q0[1] * q1[3] - q0[2] * q1[0] - q0[3] * q1[1]
        z = q0[0] * q1[3] - q0[1] * q1[2] + q0[2] * q1[1] - q0[3] * q1[0]
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        n = math.sqrt(x * x + y * y + z * z)
        s = 2.0 * math.atan2(n, w) / n * inv if n > 1e-12 else 2.0 * inv
        v1 = vel_ned_m_s
        a = ((v1[0] - v0[0]) * inv, (v1[1] - v0[1]) * inv, (v1[2] - v0[2]) * inv - g_m_s2)
        return (s * x, s * y, s * z), rotate_ned_to_body(q1, a)

    def step(self, time_us: int, *, pos_ned_m, vel_ned_m_s, quat_wxyz, rates_body_rad_s,
             specific_force_body_m_s2, g_m_s2: float = G_M_S2, rotor_rad_s=None) -> SensorFrames:
        from firmware_py.lib.rotation import rotate_ned_to_body

        k = self.k
        self.k += 1
        prof = self.profile
        im = prof.imu
        if im.mean_over_interval:
            rates_body_rad_s, specific_force_body_m_s2 = self._interval_means(
                vel_ned_m_s, quat_wxyz, rates_body_rad_s, specific_force_body_m_s2, g_m_s2)
        ri = self._r_imu
        gb, ab = self._gyro_bias, self._accel_bias
        gyro = [0.0, 0.0, 0.0]
        acc = [0.0, 0.0, 0.0]
        if prof.vibration is not None and rotor_rad_s is not None:
            vib = self._vibration(rotor_rad_s)
            rates_body_rad_s = [rates_body_rad_s[i] + vib[3 + i] for i in range(3)]
            specific_force_body_m_s2 = [specific_force_body_m_s2[i] + vib[i] for i in range(3)]
        for i in range(3):
            gb[i] += self._g_walk * ri.gauss(0.0, 1.0)
            ab[i] += self._a_walk * ri.gauss(0.0, 1.0)
            gyro[i] = _quant(rates_body_rad_s[i] + gb[i] + self._g_sig * ri.gauss(0.0, 1.0),
                             im.gyro_lsb_rad_s, im.gyro_range_rad_s)
            acc[i] = _quant(specific_force_body_m_s2[i] + ab[i] + self._a_sig * ri.gauss(0.0, 1.0),
                            im.accel_lsb_m_s2, im.accel_range_m_s2)
        f = self.faults
        if f is not None and f.gyro_bias_step is not None and time_us >= f.gyro_bias_step[0] * 1e6:
            gyro = [_quant(gyro[i] + f.gyro_bias_step[1][i], im.gyro_lsb_rad_s, im.gyro_range_rad_s)
                    for i in range(3)]
        imu2 = self._imu2(k, rates_body_rad_s, specific_force_body_m_s2)
        fields = 0x3F
        # barometer: drift (Gauss-Markov) + white noise, every period_steps
        b = prof.baro
        nb = self._r_baro.gauss(0.0, 1.0)
        alt = self.frame.alt0_m - pos_ned_m[2]
        if k % self.baro_every == 0:
            w = b.drift_sigma_hpa * math.sqrt(1.0 - self._baro_a ** 2)
            self._baro_drift = self._baro_a * self._baro_drift + w * self._r_baro.gauss(0.0, 1.0)
            p = isa_pressure_hpa(alt) + self._baro_drift + b.noise_hpa * nb
            self._last_baro = (p, isa_altitude_m(p), 15.0 - 0.0065 * alt)
            fields |= 0x1A00  # abs_pressure, pressure_alt, temperature
        else:
            self._r_baro.gauss(0.0, 1.0)  # keep the draw count independent of the phase
        # magnetometer: earth field into the body + hard iron + noise
        m = prof.mag
        nm = (self._r_mag.gauss(0.0, 1.0), self._r_mag.gauss(0.0, 1.0), self._r_mag.gauss(0.0, 1.0))
        if k % self.mag_every == 0:
            bx, by, bz = rotate_ned_to_body(quat_wxyz, self.mag_ned)
            h = m.hard_iron_gauss
            self._last_mag = (bx + h[0] + m.noise_gauss * nm[0], by + h[1] + m.noise_gauss * nm[1],
                              bz + h[2] + m.noise_gauss * nm[2])
            fields |= 0x1C0
        # truth history for the delayed sensors
        self._hist[k % self._hist_n] = (time_us, tuple(pos_ned_m), tuple(vel_ned_m_s), tuple(quat_wxyz))
        gps = self._gps(k) if prof.gps is not None else None
        odom = self._mocap(k) if prof.mocap is not None else None
        v = f32_round((*acc, *gyro, *self._last_mag, *self._last_baro))
        return SensorFrames(time_us=time_us, accel=v[0:3], gyro=v[3:6], mag=v[6:9], abs_pressure_hpa=v[9],
                            pressure_alt_m=v[10], temperature_c=v[11], fields_updated=fields, gps=gps,
                            odom=odom, imu2=imu2)

    def _gps(self, k: int):
        g = self.profile.gps
        r = self._r_gps
        n = [r.gauss(0.0, 1.0) for _ in range(9)]
        if k % self.gps_every or k < self.gps_lag:
            return None
        t_us, pos, vel, _ = self._hist[(k - self.gps_lag) % self._hist_n]
        out = self.faults.gps_outage if self.faults is not None else None
        if out is not None and out[0] * 1e6 <= t_us < (out[0] + out[1]) * 1e6:
            return None  # the noise above was drawn: the streams after the outage are unchanged
        a = self._gps_a
        s = math.sqrt(1.0 - a * a)
        sig = (g.gm_sigma_ne_m, g.gm_sigma_ne_m, g.gm_sigma_d_m)
        wn = (g.white_ne_m, g.white_ne_m, g.white_d_m)
        vw = (g.vel_white_ne_m_s, g.vel_white_ne_m_s, g.vel_white_d_m_s)
        e = self._gps_err
        p = [0.0, 0.0, 0.0]
        vv = [0.0, 0.0, 0.0]
        f = self.faults
        gl = f.gps_glitch if f is not None else None
        jump = gl[2] if gl is not None and gl[0] * 1e6 <= t_us < (gl[0] + gl[1]) * 1e6 else (0.0, 0.0, 0.0)
        for i in range(3):
            e[i] = a * e[i] + sig[i] * s * n[i]
            p[i] = pos[i] + e[i] + wn[i] * n[3 + i] + jump[i]
            vv[i] = vel[i] + vw[i] * n[6 + i]
        lat, lon, alt = self.frame.to_global(p[0], p[1], p[2])
        eph = math.hypot(g.gm_sigma_ne_m, g.white_ne_m)
        epv = math.hypot(g.gm_sigma_d_m, g.white_d_m)
        return (t_us, g.fix_type, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
                max(1, int(round(eph * 100.0))), max(1, int(round(epv * 100.0))),
                _i16(vv[0] * 100.0), _i16(vv[1] * 100.0), _i16(vv[2] * 100.0), g.satellites)

    def _mocap(self, k: int):
        mc = self.profile.mocap
        r = self._r_mocap
        n = [r.gauss(0.0, 1.0) for _ in range(6)]
        if k % self.mocap_every or k < self.mocap_lag:
            return None
        t_us, pos, _, q = self._hist[(k - self.mocap_lag) % self._hist_n]
        sp, sa = mc.pos_noise_m, mc.att_noise_rad
        qn = _rotvec_quat(q, sa * n[3], sa * n[4], sa * n[5])
        v = f32_round((pos[0] + sp * n[0], pos[1] + sp * n[1], pos[2] + sp * n[2], *qn))
        return (t_us, v[0], v[1], v[2], v[3:7])


class WhiteInputNoise:
    """The naive experiment of issue 10: plain white noise added to the controllers' inputs (the
    ideal profile's :class:`~firmware_py.topics.SensorSample`): position, velocity, attitude (a
    small random rotation), body rates, specific force; 1-sigma values, seeded. No latency, no
    bias, no estimator -- what the firmware must *not* fly on."""

    ISSUE_SIGMAS = (0.01, 0.02, 0.002, 0.01, 0.1)  # m, m/s, rad, rad/s, m/s^2

    def __init__(self, sigmas=ISSUE_SIGMAS, seed: int = 0) -> None:
        self.s = sigmas
        self.rng = random.Random(f"asmc-white-input-noise/{seed}")

    def __call__(self, sample):
        g = self.rng.gauss
        sp, sv, sa, sr, sf = self.s
        p, v, w = sample.pos_ned_m, sample.vel_ned_m_s, sample.rates_body_rad_s
        f = sample.specific_force_body_m_s2
        q = _rotvec_quat(sample.quat_wxyz, sa * g(0, 1), sa * g(0, 1), sa * g(0, 1))
        return sample._replace(
            pos_ned_m=tuple(x + sp * g(0, 1) for x in p), vel_ned_m_s=tuple(x + sv * g(0, 1) for x in v),
            quat_wxyz=q, rates_body_rad_s=tuple(x + sr * g(0, 1) for x in w),
            specific_force_body_m_s2=tuple(x + sf * g(0, 1) for x in f) if f is not None else None)
