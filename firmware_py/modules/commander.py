"""Commander: identity, flight modes and their MAVLink encoding, pre-arm checks, landed detector.

Identity and mode encoding (decision)
-------------------------------------
The vehicle reports ``HEARTBEAT.type = MAV_TYPE_QUADROTOR`` and ``autopilot =
MAV_AUTOPILOT_ARDUPILOTMEGA`` and encodes its flight mode as ArduCopter's ``custom_mode`` numbers
with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` set. Reason (see ``shared/reference/interop-notes.md``):
pymavlink/MAVProxy pick the mode table from the vehicle type for every non-PX4 autopilot
(quadrotor -> ArduCopter numbers) and MAVSDK picks it from the autopilot (ArduPilot -> ArduCopter
numbers), so this is the one identity for which both ask for AUTO as ``custom_mode = 3``. With
GENERIC they disagree, and the PX4 identity is untried. QGroundControl then uses its ArduPilot
plugin, which speaks the same numbers.

Modes (ArduCopter numbering; behaviour is ours):

===========  ===  ==========================================================================
STABILIZE      0  manual/stabilised: level attitude, hover thrust (no RC input exists, so no
                  throttle stick: armed on the ground it idles at MOT_SPIN_ARM)
ALT_HOLD       2  level, altitude held, horizontal velocity damped to zero
AUTO           3  mission (``mission_exec``)
GUIDED         4  position targets (SET_POSITION_TARGET_*), NAV_TAKEOFF
LOITER         5  hold position
RTL            6  climb to RTL_ALT, return above home, land
LAND           9  land here
BRAKE         17  hold position (MAVSDK's "hold" for ArduPilot)
===========  ===  ==========================================================================

An unknown ``custom_mode`` (or a DO_SET_MODE without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) is
answered MAV_RESULT_DENIED ("invalid parameter") with STATUSTEXT "No such mode"; a known mode
that cannot be entered now (AUTO with no mission, a position mode without home) gets
MAV_RESULT_FAILED with the reason.

Pre-arm checks (all must pass; a refused arm names the first failing one in STATUSTEXT,
"PreArm: ..."): a vehicle state has been received and is current (no sensor timeout), home is
known, the state is finite, level (tilt < 15 deg) and at rest (speed < 0.5 m/s), the vehicle is
not already flying, no mission upload is in progress, the simulated battery is above BATT_LOW_PCT
(when FS_BATT_ENABLE is on: a vehicle that would enter its low-battery failsafe at once does not
arm, as PX4's "low battery" and ArduPilot's battery pre-arm checks), and the mode allows arming
(not RTL/LAND). BRAKE is armable although ArduCopter's is not: MAVSDK's ``action.arm()`` switches an
ArduPilot vehicle that is in AUTO, RTL or LAND to its "hold" mode (BRAKE) and then arms, so a
vehicle that refused to arm in BRAKE could never be re-armed by MAVSDK after a mission or an RTL.
``force`` (param2 = 21196) skips them. The result also drives SYS_STATUS's
MAV_SYS_STATUS_PREARM_CHECK health bit (MAVSDK's ``is_armable``).

Landed detector: in a final descent (or when the controller is not airborne), the vehicle is
landed when its vertical speed is below 0.15 m/s and the collective thrust setpoint is below
LAND_THR_FRAC of the hover-thrust estimate, continuously for LAND_DET_S of simulated time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.topics import VehicleState

STABILIZE = 0
ALT_HOLD = 2
AUTO = 3
GUIDED = 4
LOITER = 5
RTL = 6
LAND = 9
BRAKE = 17

MODE_NAMES: dict[int, str] = {
    STABILIZE: "STABILIZE", ALT_HOLD: "ALT_HOLD", AUTO: "AUTO", GUIDED: "GUIDED", LOITER: "LOITER",
    RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE",
}
#: Modes in which the motors may be armed.
ARMABLE_MODES = frozenset({STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, BRAKE})
#: Modes that need a position (home / global frame).
POSITION_MODES = frozenset({AUTO, GUIDED, LOITER, RTL, BRAKE})

FORCE_MAGIC = 21196

# MAV_MODE_FLAG bits
MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MODE_FLAG_GUIDED_ENABLED = 8
MODE_FLAG_STABILIZE_ENABLED = 16
MODE_FLAG_SAFETY_ARMED = 128


def mode_name(mode: int) -> str:
    return MODE_NAMES.get(mode, f"MODE{mode}")


def base_mode_flags(mode: int, armed: bool) -> int:
    """HEARTBEAT.base_mode for ``mode`` (ArduPilot sets the same informative bits)."""
    flags = MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAG_STABILIZE_ENABLED
    if mode in (AUTO, GUIDED, RTL, LAND, LOITER, BRAKE):
        flags |= MODE_FLAG_GUIDED_ENABLED
    if armed:
        flags |= MODE_FLAG_SAFETY_ARMED
    return flags


def parse_mode_request(base_mode: float, custom_mode: float) -> int | None:
    """Mode number asked for by DO_SET_MODE / SET_MODE; None if invalid or unknown (NaN-safe)."""
    if not (math.isfinite(base_mode) and math.isfinite(custom_mode)):
        return None
    if not int(base_mode) & MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    if custom_mode != int(custom_mode):
        return None
    m = int(custom_mode)
    return m if m in MODE_NAMES else None


@dataclass(frozen=True)
class ArmContext:
    """Inputs of the pre-arm checks (units in the names)."""

    have_state: bool
    sensor_ok: bool
    home_known: bool
    state: VehicleState | None
    flying: bool
    upload_in_progress: bool
    mode: int
    battery_pct: float = 100.0
    #: BATT_LOW_PCT when the battery failsafe is on (FS_BATT_ENABLE != 0), else None (no check)
    battery_low_pct: float | None = None


TILT_MAX_ARM_RAD = math.radians(15.0)
SPEED_MAX_ARM_M_S = 0.5


def prearm_failure(ctx: ArmContext) -> str | None:
    """First failing pre-arm check as a short reason, or None when the vehicle may arm."""
    if not ctx.have_state:
        return "no vehicle state yet"
    if not ctx.sensor_ok:
        return "sensor timeout"
    if not ctx.home_known:
        return "no home position"
    s = ctx.state
    assert s is not None
    vals = s.pos_ned_m + s.vel_ned_m_s + s.euler_rad + s.euler_rate_rad_s
    if not all(math.isfinite(v) for v in vals):
        return "state not finite"
    tilt = math.acos(max(-1.0, min(1.0, math.cos(s.euler_rad[0]) * math.cos(s.euler_rad[1]))))
    if tilt > TILT_MAX_ARM_RAD:
        return f"not level ({math.degrees(tilt):.0f} deg)"
    if math.sqrt(sum(v * v for v in s.vel_ned_m_s)) > SPEED_MAX_ARM_M_S:
        return "vehicle moving"
    if ctx.flying:
        return "already flying"
    if ctx.upload_in_progress:
        return "mission upload in progress"
    if ctx.battery_low_pct is not None and ctx.battery_pct <= ctx.battery_low_pct:
        return f"battery low ({ctx.battery_pct:.0f} %)"
    if ctx.mode not in ARMABLE_MODES:
        return f"mode {mode_name(ctx.mode)} not armable"
    return None


class LandDetector:
    """Landed = slow vertically with low thrust for ``hold_s`` (simulated time)."""

    def __init__(self) -> None:
        self._since_s: float | None = None

    def reset(self) -> None:
        self._since_s = None

    def update(self, now_s: float, *, active: bool, vz_m_s: float, thrust_n: float, hover_n: float,
               thr_frac: float, hold_s: float) -> bool:
        if not active or abs(vz_m_s) > 0.15 or thrust_n > thr_frac * hover_n:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = now_s
        return now_s - self._since_s >= hold_s
