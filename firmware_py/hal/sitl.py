"""Hardware abstraction layer: clock, sensor/state input, motor output, MAVLink links.

The vehicle code (``firmware_py.modules.vehicle``) never touches a socket or a clock: the firmware main
loop (``firmware_py.__main__``) builds these HAL objects and hands their values to it. Two sets
of implementations exist: the SITL one (UDP HIL link to the plant process, pymavlink GCS links)
and test doubles (:class:`ManualClock`, :class:`RecordingMotorOutput`, :class:`MemoryLink`).

Clocks: which timer uses which
------------------------------
- :class:`SimClock` -- the firmware's time. In SITL it is set from the plant's ``time_usec`` in
  lockstep (PX4's SimulatorMavlink does the same with HIL_SENSOR). Control, the mission, the
  scheduler and the flight failsafes read only this clock, so a flight is identical at any
  speedup. It never goes backwards: an older ``time_usec`` is rejected (counted in
  ``backwards``).
- Wall clock (``time.monotonic``) -- only for what talks to the outside world in real time:
  retry timers of the mission/parameter protocols (a ground station retries on its wall clock;
  a sim-time timer would fire 20x too early at 20x speedup and never while the plant is
  frozen), the sensor-timeout failsafe (when the plant dies its time freezes, so only the wall
  clock can notice), and heartbeats while no sensor data arrives.
- ``time.perf_counter`` -- only to *measure* task run times (scheduler statistics).

Sensor input (PX4 simulator interface, ideal-state mode)
--------------------------------------------------------
:class:`HilSensorInput` keeps the latest HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION and
LOCAL_POSITION_NED. A lockstep step is triggered by HIL_STATE_QUATERNION (the plant sends it
last in each step's datagram). :meth:`HilSensorInput.vehicle_state` builds the controllers'
:class:`VehicleState`:

- position/velocity NED from LOCAL_POSITION_NED (float metres, m/s) when it belongs to the
  same step (``time_boot_ms == time_usec // 1000``); HIL_STATE_QUATERNION quantises them
  (lat/lon degE7 ~ 1 cm, alt mm, vel cm/s), which would show up as noise in the sliding
  surfaces. Without it (another simulator), they come from HIL_STATE_QUATERNION's lat/lon/alt
  relative to home (``firmware_py.lib.geo.LocalFrame``, the tangent plane the plant uses too) and
  its velocity.
- attitude: ZYX Euler angles from the quaternion; Euler-angle rates from the body rates.
- acceleration NED: HIL_SENSOR's specific force (body FRD) rotated to NED plus gravity
  (``G_M_S2`` = 9.8, the plant's value).
- rotor gyro sum ``w1 - w2 + w3 - w4`` from the last *commanded* rotor speeds (the firmware has
  no rotor speed sensor).

Sensor input, raw mode (``HilSensorInput(raw=True)``: every sensor profile but ideal)
-------------------------------------------------------------------------------------
The firmware flies on what a real board sees: HIL_SENSOR triggers the step (lockstep on its
``time_usec``, as PX4's SimulatorMavlink), HIL_GPS and ODOMETRY that arrived since the previous
step ride along, and the sample is a :class:`~firmware_py.topics.RawSensors` built by
``firmware_py.hal.hil_decode`` (the function the in-memory HAL uses too). HIL_STATE_QUATERNION and
LOCAL_POSITION_NED are ignored (counted in ``truth_ignored``); the estimator
(``firmware_py.modules.estimator.FusionEstimator``) turns the raw sample into the state.

Motor output scaling (HIL_ACTUATOR_CONTROLS)
--------------------------------------------
``controls[i] = omega_i / MOT_OMEGA_MAX`` for rotors i = 0..3 (thesis rotors 1..4), clipped to
[0, 1]: linear in rotor SPEED, PX4's "motors 0..1" convention; ``controls[4..15] = 0``.
``mode`` = MAV_MODE_FLAG_SAFETY_ARMED | CUSTOM_MODE_ENABLED when armed (0 disarmed), ``flags`` = 1
(HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP). The plant multiplies by its own rotor speed limit
(``--motor-omega-max``, default 1000 rad/s = MOT_OMEGA_MAX's default); keep the two equal.
"""

