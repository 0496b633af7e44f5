"""Telemetry: which messages stream at which rate, and how each one is built from the vehicle.

Design
------
:class:`StreamTable` keeps one interval per message id (seconds; 0 = off). Defaults below are
what a ground station needs to show the vehicle without asking (ArduPilot streams nothing until
asked; QGC, MAVSDK and MAVProxy all ask, but a plain pymavlink script should see something).
SET_MESSAGE_INTERVAL / MAV_CMD_SET_MESSAGE_INTERVAL set one message (-1 off, 0 default), and the
legacy REQUEST_DATA_STREAM (MAVProxy sends it) sets the group of messages of a MAV_DATA_STREAM
id, as ArduPilot groups them. The table is vehicle-wide (not per link): every GCS link gets the
same streams, which keeps the firmware simple; the last request wins.

Clock: streams are paced in SIMULATED time (the telemetry task runs in the lockstep loop), so a
recorded flight holds the same samples at any speedup; at ``--speedup 10`` a 10 Hz stream is
100 messages per wall second, which loopback UDP carries easily. HEARTBEAT is sent by its own
1 Hz task (also simulated time). The project's dialect messages (ASMC_STATUS, ROTOR_STATUS,
TASK_STATS) take their rates from the TEL_*_HZ parameters, overridable by SET_MESSAGE_INTERVAL;
ESTIMATOR_INNOVATIONS (dialect) has a default interval like the common messages.

Builders (``build(name, vehicle, now_s)``) read only the vehicle's public attributes; units are
converted to the MAVLink field units here and nowhere else.
"""

from __future__ import annotations

import math
from typing import Any

from firmware_py.modules import commander as cm
from firmware_py.modules.mission_exec import MISSION_STATE_NO_MISSION
from firmware_py.modules.mission_protocol import encode
from mavlink_defs import dialect as d

#: Default intervals [s] of the common messages (0 = only on request).
DEFAULT_INTERVALS_S: dict[str, float] = {
    "SYS_STATUS": 1.0,
    "ATTITUDE": 0.1,
    "LOCAL_POSITION_NED": 0.1,
    "GLOBAL_POSITION_INT": 0.1,
    "GPS_RAW_INT": 0.5,
    "EXTENDED_SYS_STATE": 1.0,
    "VFR_HUD": 0.25,
    "SERVO_OUTPUT_RAW": 0.25,
    "MISSION_CURRENT": 1.0,
    "ESTIMATOR_STATUS": 0.2,  # only with the fusion estimator (modelled sensors); PX4: 1-5 Hz
    "EKF_STATUS_REPORT": 0.5,  # ardupilotmega, ditto; ArduCopter's EXTRA3 stream
    "ESTIMATOR_INNOVATIONS": 0.1,  # dialect, ditto: the GPS rate (ground_station report)
    "VIBRATION": 0.5,  # only with the modelled sensors; ArduCopter's EXTRA3 stream
    "HOME_POSITION": 0.0,
    "AUTOPILOT_VERSION": 0.0,
}
#: Dialect messages and the parameter holding their rate [Hz].
PARAM_RATE: dict[str, str] = {"ASMC_STATUS": "TEL_ASMC_HZ", "ROTOR_STATUS": "TEL_ROTOR_HZ",
                              "TASK_STATS": "TEL_TASK_HZ"}
#: MAV_DATA_STREAM groups (ArduPilot's grouping).
DATA_STREAMS: dict[int, tuple[str, ...]] = {
    1: ("GPS_RAW_INT",),  # RAW_SENSORS
    2: ("SYS_STATUS", "MISSION_CURRENT", "GPS_RAW_INT"),  # EXTENDED_STATUS
    3: ("SERVO_OUTPUT_RAW",),  # RC_CHANNELS
    6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),  # POSITION
    10: ("ATTITUDE",),  # EXTRA1
    11: ("VFR_HUD",),  # EXTRA2
    12: ("EXTENDED_SYS_STATE", "EKF_STATUS_REPORT", "VIBRATION"),  # EXTRA3
}


