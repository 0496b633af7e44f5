"""Autopilot profiles: what the ground station must know about the autopilot it talks to.

A profile is chosen from the vehicle's HEARTBEAT (autopilot, type) and its AUTOPILOT_VERSION:

* ``asmc``: the project's own firmware. It identifies as an ArduPilot quadrotor (ArduCopter mode
  numbers, item 0 = home) and is told apart by AUTOPILOT_VERSION.flight_custom_version, which
  starts with ``b"asmcpy"``. Parameters in SI units; it streams the project's dialect
  (ASMC_STATUS, ROTOR_STATUS) and its report reference is the minimum-jerk planner.
* ``arducopter``: MAV_AUTOPILOT_ARDUPILOTMEGA with a multirotor type and anything else (or no)
  AUTOPILOT_VERSION. Arms in GUIDED/LOITER/STABILIZE (not AUTO, RTL, LAND); AUTO plus
  MISSION_START starts a mission from the ground; stores altitudes in cm, INT frames as their
  non-INT twins, item 0 as its own home; a final NAV_LAND reports no MISSION_ITEM_REACHED.
  LAND_SPEED, WPNAV_RADIUS, WPNAV_SPEED, RTL_ALT are in cm or cm/s.
* ``px4``: MAV_AUTOPILOT_PX4 multicopter. Modes are main/sub modes packed into custom_mode
  (main << 16 | sub << 24; DO_SET_MODE param2 = main, param3 = sub); arms in HOLD (AUTO.LOITER);
  entering AUTO.MISSION while armed starts the mission; no home item in the mission.

Everything here is data; `detect()` is the only logic, so a profile can be forced by name
(``--autopilot``) and unit-tested without a link.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MULTIROTOR_TYPES = frozenset({2, 3, 4, 13, 14, 15})  # QUADROTOR, COAXIAL, HELICOPTER, HEXA, OCTO, TRI
PROJECT_CUSTOM_VERSION = b"asmcpy"

# MAV_CMD numbers used below
_WAYPOINT, _LOITER_TIME, _RTL, _LAND, _TAKEOFF = 16, 19, 20, 21, 22
_DO_JUMP, _DO_CHANGE_SPEED = 177, 178

#: Params the MAVLink spec marks reserved/empty per command (1-based index; 5-7 are x, y, z).
SPEC_UNUSED_PARAMS: dict[int, frozenset[int]] = {
    _LAND: frozenset({3}),
    _TAKEOFF: frozenset({2, 3}),
    _RTL: frozenset({1, 2, 3, 4, 5, 6, 7}),
    _DO_JUMP: frozenset({3, 4, 5, 6, 7}),
    _DO_CHANGE_SPEED: frozenset({4, 5, 6, 7}),
}

#: What ArduCopter stores of each command (AP_Mission's packing): everything else is dropped and
#: comes back as 0 (or as ArduCopter's own value), so it is not a difference.
_ARDUCOPTER_IGNORED: dict[int, frozenset[int]] = {
    _WAYPOINT: frozenset({2, 3, 4}),
    _LOITER_TIME: frozenset({2, 3, 4}),
    _LAND: frozenset({1, 2, 3, 4}),
    _TAKEOFF: frozenset({1, 2, 3, 4, 5, 6}),
    _RTL: frozenset({1, 2, 3, 4, 5, 6, 7}),
    _DO_JUMP: frozenset({3, 4, 5, 6, 7}),
    _DO_CHANGE_SPEED: frozenset({3, 4, 5, 6, 7}),
}


@dataclass(frozen=True)
class Mode:
    """A flight mode: `custom_mode` as HEARTBEAT reports it, `set_params` for DO_SET_MODE p1..p3."""

    name: str
    custom_mode: int
    set_params: tuple[float, float, float]


@dataclass(frozen=True)
class UnitParam:
    """A common quantity, the autopilot's parameter for it and the factor to SI (value * si = SI)."""

    name: str
    si_per_unit: float
    unit: str


def _apm(name: str, number: int) -> Mode:
    return Mode(name, number, (1.0, float(number), 0.0))


def _px4(name: str, main: int, sub: int = 0) -> Mode:
    return Mode(name, (main << 16) | (sub << 24), (1.0, float(main), float(sub)))


_ARDUCOPTER_MODES = tuple(
    _apm(n, k)
    for n, k in (
        ("STABILIZE", 0),
        ("ALT_HOLD", 2),
        ("AUTO", 3),
        ("GUIDED", 4),
        ("LOITER", 5),
        ("RTL", 6),
        ("LAND", 9),
        ("POSHOLD", 16),
        ("BRAKE", 17),
        ("SMART_RTL", 21),
    )
)
_PX4_MODES = (
    _px4("MANUAL", 1),
    _px4("ALTCTL", 2),
    _px4("POSCTL", 3),
    _px4("HOLD", 4, 3),
    _px4("AUTO", 4, 4),
    _px4("RTL", 4, 5),
    _px4("LAND", 4, 6),
    _px4("TAKEOFF", 4, 2),
    _px4("OFFBOARD", 6),
    _px4("STABILIZED", 7),
)