from __future__ import annotations

import os
import select
import socket
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from firmware_py.hal.hil_decode import decode_gps, decode_odometry, raw_from_fields
from firmware_py.lib.geo import LocalFrame
from firmware_py.topics import GpsSample, MocapSample, RawSensors, SensorSample
from mavlink_defs import dialect as _d

_ID_HIL_STATE_QUATERNION = _d.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
_ID_HIL_SENSOR = _d.MAVLINK_MSG_ID_HIL_SENSOR
_ID_LOCAL_POSITION_NED = _d.MAVLINK_MSG_ID_LOCAL_POSITION_NED
_ID_HIL_GPS = _d.MAVLINK_MSG_ID_HIL_GPS
_ID_ODOMETRY = _d.MAVLINK_MSG_ID_ODOMETRY
HIL_ACTUATOR_FLAG_LOCKSTEP = _d.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
_MAV_MODE_FLAG_SAFETY_ARMED = _d.MAV_MODE_FLAG_SAFETY_ARMED
_MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = _d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class HalError(ValueError):
    """A HAL device cannot be opened or is misconfigured; the message names it."""


# ------------------------------------------------------------------------------------ clocks
class SimClock:
    """Firmware clock set from the plant's time_usec; monotonic (older times are rejected)."""

    def __init__(self) -> None:
        self.now_us = 0
        self.valid = False
        self.backwards = 0

    def set_time_us(self, time_us: int) -> bool:
        """Advance to ``time_us``; False (and ``backwards`` += 1) if it is older than now."""
        if self.valid and time_us < self.now_us:
            self.backwards += 1
            return False
        self.now_us = int(time_us)
        self.valid = True
        return True

    @property
    def now_s(self) -> float:
        return self.now_us * 1e-6


def wall_s() -> float:
    """Wall-clock seconds for protocol timers and the sensor timeout (see module docstring)."""
    return time.monotonic()


# ------------------------------------------------------------------------------------ sensors
@dataclass(frozen=True)
class GpsFix:
    """Latest HIL_GPS, in SI units."""

    time_us: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_m_s: tuple[float, float, float]
    fix_type: int
    satellites: int


