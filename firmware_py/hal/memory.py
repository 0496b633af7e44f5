"""In-memory HAL: what the in-process simulator (``sitl.sim``) and the tests plug into the
FlightStack instead of sockets. Values cross it rounded to float32 exactly as the HIL messages
carry them, so a flight in-process and a flight over UDP are the same flight.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from typing import Any

from firmware_py.hal.hil_decode import decode_gps, decode_odometry, raw_from_fields
from firmware_py.hal.sitl import HalError
from firmware_py.lib.geo import LocalFrame
from firmware_py.topics import RawSensors, SensorSample


class MemorySensorInput:
    """In-memory HAL: the in-process simulator (``sitl.sim``) hands each step's
    :class:`SensorSample` over directly, already rounded as the wire would round it."""

    def __init__(self, home: tuple[float, float, float] | None = None) -> None:
        self.home = home
        self._sample: SensorSample | RawSensors | None = None
        self.samples = 0
        self._frame: LocalFrame | None = None
        self._frame_home: tuple[float, float, float] | None = None

    def put(self, sample: SensorSample | RawSensors) -> int:
        self._sample = sample
        self.samples += 1
        return sample.time_us

    def put_fields(self, time_us: int, accel, gyro, mag, abs_pressure_hpa: float, fields_updated: int,
                   gps_fields: tuple | None, odom_fields: tuple | None,
                   imu2_fields: tuple | None = None) -> int:
        """Raw mode (the non-ideal sensor profiles): the values the plant side puts in HIL_SENSOR,
        HIL_GPS, ODOMETRY and the second IMU's HIL_SENSOR (floats already float32-rounded, GPS as
        its integers), decoded by the same function as the SITL HAL's (``hal.hil_decode``) into
        :class:`RawSensors`."""
        if gps_fields is not None and self.home is None and gps_fields[1] >= 3:
            self.home = (gps_fields[2] * 1e-7, gps_fields[3] * 1e-7, gps_fields[4] * 1e-3)
        if self.home is not None and (self._frame is None or self._frame_home != self.home):
            self._frame, self._frame_home = LocalFrame(*self.home), self.home
        gps = None
        if gps_fields is not None and self._frame is not None:
            gps = decode_gps(gps_fields, self._frame)
        mocap = decode_odometry(odom_fields) if odom_fields is not None else None
        return self.put(raw_from_fields(time_us, accel, gyro, mag, abs_pressure_hpa, fields_updated, gps,
                                        mocap, imu2_fields))

    def sample(self) -> SensorSample | RawSensors | None:
        return self._sample


_F32: dict[int, struct.Struct] = {}


def f32_round(values: Sequence[float]) -> tuple[float, ...]:
    """``values`` rounded to IEEE float32, as a MAVLink float field carries them."""
    n = len(values)
    s = _F32.get(n)
    if s is None:
        s = _F32[n] = struct.Struct(f"<{n}f")  # compiled once per length (the hot path)
    return s.unpack(s.pack(*values))


_F32X4 = struct.Struct("<4f")


class MemoryMotorOutput:
    """In-memory HAL motor output: the same scaling and float32 rounding as
    :class:`HilMotorOutput` (``controls``, what the plant receives), no socket."""

    def __init__(self, omega_max_rad_s: float) -> None:
        if not omega_max_rad_s > 0.0:
            raise HalError(f"motor output: omega_max_rad_s must be > 0, got {omega_max_rad_s!r}")
        self.omega_max_rad_s = float(omega_max_rad_s)
        self._inv = 1.0 / self.omega_max_rad_s
        self.controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.armed = False
        self.last_time_us: int | None = None
        self.last_omega_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def write(self, time_us: int, omega_rad_s: Sequence[float], armed: bool) -> None:
        # scale_controls (omega / MOT_OMEGA_MAX clipped to [0, 1], NaN -> 0), unrolled: every step
        inv = self._inv
        c0, c1, c2, c3 = (omega_rad_s[0] * inv, omega_rad_s[1] * inv, omega_rad_s[2] * inv,
                          omega_rad_s[3] * inv)
        c0 = 0.0 if not c0 > 0.0 else (1.0 if c0 > 1.0 else c0)
        c1 = 0.0 if not c1 > 0.0 else (1.0 if c1 > 1.0 else c1)
        c2 = 0.0 if not c2 > 0.0 else (1.0 if c2 > 1.0 else c2)
        c3 = 0.0 if not c3 > 0.0 else (1.0 if c3 > 1.0 else c3)
        om = self.omega_max_rad_s
        self.last_omega_rad_s = (c0 * om, c1 * om, c2 * om, c3 * om)
        self.controls = _F32X4.unpack(_F32X4.pack(c0, c1, c2, c3))  # f32_round, compiled once
        self.armed = bool(armed)
        self.last_time_us = time_us

    def resend(self) -> None:
        pass


class MemoryLink:
    """Test double: a link whose 'wire' is two in-memory byte queues with real MAVLink framing.

    ``MemoryLink.pair(mav_factory_a, mav_factory_b)`` gives two connected ends.
    """

    def __init__(self, mav: Any, link_id: int = 0) -> None:
        self.mav = mav
        self.mav.robust_parsing = True
        self.link_id = link_id
        self.inbox: list[bytes] = []
        self.peer: MemoryLink | None = None
        self.tx_encode_errors = 0

    @classmethod
    def pair(cls, make_mav_a: Callable[[], Any],
             make_mav_b: Callable[[], Any]) -> tuple[MemoryLink, MemoryLink]:
        a, b = cls(make_mav_a()), cls(make_mav_b())
        a.peer, b.peer = b, a
        return a, b

    def send(self, msg: Any) -> None:
        """Framed into the peer's inbox; a message whose fields cannot be encoded is dropped and
        counted in ``tx_encode_errors`` (as :class:`firmware_py.hal.sitl.MavLink` does)."""
        if self.peer is not None:
            try:
                buf = msg.pack(self.mav)
            except struct.error:
                self.tx_encode_errors += 1
                return
            self.peer.inbox.append(buf)

    def recv_pending(self, max_n: int = 200) -> list[Any]:
        out: list[Any] = []
        while self.inbox and len(out) < max_n:
            out.extend(self.mav.parse_buffer(self.inbox.pop(0)) or [])
        return out

    def close(self) -> None:
        self.inbox.clear()
