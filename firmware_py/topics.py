"""Typed messages between the stages (as PX4's uORB topics): frozen, time-stamped, units in names.

HAL -> SensorSample -> estimator -> VehicleState -> navigator (PositionReference) -> position
control (AttitudeSetpoint) -> attitude control (ControlSignals) -> mixer (SaturationFlags back).

Frames: earth NED (z down), body FRD; Euler angles ZYX (roll, pitch, yaw) in rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class VehicleState:
    """Estimated (in SITL: ideal) vehicle state at ``time_s``."""

    time_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    euler_rad: Vec3
    euler_rate_rad_s: Vec3
    rates_body_rad_s: Vec3 = (0.0, 0.0, 0.0)
    accel_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    rotor_gyro_rad_s: float = 0.0  # Omega = w1 - w2 + w3 - w4 (eq. 3.22)


@dataclass(frozen=True)
class PositionReference:
    """Trajectory sample in NED."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    acc_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the outer loop hands the inner loop."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    thrust_n: float = 0.0


@dataclass(frozen=True)
class ControlSignals:
    """Thesis control inputs: U1 thrust [N], U2..U4 roll/pitch/yaw torque [N m] (FRD)."""

    u1_n: float
    u2_nm: float
    u3_nm: float
    u4_nm: float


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