class HilSensorInput:
    """Latest HIL input of the plant -> :class:`VehicleState` (see module docstring)."""

    def __init__(self, home: tuple[float, float, float] | None = None, *, raw: bool = False) -> None:
        self.home = home
        self._frame: LocalFrame | None = LocalFrame(*home) if home is not None else None
        self.sensor = None  # last HIL_SENSOR message
        self.state_q = None  # last HIL_STATE_QUATERNION
        self.local = None  # last LOCAL_POSITION_NED
        self.gps: GpsFix | None = None
        self.step_time_us: int | None = None
        self.samples = 0
        # raw mode (sensor profiles other than ideal): HIL_SENSOR triggers the step and the sample
        # is RawSensors; the truth messages are ignored (counted in truth_ignored)
        self.raw = raw
        self._raw: RawSensors | None = None
        self._pending_gps: GpsSample | None = None
        self._pending_mocap: MocapSample | None = None
        self._pending_imu2: tuple | None = None  # the second IMU's HIL_SENSOR (id 1) fields
        self.truth_ignored = 0

    def _update_raw(self, msg: Any, mid: int) -> int | None:
        if mid == _ID_HIL_SENSOR:
            if msg.id:  # a further sensor (PX4's multi-instance HIL_SENSOR id): not the step trigger
                if msg.id == 1 and msg.fields_updated & 0x3F == 0x3F:  # a second IMU (accel + gyro)
                    self._pending_imu2 = (msg.xacc, msg.yacc, msg.zacc, msg.xgyro, msg.ygyro, msg.zgyro)
                return None
            self.sensor = msg
            self._raw = raw_from_fields(msg.time_usec, (msg.xacc, msg.yacc, msg.zacc),
                                        (msg.xgyro, msg.ygyro, msg.zgyro), (msg.xmag, msg.ymag, msg.zmag),
                                        msg.abs_pressure, msg.fields_updated, self._pending_gps,
                                        self._pending_mocap, self._pending_imu2)
            self._pending_gps = self._pending_mocap = self._pending_imu2 = None
            self.step_time_us = msg.time_usec
            self.samples += 1
            return msg.time_usec
        if mid == _ID_HIL_GPS:
            if self._frame is None and msg.fix_type >= 3:
                self.home = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
                self._frame = LocalFrame(*self.home)
            if self._frame is not None:
                self._pending_gps = decode_gps((msg.time_usec, msg.fix_type, msg.lat, msg.lon, msg.alt,
                                                msg.eph, msg.epv, msg.vn, msg.ve, msg.vd,
                                                msg.satellites_visible), self._frame)
        elif mid == _ID_ODOMETRY:
            self._pending_mocap = decode_odometry((msg.time_usec, msg.x, msg.y, msg.z, msg.q))
        elif mid in (_ID_HIL_STATE_QUATERNION, _ID_LOCAL_POSITION_NED):
            self.truth_ignored += 1
        return None

    def update(self, msg: Any) -> int | None:
        """Take one decoded message; returns the step's time_usec when it triggers a step."""
        mid = msg._header.msgId  # not msg.id: HIL_SENSOR and HIL_GPS have a field named id
        if self.raw:
            return self._update_raw(msg, mid)
        if mid == _ID_HIL_STATE_QUATERNION:  # the step trigger
            self.state_q = msg
            self.step_time_us = msg.time_usec
            self.samples += 1
            return msg.time_usec
        if mid == _ID_HIL_SENSOR:
            if not msg.id:  # the first instance only (a second IMU's sample is not this step's)
                self.sensor = msg
        elif mid == _ID_LOCAL_POSITION_NED:
            self.local = msg
        elif mid == _ID_HIL_GPS:
            self.gps = GpsFix(time_us=msg.time_usec, lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7,
                              alt_m=msg.alt * 1e-3,
                              vel_ned_m_s=(msg.vn * 0.01, msg.ve * 0.01, msg.vd * 0.01),
                              fix_type=msg.fix_type, satellites=msg.satellites_visible)
            if self.home is None and msg.fix_type >= 3:
                self.home = (self.gps.lat_deg, self.gps.lon_deg, self.gps.alt_m)
                self._frame = LocalFrame(*self.home)
        return None

    def sample(self) -> SensorSample | RawSensors | None:
        """The last step's :class:`SensorSample` (raw mode: :class:`RawSensors`), or None before
        the first trigger."""
        if self.raw:
            return self._raw
        sq = self.state_q
        if sq is None:
            return None
        lp = self.local
        if lp is not None and lp.time_boot_ms == sq.time_usec // 1000:
            pos = (lp.x, lp.y, lp.z)
            vel = (lp.vx, lp.vy, lp.vz)
        else:
            if self._frame is None:
                self.home = (sq.lat * 1e-7, sq.lon * 1e-7, sq.alt * 1e-3)
                self._frame = LocalFrame(*self.home)
            pos = self._frame.to_ned(sq.lat * 1e-7, sq.lon * 1e-7, sq.alt * 1e-3)
            vel = (sq.vx * 0.01, sq.vy * 0.01, sq.vz * 0.01)
        sn = self.sensor
        w, x, y, z = sq.attitude_quaternion
        # SensorSample(time_us, quat_wxyz, rates_body_rad_s, specific_force_body_m_s2, pos_ned_m,
        # vel_ned_m_s), positional (once per lockstep step)
        return _tuple_new(SensorSample, (sq.time_usec, (w, x, y, z),
                                         (sq.rollspeed, sq.pitchspeed, sq.yawspeed),
                                         (sn.xacc, sn.yacc, sn.zacc) if sn is not None else None, pos, vel))