def msg_id(name: str) -> int:
    return int(getattr(d, f"MAVLINK_MSG_ID_{name}"))


NAME_OF_ID: dict[int, str] = {msg_id(n): n for n in [*DEFAULT_INTERVALS_S, *PARAM_RATE,
                                                     "HEARTBEAT", "MISSION_ITEM_REACHED"]}


class StreamTable:
    """Per-message intervals in simulated seconds and their next due times."""

    def __init__(self, param_rate_hz) -> None:
        self._param_rate_hz = param_rate_hz  # fn(param name) -> Hz
        self._override_s: dict[str, float] = {}
        self._next_s: dict[str, float] = {}

    def interval_s(self, name: str) -> float:
        if name in self._override_s:
            return self._override_s[name]
        if name in PARAM_RATE:
            hz = self._param_rate_hz(PARAM_RATE[name])
            return 1.0 / hz if hz > 0.0 else 0.0
        return DEFAULT_INTERVALS_S.get(name, 0.0)

    def set_interval_us(self, msgid: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else microseconds."""
        name = NAME_OF_ID.get(msgid)
        if name is None or name in ("HEARTBEAT", "MISSION_ITEM_REACHED") or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            self._override_s.pop(name, None)
        elif interval_us < 0:
            self._override_s[name] = 0.0
        else:
            self._override_s[name] = max(interval_us * 1e-6, 0.002)
        self._next_s.pop(name, None)
        return True

    def set_data_stream(self, stream_id: int, rate_hz: float, start: bool) -> None:
        names = {n for g in DATA_STREAMS.values() for n in g} if stream_id == 0 else \
            set(DATA_STREAMS.get(stream_id, ()))
        for n in names:
            self._override_s[n] = 1.0 / rate_hz if start and rate_hz > 0 else 0.0
            self._next_s.pop(n, None)

    def due(self, now_s: float) -> list[str]:
        """Names due at ``now_s`` (each rescheduled one interval later, no catch-up bursts)."""
        out = []
        override, next_s = self._override_s, self._next_s
        for name in _STREAM_NAMES:
            # self.interval_s(name), inlined (every telemetry run, 16 names)
            iv = override[name] if name in override else (
                _DEFAULT_S[name] if name not in PARAM_RATE else self.interval_s(name))
            if iv <= 0.0:
                continue
            nxt = next_s.get(name)
            if nxt is None or now_s >= nxt or nxt - now_s > iv:
                out.append(name)
                # from now if it fell behind by more than an interval, or if the next time lies
                # more than an interval ahead (time went back, or a TEL_*_HZ rate was raised:
                # kept, that next time moved further ahead on every run and the stream went out
                # on every telemetry run, 50 Hz, for good); else on the old phase
                late_or_ahead = nxt is None or now_s - nxt > iv or nxt - now_s > iv
                next_s[name] = (now_s if late_or_ahead else nxt) + iv
        return out


_STREAM_NAMES = (*DEFAULT_INTERVALS_S, *PARAM_RATE)  # StreamTable.due's order
_DEFAULT_S = {n: DEFAULT_INTERVALS_S.get(n, 0.0) for n in _STREAM_NAMES}


# ------------------------------------------------------------------------------- builders
SENSORS = (d.MAV_SYS_STATUS_SENSOR_3D_GYRO | d.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | d.MAV_SYS_STATUS_SENSOR_3D_MAG | d.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | d.MAV_SYS_STATUS_SENSOR_GPS | d.MAV_SYS_STATUS_AHRS)
CONTROL = (d.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | d.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | d.MAV_SYS_STATUS_SENSOR_YAW_POSITION | d.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | d.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | d.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)

CAPABILITIES = (d.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | d.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | d.MAV_PROTOCOL_CAPABILITY_MISSION_INT | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | d.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | d.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | d.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0xFF  # 0.1.0, FIRMWARE_VERSION_TYPE_OFFICIAL


def _ms(now_s: float) -> int:
    # rounded, not truncated: 12.4 s * 1000 is 12399.999..., and a 1 ms early stamp is 2 mm of
    # apparent tracking error at 2 m/s in a ground station's report
    return int(round(max(now_s, 0.0) * 1000.0)) & 0xFFFFFFFF


def _clip(v: float, lo: int, hi: int) -> int:
    if not math.isfinite(v):
        return 0
    return int(min(max(round(v), lo), hi))


def build(name: str, v: Any, now_s: float) -> Any | None:
    """The message ``name`` for vehicle ``v`` at ``now_s``; None if it cannot be built now."""
    fn = _BUILDERS.get(name)
    return None if fn is None else fn(v, now_s)


def _sys_status(v: Any, now_s: float) -> Any:
    present = SENSORS | CONTROL | d.MAV_SYS_STATUS_PREARM_CHECK
    enabled = SENSORS | (CONTROL if v.motors_armed else 0) | d.MAV_SYS_STATUS_PREARM_CHECK
    # GEOFENCE health = "no breach": no fence exists, so none is breached (ArduPilot sets it the same
    # way; MAVProxy announces "fence breach" when the bit is clear)
    health = (SENSORS if v.sensor_ok and v.state is not None else 0) | CONTROL | d.MAV_SYS_STATUS_GEOFENCE
    if v.prearm_reason() is None:
        health |= d.MAV_SYS_STATUS_PREARM_CHECK
    cap = v.params.get("BATT_CAPACITY")
    b = v.battery
    volt_mv = int(round(b.voltage_v(cap, 3) * 1000.0))
    current_ca = min(int(round(b.current_a * 100.0)), 32767)  # int16 centiamperes
    return v.mav.sys_status_encode(present, enabled, health, 0, min(volt_mv, 65535), current_ca,
                                   int(round(b.remaining_pct(cap))), 0, 0, 0, 0, 0, 0)


def _attitude(v: Any, now_s: float) -> Any | None:
    s = v.state
    if s is None:
        return None
    r = s.rates_body_rad_s
    return v.mav.attitude_encode(_ms(now_s), *s.euler_rad, *r)


def _local_position(v: Any, now_s: float) -> Any | None:
    s = v.state
    if s is None:
        return None
    return v.mav.local_position_ned_encode(_ms(now_s), *s.pos_ned_m, *s.vel_ned_m_s)


def _heading_cdeg(yaw_rad: float) -> int:
    if not math.isfinite(yaw_rad):
        return 65535  # UINT16_MAX: unknown
    return int(round(math.degrees(yaw_rad) % 360.0 * 100.0)) % 36000


_INT32_MIN, _INT32_MAX = -(1 << 31), (1 << 31) - 1


def _int32_fields(*values: float) -> tuple[int, ...] | None:
    """``values`` rounded to int32 fields, or None if one is non-finite or out of the int32 range
    (a diverged estimate: the message is skipped rather than clipped to a plausible-looking
    position, and it must not reach the encoder, whose struct.error would stop the firmware)."""
    out = []
    for x in values:
        if not math.isfinite(x):
            return None
        i = int(round(x))
        if not _INT32_MIN <= i <= _INT32_MAX:
            return None
        out.append(i)
    return tuple(out)


def _global_fields(s: Any, f: Any) -> tuple[int, ...] | None:
    """(lat degE7, lon degE7, alt mm AMSL, relative alt mm) of the estimate, or None."""
    pos = s.pos_ned_m
    if not all(math.isfinite(x) for x in pos):
        return None
    lat_deg, lon_deg, alt_m = f.to_global(*pos)
    return _int32_fields(lat_deg * 1e7, lon_deg * 1e7, alt_m * 1000.0, -pos[2] * 1000.0)


def _global_position(v: Any, now_s: float) -> Any | None:
    s, f = v.state, v.frame
    if s is None or f is None:
        return None
    g = _global_fields(s, f)
    if g is None:
        return None
    vn, ve, vd = s.vel_ned_m_s
    return v.mav.global_position_int_encode(
        _ms(now_s), *g, _clip(vn * 100, -32768, 32767), _clip(ve * 100, -32768, 32767),
        _clip(vd * 100, -32768, 32767), _heading_cdeg(s.euler_rad[2]))


def _gps_raw(v: Any, now_s: float) -> Any | None:
    """The receiver's last fix as it came (position, accuracies, fix type, satellites) with the
    modelled sensors; NO_GPS without a receiver (mocap); with ``ideal`` (truth, no receiver
    modelled) the state as a perfect 3D fix."""
    s, f = v.state, v.frame
    if s is None or f is None:
        return None
    e = getattr(v, "estimator", None)
    if e is not None and hasattr(e, "last_gps"):
        return _gps_raw_fix(v, e, f)
    g = _global_fields(s, f)
    if g is None:
        return None
    vn, ve, _ = s.vel_ned_m_s
    gs = math.hypot(vn, ve)
    moving = 0.1 < gs < math.inf
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000 if moving else 65535
    lat_e7, lon_e7, alt_mm, _ = g
    return v.mav.gps_raw_int_encode(int(now_s * 1e6), 3, lat_e7, lon_e7, alt_mm, 100, 100,
                                    _clip(gs * 100, 0, 65534), cog, 12)


#: A fix whose time of validity is this much older than the estimator's time is no fix any more
#: (the receiver stopped sending: 10 fixes at 10 Hz; its latency is 0.1-0.2 s).
GPS_STALE_US = 1_000_000


def gps_fix_type(e: Any) -> int | None:
    """The receiver's fix type now: its last fix's, NO_FIX (1) when that is older than
    :data:`GPS_STALE_US`, None without a receiver seen (ideal, mocap)."""
    g = getattr(e, "last_gps", None)
    if g is None:
        return None
    t = getattr(e, "t_us", None)
    if t is not None and t - g.time_us > GPS_STALE_US:
        return d.GPS_FIX_TYPE_NO_FIX
    return g.fix_type


def _gps_raw_fix(v: Any, e: Any, f: Any) -> Any | None:
    """GPS_RAW_INT as PX4 and ArduPilot fill it: ``eph``/``epv`` are the dilutions of precision
    (x100; not modelled here: UINT16_MAX, unknown), ``h_acc``/``v_acc`` the receiver's reported
    accuracies [mm]."""
    g = e.last_gps
    if g is None:  # no receiver (vision only)
        return v.mav.gps_raw_int_encode(0, d.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, 65535, 65535, 65535, 65535, 255)
    if gps_fix_type(e) == d.GPS_FIX_TYPE_NO_FIX:  # the receiver went silent: no position to show
        return v.mav.gps_raw_int_encode(int(e.t_us), d.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 65535,
                                        65535, 255)
    lat_deg, lon_deg, alt_m = f.to_global(*g.pos_ned_m)
    ints = _int32_fields(lat_deg * 1e7, lon_deg * 1e7, alt_m * 1000.0)
    if ints is None:
        return None
    vn, ve, _ = g.vel_ned_m_s
    gs = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000 if gs > 0.1 else 65535
    return v.mav.gps_raw_int_encode(g.time_us, g.fix_type, *ints, 65535, 65535, _clip(gs * 100, 0, 65534),
                                    cog, _clip(g.satellites, 0, 254), 0, _clip(g.eph_m * 1000, 0, 2**31 - 1),
                                    _clip(g.epv_m * 1000, 0, 2**31 - 1))


def _extended_sys_state(v: Any, now_s: float) -> Any:
    return v.mav.extended_sys_state_encode(d.MAV_VTOL_STATE_UNDEFINED, v.landed_state)


def _vfr_hud(v: Any, now_s: float) -> Any | None:
    s = v.state
    if s is None:
        return None
    vn, ve, vd = s.vel_ned_m_s
    alt = (v.frame.alt0_m if v.frame else 0.0) - s.pos_ned_m[2]
    heading = int(round(math.degrees(s.euler_rad[2]) % 360.0)) % 360
    return v.mav.vfr_hud_encode(0.0, math.hypot(vn, ve), heading, _clip(v.throttle_pct, 0, 100), alt, -vd)


def _servo_output(v: Any, now_s: float) -> Any:
    top = max(v.omega_max_rad_s, 1.0)
    pwm = [_clip(1000.0 + 1000.0 * w / top, 1000, 2000) if v.motors_armed else 1000 for w in v.omega_cmd]
    return v.mav.servo_output_raw_encode(int(now_s * 1e6) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def _mission_current(v: Any, now_s: float) -> Any:
    return mission_current_msg(v)


def _home_position(v: Any, now_s: float) -> Any | None:
    return home_position_msg(v)


def _autopilot_version(v: Any, now_s: float) -> Any:
    return autopilot_version_msg(v)


def _asmc_status(v: Any, now_s: float) -> Any | None:
    ctl = v.controller
    it = ctl.internals()
    sg = tuple(it.get("sigma", (0.0,) * 6))
    dh = tuple(it.get("d_hat", (0.0,) * 6))
    m = float(it.get("mass_hat_kg", v.design_mass_kg))
    k = tuple(it.get("inertia_scale", (1.0, 1.0, 1.0)))
    inertia = v.design_inertia_kg_m2
    ref = v.reference
    sp = ctl.setpoint
    # d_hat is a force/torque; the message carries it per unit mass / inertia
    lin = [dh[i] / m for i in range(3)]
    ang = [dh[3 + i] / max(inertia[i] * k[i], 1e-9) for i in range(3)]
    return v.mav.asmc_status_encode(
        int(now_s * 1e6), *sg[:6], lin, ang, m, m * v.g_m_s2, [inertia[i] * k[i] for i in range(3)],
        list(ref.pos_ned_m), list(ref.vel_ned_m_s), [sp.roll_rad, sp.pitch_rad, sp.yaw_rad],
        v.sat_bits, v.controller_id)


def _rotor_status(v: Any, now_s: float) -> Any:
    u = v.control_signals
    return v.mav.rotor_status_encode(int(now_s * 1e6), list(v.omega_cmd), [math.nan] * 4, u[0], list(u[1:]))


def _task_stats(v: Any, now_s: float) -> Any | None:
    return next_task_stats_msg(v, now_s)


def _estimator_status(v: Any, now_s: float) -> Any | None:
    """PX4's ESTIMATOR_STATUS from the fusion estimator (none with the pass-through of ``ideal``):
    flags say what is usable, the test ratios are the last innovation's ``nu^2 / (S gate^2)`` per
    source (> 1: rejected; horizontal: the larger of north and east), the accuracies the filter's
    1-sigma position (its error covariance, ``_Axis.cov``)."""
    e = v.estimator
    if e is None or not hasattr(e, "test_ratio"):
        return None
    ax = e.axes
    return v.mav.estimator_status_encode(
        int(round(max(now_s, 0.0) * 1e6)), _estimator_flags(e), _ratio(e, ("gps_vel",), (0, 1, 2)),
        _ratio(e, ("mocap", "gps_pos"), (0, 1)), _ratio(e, ("baro",), (2,)),
        0.0, 0.0, 0.0, math.sqrt(max(ax[0].cov(0, 0), ax[1].cov(0, 0), 0.0)),
        math.sqrt(max(ax[2].cov(0, 0), 0.0)))


def _estimator_flags(e: Any) -> int:
    """What the fusion estimator can give, as ESTIMATOR_STATUS_FLAGS; bits 1-512 have the same
    values and meanings in ArduPilot's EKF_STATUS_FLAGS."""
    flags = d.ESTIMATOR_ATTITUDE if e.att_ok else 0
    if e.ready:
        flags |= (d.ESTIMATOR_VELOCITY_HORIZ | d.ESTIMATOR_VELOCITY_VERT | d.ESTIMATOR_POS_HORIZ_REL
                  | d.ESTIMATOR_POS_VERT_ABS | d.ESTIMATOR_PRED_POS_HORIZ_REL)
        if e.fused["gps"]:
            flags |= d.ESTIMATOR_POS_HORIZ_ABS | d.ESTIMATOR_PRED_POS_HORIZ_ABS
    if e.fake_pos_ned_m is not None:  # no aiding: the held position is fused
        flags |= d.ESTIMATOR_CONST_POS_MODE
    return flags


def _ekf_status_report(v: Any, now_s: float) -> Any | None:
    """ArduPilot's EKF_STATUS_REPORT (ardupilotmega; MAVProxy's and Mission Planner's EKF
    indicator), from the fusion estimator (none with ``ideal``). As ArduPilot's EKF3 sends it, the
    "variance" fields are the square roots of the test ratios (< 0.5 good, 0.5-0.8 warning,
    >= 1 rejected); compass, terrain and airspeed are not gated here and read 0."""
    e = v.estimator
    if e is None or not hasattr(e, "test_ratio"):
        return None
    flags = _estimator_flags(e)
    if not e.att_ok:
        flags |= d.EKF_UNINITIALIZED
    if _ratio(e, ("gps_pos",), (0, 1)) > 1.0:  # the last GPS position was outside the gate (N or E)
        flags |= d.EKF_GPS_GLITCHING
    vel = math.sqrt(_ratio(e, ("gps_vel",), (0, 1, 2)))
    horiz = math.sqrt(_ratio(e, ("mocap", "gps_pos"), (0, 1)))
    vert = math.sqrt(_ratio(e, ("baro",), (2,)))
    return v.mav.ekf_status_report_encode(flags, vel, horiz, vert, 0.0, 0.0, 0.0)


def _ratio(e: Any, sources: tuple[str, ...], axes: tuple[int, ...]) -> float:
    """The largest last test ratio ``nu^2 / (S gate^2)`` of ``sources`` over ``axes`` (PX4's
    pos_horiz_ratio: north and east); the estimator's last ratio of any axis when it keeps no
    innovations."""
    inn = getattr(e, "innovation", None)
    if inn is None:
        return max(e.test_ratio[s] for s in sources)
    g2 = e.p.gate_sigma ** 2
    out = 0.0
    for s in sources:
        for i in axes:
            r = inn.get((s, i))
            if r is not None:
                out = max(out, r[0] * r[0] / (r[1] * g2))
    return out


def _vibration(v: Any, now_s: float) -> Any | None:
    """VIBRATION (common; ArduPilot's levels and clipping counts, ``modules/imu_monitor.py``);
    only with the modelled sensors (none with ``ideal``: no IMU model)."""
    mon = getattr(v, "imu_monitor", None)
    if mon is None or not mon.vibe_samples:
        return None
    x, y, z = mon.vibration_m_s2
    c = mon.clipping
    return v.mav.vibration_encode(int(round(max(now_s, 0.0) * 1e6)), x, y, z, c[0] & 0xFFFFFFFF,
                                  c[1] & 0xFFFFFFFF, 0)


def _estimator_innovations(v: Any, now_s: float) -> Any | None:
    """ESTIMATOR_INNOVATIONS (dialect): the fusion estimator's last innovation and variance per
    source and NED axis (NaN: never fused, or not for the estimator's ``INNOVATION_STALE_S``), its
    gate and the samples processed per source."""
    e = v.estimator
    inn = None if e is None else getattr(e, "innovation", None)
    if inn is None:
        return None
    nan2 = (math.nan, math.nan)
    rows = {s: [inn.get((s, i), nan2) for i in range(3)] for s in ("gps_pos", "gps_vel", "mocap")}
    b = inn.get(("baro", 2), nan2)
    f = e.fused
    cols = [[r[k] for r in rows[s]] for s in ("gps_pos", "gps_vel", "mocap") for k in (0, 1)]
    return v.mav.estimator_innovations_encode(
        int(round(max(now_s, 0.0) * 1e6)), *cols, b[0], b[1], e.p.gate_sigma,
        f["gps"] & 0xFFFFFFFF, f["mocap"] & 0xFFFFFFFF, f["baro"] & 0xFFFFFFFF)


_BUILDERS = {
    "SYS_STATUS": _sys_status,
    "ESTIMATOR_STATUS": _estimator_status,
    "EKF_STATUS_REPORT": _ekf_status_report,
    "ESTIMATOR_INNOVATIONS": _estimator_innovations,
    "VIBRATION": _vibration,
    "ATTITUDE": _attitude,
    "LOCAL_POSITION_NED": _local_position,
    "GLOBAL_POSITION_INT": _global_position,
    "GPS_RAW_INT": _gps_raw,
    "EXTENDED_SYS_STATE": _extended_sys_state,
    "VFR_HUD": _vfr_hud,
    "SERVO_OUTPUT_RAW": _servo_output,
    "MISSION_CURRENT": _mission_current,
    "HOME_POSITION": _home_position,
    "AUTOPILOT_VERSION": _autopilot_version,
    "ASMC_STATUS": _asmc_status,
    "ROTOR_STATUS": _rotor_status,
    "TASK_STATS": _task_stats,
}


# ---------------------------------------------------------------- messages sent on request too
def heartbeat_msg(v: Any) -> Any:
    """HEARTBEAT; system_status EMERGENCY after a sensor loss in flight (the motors were cut in
    the air), CRITICAL for a sensor loss on the ground or a GCS-link or battery failsafe."""
    if not v.sensor_ok:
        status = d.MAV_STATE_EMERGENCY if v.sensor_loss_in_flight else d.MAV_STATE_CRITICAL
    elif v.gcs_link.failsafe or v.battery_failsafe:
        status = d.MAV_STATE_CRITICAL
    elif v.armed:
        status = d.MAV_STATE_ACTIVE
    else:
        status = d.MAV_STATE_STANDBY
    return v.mav.heartbeat_encode(d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                  cm.base_mode_flags(v.mode, v.armed), v.mode, status, 3)


def mission_current_msg(v: Any) -> Any:
    """MISSION_CURRENT of the executor (a complete mission: its last item, state COMPLETE)."""
    ex = v.executor
    state = ex.state if v.mission.items else MISSION_STATE_NO_MISSION
    seq = min(ex.current, max(len(ex.items) - 1, 0))
    return v.mission.mission_current(seq, mission_state=state, mission_mode=1 if v.mode == cm.AUTO else 0)


def home_position_msg(v: Any) -> Any | None:
    f = v.frame
    if f is None:
        return None
    return encode(v.mav, "home_position", latitude=int(round(f.lat0_deg * 1e7)),
                  longitude=int(round(f.lon0_deg * 1e7)), altitude=int(round(f.alt0_m * 1000)),
                  x=0.0, y=0.0, z=0.0, q=[1.0, 0.0, 0.0, 0.0], approach_x=0.0, approach_y=0.0,
                  approach_z=0.0, time_usec=int(v.now_s * 1e6))


def autopilot_version_msg(v: Any) -> Any:
    return encode(v.mav, "autopilot_version", capabilities=CAPABILITIES,
                  flight_sw_version=FLIGHT_SW_VERSION, middleware_sw_version=0, os_sw_version=0,
                  board_version=0, flight_custom_version=b"asmcpy\0\0",
                  middleware_custom_version=bytes(8),
                  os_custom_version=bytes(8), vendor_id=0, product_id=0, uid=v.sysid, uid2=bytes(18))


class TaskStatsCycle:
    """The scheduler's statistics, one task per TASK_STATS message, cycling through the table.
    ``source(index)`` returns (i, task count, (name, rate_hz, budget_us, mean_us, max_us, p99_us,
    runs, overruns)) of task i = index modulo the count (the runtime's ``FlightStack.task_stat``)."""

    def __init__(self) -> None:
        self.source = None
        self.index = 0

    def next(self) -> tuple[int, int, tuple] | None:
        got = self.source(self.index) if self.source is not None else None
        if got is None:
            return None
        self.index = got[0] + 1
        return got


def next_task_stats_msg(v: Any, now_s: float) -> Any | None:
    nxt = v.task_stats.next()
    if nxt is None:
        return None
    i, n, rec = nxt
    name, rate_hz, budget_us, mean_us, max_us, p99_us, runs, overruns = rec
    return v.mav.task_stats_encode(int(now_s * 1e6), i, n, str(name).encode()[:16],
                                      float(rate_hz), float(budget_us), float(mean_us), float(max_us),
                                      float(p99_us),
                                      int(runs) & 0xFFFFFFFF, int(overruns) & 0xFFFFFFFF)
