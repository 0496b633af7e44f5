"""Attitude mathematics (one module): unit quaternions (w, x, y, z) rotating body FRD -> NED.

Conventions: Hamilton quaternions, active rotation of a body vector into the earth frame
``v_ned = R(q) v_body``; Euler angles ZYX (yaw, then pitch, then roll) in rad.
Plain floats only (firmware hot path: no allocation beyond the result tuple).
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def quat_to_euler_zyx(q: Quat) -> Vec3:
    """(roll, pitch, yaw) [rad] of a body->NED quaternion; pitch clamped at +-pi/2."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """Body->NED quaternion of ZYX Euler angles [rad]."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def rotate_body_to_ned(q: Quat, v: Vec3) -> Vec3:
    """``R(q) v``: a body-frame vector expressed in NED."""
    w, x, y, z = q
    a, b, c = v
    return (
        (1.0 - 2.0 * (y * y + z * z)) * a + 2.0 * (x * y - w * z) * b + 2.0 * (x * z + w * y) * c,
        2.0 * (x * y + w * z) * a + (1.0 - 2.0 * (x * x + z * z)) * b + 2.0 * (y * z - w * x) * c,
        2.0 * (x * z - w * y) * a + 2.0 * (y * z + w * x) * b + (1.0 - 2.0 * (x * x + y * y)) * c,
    )


def rotate_ned_to_body(q: Quat, v: Vec3) -> Vec3:
    """``R(q)^T v``: an NED vector expressed in the body frame."""
    w, x, y, z = q
    a, b, c = v
    return (
        (1.0 - 2.0 * (y * y + z * z)) * a + 2.0 * (x * y + w * z) * b + 2.0 * (x * z - w * y) * c,
        2.0 * (x * y - w * z) * a + (1.0 - 2.0 * (x * x + z * z)) * b + 2.0 * (y * z + w * x) * c,
        2.0 * (x * z + w * y) * a + 2.0 * (y * z - w * x) * b + (1.0 - 2.0 * (x * x + y * y)) * c,
    )


def quat_normalize(q: Quat) -> Quat:
    """``q`` scaled to unit norm."""
    s = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


def euler_rates_zyx(roll_rad: float, pitch_rad: float, p: float, q: float, r: float) -> Vec3:
    """ZYX Euler-angle rates (roll, pitch, yaw rates [rad/s]) of the body rates (p, q, r) [rad/s]
    at the attitude (roll, pitch): the kinematics of thesis eq. 3.4's inverse. Near pitch +-90 deg
    cos(pitch) is held at +-1e-6 (the yaw rate is then meaningless, not infinite)."""
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    cp = math.cos(pitch_rad)
    if abs(cp) < 1e-6:
        cp = 1e-6 if cp >= 0.0 else -1e-6
    tp = math.sin(pitch_rad) / cp
    qs_rc = q * sr + r * cr
    return (p + qs_rc * tp, q * cr - r * sr, qs_rc / cp)
