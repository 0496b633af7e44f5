"""Flight record: everything the report needs, from a live link or a .tlog (one reader for both).

See ground_station.report for the time base and what is recorded."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground_station.missionfile import MissionItem, from_wire

COPTER_MODE_AUTO = 3

#: The fields of the project's dialect messages the record keeps (mavlink_defs/asmc.xml).
ASMC_STATUS_FIELDS = ("sigma_x", "sigma_y", "sigma_z", "sigma_roll", "sigma_pitch", "sigma_yaw",
                      "dist_hat_lin", "dist_hat_ang", "mass_hat_kg", "hover_thrust_n", "pos_ref_ned",
                      "att_ref", "sat_flags", "controller_id")
ROTOR_STATUS_FIELDS = ("omega_cmd", "omega_meas", "thrust_n", "torque_nm")

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
ARDUCOPTER_MODES = {
    0: "STABILIZE",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    9: "LAND",
    17: "BRAKE",
}
from ground_station.profiles import ASMC, Profile, UnsupportedAutopilot, by_name, detect  # noqa: E402

_STAMPED_MS = ("ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")
_STAMPED_US_SINCE_BOOT = ("ASMC_STATUS", "ROTOR_STATUS", "TASK_STATS", "ESTIMATOR_STATUS",
                          "ESTIMATOR_INNOVATIONS")
#: ESTIMATOR_STATUS (common; PX4's and the project's firmware) and ESTIMATOR_INNOVATIONS (dialect)
ESTIMATOR_STATUS_FIELDS = ("flags", "vel_ratio", "pos_horiz_ratio", "pos_vert_ratio", "pos_horiz_accuracy",
                           "pos_vert_accuracy")
INNOVATION_FIELDS = ("gps_pos_innov", "gps_pos_innov_var", "gps_vel_innov", "gps_vel_innov_var",
                     "ev_pos_innov", "ev_pos_innov_var", "baro_innov", "baro_innov_var", "gate_sigma",
                     "gps_count", "ev_count", "baro_count")
_EVENTS = ("HEARTBEAT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT")


class ReportError(ValueError):
    """The log cannot be analysed (one line)."""


def mode_name(custom_mode: int) -> str:
    return ARDUCOPTER_MODES.get(custom_mode, f"MODE{custom_mode}")


@dataclass
class FlightRecord:
    """Everything the report needs, collected from a message stream (live or log)."""

    vehicle_sysid: int | None = None
    t_vehicle_s: float | None = None
    t_first_wall_s: float | None = None
    t_last_wall_s: float | None = None
    messages: int = 0
    mission: list[MissionItem] = field(default_factory=list)
    uploaded: list[MissionItem] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    gpos: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, lat, lon, rel_alt_m
    lpos: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, z (NED m)
    att: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, roll, pitch, yaw rad
    lvel: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, vx, vy, vz (NED m/s)
    # SIM_STATE (a simulator's truth, from any sender): t, lat, lon [deg], alt [m AMSL], vn, ve,
    # vd [m/s], roll, pitch, yaw [rad]. SIM_STATE has no time field: t is the time_boot_ms of a
    # SYSTEM_TIME the same sender sent just before it (the project's plant stamps its truth so),
    # else the vehicle's last time stamp (up to one stream period late); truth_vehicle_t holds
    # the latter for every row, truth_stamped how many rows the sender stamped
    truth: list[tuple[float, ...]] = field(default_factory=list)
    truth_vehicle_t: list[float | None] = field(default_factory=list)
    truth_stamped: int = 0
    truth_source: str = "SIM_STATE"  # or ArduPilot's SIMSTATE (position and attitude only)
    est_status: list[dict[str, Any]] = field(default_factory=list)  # ESTIMATOR_STATUS rows (+ "t")
    innovations: list[dict[str, Any]] = field(default_factory=list)  # ESTIMATOR_INNOVATIONS rows
    # VIBRATION (common; ArduPilot, PX4 and the project's firmware): t, level x, y, z [m/s^2],
    # clipping counts of IMU 1-3 (at the vehicle time of the last stamped message)
    vibration: list[tuple[float, float, float, float, int, int, int]] = field(default_factory=list)
    asmc: list[dict[str, Any]] = field(default_factory=list)
    rotor: list[dict[str, Any]] = field(default_factory=list)
    heartbeats: list[tuple[float, int, bool]] = field(default_factory=list)  # t, custom_mode, armed
    autopilot: int | None = None  # HEARTBEAT.autopilot / .type of the vehicle
    mav_type: int | None = None
    autopilot_version: Any | None = None  # the vehicle's AUTOPILOT_VERSION, if any
    profile_name: str | None = None  # set by `fly` (the profile it flew with)
    current: list[tuple[float, int]] = field(default_factory=list)  # t, seq (changes only)
    reached: list[tuple[float, int]] = field(default_factory=list)  # t, seq (first each)
    statustext: list[tuple[float, str]] = field(default_factory=list)
    home: tuple[float, float, float] | None = None  # HOME_POSITION lat, lon [deg], alt [m AMSL]
    stamps: list[float] = field(default_factory=list)  # every vehicle time stamp seen [s]
    _count_vehicle: int | None = None
    _items_vehicle: dict[int, MissionItem] = field(default_factory=dict)
    _count_gcs: int | None = None
    _items_gcs: dict[int, MissionItem] = field(default_factory=dict)
    _pending: list[Any] = field(default_factory=list)
    _truth_stamp: tuple[int, tuple[int, int], float] | None = None  # message no., sender, t [s]

    def _is_vehicle(self, msg: Any) -> bool:
        return self.vehicle_sysid is not None and msg.get_srcSystem() == self.vehicle_sysid

    def feed(self, msg: Any, t_wall_s: float | None = None) -> None:
        """Take one decoded message (t_wall_s: log or receive time, seconds since the epoch)."""
        mtype = msg.get_type()
        if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
            return
        self.messages += 1
        if t_wall_s is not None:
            if self.t_first_wall_s is None:
                self.t_first_wall_s = t_wall_s
            self.t_last_wall_s = t_wall_s
        if mtype == "HEARTBEAT" and self.vehicle_sysid is None:
            if msg.type != MAV_TYPE_GCS and msg.autopilot != MAV_AUTOPILOT_INVALID:
                self.vehicle_sysid = msg.get_srcSystem()
                self.autopilot, self.mav_type = int(msg.autopilot), int(msg.type)
        if mtype == "SYSTEM_TIME":
            self._truth_stamp = (self.messages, (msg.get_srcSystem(), msg.get_srcComponent()),
                                 msg.time_boot_ms * 1e-3)
        if mtype == "SIM_STATE":
            self._sim_state(msg)
            return
        if mtype == "SIMSTATE":  # ArduPilot's SITL: its truth in the vehicle's own stream
            if self.truth_source == "SIMSTATE" or not self.truth:  # SIM_STATE, when there, wins
                self._simstate(msg)
            return
        src_vehicle = self._is_vehicle(msg)
        if not src_vehicle:
            self._feed_gcs(msg, mtype)
            return
        first_stamp = self.t_vehicle_s is None
        if mtype in _STAMPED_MS and hasattr(msg, "time_boot_ms"):
            self.t_vehicle_s = msg.time_boot_ms * 1e-3
        elif mtype in _STAMPED_US_SINCE_BOOT:
            self.t_vehicle_s = msg.time_usec * 1e-6
        if self.t_vehicle_s is not None and (not self.stamps or self.stamps[-1] != self.t_vehicle_s):
            self.stamps.append(self.t_vehicle_s)
        if first_stamp and self.t_vehicle_s is not None and self._pending:
            pending, self._pending = self._pending, []
            for m in pending:  # events seen before any time stamp: at the first stamp
                self._vehicle_msg(m, m.get_type(), self.t_vehicle_s)
        if self.t_vehicle_s is None and mtype in _EVENTS:
            self._pending.append(msg)
        self._vehicle_msg(msg, mtype, self.t_vehicle_s)

    def _sim_state(self, msg: Any) -> None:
        if self.truth_source != "SIM_STATE":  # a log with both: the full truth replaces SIMSTATE's
            self.truth, self.truth_vehicle_t, self.truth_source = [], [], "SIM_STATE"
        ts = self._truth_stamp
        own = ts is not None and ts[0] == self.messages - 1 and ts[1] == (msg.get_srcSystem(),
                                                                          msg.get_srcComponent())
        t = ts[2] if own else self.t_vehicle_s
        if t is None:
            return
        lat = msg.lat_int * 1e-7 if getattr(msg, "lat_int", 0) else msg.lat
        lon = msg.lon_int * 1e-7 if getattr(msg, "lon_int", 0) else msg.lon
        self.truth.append((t, lat, lon, msg.alt, msg.vn, msg.ve, msg.vd, msg.roll, msg.pitch, msg.yaw))
        self.truth_vehicle_t.append(self.t_vehicle_s)
        self.truth_stamped += own

    def _simstate(self, msg: Any) -> None:
        """ArduPilot's SIMSTATE (ardupilotmega): lat/lng [degE7] and attitude [rad] only -- no
        altitude, no velocity (NaN in the row); unstamped: at the vehicle's last time stamp."""
        if self.t_vehicle_s is None:
            return
        nan = math.nan
        self.truth.append((self.t_vehicle_s, msg.lat * 1e-7, msg.lng * 1e-7, nan, nan, nan, nan,
                           msg.roll, msg.pitch, msg.yaw))
        self.truth_vehicle_t.append(self.t_vehicle_s)
        self.truth_source = "SIMSTATE"

    def _vehicle_msg(self, msg: Any, mtype: str, t: float | None) -> None:
        if mtype == "MISSION_COUNT" and getattr(msg, "mission_type", 0) == 0:
            self._count_vehicle = int(msg.count)
            self._items_vehicle = {}
        elif mtype == "MISSION_ITEM_INT" and getattr(msg, "mission_type", 0) == 0:
            self._items_vehicle[int(msg.seq)] = from_wire(msg)
            self._complete_vehicle()
        elif mtype == "PARAM_VALUE":
            self.params[str(msg.param_id)] = float(msg.param_value)
        elif mtype == "AUTOPILOT_VERSION":
            self.autopilot_version = msg
        elif mtype == "HOME_POSITION":
            self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif t is None:
            return
        elif mtype == "GLOBAL_POSITION_INT":
            self.gpos.append((t, msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt * 1e-3))
        elif mtype == "LOCAL_POSITION_NED":
            self.lpos.append((t, msg.x, msg.y, msg.z))
            self.lvel.append((t, msg.vx, msg.vy, msg.vz))
        elif mtype == "ATTITUDE":
            self.att.append((t, msg.roll, msg.pitch, msg.yaw))
        elif mtype == "ASMC_STATUS":
            self.asmc.append({"t": t, **{k: getattr(msg, k) for k in ASMC_STATUS_FIELDS}})
        elif mtype == "ROTOR_STATUS":
            self.rotor.append({"t": t, **{k: getattr(msg, k) for k in ROTOR_STATUS_FIELDS}})
        elif mtype == "ESTIMATOR_STATUS":
            self.est_status.append({"t": t, **{k: getattr(msg, k) for k in ESTIMATOR_STATUS_FIELDS}})
        elif mtype == "ESTIMATOR_INNOVATIONS":
            self.innovations.append({"t": t, **{k: getattr(msg, k) for k in INNOVATION_FIELDS}})
        elif mtype == "VIBRATION":
            self.vibration.append((t, float(msg.vibration_x), float(msg.vibration_y), float(msg.vibration_z),
                                   int(msg.clipping_0), int(msg.clipping_1), int(msg.clipping_2)))
        elif mtype == "HEARTBEAT":
            armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            if not self.heartbeats or self.heartbeats[-1][1:] != (msg.custom_mode, armed):
                self.heartbeats.append((t, int(msg.custom_mode), armed))
        elif mtype == "MISSION_CURRENT":
            if not self.current or self.current[-1][1] != msg.seq:
                self.current.append((t, int(msg.seq)))
        elif mtype == "MISSION_ITEM_REACHED":
            if not any(s == msg.seq and t - tr < 1.0 for tr, s in self.reached):
                self.reached.append((t, int(msg.seq)))
        elif mtype == "STATUSTEXT":
            self.statustext.append((t, str(msg.text)))

    def _feed_gcs(self, msg: Any, mtype: str) -> None:
        # what a ground station sent: the mission it uploaded
        if mtype == "MISSION_COUNT" and getattr(msg, "mission_type", 0) == 0:
            self._count_gcs = int(msg.count)
            self._items_gcs = {}
        elif mtype == "MISSION_ITEM_INT" and getattr(msg, "mission_type", 0) == 0:
            self._items_gcs[int(msg.seq)] = from_wire(msg)
            if self._count_gcs is not None and len(self._items_gcs) == self._count_gcs:
                self.uploaded = [self._items_gcs[i] for i in range(self._count_gcs)]

    def _complete_vehicle(self) -> None:
        n = self._count_vehicle
        if n is not None and n > 0 and all(i in self._items_vehicle for i in range(n)):
            self.mission = [self._items_vehicle[i] for i in range(n)]

    def profile(self) -> Profile:
        """The autopilot that flew: as `fly` identified it, else from HEARTBEAT/AUTOPILOT_VERSION
        (a log with the project's ASMC_STATUS is the project's firmware)."""
        if self.profile_name is not None:
            return by_name(self.profile_name)
        if self.asmc or self.autopilot is None:
            return ASMC
        try:
            return detect(self.autopilot, self.mav_type or 0, self.autopilot_version)
        except UnsupportedAutopilot:
            return ASMC

    def mode_name(self, custom_mode: int) -> str:
        return self.profile().mode_name(custom_mode)

    def mission_items(self) -> list[MissionItem]:
        return self.mission or self.uploaded


def read_log(path: str | os.PathLike[str]) -> FlightRecord:
    """Decode a .tlog (our dialect) into a FlightRecord."""
    import mavlink_defs

    path = Path(path)
    if not path.is_file():
        raise ReportError(f"{path}: file not found")
    conn = mavlink_defs.mavlink_connection(str(path), robust_parsing=True)
    rec = FlightRecord()
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            rec.feed(m, getattr(m, "_timestamp", None))
    finally:
        conn.close()
    if rec.messages == 0:
        raise ReportError(f"{path}: no MAVLink messages in the log")
    return rec