_tuple_new = tuple.__new__  # a NamedTuple built without its Python-level __new__ (every step)


# ------------------------------------------------------------------------------------ HIL link
def scale_controls(omega_rad_s: Sequence[float], inv_omega_max: float, out: list[float]) -> list[float]:
    """Rotor speeds [rad/s] -> actuator controls ``out[0..3] = omega_i / MOT_OMEGA_MAX`` clipped to
    [0, 1] (NaN -> 0); the scaling of HIL_ACTUATOR_CONTROLS (module docstring)."""
    v0, v1, v2, v3 = (omega_rad_s[0] * inv_omega_max, omega_rad_s[1] * inv_omega_max,
                      omega_rad_s[2] * inv_omega_max, omega_rad_s[3] * inv_omega_max)
    out[0] = 0.0 if not v0 > 0.0 else (1.0 if v0 > 1.0 else v0)  # not > 0: also NaN
    out[1] = 0.0 if not v1 > 0.0 else (1.0 if v1 > 1.0 else v1)
    out[2] = 0.0 if not v2 > 0.0 else (1.0 if v2 > 1.0 else v2)
    out[3] = 0.0 if not v3 > 0.0 else (1.0 if v3 > 1.0 else v3)
    return out


def parse_port(device: str, port_s: str) -> int:
    """The port number of a HIL device string, or a one-line HalError."""
    try:
        port = int(port_s)
    except ValueError:
        raise HalError(f"HIL link {device!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise HalError(f"HIL link {device!r}: port {port} out of range")
    return port


def parse_udp_endpoint(device: str) -> tuple[str, str, int]:
    """``udp:H:P`` / ``udpin:H:P`` (listen) or ``udpout:H:P`` (send to) -> (mode, host, port)."""
    kind, sep, rest = device.partition(":")
    host, sep2, port_s = rest.rpartition(":")
    if not sep or not sep2 or kind not in ("udp", "udpin", "udpout"):
        raise HalError(f"HIL link {device!r}: expected udp:HOST:PORT, udpin:HOST:PORT or udpout:HOST:PORT")
    return ("out" if kind == "udpout" else "in"), host or "127.0.0.1", parse_port(device, port_s)


class UdpHilLink:
    """Lean UDP MAVLink endpoint for the lockstep hot path (no mavutil bookkeeping).

    ``udp:``/``udpin:`` binds HOST:PORT and answers the address the last datagram came from
    (the firmware side); ``udpout:`` sends to HOST:PORT from an ephemeral port (the plant side).
    Frames are real MAVLink 2 (pymavlink encoder/parser of our dialect); one ``send`` is one
    datagram, which may hold several frames (the plant sends a whole step at once).

    ``spin_s`` (or the environment variable ``ASMC_HIL_SPIN_US``, read by both processes): busy-
    poll that long for the next datagram before sleeping in ``select``. On this 2-core VM the
    wake-up of a process sleeping in ``select`` costs ~150 us per hop, which dominates the
    lockstep round trip: spinning 2000 us takes the raw echo from ~7.5x to ~28x and the full
    stack from ~5x to ~12x real time, at the price of two busy cores. Default 0 (sleep).
    """

    def __init__(self, device: str, *, mav: Any, rcvbuf: int = 1 << 20, spin_s: float = 0.0) -> None:
        mode, host, port = parse_udp_endpoint(device)
        if not spin_s:
            spin_s = float(os.environ.get("ASMC_HIL_SPIN_US", "0") or 0.0) * 1e-6
        self.spin_s = float(spin_s)
        self.device = device
        self.mav = mav  # encoder + parser (pymavlink MAVLink object of our dialect)
        self.mav.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        except OSError:
            pass
        self.peer: tuple[str, int] | None = None
        self._listen = mode == "in"
        try:
            if mode == "in":
                self.sock.bind((host, port))
            else:
                self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
                self.peer = (host, port)
        except OSError as e:
            self.sock.close()
            raise HalError(f"HIL link {device!r}: cannot open: {e.strerror or e}") from None
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]

    def fileno(self) -> int:
        return self.sock.fileno()

    def _poll_spin(self, spin_s: float) -> bool:
        """Busy-wait up to ``spin_s`` for a datagram (True if one is ready)."""
        end = time.perf_counter() + spin_s
        sel = select.select
        sock = (self.sock,)
        while time.perf_counter() < end:
            r, _, _ = sel(sock, (), (), 0.0)
            if r:
                return True
        return False

    def recv(self, timeout_s: float) -> list[Any]:
        """Decoded messages of every pending datagram; waits up to ``timeout_s`` for the first."""
        sock = self.sock
        out: list[Any] = []
        try:
            data, addr = sock.recvfrom(65535)
        except BlockingIOError:
            if timeout_s <= 0.0:
                return out
            if self.spin_s > 0.0 and self._poll_spin(min(self.spin_s, timeout_s)):
                timeout_s = 0.0
            r, _, _ = select.select((sock,), (), (), timeout_s)
            if not r:
                return out
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError):
                return out
        except ConnectionRefusedError:
            return out
        parse = self.mav.parse_buffer
        while True:
            if self._listen:
                self.peer = addr
            msgs = parse(data)
            if msgs:
                out.extend(msgs)
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError):
                return out

    def send_bytes(self, buf: bytes) -> None:
        if self.peer is None:
            return
        try:
            self.sock.sendto(buf, self.peer)
        except (BlockingIOError, ConnectionRefusedError):
            pass

    def close(self) -> None:
        self.sock.close()


