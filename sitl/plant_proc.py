"""The plant process: :class:`sitl.plant.Plant` behind the PX4 simulator interface, lockstep over UDP.

Run: ``python -m sitl.plant_proc --port 4560 [--mass 0.5] [--wind N E D] [--gust] [--seed 0]
[--home LAT LON ALT] [--physics-hz 1200] [--rate-hz 400] [--speedup 1|N|0|max] [--log FILE]``.

``--listen tcp:HOST:PORT`` instead: PX4's simulator interface, this process listens and the
firmware connects (``firmware_py --sim tcp:HOST:PORT``, as PX4 connects to port 4560); the same
frames go over the stream, a step is never re-sent (the stream loses nothing), and a firmware that
goes away is waited for with the time frozen.

Wire (UDP, MAVLink 2, our dialect; the firmware listens on ``--host:--port``, this process
sends to it from an ephemeral port and reads the replies there)
-------------------------------------------------------------------------------------------
One datagram per control step ``k`` with ``time_usec = k * round(1e6 / rate_hz)``, frames in
this order:

1. HIL_SENSOR -- body FRD, SI units: accel = specific force [m/s^2] (``Plant.
   specific_force_body_m_s2``), gyro = body rates [rad/s], mag [gauss] = a constant earth field
   (:data:`MAG_FIELD_NED_GAUSS`, roughly Adama's) rotated into the body, abs_pressure [hPa] from
   the ISA troposphere at the altitude, pressure_alt [m], temperature [degC] (ISA),
   diff_pressure 0, ``fields_updated`` = 0x1FFF (all 13 fields).
2. HIL_GPS -- every 100 ms of sim time (10 Hz): lat/lon degE7, alt mm AMSL, vn/ve/vd and ground
   speed cm/s, course cdeg, fix 3, 12 satellites, eph/epv 100 (HDOP 1.0).
3. LOCAL_POSITION_NED -- truth position/velocity in float m, m/s relative to home (the firmware
   prefers it: HIL_STATE_QUATERNION quantises position to ~1 cm and velocity to 1 cm/s),
   ``time_boot_ms = time_usec // 1000`` (this is how the firmware matches it to the step).
4. HIL_STATE_QUATERNION -- truth attitude quaternion (w, x, y, z) body->NED, body rates, lat/lon/
   alt, velocity cm/s, accel mG (specific force, body). It is sent last and triggers the
   firmware's step.

Sensor profiles (``--sensors mocap|gps|rtk``; ``ideal``, the default, is the above): the
datagram is [HIL_GPS] [ODOMETRY] HIL_SENSOR with the modelled sensors of ``sitl.sensors``
(``fields_updated`` says which of IMU / mag / baro are new), HIL_SENSOR last (the trigger), and
no truth message at all: the firmware flies on what a real board sees (``docs/sensors.md``).

Geodesy: NED relative to ``--home`` (default Adama, Ethiopia: 8.5400 N, 39.2700 E, 1712 m) in
the tangent plane of ``firmware_py.lib.geo.LocalFrame`` (WGS-84 radii at home), the same conversion
the firmware uses, so plant and vehicle agree on lat/lon for every NED point.

Lockstep: after sending step ``k`` the plant waits for HIL_ACTUATOR_CONTROLS with the same
``time_usec``; replies for other times are dropped. Then it sets the rotor commands
``omega_i = controls[i] * --motor-omega-max`` (i = 0..3, clipped to [0, 1]; see
``firmware_py.hal`` for the scaling) and advances ``physics_hz / rate_hz`` physics steps. Time
never goes backwards. If no answer comes: the last datagram is re-sent every
:data:`RESEND_S` (1 s, as ArduPilot's JSON backend; 0.1 s until the firmware answered the first
time, so start-up order does not matter), time stays frozen, and "firmware not answering, time
frozen at T s" is printed to stderr every :data:`FROZEN_NOTICE_S` of wall time.

Pacing: ``--speedup N`` keeps simulated time at N x the wall clock (it sleeps when ahead, and
re-anchors after a freeze instead of racing to catch up); ``0`` or ``max`` never sleeps.
Lockstep makes the trajectory the same at any speedup.

``--sim-state udpout:HOST:PORT`` sends the truth as SIM_STATE (common MAVLink, 10 Hz of sim time,
sysid 1 / compid 200) to a ground station, for tools that compare the estimate with it; the firmware
never receives it. Each datagram is SYSTEM_TIME (time_boot_ms: the truth's lockstep time) + SIM_STATE.

``--log FILE`` writes one CSV line per step (``%.17g``, exact floats): time_us, position NED,
velocity NED, quaternion, rotor speeds, rotor commands. ``--duration S`` stops after S s of
simulated time. SIGTERM/SIGINT stop the process with exit code 0.
"""

