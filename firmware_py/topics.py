"""Typed messages between the stages (as PX4's uORB topics): frozen, time-stamped, units in names.

HAL -> SensorSample -> estimator -> VehicleState -> navigator (PositionReference) -> position
control (AttitudeSetpoint) -> attitude control (ControlSignals) -> mixer (SaturationFlags back).

Frames: earth NED (z down), body FRD; Euler angles ZYX (roll, pitch, yaw) in rad.

Speed: the four messages made on every lockstep step (VehicleState, PositionReference,
AttitudeSetpoint, ControlSignals) keep every property of a frozen dataclass (fields, equality,
hash, repr, ``dataclasses.replace``, assignment raises) but have a hand-written ``__init__`` that
fills the instance dict in one call: the generated frozen ``__init__`` calls
``object.__setattr__`` once per field, about twice the cost. ``tests/firmware_py/test_topics.py``
checks that each signature matches its fields and defaults.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

Vec3 = tuple[float, float, float]


_Z3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, init=False)
class VehicleState:
    """Estimated (in SITL: ideal) vehicle state at ``time_s``."""

    time_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    euler_rad: Vec3
    euler_rate_rad_s: Vec3
    rates_body_rad_s: Vec3 = _Z3
    accel_ned_m_s2: Vec3 = _Z3
    rotor_gyro_rad_s: float = 0.0  # Omega = w1 - w2 + w3 - w4 (eq. 3.22)

    def __init__(self, time_s: float, pos_ned_m: Vec3, vel_ned_m_s: Vec3, euler_rad: Vec3,
                 euler_rate_rad_s: Vec3, rates_body_rad_s: Vec3 = _Z3, accel_ned_m_s2: Vec3 = _Z3,
                 rotor_gyro_rad_s: float = 0.0) -> None:
        self.__dict__.update(time_s=time_s, pos_ned_m=pos_ned_m, vel_ned_m_s=vel_ned_m_s, euler_rad=euler_rad,
                             euler_rate_rad_s=euler_rate_rad_s, rates_body_rad_s=rates_body_rad_s,
                             accel_ned_m_s2=accel_ned_m_s2, rotor_gyro_rad_s=rotor_gyro_rad_s)


@dataclass(frozen=True, init=False)
class PositionReference:
    """Trajectory sample in NED. ``xy_free``: the horizontal position is not held (ALT_HOLD: the
    vehicle's measured position is passed); a controller that feeds back its own horizontal
    position estimate takes that estimate as the reference, so the horizontal position error is
    zero there too."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 = _Z3
    acc_ned_m_s2: Vec3 = _Z3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    xy_free: bool = False

    def __init__(self, pos_ned_m: Vec3, vel_ned_m_s: Vec3 = _Z3, acc_ned_m_s2: Vec3 = _Z3,
                 yaw_rad: float = 0.0, yaw_rate_rad_s: float = 0.0, xy_free: bool = False) -> None:
        self.__dict__.update(pos_ned_m=pos_ned_m, vel_ned_m_s=vel_ned_m_s, acc_ned_m_s2=acc_ned_m_s2,
                             yaw_rad=yaw_rad, yaw_rate_rad_s=yaw_rate_rad_s, xy_free=xy_free)


@dataclass(frozen=True, init=False)
class AttitudeSetpoint:
    """What the outer loop hands the inner loop."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    thrust_n: float = 0.0

    def __init__(self, roll_rad: float, pitch_rad: float, yaw_rad: float, roll_rate_rad_s: float = 0.0,
                 pitch_rate_rad_s: float = 0.0, yaw_rate_rad_s: float = 0.0, thrust_n: float = 0.0) -> None:
        self.__dict__.update(roll_rad=roll_rad, pitch_rad=pitch_rad, yaw_rad=yaw_rad,
                             roll_rate_rad_s=roll_rate_rad_s, pitch_rate_rad_s=pitch_rate_rad_s,
                             yaw_rate_rad_s=yaw_rate_rad_s, thrust_n=thrust_n)


@dataclass(frozen=True, init=False)
class ControlSignals:
    """Thesis control inputs: U1 thrust [N], U2..U4 roll/pitch/yaw torque [N m] (FRD)."""

    u1_n: float
    u2_nm: float
    u3_nm: float
    u4_nm: float

    def __init__(self, u1_n: float, u2_nm: float, u3_nm: float, u4_nm: float) -> None:
        self.__dict__.update(u1_n=u1_n, u2_nm=u2_nm, u3_nm=u3_nm, u4_nm=u4_nm)


@dataclass(frozen=True)
class SaturationFlags:
    """Mixer limits hit in the last step; controllers freeze adaptation on them."""

    thrust_upper: bool = False
    thrust_lower: bool = False
    roll_pitch: bool = False
    yaw: bool = False

    @property
    def any(self) -> bool:
        return self.thrust_upper or self.thrust_lower or self.roll_pitch or self.yaw


NO_SATURATION = SaturationFlags()


class SensorSample(NamedTuple):
    """One lockstep step's sensor values, SI units, as they cross the HAL (float32 on the wire).

    quat_wxyz: attitude body FRD -> NED; rates_body_rad_s: gyro; specific_force_body_m_s2:
    accelerometer (body FRD, includes -g); pos_ned_m / vel_ned_m_s: position and velocity about
    home (NED, z down).
    """

    time_us: int
    quat_wxyz: tuple[float, float, float, float]
    rates_body_rad_s: tuple[float, float, float]
    specific_force_body_m_s2: tuple[float, float, float] | None
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]


class GpsSample(NamedTuple):
    """One GPS fix as the firmware decodes HIL_GPS: NED about home [m] (``LocalFrame`` of the
    degE7/mm integers), velocity NED [m/s] (cm/s on the wire), accuracies [m] (eph/epv in cm, the
    PX4 simulator convention), fix type (3 = 3D, 5/6 = RTK float/fixed), satellites. ``time_us``
    is the time of validity (the sample instant, before the receiver's latency)."""

    time_us: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int


class MocapSample(NamedTuple):
    """One external-vision pose (ODOMETRY): position NED about home [m], attitude body FRD -> NED.
    ``time_us`` is the capture instant (the message's time_usec)."""

    time_us: int
    pos_ned_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]


class RawSensors(NamedTuple):
    """What a real board's drivers publish in one lockstep step (the non-ideal sensor profiles):
    the estimator's only input then. Decoded from HIL_SENSOR (``fields_updated`` decides what is
    new), HIL_GPS and ODOMETRY -- never from the truth messages -- by ``firmware_py.hal``.

    gyro_rad_s / accel_m_s2: body FRD (accel = specific force); mag_gauss: body FRD, None when
    not updated this step; baro_alt_m: pressure altitude AMSL [m] from abs_pressure (ISA), None
    when not updated; gps / mocap: a measurement that arrived this step, else None. imu2: the
    second IMU's (accel_m_s2, gyro_rad_s), body FRD, when it published this step (HIL_SENSOR with
    ``id`` 1, at a lower rate), else None: only the IMU-consistency monitor reads it."""

    time_us: int
    gyro_rad_s: tuple[float, float, float]
    accel_m_s2: tuple[float, float, float]
    mag_gauss: tuple[float, float, float] | None
    baro_alt_m: float | None
    gps: GpsSample | None
    mocap: MocapSample | None
    imu2: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
