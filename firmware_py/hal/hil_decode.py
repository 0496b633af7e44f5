"""Decoding of the PX4 simulator's sensor messages into :class:`~firmware_py.topics.RawSensors`.

One function for both HALs: the SITL HAL (``hal.sitl.HilSensorInput``, raw mode) calls it with
the fields of the decoded HIL_SENSOR / HIL_GPS / ODOMETRY messages, the in-memory HAL
(``hal.memory.MemorySensorInput.put_fields``) with the same values as the plant side put on the
wire (float32-rounded floats, the integers of HIL_GPS), so both hand the estimator the same
floats to the bit.

- HIL_SENSOR ``fields_updated`` (PX4's HIL_SENSOR_UPDATED_* bits): accel 0-2, gyro 3-5, mag 6-8,
  abs_pressure 9, diff_pressure 10, pressure_alt 11, temperature 12. The IMU is read every
  step; mag and barometer only when their bits are set.
- Barometer: altitude AMSL from ``abs_pressure`` [hPa] by the ISA troposphere (the driver's
  job on a real board), not from the simulator's ``pressure_alt``.
- HIL_GPS: lat/lon degE7 and alt mm -> NED about home in the ``LocalFrame`` tangent plane, vn/ve/vd
  cm/s -> m/s, eph/epv cm -> m (PX4 simulator convention: accuracy, not HDOP).
- ODOMETRY: position (frame MAV_FRAME_LOCAL_NED about home) and quaternion; velocity ignored
  (a motion-capture system measures pose).
"""

from __future__ import annotations

from firmware_py.lib.geo import LocalFrame
from firmware_py.topics import GpsSample, MocapSample, RawSensors

FIELDS_MAG = 0x1C0
FIELDS_BARO = 0x200
FIELDS_IMU = 0x3F
_ISA_P0_HPA = 1013.25
_ISA_EXP_INV = 1.0 / 5.25588
_ISA_K = 2.25577e-5


def baro_alt_from_pressure(abs_pressure_hpa: float) -> float:
    """Pressure altitude [m AMSL] of a static pressure [hPa] (ISA troposphere)."""
    if not abs_pressure_hpa > 0.0:
        return float("nan")
    return (1.0 - (abs_pressure_hpa / _ISA_P0_HPA) ** _ISA_EXP_INV) / _ISA_K


def decode_gps(fields: tuple, frame: LocalFrame) -> GpsSample:
    """``fields`` = (time_us, fix_type, lat_e7, lon_e7, alt_mm, eph_cm, epv_cm, vn, ve, vd [cm/s],
    satellites) -> :class:`GpsSample` in the NED frame about home."""
    t, fix, lat, lon, alt, eph, epv, vn, ve, vd, sats = fields
    pos = frame.to_ned(lat * 1e-7, lon * 1e-7, alt * 1e-3)
    return GpsSample(time_us=int(t), pos_ned_m=pos, vel_ned_m_s=(vn * 0.01, ve * 0.01, vd * 0.01),
                     eph_m=eph * 0.01, epv_m=epv * 0.01, fix_type=int(fix), satellites=int(sats))


def decode_odometry(fields: tuple) -> MocapSample:
    """``fields`` = (time_us, x, y, z, (qw, qx, qy, qz)) -> :class:`MocapSample`."""
    t, x, y, z, q = fields
    return MocapSample(time_us=int(t), pos_ned_m=(x, y, z), quat_wxyz=(q[0], q[1], q[2], q[3]))


def raw_from_fields(time_us: int, accel, gyro, mag, abs_pressure_hpa: float, fields_updated: int,
                    gps: GpsSample | None, mocap: MocapSample | None, imu2=None) -> RawSensors:
    """One step's :class:`RawSensors` from HIL_SENSOR's fields and the GPS / vision samples that
    arrived since the previous step; ``imu2`` = the second IMU's HIL_SENSOR (``id`` 1) fields
    (xacc, yacc, zacc, xgyro, ygyro, zgyro) when one arrived, else None."""
    fu = int(fields_updated)
    return RawSensors(
        time_us=int(time_us), gyro_rad_s=(gyro[0], gyro[1], gyro[2]),
        accel_m_s2=(accel[0], accel[1], accel[2]),
        mag_gauss=(mag[0], mag[1], mag[2]) if fu & FIELDS_MAG == FIELDS_MAG else None,
        baro_alt_m=baro_alt_from_pressure(abs_pressure_hpa) if fu & FIELDS_BARO else None,
        gps=gps, mocap=mocap,
        imu2=None if imu2 is None else ((imu2[0], imu2[1], imu2[2]), (imu2[3], imu2[4], imu2[5])))