from __future__ import annotations

import argparse
import math
import signal
import struct
import sys
import time
from dataclasses import dataclass
from typing import Any

import mavlink_defs
from firmware_py.hal import UdpHilLink, tcp_hil
from firmware_py.lib.geo import LocalFrame
from firmware_py.lib.physics import G0_M_S2
from firmware_py.lib.rotation import rotate_ned_to_body
from firmware_py.topics import SensorSample
from sitl.plant import GustParams, Plant, VehicleParams

ADAMA_HOME = (8.5400, 39.2700, 1712.0)
#: Constant earth magnetic field, NED [gauss] (near-equatorial: weak dip, ~0.36 G total).
MAG_FIELD_NED_GAUSS = (0.355, 0.005, 0.045)
RESEND_S = 1.0
RESEND_START_S = 0.1
FROZEN_NOTICE_S = 3.0
SIM_SYSID = 1
SIM_COMPID = 200  # any id; the firmware's HIL link does not filter on ids
GPS_PERIOD_US = 100_000


def isa_pressure_hpa(alt_m: float) -> float:
    """ISA troposphere static pressure [hPa] at altitude ``alt_m`` [m AMSL]."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588


def isa_temperature_c(alt_m: float) -> float:
    return 15.0 - 0.0065 * alt_m


@dataclass(frozen=True)
class PlantProcConfig:
    """Command-line configuration of the plant process (units in the names)."""

    host: str = "127.0.0.1"
    port: int = 4560
    mass_kg: float = 0.5
    inertia_rule: str = "linear"
    model: str = "rigid"
    wind_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust: bool = False
    home: tuple[float, float, float] = ADAMA_HOME
    seed: int = 0
    physics_hz: int = 1200
    rate_hz: int = 400
    speedup: float = 1.0  # 0 = as fast as possible
    motor_omega_max_rad_s: float = 1000.0
    duration_s: float = 0.0  # 0 = run until stopped
    log_path: str | None = None
    sensors: str = "ideal"  # sensor profile (sitl.sensors)
    vibration_m_s2: float = 0.0  # rotor vibration at full rotor speed (sitl.sensors.VibrationSpec)
    listen: str | None = None  # "tcp:HOST:PORT": PX4's way, the firmware connects (None: UDP to host:port)
    sim_state: str | None = None  # "udpout:HOST:PORT": SIM_STATE (the truth) to a ground station


class HilPacketBuilder:
    """Encodes one step's HIL frames (see module docstring) into one datagram."""

    def __init__(self, mav, home: tuple[float, float, float]) -> None:
        d = mavlink_defs.load_dialect()
        self.mav = mav
        self.home = home
        self.frame = LocalFrame(*home)
        self._sensor = d.MAVLink_hil_sensor_message
        self._gps = d.MAVLink_hil_gps_message
        self._lpn = d.MAVLink_local_position_ned_message
        self._hsq = d.MAVLink_hil_state_quaternion_message
        self._odom = d.MAVLink_odometry_message
        self._frame_local_ned = d.MAV_FRAME_LOCAL_NED
        self._frame_body_frd = d.MAV_FRAME_BODY_FRD
        self._est_mocap = d.MAV_ESTIMATOR_TYPE_MOCAP

    def build_raw(self, fr) -> bytes:
        """The non-ideal profiles' datagram (``sitl.sensors.SensorFrames``): [HIL_GPS], [ODOMETRY],
        [HIL_SENSOR id 1: the second IMU], then HIL_SENSOR id 0 (the step trigger) -- no truth
        message."""
        mav = self.mav
        buf = b""
        if fr.gps is not None:
            t, fix, lat, lon, alt, eph, epv, vn, ve, vd, sats = fr.gps
            gs = math.hypot(vn, ve)
            cog = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000 if gs > 10 else 65535
            buf += self._gps(t, fix, lat, lon, alt, eph, epv, int(round(gs)), vn, ve, vd, cog, sats, 0,
                             0).pack(mav)
        if fr.odom is not None:
            t, x, y, z, q = fr.odom
            nan = float("nan")
            cov = [nan] + [0.0] * 20
            buf += self._odom(t, self._frame_local_ned, self._frame_body_frd, x, y, z, list(q), nan, nan, nan,
                              nan, nan, nan, cov, cov, 0, self._est_mocap, 100).pack(mav)
        if fr.imu2 is not None:  # the second IMU: HIL_SENSOR id 1, accel and gyro only, before the trigger
            buf += self._sensor(fr.time_us, *fr.imu2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0x3F, 1).pack(mav)
        buf += self._sensor(fr.time_us, *fr.accel, *fr.gyro, *fr.mag, fr.abs_pressure_hpa, 0.0,
                            fr.pressure_alt_m, fr.temperature_c, fr.fields_updated, 0).pack(mav)
        return buf

    def build(self, time_us: int, *, pos_ned_m, vel_ned_m_s, quat_wxyz, rates_body_rad_s,
              specific_force_body_m_s2) -> bytes:
        mav = self.mav
        w, x, y, z = quat_wxyz
        n, e, dd = pos_ned_m
        vn, ve, vd = vel_ned_m_s
        fx, fy, fz = specific_force_body_m_s2
        p, q, r = rates_body_rad_s
        lat, lon, alt = self.frame.to_global(n, e, dd)
        # earth field into body: R^T m
        bx, by, bz = rotate_ned_to_body(quat_wxyz, MAG_FIELD_NED_GAUSS)
        buf = self._sensor(time_us, fx, fy, fz, p, q, r, bx, by, bz, isa_pressure_hpa(alt), 0.0, alt,
                           isa_temperature_c(alt), 0x1FFF, 0).pack(mav)
        lat_e7 = int(round(lat * 1e7))
        lon_e7 = int(round(lon * 1e7))
        alt_mm = int(round(alt * 1000.0))
        if time_us % GPS_PERIOD_US == 0:
            gs = math.hypot(vn, ve)
            cog = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000 if gs > 0.1 else 65535
            buf += self._gps(time_us, 3, lat_e7, lon_e7, alt_mm, 100, 100, int(round(gs * 100.0)),
                             _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0), cog, 12, 0, 0).pack(mav)
        buf += self._lpn(time_us // 1000, n, e, dd, vn, ve, vd).pack(mav)
        g_to_mg = 1000.0 / G0_M_S2
        buf += self._hsq(time_us, (w, x, y, z), p, q, r, lat_e7, lon_e7, alt_mm,
                         _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0), 0, 0,
                         _i16(fx * g_to_mg), _i16(fy * g_to_mg), _i16(fz * g_to_mg)).pack(mav)
        return buf


