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
"PreArm: ..."): a vehicle state has been received and is current (no sensor timeout), the state
estimator is ready (the fusion estimator of the modelled sensors: attitude initialised and a
position source fused within the last second; "estimator not ready"), home is known, the state is
finite, level (tilt < 15 deg) and at rest (speed < 0.5 m/s), the vehicle is
not already flying, no mission upload is in progress, the simulated battery is above BATT_LOW_PCT
(when FS_BATT_ENABLE is on: a vehicle that would enter its low-battery failsafe at once does not
arm, as PX4's "low battery" and ArduPilot's battery pre-arm checks), and the mode allows arming
(not RTL/LAND). BRAKE is armable although ArduCopter's is not: MAVSDK's ``action.arm()`` switches an
ArduPilot vehicle that is in AUTO, RTL or LAND to its "hold" mode (BRAKE) and then arms, so a
vehicle that refused to arm in BRAKE could never be re-armed by MAVSDK after a mission or an RTL.
``force`` (param2 = 21196) skips them. The result also drives SYS_STATUS's
MAV_SYS_STATUS_PREARM_CHECK health bit (MAVSDK's ``is_armable``).

Landed detector (:class:`LandDetector`, after PX4's multicopter land detector): armed in a final
descent, the vehicle is landed when, continuously for LAND_DET_S of simulated time,

- the collective thrust setpoint is below LAND_THR_FRAC of the hover-thrust estimate (the rotors
  do not carry the weight), and
- the estimated vertical speed is below :data:`LAND_VZ_MAX_M_S` (0.25 m/s, PX4's
  LNDMC_Z_VEL_MAX) and the horizontal speed below :data:`LAND_VXY_MAX_M_S` (1.5 m/s,
  LNDMC_XY_VEL_MAX), and
- the body rates are below :data:`LAND_ROT_MAX_RAD_S` (20 deg/s, LNDMC_ROT_MAX), and
- the estimated vertical acceleration is below ``(1 - LAND_THR_FRAC) g / 2`` (1.5 m/s^2 by
  default): with less than LAND_THR_FRAC of the hover thrust a vehicle in the air accelerates
  down at ``(1 - LAND_THR_FRAC) g`` or more; only the ground's reaction holds it at rest. This
  check, from the accelerometer, does not depend on the velocity estimate (PX4's free-fall test
  plays that part): a velocity estimate that is wrong at low thrust cannot make a falling vehicle
  "landed".

Its first stage, ground contact (:meth:`LandDetector.ground_contact`, PX4's): in a final descent
with the thrust setpoint below LAND_THR_FRAC of the hover thrust, the position step levels the
attitude setpoint (PX4 zeroes the horizontal thrust on ground contact). At the controller's thrust
floor the setpoint's direction is otherwise that of a force of a few hundredths of a newton: after
a 1 m/s touchdown it tilted to 35 deg, the mixer raised the collective to hold it and the vehicle
tumbled and hopped on the ground (docs/sensors.md, "Touchdown and the landed detector").

Margins over the estimate's excursions on the ground from 1 s after touchdown (measured,
in-process AUTO missions, 0.5 kg): ``mocap`` |vz| <= 0.004 m/s, horizontal <= 0.006 m/s, |az|
<= 0.05 m/s^2, rates <= 1.3 deg/s; ``gps`` |vz| <= 0.19 m/s, horizontal <= 1.0 m/s, |az| <= 0.14
m/s^2, rates <= 1.4 deg/s (the old 0.15 m/s limit sat inside the gps excursions). Touchdown to
disarm (LAND_DET_S 1 s) at a 1 m/s touchdown with the ground-contact stage: ``ideal`` 1.01 s,
``mocap`` 1.23-1.25 s (seeds 1-10), ``gps`` 1.04-3.3 s (seeds 0-5); before it ``mocap`` took
1.2-5.1 s and hopped up to 6 cm (``tests/sitl/test_sensors.py``,
``tests/firmware_py/test_land_detector.py``).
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
    estimator_ready: bool = True
    #: BATT_LOW_PCT when the battery failsafe is on (FS_BATT_ENABLE != 0), else None (no check)
    battery_low_pct: float | None = None
    #: fix type of the GPS receiver's last fix (3 = 3D), None without a receiver (ideal, mocap)
    gps_fix_type: int | None = None
    #: why the two IMUs do not count as consistent (modules/imu_monitor.py), None when they do
    #: or there is only one
    imu_inconsistent: str | None = None


TILT_MAX_ARM_RAD = math.radians(15.0)
SPEED_MAX_ARM_M_S = 0.5


def prearm_failure(ctx: ArmContext) -> str | None:
    """First failing pre-arm check as a short reason, or None when the vehicle may arm."""
    if not ctx.have_state:
        return "no vehicle state yet"
    if not ctx.sensor_ok:
        return "sensor timeout"
    if ctx.imu_inconsistent is not None:  # ArduPilot: "Accels inconsistent" / "Gyros inconsistent"
        return ctx.imu_inconsistent
    if ctx.gps_fix_type is not None and ctx.gps_fix_type < 3:  # ArduPilot: "GPS 1: Bad fix"
        return f"GPS fix too low (fix type {ctx.gps_fix_type}, need 3D)"
    if not ctx.estimator_ready:
        return "estimator not ready"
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


#: Landed detector limits (PX4's LNDMC_Z_VEL_MAX, LNDMC_XY_VEL_MAX, LNDMC_ROT_MAX defaults).
LAND_VZ_MAX_M_S = 0.25
LAND_VXY_MAX_M_S = 1.5
LAND_ROT_MAX_RAD_S = math.radians(20.0)


class LandDetector:
    """Landed = all the conditions of the module docstring for ``hold_s`` (simulated time).
    ``blocker``: the condition that last failed ("" while they hold), for diagnostics."""

    def __init__(self) -> None:
        self._since_s: float | None = None
        self.blocker = "inactive"

    def reset(self) -> None:
        self._since_s = None
        self.blocker = "inactive"

    def _blocker(self, active: bool, vel_ned_m_s, accel_down_m_s2: float, rates_body_rad_s, thrust_n: float,
                 hover_n: float, thr_frac: float, g_m_s2: float) -> str:
        if not active:
            return "inactive"
        if not all(math.isfinite(x) for x in (*vel_ned_m_s, accel_down_m_s2, *rates_body_rad_s, thrust_n,
                                               hover_n)):
            return "non-finite input"  # a broken estimate never counts as landed
        if thrust_n > thr_frac * hover_n:
            return "thrust"
        if abs(vel_ned_m_s[2]) > LAND_VZ_MAX_M_S:
            return "vertical speed"
        if math.hypot(vel_ned_m_s[0], vel_ned_m_s[1]) > LAND_VXY_MAX_M_S:
            return "horizontal speed"
        p, q, r = rates_body_rad_s
        if p * p + q * q + r * r > LAND_ROT_MAX_RAD_S * LAND_ROT_MAX_RAD_S:
            return "rotation"
        if abs(accel_down_m_s2) > 0.5 * (1.0 - thr_frac) * g_m_s2:
            return "acceleration"
        return ""

    @staticmethod
    def ground_contact(*, active: bool, thrust_n: float, hover_n: float, thr_frac: float) -> bool:
        """Ground contact (PX4's first land-detector stage): in a final descent, the collective thrust
        setpoint is below ``thr_frac`` of the hover thrust -- the controller is pushing the vehicle
        down against something. The position step then levels the attitude setpoint (no
        horizontal thrust; PX4 zeroes the horizontal thrust on ground contact, ArduPilot levels a
        vehicle that may have landed). Without hysteresis: the attitude setpoint is the direction
        of the thrust force, and at the controller's thrust floor (0.05 N, 1 % of the hover
        thrust; PX4's MPC_THR_MIN is 12 % of full thrust) that direction is set by mN of
        horizontal demand -- the touchdown impulse learnt by the disturbance observer tilted the
        setpoint to 35 deg within 5 ms, and the mixer raised the collective to hold it (module
        docstring). A false alarm in the air levels the vehicle while it sinks and zeroes the attitude
        law's integrals and torque estimates (``reset_attitude_integrators``; they are learnt again
        by the torque observer, τ ~30 ms, once the adaptation is no longer held).
        PX4 also requires no vertical movement (``|vz|`` under LNDMC_Z_VEL_MAX, 0.25 m/s). Tried
        here: at a 1 m/s touchdown the velocity estimate stays above that for the first tens of
        ms, the stage came too late and the bounces came back (mocap seeds 1-10: up to 12.6 mm;
        gps seed 3: disarm 14.5 s after touchdown, against 2.1 s)."""
        return active and thrust_n < thr_frac * hover_n

    def update(self, now_s: float, *, active: bool, vel_ned_m_s, accel_down_m_s2: float, rates_body_rad_s,
               thrust_n: float, hover_n: float, thr_frac: float, hold_s: float, g_m_s2: float) -> bool:
        self.blocker = self._blocker(active, vel_ned_m_s, accel_down_m_s2, rates_body_rad_s, thrust_n,
                                     hover_n, thr_frac, g_m_s2)
        if self.blocker:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = now_s
        return now_s - self._since_s >= hold_s


# ------------------------------------------------------------------ ground contact in flight
CONTACT_TILT_ERR_RAD = 0.12  # roll or pitch this far from the setpoint ...
CONTACT_RATE_MAX_RAD_S = 0.3  # ... while the vehicle does not rotate towards it ...
CONTACT_SAMPLES = 2  # ... for this many mission-rate samples in a row (40 ms at 50 Hz)


class GroundContactMonitor:
    """Ground contact while flying: the attitude does not follow its setpoint (roll or pitch error
    over :data:`CONTACT_TILT_ERR_RAD`) although the vehicle does not rotate (roll/pitch rate under
    :data:`CONTACT_RATE_MAX_RAD_S`), for :data:`CONTACT_SAMPLES` samples. In the air an attitude
    error that large drives the rates well past that limit within one sample; on the ground the
    contact holds the vehicle level. Seen on a metre-level GPS, whose estimate flies the thesis
    trajectory's first seconds into the ground: the torque and disturbance observers then learnt
    the ground's reaction and released it at the next lift-off as a flip (docs/control.md,
    "Ground contact in flight"). ``contacts`` counts the episodes."""

    def __init__(self) -> None:
        self._n = 0
        self.contacts = 0

    def reset(self) -> None:
        self._n = 0

    def update(self, *, airborne: bool, roll_sp_rad: float, pitch_sp_rad: float, state: VehicleState) -> bool:
        """True while ground contact is suspected (call at the mission rate)."""
        e, r = state.euler_rad, state.rates_body_rad_s
        stuck = (airborne and max(abs(roll_sp_rad - e[0]), abs(pitch_sp_rad - e[1])) > CONTACT_TILT_ERR_RAD
                 and r[0] * r[0] + r[1] * r[1] < CONTACT_RATE_MAX_RAD_S * CONTACT_RATE_MAX_RAD_S)
        self._n = self._n + 1 if stuck else 0
        if self._n == CONTACT_SAMPLES:
            self.contacts += 1
        return self._n >= CONTACT_SAMPLES