# ------------------------------------------------------------------------------------ motors
class HilMotorOutput:
    """Rotor speed commands -> HIL_ACTUATOR_CONTROLS (scaling in the module docstring)."""

    def __init__(self, link: UdpHilLink, omega_max_rad_s: float) -> None:
        if not omega_max_rad_s > 0.0:
            raise HalError(f"motor output: omega_max_rad_s must be > 0, got {omega_max_rad_s!r}")
        self.link = link
        self.omega_max_rad_s = float(omega_max_rad_s)
        self._inv = 1.0 / self.omega_max_rad_s
        self._controls = [0.0] * 16
        from mavlink_defs import load_dialect

        self._msg_cls = load_dialect().MAVLink_hil_actuator_controls_message
        self.last_packet = b""
        self.last_time_us: int | None = None
        self.last_omega_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def write(self, time_us: int, omega_rad_s: Sequence[float], armed: bool) -> None:
        """Send the four rotor speed commands [rad/s] for the step ``time_us``."""
        c = self._controls
        scale_controls(omega_rad_s, self._inv, c)
        mode = (_MAV_MODE_FLAG_SAFETY_ARMED | _MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) if armed else 0
        buf = self._msg_cls(time_us, c, mode, HIL_ACTUATOR_FLAG_LOCKSTEP).pack(self.link.mav)
        self.last_packet = buf
        self.last_time_us = time_us
        self.last_omega_rad_s = (c[0] * self.omega_max_rad_s, c[1] * self.omega_max_rad_s,
                                 c[2] * self.omega_max_rad_s, c[3] * self.omega_max_rad_s)
        self.link.send_bytes(buf)

    def resend(self) -> None:
        """Repeat the last packet (the plant re-sent a step we already answered)."""
        if self.last_packet:
            self.link.send_bytes(self.last_packet)