def specific_force_body(st, g_m_s2: float) -> tuple[float, float, float]:
    """Accelerometer reading [m/s^2, body FRD] of a PlantState (as Plant.specific_force_body_m_s2,
    without computing the state a second time)."""
    a = (0.0, 0.0, 0.0) if st.on_ground else st.accel_ned_m_s2
    return rotate_ned_to_body(st.quat_wxyz, (a[0], a[1], a[2] - g_m_s2))


def hil_sample(st, time_us: int, g_m_s2: float) -> SensorSample:
    """What the firmware reads from this step's HIL frames, as :class:`SensorSample`: the values
    :class:`HilPacketBuilder` puts in float32 fields (LOCAL_POSITION_NED, HIL_STATE_QUATERNION's
    attitude and rates, HIL_SENSOR's accelerometer), rounded to float32 as the wire rounds them.
    The in-process simulator (``sitl.sim``) hands this to the firmware instead of the datagram."""
    q, a = st.quat_wxyz, st.accel_ned_m_s2
    if st.on_ground:  # specific_force_body(st, g_m_s2), inlined (every step)
        a = (0.0, 0.0, 0.0)
    (q0, q1, q2, q3, r0, r1, r2, f0, f1, f2, p0, p1, p2, v0, v1, v2) = _F32X16.unpack(_F32X16.pack(
        *q, *st.rates_body_rad_s, *rotate_ned_to_body(q, (a[0], a[1], a[2] - g_m_s2)), *st.pos_ned_m,
        *st.vel_ned_m_s))
    # SensorSample(...) positionally, without the namedtuple's Python-level __new__
    return _tuple_new(SensorSample, (time_us, (q0, q1, q2, q3), (r0, r1, r2), (f0, f1, f2), (p0, p1, p2),
                                     (v0, v1, v2)))


