"""The firmware's parameter table: every runtime setting, declared once.

Rules for editing (indices are the MAVLink ``param_index``, so order matters):
- Append new parameters at the END of their group list, and add new groups at the end of
  ``ALL_PARAMS``; never reorder, rename or remove a released parameter (retire it in its doc).
- ``CONTROL_PARAMS`` is last in ``ALL_PARAMS`` so controller gains can grow without moving any
  other index. Fill it with the gains of the control laws (name prefix per law, e.g. ``ASMC_``,
  ``SMC_``), with the thesis values as defaults and units in ``unit``.
- Names: <= 16 characters, upper case, prefix = subsystem (SCHED_/ATT_/POS_/MIS_, FS_, TKOFF_,
  LAND_, RTL_, CTL_, MOT_, TEL_, SYSID_). After editing run ``python -m firmware_py.params --doc``.
- Enumerations are INT32 with their values listed in ``doc``.
"""

from __future__ import annotations

from firmware_py.params import ParamDef, ParamTable

# Scheduler task rates. The task table is built at start, hence reboot_required.
SCHED_PARAMS: list[ParamDef] = [
    ParamDef(name="ATT_RATE_HZ", default=400.0, min=50.0, max=1000.0, unit="Hz",
             doc="Attitude controller and mixer task rate.", type="INT32", reboot_required=True),
    ParamDef(name="POS_RATE_HZ", default=100.0, min=10.0, max=400.0, unit="Hz",
             doc="Position controller task rate.", type="INT32", reboot_required=True),
    ParamDef(name="MIS_RATE_HZ", default=50.0, min=1.0, max=100.0, unit="Hz",
             doc="Mission / navigation (reference generation) task rate.", type="INT32",
             reboot_required=True),
]

# Failsafes.
FAILSAFE_PARAMS: list[ParamDef] = [
    ParamDef(name="FS_GCS_ENABLE", default=1.0, min=0.0, max=2.0, unit="",
             doc="Ground station heartbeat loss action: 0 off, 1 return to launch, 2 land.", type="INT32"),
    ParamDef(name="FS_GCS_TIMEOUT", default=5.0, min=1.0, max=120.0, unit="s",
             doc="Time without a GCS heartbeat before the GCS failsafe triggers."),
    ParamDef(name="FS_SENSOR_TOUT", default=0.5, min=0.05, max=5.0, unit="s",
             doc="Time without a sensor sample before the sensor failsafe (land, or disarm on the "
                 "ground) triggers."),
]

# Mission, takeoff, landing and return-to-launch.
MISSION_PARAMS: list[ParamDef] = [
    ParamDef(name="MIS_SPEED_M_S", default=2.0, min=0.1, max=15.0, unit="m/s",
             doc="Horizontal cruise speed between waypoints."),
    ParamDef(name="MIS_ACC_M_S2", default=1.0, min=0.1, max=10.0, unit="m/s^2",
             doc="Acceleration limit of the waypoint reference trajectory."),
    ParamDef(name="MIS_ACC_RAD_M", default=0.5, min=0.05, max=20.0, unit="m",
             doc="Waypoint acceptance radius used when a mission item gives none."),
    ParamDef(name="TKOFF_ALT", default=2.5, min=0.5, max=100.0, unit="m",
             doc="Takeoff altitude above home when a takeoff command gives none."),
    ParamDef(name="LAND_SPEED", default=0.5, min=0.1, max=3.0, unit="m/s",
             doc="Descent speed in the final landing phase."),
    ParamDef(name="RTL_ALT", default=10.0, min=1.0, max=120.0, unit="m",
             doc="Minimum altitude above home for the return leg of return-to-launch."),
]

# Vehicle model used by the controllers, attitude limit.
VEHICLE_PARAMS: list[ParamDef] = [
    ParamDef(name="CTL_MASS_KG", default=0.5, min=0.05, max=10.0, unit="kg",
             doc="Design mass of the vehicle (controller model; nominal thesis runs use 0.5 kg)."),
    ParamDef(name="CTL_TYPE", default=0.0, min=0.0, max=3.0, unit="",
             doc="Control law: 0 ASMC (project), 1 SMC, 2 ASMC as in the thesis, 3 ASMC with thesis "
                 "errata fixed (same numbering as MAVLink enum ASMC_CONTROLLER_ID).",
             type="INT32", reboot_required=True),
    ParamDef(name="ATT_TILT_MAX", default=35.0, min=5.0, max=70.0, unit="deg",
             doc="Maximum roll/pitch reference produced by the position controller."),
]

# Motor limits.
MOTOR_PARAMS: list[ParamDef] = [
    ParamDef(name="MOT_OMEGA_MAX", default=1000.0, min=100.0, max=5000.0, unit="rad/s",
             doc="Maximum rotor speed command."),
    ParamDef(name="MOT_OMEGA_MIN", default=0.0, min=0.0, max=1000.0, unit="rad/s",
             doc="Minimum rotor speed command while flying."),
    ParamDef(name="MOT_SPIN_ARM", default=100.0, min=0.0, max=1000.0, unit="rad/s",
             doc="Rotor speed while armed on the ground, before takeoff (0 = motors stopped)."),
]

# Telemetry stream rates of the project's dialect messages.
TELEMETRY_PARAMS: list[ParamDef] = [
    ParamDef(name="TEL_ASMC_HZ", default=20.0, min=0.0, max=50.0, unit="Hz",
             doc="ASMC_STATUS stream rate (0 = off)."),
    ParamDef(name="TEL_ROTOR_HZ", default=10.0, min=0.0, max=50.0, unit="Hz",
             doc="ROTOR_STATUS stream rate (0 = off)."),
    ParamDef(name="TEL_TASK_HZ", default=5.0, min=0.0, max=50.0, unit="Hz",
             doc="TASK_STATS messages per second, cycling through the task table (0 = off)."),
    ParamDef(name="SYSID_THISMAV", default=1.0, min=1.0, max=255.0, unit="",
             doc="MAVLink system id of this vehicle.", type="INT32", reboot_required=True),
]

# Controller gains: the integrator appends here (see module docstring).
CONTROL_PARAMS: list[ParamDef] = []

ALL_PARAMS: list[ParamDef] = [
    *SCHED_PARAMS,
    *FAILSAFE_PARAMS,
    *MISSION_PARAMS,
    *VEHICLE_PARAMS,
    *MOTOR_PARAMS,
    *TELEMETRY_PARAMS,
    *CONTROL_PARAMS,
]

TABLE = ParamTable(ALL_PARAMS)