# ------------------------------------------------------------------------------------ GCS links
class MavLink:
    """A ground-station link: any pymavlink connection string (``udpout:H:P``, ``udpin:H:P``,
    ``tcp:H:P``, a serial device such as ``/dev/pts/3`` with ``baud``), MAVLink 2, our dialect.

    ``udpout`` sends to the given address and reads whatever comes back to its port; ``udpin``
    answers the last sender; serial is pyserial through mavutil. ``recv_pending`` never blocks.

    MAVLink 2 signing (:meth:`set_signing_key`; policy in ``firmware_py.modules.security``):
    every frame sent is signed (link id = ``link_id``); every frame received is checked by
    pymavlink (signature, per-stream timestamp) and passed on, never dropped here: a good one
    has ``get_signed()`` True, a signed one that failed carries ``_sig_fail`` = ``"replay"``
    (old timestamp) or ``"bad"`` (wrong signature), so the policy can refuse and count it.
    pymavlink records a stream's timestamp before it compares the signature, so one forged
    frame with a far-future timestamp would lock the real ground station out; the check is
    wrapped to put the stream's timestamp back when the signature is wrong. On a ``udpin``
    link with signing on and unsigned listeners not allowed, only addresses that sent a
    correctly signed frame receive anything (pymavlink alone sends to every address it ever
    heard from). UDP links parse each datagram on its own (see :meth:`_recv_datagrams`).
    """

    def __init__(self, device: str, *, link_id: int, source_system: int, source_component: int = 1,
                 baud: int = 57600, signing_key: bytes | None = None) -> None:
        import mavlink_defs

        self.device = device
        self.link_id = link_id
        kind = device.split(":", 1)[0]
        is_net = kind in ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin")
        if not is_net and not os.path.exists(device):
            raise HalError(f"GCS link {device!r}: no such serial device (or use udpout:HOST:PORT)")
        try:
            self.conn = mavlink_defs.mavlink_connection(
                device, baud=baud, source_system=source_system, source_component=source_component)
        except Exception as e:  # pymavlink raises many kinds
            raise HalError(f"GCS link {device!r}: cannot open: {e}") from None
        self.conn.mav.robust_parsing = True
        self.rx_count = 0
        self.tx_count = 0
        self.tx_encode_errors = 0  # messages dropped because a field could not be encoded
        self._sig_fail: str | None = None
        self._filter_listeners = False
        mav = self.conn.mav
        check = type(mav).check_signature

        def checked(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
            streams = mav.signing.stream_timestamps
            stream = (msgbuf[-13], src_system, src_component)
            before = streams.get(stream)
            ok = check(mav, msgbuf, src_system, src_component)
            if ok:
                self._sig_fail = None
                return True
            if streams.get(stream) == before:
                self._sig_fail = "replay"  # refused on its timestamp, before the signature was looked at
            else:
                self._sig_fail = "bad"
                if before is None:
                    del streams[stream]
                else:
                    streams[stream] = before
            return False

        mav.check_signature = checked
        # UDP links (udpin/udpout, not broadcast) are read one datagram at a time (_recv_datagrams)
        port = getattr(self.conn, "port", None)
        self._server = bool(getattr(self.conn, "udp_server", False))
        self._datagrams = (isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM
                           and not getattr(self.conn, "broadcast", False) and hasattr(self.conn, "clients"))
        self._frame_start_len = mavlink_defs.load_dialect().HEADER_LEN_V1 + 2  # the parser's initial state
        if self._datagrams:
            try:  # room for a few seconds of a busy link while this process is descheduled
                port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            except OSError:
                pass
        if signing_key is not None:
            self.set_signing_key(signing_key)

    @property
    def signing_on(self) -> bool:
        return self.conn.mav.signing.secret_key is not None

    def set_signing_key(self, key: bytes | None, initial_timestamp: int | None = None, *,
                        allow_unsigned_listeners: bool = False,
                        streams: dict[tuple[int, int, int], int] | None = None) -> None:
        """Sign with ``key`` (32 bytes) from now on, or stop signing (None). The timestamp goes
        on from ``max(initial_timestamp, the wall clock, the link's own)``; per-stream
        timestamps of the previous key are forgotten. ``streams``: a dict of the last timestamp
        per stream shared by all the vehicle's links (as ArduPilot's signing streams are global),
        so a frame heard on one link cannot be replayed on another."""
        sg = self.conn.mav.signing
        if key is None:
            self.conn.disable_signing()
            self._filter_listeners = False
            return
        if len(key) != 32:
            raise HalError(f"GCS link {self.device!r}: signing key must be 32 bytes, got {len(key)}")
        ts = initial_timestamp
        if ts is None:
            ts = int(max(0.0, time.time() - 1420070400) * 100_000)
        ts = max(int(ts), sg.timestamp)
        new_key = sg.secret_key != bytes(key)
        self.conn.setup_signing(bytes(key), sign_outgoing=True, initial_timestamp=ts,
                                link_id=self.link_id & 0xFF,
                                allow_unsigned_callback=lambda _mav, _mid: True)  # the policy decides
        if streams is not None:
            sg.stream_timestamps = streams
        if new_key:
            sg.stream_timestamps.clear()
        self._filter_listeners = self._server and self._datagrams and not allow_unsigned_listeners
        if self._filter_listeners:
            self.conn.clients.clear()  # peers come back with their next signed frame
            self.conn.clients_last_alive.clear()

    def _tag(self, m: Any) -> None:
        if self.conn.mav.signing.secret_key is not None and not m._signed and (
                m._header.incompat_flags & 1):  # MAVLINK_IFLAG_SIGNED
            m._sig_fail = self._sig_fail or "bad"

    def recv_pending(self, max_n: int = 200) -> list[Any]:
        if self._datagrams:
            return self._recv_datagrams(max_n)
        out = []
        recv = self.conn.recv_msg
        for _ in range(max_n):
            self._sig_fail = None
            try:
                m = recv()
            except (OSError, ValueError):
                break
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                continue
            self._tag(m)
            out.append(m)
        self.rx_count += len(out)
        return out

    def _recv_datagrams(self, max_n: int) -> list[Any]:
        """UDP: each datagram parsed on its own. pymavlink's link treats UDP as a byte stream, so a
        datagram ending in a partial frame (noise, or a stranger's) swallowed the next datagram's
        frame -- the real ground station's. A ``udpin`` link with signing on (and unsigned
        listeners not allowed) adds an address to its listeners only when its datagram held a
        correctly signed frame; otherwise every sender is a listener, as with pymavlink."""
        conn = self.conn
        mav = conn.mav
        server = self._server
        out: list[Any] = []
        while len(out) < max_n:
            try:
                data, addr = conn.port.recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break
            except OSError:
                break
            mav.buf = bytearray()  # a new datagram starts a new frame
            mav.buf_index = 0
            mav.expected_length = self._frame_start_len
            mav.have_prefix_error = False
            trusted = not self._filter_listeners
            self._sig_fail = None
            m = mav.parse_char(data)
            while m is not None:
                if m.get_type() != "BAD_DATA":
                    self._tag(m)
                    trusted = trusted or m._signed
                    out.append(m)
                self._sig_fail = None
                m = mav.parse_char(b"")
            if server and trusted:
                conn.clients.add(addr)
                conn.clients_last_alive[addr] = time.time()
        self.rx_count += len(out)
        return out

    def send(self, msg: Any) -> None:
        try:
            self.conn.mav.send(msg)
            self.tx_count += 1
        except OSError:
            pass  # a GCS that went away must not stop the firmware
        except struct.error:  # a field that cannot be encoded (out of range, NaN in an integer)
            self.tx_encode_errors += 1  # dropped: a bad message must not stop the firmware either

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