_tuple_new = tuple.__new__


_F32X16 = struct.Struct("<16f")  # hil_sample's float32 rounding (f32_round of 16 values, compiled once)


def sensor_frames(model, st, time_us: int, g_m_s2: float):
    """This step's wire values from the sensor model (``sitl.sensors.SensorModel``) and the truth."""
    return model.step(time_us, pos_ned_m=st.pos_ned_m, vel_ned_m_s=st.vel_ned_m_s, quat_wxyz=st.quat_wxyz,
                      rates_body_rad_s=st.rates_body_rad_s,
                      specific_force_body_m_s2=specific_force_body(st, g_m_s2), g_m_s2=g_m_s2,
                      rotor_rad_s=st.omega_rad_s)


SIM_STATE_PERIOD_US = 100_000  # the truth for ground stations at 10 Hz


def sim_state_bytes(mav, st, frame: LocalFrame, g_m_s2: float) -> bytes:
    """SIM_STATE (common MAVLink; ArduPilot's SITL sends it too) of the plant's truth ``st``: what
    ground-station tools compare the vehicle's estimate with (``ground_station report``:
    estimate_vs_truth.png). For ground stations only -- never sent to the firmware."""
    lat, lon, alt = frame.to_global(*st.pos_ned_m)
    w, x, y, z = st.quat_wxyz
    roll, pitch, yaw = st.euler_rad
    f = specific_force_body(st, g_m_s2)
    p, q, r = st.rates_body_rad_s
    vn, ve, vd = st.vel_ned_m_s
    return mav.sim_state_encode(w, x, y, z, roll, pitch, yaw, f[0], f[1], f[2], p, q, r, lat, lon, alt,
                                0.0, 0.0, vn, ve, vd, int(round(lat * 1e7)), int(round(lon * 1e7))).pack(mav)


def truth_time_bytes(mav, time_us: int) -> bytes:
    """SYSTEM_TIME (time_boot_ms = the lockstep time of the truth, which is the firmware's time
    since boot; time_unix_usec 0: unknown), sent by the plant just before each SIM_STATE, which has
    no time field: ``ground_station report`` pairs the truth with the estimate by it."""
    return mav.system_time_encode(0, int(round(time_us * 1e-3)) & 0xFFFFFFFF).pack(mav)