@dataclass(frozen=True)
class Profile:
    """What differs between autopilots, as data (see the module docstring)."""

    name: str
    label: str
    modes: tuple[Mode, ...]
    arm_mode: str  # switched to before arming when the current mode does not arm
    not_armable: frozenset[str]  # modes `fly` does not arm in (refused there, or no position checks)
    mission_start: bool  # send MISSION_START after AUTO
    home_is_item0: bool
    final_land_reports_reached: bool
    units: Mapping[str, UnitParam]  # "land_speed", "wp_radius", "wp_speed", "rtl_alt"
    alt_quantum_m: float  # storage resolution of altitudes (0 = float32)
    folds_int_frames: bool  # stores GLOBAL_INT as GLOBAL, RELATIVE_ALT_INT as RELATIVE_ALT
    item0_is_vehicle_home: bool  # item 0 comes back as the vehicle's own home
    ignored_params: Mapping[int, frozenset[int]] = field(default_factory=dict)
    project_streams: bool = False  # ASMC_STATUS / ROTOR_STATUS (project dialect)
    minimum_jerk_reference: bool = False  # the report rebuilds the project's planner

    def mode(self, name: str) -> Mode:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(f"{self.label} has no mode {name}")

    def mode_name(self, custom_mode: int) -> str:
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m.name
        if self.name == "px4":
            return f"MODE{(custom_mode >> 16) & 0xFF}.{(custom_mode >> 24) & 0xFF}"
        return f"MODE{custom_mode}"

    def unused_params(self, command: int) -> frozenset[int]:
        return SPEC_UNUSED_PARAMS.get(command, frozenset()) | self.ignored_params.get(command, frozenset())

    def to_si(self, quantity: str, params: Mapping[str, float]) -> float | None:
        """The value of a common quantity in SI units from the vehicle's parameters, or None."""
        up = self.units.get(quantity)
        if up is None or up.name not in params:
            return None
        return float(params[up.name]) * up.si_per_unit


ASMC = Profile(
    name="asmc",
    label="asmc-quad (project firmware)",
    modes=_ARDUCOPTER_MODES,
    arm_mode="LOITER",
    not_armable=frozenset({"RTL", "LAND"}),
    mission_start=True,
    home_is_item0=True,
    final_land_reports_reached=True,
    units={
        "land_speed": UnitParam("LAND_SPEED", 1.0, "m/s"),
        "wp_radius": UnitParam("MIS_ACC_RAD_M", 1.0, "m"),
        "wp_speed": UnitParam("MIS_SPEED_M_S", 1.0, "m/s"),
    },
    alt_quantum_m=0.0,
    folds_int_frames=False,
    item0_is_vehicle_home=False,
    project_streams=True,
    minimum_jerk_reference=True,
)
ARDUCOPTER = Profile(
    name="arducopter",
    label="ArduCopter",
    modes=_ARDUCOPTER_MODES,
    arm_mode="GUIDED",
    # STABILIZE / ALT_HOLD arm without a position, and AUTO is then refused ("requires position"):
    # arming in GUIDED lets ArduCopter's own pre-arm position checks hold the arm until it is ready
    not_armable=frozenset({"AUTO", "RTL", "LAND", "SMART_RTL", "BRAKE", "STABILIZE", "ALT_HOLD"}),
    mission_start=True,
    home_is_item0=True,
    final_land_reports_reached=False,
    units={
        "land_speed": UnitParam("LAND_SPEED", 0.01, "cm/s"),
        "wp_radius": UnitParam("WPNAV_RADIUS", 0.01, "cm"),
        "wp_speed": UnitParam("WPNAV_SPEED", 0.01, "cm/s"),
        "rtl_alt": UnitParam("RTL_ALT", 0.01, "cm"),
    },
    alt_quantum_m=0.01,
    folds_int_frames=True,
    item0_is_vehicle_home=True,
    ignored_params=_ARDUCOPTER_IGNORED,
)
PX4 = Profile(
    name="px4",
    label="PX4 multicopter",
    modes=_PX4_MODES,
    arm_mode="HOLD",
    not_armable=frozenset({"RTL", "LAND"}),
    mission_start=False,
    home_is_item0=False,
    final_land_reports_reached=False,
    units={
        "land_speed": UnitParam("MPC_LAND_SPEED", 1.0, "m/s"),
        "wp_radius": UnitParam("NAV_ACC_RAD", 1.0, "m"),
        "wp_speed": UnitParam("MPC_XY_CRUISE", 1.0, "m/s"),
        "rtl_alt": UnitParam("RTL_RETURN_ALT", 1.0, "m"),
    },
    alt_quantum_m=0.0,
    folds_int_frames=False,
    item0_is_vehicle_home=False,
)
PROFILES = {p.name: p for p in (ASMC, ARDUCOPTER, PX4)}


class UnsupportedAutopilot(ValueError):
    """The vehicle is no autopilot the ground station knows how to fly (one line)."""


def custom_version(msg: Any) -> bytes:
    """AUTOPILOT_VERSION.flight_custom_version as bytes (pymavlink gives a list of ints or bytes)."""
    v = getattr(msg, "flight_custom_version", b"")
    if isinstance(v, str):
        return v.encode("latin-1")
    return bytes(v)


def detect(autopilot: int, mav_type: int, autopilot_version: Any | None = None) -> Profile:
    """The profile for a HEARTBEAT's (autopilot, type) and the AUTOPILOT_VERSION (or None)."""
    if autopilot_version is not None and custom_version(autopilot_version).startswith(PROJECT_CUSTOM_VERSION):
        return ASMC
    if mav_type not in MULTIROTOR_TYPES:
        raise UnsupportedAutopilot(f"vehicle type {mav_type} is not a multirotor (autopilot {autopilot})")
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUCOPTER
    if autopilot == MAV_AUTOPILOT_PX4:
        return PX4
    raise UnsupportedAutopilot(f"autopilot {autopilot} is neither ArduPilot (3) nor PX4 (12)")


def by_name(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise UnsupportedAutopilot(
            f"unknown autopilot profile '{name}' (one of {', '.join(PROFILES)})"
        ) from None