class SimStateOut:
    """``--sim-state udpout:HOST:PORT``: SIM_STATE every :data:`SIM_STATE_PERIOD_US` of sim time."""

    def __init__(self, device: str, home: tuple[float, float, float], dialect) -> None:
        import socket

        kind, _, hp = device.partition(":")
        host, _, port = hp.rpartition(":")
        if kind != "udpout" or not host or not port.isdigit():
            raise ValueError(f"--sim-state {device!r}: want udpout:HOST:PORT")
        self.addr = (host, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.frame = LocalFrame(*home)
        self.mav = dialect.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
        self._period = -1

    def maybe_send(self, st, t_us: int, g_m_s2: float) -> None:
        """Send at the first step of every period (any step length, not only divisors of it)."""
        k = t_us // SIM_STATE_PERIOD_US
        if k != self._period:
            self._period = k
            try:
                self.sock.sendto(truth_time_bytes(self.mav, t_us)
                                 + sim_state_bytes(self.mav, st, self.frame, g_m_s2), self.addr)
            except OSError:
                pass  # nobody listening (ICMP unreachable): a ground station may come later

    def close(self) -> None:
        self.sock.close()


def commands_from_controls(controls, omega_max_rad_s: float, out: list[float]) -> list[float]:
    """HIL_ACTUATOR_CONTROLS controls[0..3] -> rotor speed commands [rad/s] (clipped to [0, 1])."""
    v0, v1, v2, v3 = controls[0], controls[1], controls[2], controls[3]  # unrolled: every step
    out[0] = (0.0 if not v0 > 0.0 else (1.0 if v0 > 1.0 else v0)) * omega_max_rad_s
    out[1] = (0.0 if not v1 > 0.0 else (1.0 if v1 > 1.0 else v1)) * omega_max_rad_s
    out[2] = (0.0 if not v2 > 0.0 else (1.0 if v2 > 1.0 else v2)) * omega_max_rad_s
    out[3] = (0.0 if not v3 > 0.0 else (1.0 if v3 > 1.0 else v3)) * omega_max_rad_s
    return out


def _i16(v: float) -> int:
    i = int(round(v))
    return 32767 if i > 32767 else (-32768 if i < -32768 else i)


class _Stop:
    flag = False


def _make_plant(cfg: PlantProcConfig) -> tuple[VehicleParams, Plant]:
    """The vehicle parameters and the plant of ``cfg`` (rates checked: integer physics substeps,
    integer microsecond lockstep steps)."""
    if cfg.physics_hz % cfg.rate_hz != 0:
        raise ValueError(f"--physics-hz {cfg.physics_hz} must be an integer multiple of "
                         f"--rate-hz {cfg.rate_hz}")
    if 1_000_000 % cfg.rate_hz != 0:
        raise ValueError(f"--rate-hz {cfg.rate_hz} must divide 1e6 (integer microsecond steps)")
    vp = VehicleParams.for_mass(cfg.mass_kg, inertia_rule=cfg.inertia_rule,
                                omega_max_rad_s=cfg.motor_omega_max_rad_s)
    plant = Plant(vp, model=cfg.model, physics_hz=cfg.physics_hz, wind_n=cfg.wind_n,
                  gust=GustParams() if cfg.gust else None, seed=cfg.seed)
    return vp, plant


def _sensor_model(cfg: PlantProcConfig):
    """The seeded sensor models of ``cfg.sensors``; None for ``ideal`` (truth messages)."""
    from sitl.sensors import SensorModel, profile

    prof = profile(cfg.sensors, cfg.vibration_m_s2)
    return SensorModel(prof, cfg.home, seed=cfg.seed, rate_hz=cfg.rate_hz) if prof is not None else None


def _stop_on_signals() -> tuple[_Stop, dict]:
    """A stop flag raised by SIGTERM / SIGINT, and the handlers it replaced (to restore)."""
    stop = _Stop()

    def on_signal(_sig, _frm):
        stop.flag = True

    return stop, {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}


def _hil_packet(builder: HilPacketBuilder, smodel, st, t_us: int, g: float) -> bytes:
    """The step's sensor packet: the truth messages (``ideal``) or the modelled raw sensors."""
    if smodel is None:
        return builder.build(t_us, pos_ned_m=st.pos_ned_m, vel_ned_m_s=st.vel_ned_m_s,
                             quat_wxyz=st.quat_wxyz, rates_body_rad_s=st.rates_body_rad_s,
                             specific_force_body_m_s2=specific_force_body(st, g))
    return builder.build_raw(sensor_frames(smodel, st, t_us, g))


def _await_controls(link: UdpHilLink, pkt: bytes, t_us: int, msg_id: int, stop: _Stop, *,
                    answered_once: bool, peer: str, out) -> tuple[Any | None, bool]:
    """Wait for the firmware's HIL_ACTUATOR_CONTROLS (``msg_id``) of step ``t_us``, re-sending
    ``pkt`` (time stays frozen) every RESEND_START_S until the firmware first answered, RESEND_S
    after, with a notice every FROZEN_NOTICE_S. Returns (the message, None when stopped; whether
    time froze on a firmware that had answered before)."""
    t_sent = time.monotonic()
    t_notice = t_sent
    froze = False
    resend = RESEND_S if answered_once else RESEND_START_S
    while not stop.flag:
        wait = t_sent + resend - time.monotonic()
        got = None
        for m in link.recv(wait if wait > 0.0 else 0.0):
            if m._header.msgId == msg_id and m.time_usec == t_us:
                got = m
        if got is not None:
            return got, froze
        now = time.monotonic()
        if getattr(link, "closed", False):
            return None, froze
        if now - t_sent >= resend:
            if not getattr(link, "reliable", False):
                link.send_bytes(pkt)  # time stays frozen at t_us (a TCP stream loses nothing)
            t_sent = now
            if not answered_once and now - t_notice >= FROZEN_NOTICE_S:
                print(f"plant: waiting for the firmware on {peer}", file=out, flush=True)
                t_notice = now
            elif answered_once and (not froze or now - t_notice >= FROZEN_NOTICE_S):
                print(f"plant: firmware not answering, time frozen at {t_us * 1e-6:.3f} s", file=out,
                      flush=True)
                froze = True
                t_notice = now
    return None, froze


def run(cfg: PlantProcConfig, *, out=sys.stderr) -> int:
    """Run the lockstep plant until stopped (signal or ``duration_s``); returns the exit code."""
    vp, plant = _make_plant(cfg)
    n_phys = cfg.physics_hz // cfg.rate_hz
    step_us = 1_000_000 // cfg.rate_hz
    d = mavlink_defs.load_dialect()
    mav = d.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
    listener = tcp_hil.TcpHilListener(cfg.listen) if cfg.listen else None
    link = None if listener is not None else UdpHilLink(f"udpout:{cfg.host}:{cfg.port}", mav=mav)
    builder = HilPacketBuilder(mav, cfg.home)
    smodel = _sensor_model(cfg)
    sim_state = None
    if cfg.sim_state:
        sim_state = SimStateOut(cfg.sim_state, cfg.home, d)
    log = open(cfg.log_path, "w", buffering=1 << 16) if cfg.log_path else None  # noqa: SIM115
    stop, old = _stop_on_signals()
    omax = vp.omega_max_rad_s
    g = vp.g_m_s2
    cmd = [0.0, 0.0, 0.0, 0.0]
    t_us = 0
    end_us = int(round(cfg.duration_s * 1e6)) if cfg.duration_s > 0 else None
    speedup = cfg.speedup
    wall0 = time.monotonic()
    sim0_us = 0
    answered_once = False
    peer = cfg.listen or f"{cfg.host}:{cfg.port}"
    where = (f"listening for the firmware on {cfg.listen} (port {listener.port})" if listener is not None
             else f"sending HIL to {peer} from port {link.port}")
    print(f"plant: {where}, mass {cfg.mass_kg} kg, "
          f"physics {cfg.physics_hz} Hz, lockstep {cfg.rate_hz} Hz, speedup "
          f"{'max' if speedup <= 0 else speedup}", file=out, flush=True)
    try:
        while not stop.flag:
            if end_us is not None and t_us >= end_us:
                break
            if listener is not None and (link is None or link.closed):
                if link is not None:
                    link.close()
                    print(f"plant: the firmware closed the connection, time frozen at {t_us * 1e-6:.3f} s",
                          file=out, flush=True)
                link = _accept(listener, mav, stop, out)
                if link is None:
                    break
                answered_once = False
            st = plant.state()
            pkt = _hil_packet(builder, smodel, st, t_us, g)
            link.send_bytes(pkt)
            if sim_state is not None:
                sim_state.maybe_send(st, t_us, g)
            got, froze = _await_controls(link, pkt, t_us, d.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, stop,
                                         answered_once=answered_once, peer=peer, out=out)
            if got is None and getattr(link, "closed", False) and not stop.flag:
                continue  # TCP: the firmware went away; wait for it to connect again
            if got is None:
                break
            if froze:
                print(f"plant: firmware answering again at {t_us * 1e-6:.3f} s", file=out, flush=True)
            if froze or not answered_once:
                wall0, sim0_us = time.monotonic(), t_us  # re-anchor the pacing
            answered_once = True
            plant.set_motor_commands(commands_from_controls(got.controls, omax, cmd))
            if log is not None:
                vals = (*st.pos_ned_m, *st.vel_ned_m_s, *st.quat_wxyz, *st.omega_rad_s, *cmd)
                log.write(f"{t_us}," + ",".join(f"{v:.17g}" for v in vals) + "\n")
            plant.step(n_phys)
            t_us += step_us
            if speedup > 0.0:
                ahead = (t_us - sim0_us) * 1e-6 / speedup - (time.monotonic() - wall0)
                if ahead > 0.0:
                    time.sleep(ahead)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if link is not None:
            link.close()
        if listener is not None:
            listener.close()
        if log is not None:
            log.close()
        if sim_state is not None:
            sim_state.close()
    print(f"plant: stopped at {t_us * 1e-6:.3f} s sim", file=out, flush=True)
    return 0


def _accept(listener, mav, stop, out):
    """Wait for the firmware's TCP connection (PX4's simulator_mavlink connects to port 4560)."""
    t_notice = time.monotonic()
    while not stop.flag:
        link = listener.accept(0.2, mav=mav)
        if link is not None:
            print(f"plant: firmware connected from {link.peer[0]}:{link.peer[1]}", file=out, flush=True)
            return link
        if time.monotonic() - t_notice >= FROZEN_NOTICE_S:
            print(f"plant: waiting for the firmware to connect to {listener.device}", file=out, flush=True)
            t_notice = time.monotonic()
    return None


def _speedup(s: str) -> float:
    if s.lower() == "max":
        return 0.0
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speedup {s!r}: expected a number or 'max'") from None
    if not (v >= 0.0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"--speedup {s!r}: must be >= 0 (0 = max)")
    return v


def build_arg_parser(prog: str = "python -m sitl.plant_proc") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog,
                                 description="SITL plant process (PX4 HIL interface, lockstep over UDP "
                                             "or, with --listen, TCP)")
    ap.add_argument("--host", default="127.0.0.1", help="firmware HIL address (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=4560, help="firmware HIL UDP port (default 4560)")
    ap.add_argument("--listen", default=None, metavar="tcp:HOST:PORT",
                    help="instead of UDP: listen there and let the firmware connect, as PX4's SITL "
                         "connects to its simulator (e.g. tcp:127.0.0.1:4560)")
    add_plant_options(ap)
    ap.add_argument("--duration", type=float, default=0.0,
                    help="stop after this many sim seconds (0 = never)")
    ap.add_argument("--log", default=None, help="CSV trajectory log, one line per step")
    ap.add_argument("--sim-state", default=None, metavar="udpout:HOST:PORT",
                    help="also send the truth as SIM_STATE (10 Hz) to this address (never to the "
                         "firmware); use a port of its own, not a ground station's link port")
    return ap


def add_plant_options(ap: argparse.ArgumentParser, sensors_default: str = "ideal") -> None:
    """Options shared with ``python -m sitl`` (whose sensor profile defaults to gps)."""
    ap.add_argument("--mass", type=float, default=0.5, help="vehicle mass, kg (default 0.5)")
    ap.add_argument("--inertia-rule", choices=("linear", "fixed"), default="linear",
                    help="inertia vs mass: linear (scaled with mass) or fixed (Table 5.1)")
    ap.add_argument("--model", choices=("rigid", "thesis"), default="rigid", help="plant model")
    ap.add_argument("--wind", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("N", "E", "D"),
                    help="constant wind force NED, N")
    ap.add_argument("--gust", action="store_true", help="add seeded Gauss-Markov gusts")
    ap.add_argument("--home", type=float, nargs=3, default=ADAMA_HOME, metavar=("LAT", "LON", "ALT"),
                    help="home: deg, deg, m AMSL (default Adama, Ethiopia)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (gusts, sensor noise)")
    add_sensors_option(ap, sensors_default)
    ap.add_argument("--physics-hz", type=int, default=1200, help="physics rate, >= 1000 (default 1200)")
    ap.add_argument("--rate-hz", type=int, default=400, help="lockstep control rate (default 400)")
    ap.add_argument("--speedup", type=_speedup, default=1.0,
                    help="sim time / wall time: 1 real time, N faster, 0 or max as fast as possible")
    ap.add_argument("--motor-omega-max", type=float, default=1000.0,
                    help="rotor speed for actuator control 1.0, rad/s (= firmware MOT_OMEGA_MAX)")


def add_sensors_option(ap: argparse.ArgumentParser, default: str = "ideal") -> None:
    ap.add_argument("--sensors", choices=("ideal", "mocap", "gps", "rtk"), default=default,
                    help="sensor profile: ideal (truth messages) or modelled sensors (docs/sensors.md); "
                         f"default {default}")
    ap.add_argument("--vibration", type=float, default=0.0, metavar="M_S2",
                    help="rotor vibration on the IMUs (modelled profiles): amplitude at full rotor speed "
                         "[m/s^2], scaling with (rotor speed / 1000 rad/s)^2 (docs/sensors.md); default 0")


def config_from_args(a: argparse.Namespace) -> PlantProcConfig:
    return PlantProcConfig(
        host=a.host, port=a.port, mass_kg=a.mass, inertia_rule=a.inertia_rule, model=a.model,
        wind_n=tuple(a.wind), gust=a.gust, home=tuple(a.home), seed=a.seed, physics_hz=a.physics_hz,
        rate_hz=a.rate_hz, speedup=a.speedup, motor_omega_max_rad_s=a.motor_omega_max,
        duration_s=a.duration, log_path=a.log, sensors=a.sensors, vibration_m_s2=a.vibration,
        listen=getattr(a, "listen", None),
        sim_state=getattr(a, "sim_state", None),
    )


def main(argv: list[str] | None = None) -> int:
    a = build_arg_parser().parse_args(argv)
    try:
        cfg = config_from_args(a)
        if not cfg.physics_hz >= 1000:
            raise ValueError(f"--physics-hz {cfg.physics_hz}: must be >= 1000")
        return run(cfg)
    except (ValueError, OSError) as e:
        print(f"plant: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
