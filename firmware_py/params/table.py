"""The firmware's parameter table: every runtime setting, declared once.

Rules for editing (indices are the MAVLink ``param_index``, so order matters):
- Append new parameters at the END of their group list, and add new groups at the end of
  ``ALL_PARAMS``; never reorder, rename or remove a released parameter (retire it in its doc).
- ``CONTROL_PARAMS`` is last in ``ALL_PARAMS`` so controller gains can grow without moving any
  other index. Fill it with the gains of the control laws (name prefix per law, e.g. ``ASMC_``,
  ``SMC_``), with the thesis values as defaults and units in ``unit``.
- Names: <= 16 characters, upper case, prefix = subsystem (SCHED_/ATT_/POS_/MIS_, FS_, TKOFF_,
  LAND_, RTL_, CTL_, MOT_, TEL_, SYSID_, MAV_). After editing run ``python -m firmware_py.params --doc``.
- Enumerations are INT32 with their values listed in ``doc``.
"""

from __future__ import annotations

import math

from firmware_py.lib.airframe import THESIS_AIRFRAME as _AF
from firmware_py.lib.control.asmc import DEFAULT_TUNING as _TUNE
from firmware_py.params import ParamDef, ParamTable

# Scheduler task rates. The task table is built at start, hence reboot_required.
SCHED_PARAMS: list[ParamDef] = [
    ParamDef(name="ATT_RATE_HZ", default=400.0, min=50.0, max=2000.0, unit="Hz",
             doc="Attitude controller and mixer task rate (the thesis ASMC as written needs 1000).",
             type="INT32", reboot_required=True),
    ParamDef(name="POS_RATE_HZ", default=100.0, min=10.0, max=2000.0, unit="Hz",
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
             doc="Time without a sensor sample before the sensor failsafe triggers: the motors are cut "
                 "(with no sensor data nothing can be controlled)."),
    ParamDef(name="FS_BATT_ENABLE", default=1.0, min=0.0, max=2.0, unit="",
             doc="Low-battery action (simulated battery, firmware_py/modules/battery.py): 0 off, "
                 "1 RTL at BATT_LOW_PCT and LAND at BATT_CRT_PCT, 2 LAND at BATT_LOW_PCT.", type="INT32"),
    ParamDef(name="BATT_CAPACITY", default=5000.0, min=1.0, max=100000.0, unit="mAh",
             doc="Simulated battery capacity (full at boot)."),
    ParamDef(name="BATT_LOW_PCT", default=20.0, min=0.0, max=100.0, unit="%",
             doc="Remaining charge that triggers the low-battery failsafe."),
    ParamDef(name="BATT_CRT_PCT", default=10.0, min=0.0, max=100.0, unit="%",
             doc="Remaining charge that triggers the critical-battery failsafe (LAND)."),
    ParamDef(name="BATT_A_PER_N", default=2.0, min=0.0, max=100.0, unit="A/N",
             doc="Simulated current per newton of collective thrust U1."),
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
    ParamDef(name="MIS_VZ_M_S", default=1.5, min=0.1, max=10.0, unit="m/s",
             doc="Vertical speed limit of the reference trajectory (climbs and descents)."),
    ParamDef(name="LAND_ALT_SLOW", default=2.0, min=0.2, max=20.0, unit="m",
             doc="Height above the ground where a landing changes to the constant LAND_SPEED descent."),
    ParamDef(name="LAND_DET_S", default=1.0, min=0.1, max=10.0, unit="s",
             doc="Landed detector: time the vehicle must stay slow with low thrust (simulated time) "
                 "before it counts as landed and disarms."),
    ParamDef(name="LAND_THR_FRAC", default=0.7, min=0.1, max=0.95, unit="",
             doc="Landed detector: thrust setpoint below this fraction of the hover-thrust estimate."),
    ParamDef(name="LAND_UNDERSHOOT", default=0.5, min=0.1, max=3.0, unit="m",
             doc="The final-descent reference stays at most this far below the estimated position, "
                 "so thrust falls off after touchdown wherever the estimate puts the ground."),
]

# Vehicle model used by the controllers, attitude limit.
VEHICLE_PARAMS: list[ParamDef] = [
    ParamDef(name="CTL_MASS_KG", default=0.5, min=0.05, max=10.0, unit="kg",
             doc="Design mass of the vehicle (controller model; nominal thesis runs use 0.5 kg)."),
    ParamDef(name="CTL_TYPE", default=0.0, min=0.0, max=3.0, unit="",
             doc="Control law: 0 ASMC (project, float), 1 SMC (thesis), 2 ASMC as in the thesis "
                 "appendix, 3 project ASMC in fixed point (same numbering as ASMC_CONTROLLER_ID).",
             type="INT32", reboot_required=True),
    ParamDef(name="ATT_TILT_MAX", default=round(math.degrees(_TUNE.tilt_max_rad), 6), min=5.0, max=70.0,
             unit="deg",
             doc="Maximum roll/pitch reference produced by the position controller."),
]

# Motor limits.
MOTOR_PARAMS: list[ParamDef] = [
    ParamDef(name="MOT_OMEGA_MAX", default=_AF.omega_max_rad_s, min=100.0, max=5000.0, unit="rad/s",
             doc="Maximum rotor speed command; also the HIL actuator scale (control 1.0 = this speed), "
                 "so it takes effect at restart (python -m sitl passes it to the plant).",
             reboot_required=True),
    ParamDef(name="MOT_OMEGA_MIN", default=_AF.omega_min_rad_s, min=0.0, max=1000.0, unit="rad/s",
             doc="Minimum rotor speed command while flying."),
    ParamDef(name="MOT_SPIN_ARM", default=60.0, min=0.0, max=1000.0, unit="rad/s",
             doc="Rotor speed while armed on the ground, before takeoff (0 = motors stopped). "
                 "The default's thrust (0.43 N with the default MOT_THST_COEF) is under half the weight "
                 "of the lightest vehicle flown (0.1 kg): at 100 rad/s (1.19 N) a 0.1 kg vehicle left "
                 "the ground on arming."),
    ParamDef(name="MOT_THST_COEF", default=_AF.b_n_s2, min=1e-7, max=1e-2, unit="N s^2",
             doc="Rotor thrust coefficient b (thrust = b omega^2) used by the mixer."),
    ParamDef(name="MOT_DRAG_COEF", default=_AF.d_n_m_s2, min=1e-10, max=1e-3, unit="N m s^2",
             doc="Rotor drag-torque coefficient d (torque = d omega^2) used by the mixer."),
    ParamDef(name="MOT_ARM_M", default=_AF.arm_m, min=0.02, max=5.0, unit="m",
             doc="Moment arm l of the mixer geometry."),
    ParamDef(name="MOT_GEOMETRY", default=0.0, min=0.0, max=2.0, unit="",
             doc="Rotor geometry: 0 thesis (eq. 3.44), 1 plus, 2 x (see firmware_py/lib/airframe.py).",
             type="INT32", reboot_required=True),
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
    ParamDef(name="MAV_GCS_SYSID", default=0.0, min=0.0, max=255.0, unit="",
             doc="System id of the one ground station allowed to control the vehicle: commands, "
                 "modes, mission upload/clear/set-current, parameter sets, setpoints and heartbeats "
                 "from any other system are refused (read-only requests are still answered). "
                 "0 = any system (ArduPilot's MAV_GCS_SYSID; docs/security.md).", type="INT32"),
    ParamDef(name="MAV_UNSIGNED_RO", default=0.0, min=0.0, max=1.0, unit="",
             doc="With MAVLink 2 signing on: 0 unsigned peers get nothing (every unsigned message is "
                 "ignored; a udpin link sends only to peers that sent a correctly signed message); "
                 "1 unsigned peers may read: udpin links send telemetry to them and their read-only "
                 "requests (parameter and mission download, REQUEST_MESSAGE) are answered. Control "
                 "is never accepted unsigned (docs/security.md).", type="INT32"),
]

# Controller gains: the integrator appends here (see module docstring).
CONTROL_PARAMS: list[ParamDef] = [
    # Project ASMC (firmware_py/lib/control/asmc.py); sigma = e' + K1 e + K0 int(e), reaching gain KS.
    ParamDef(name="ASMC_XY_K1", default=_TUNE.xy_k1_1_s, min=0.1, max=50.0, unit="1/s",
             doc="ASMC horizontal position surface gain on the error."),
    ParamDef(name="ASMC_XY_K0", default=_TUNE.xy_k0_1_s2, min=0.0, max=100.0, unit="1/s^2",
             doc="ASMC horizontal position surface gain on the integrated error."),
    ParamDef(name="ASMC_XY_KS", default=_TUNE.xy_ks_1_s, min=0.0, max=50.0, unit="1/s",
             doc="ASMC horizontal position exponential reaching gain."),
    ParamDef(name="ASMC_Z_K1", default=_TUNE.z_k1_1_s, min=0.1, max=50.0, unit="1/s",
             doc="ASMC vertical position surface gain on the error."),
    ParamDef(name="ASMC_Z_K0", default=_TUNE.z_k0_1_s2, min=0.0, max=100.0, unit="1/s^2",
             doc="ASMC vertical position surface gain on the integrated error."),
    ParamDef(name="ASMC_Z_KS", default=_TUNE.z_ks_1_s, min=0.0, max=50.0, unit="1/s",
             doc="ASMC vertical position exponential reaching gain."),
    ParamDef(name="ASMC_RP_K1", default=_TUNE.rp_k1_1_s, min=0.1, max=200.0, unit="1/s",
             doc="ASMC roll/pitch surface gain on the angle error."),
    ParamDef(name="ASMC_RP_K0", default=_TUNE.rp_k0_1_s2, min=0.0, max=2000.0, unit="1/s^2",
             doc="ASMC roll/pitch surface gain on the integrated angle error."),
    ParamDef(name="ASMC_RP_KS", default=_TUNE.rp_ks_1_s, min=0.0, max=200.0, unit="1/s",
             doc="ASMC roll/pitch exponential reaching gain."),
    ParamDef(name="ASMC_YAW_K1", default=_TUNE.yaw_k1_1_s, min=0.1, max=200.0, unit="1/s",
             doc="ASMC yaw surface gain on the angle error."),
    ParamDef(name="ASMC_YAW_K0", default=_TUNE.yaw_k0_1_s2, min=0.0, max=2000.0, unit="1/s^2",
             doc="ASMC yaw surface gain on the integrated angle error."),
    ParamDef(name="ASMC_YAW_KS", default=_TUNE.yaw_ks_1_s, min=0.0, max=200.0, unit="1/s",
             doc="ASMC yaw exponential reaching gain."),
    ParamDef(name="ASMC_GAMMA_M", default=_TUNE.gamma_mass_kg_s3_m2, min=0.0, max=5.0, unit="kg s^3/m^2",
             doc="ASMC mass (input gain) adaptation rate (0 = mass fixed after the lift-off estimate). "
                 "With ASMC_OBS_EN = 1 the ASMC (float and fixed point) learns the mass from the hover "
                 "relation instead (ASMC_MASS_TAU) and this rate applies only with ASMC_OBS_EN = 0."),
    ParamDef(name="ASMC_SPOOL_RATE", default=_TUNE.spool_rate_1_s, min=0.1, max=10.0, unit="1/s",
             doc="ASMC spool-up: thrust grows as exp(rate t) from the MOT_SPIN_ARM thrust until lift-off."),
    # Observers of the project ASMC, float and fixed point (docs/control.md, "Robust ASMC").
    ParamDef(name="ASMC_OBS_EN", default=_TUNE.obs_enabled, min=0.0, max=1.0, unit="",
             doc="ASMC lumped-disturbance observers, in-flight mass and inertia learning and "
                 "the noise-robust lift-off test: 1 on, 0 off (the laws without observers, the lift-off "
                 "inertia prior from the mass).", type="INT32"),
    ParamDef(name="ASMC_DOB_TAU", default=_TUNE.dob_tau_s, min=0.005, max=2.0, unit="s",
             doc="ASMC translation disturbance observer time constant (smaller: faster, noisier)."),
    ParamDef(name="ASMC_ADOB_TAU", default=_TUNE.att_dob_tau_s, min=0.005, max=2.0, unit="s",
             doc="ASMC attitude (torque) disturbance observer time constant."),
    ParamDef(name="ASMC_MASS_TAU", default=_TUNE.mass_tau_s, min=0.0, max=60.0, unit="s",
             doc="ASMC in-flight mass learning time constant (hover relation; 0 = mass fixed at lift-off)."),
    ParamDef(name="ASMC_GAMMA_J", default=_TUNE.gamma_inertia_1_s, min=0.0, max=50.0, unit="1/s",
             doc="ASMC inertia learning rate (normalised gradient on the excitation; 0 = design inertia)."),
    ParamDef(name="ASMC_LIFT_ACC", default=_TUNE.liftoff_accel_m_s2, min=0.01, max=5.0, unit="m/s^2",
             doc="ASMC lift-off test: filtered climb acceleration threshold (with ASMC_LIFT_VZ)."),
    ParamDef(name="ASMC_LIFT_VZ", default=_TUNE.liftoff_climb_m_s, min=0.001, max=1.0, unit="m/s",
             doc="ASMC lift-off test: filtered climb rate threshold (with ASMC_LIFT_ACC)."),
    ParamDef(name="ASMC_LIFT_WIN", default=_TUNE.liftoff_window_s, min=0.0, max=1.0, unit="s",
             doc="ASMC lift-off test: both thresholds must hold this long."),
    ParamDef(name="ASMC_LIFT_NTAU", default=_TUNE.liftoff_noise_tau_s, min=0.0, max=5.0, unit="s",
             doc="ASMC lift-off test: time constant with which the thresholds follow the signals' noise "
                 "after the warm-up, while both are inside them (vibration growing through the spool-up; "
                 "0 = noise held from the warm-up)."),
    ParamDef(name="ASMC_XY_BW", default=_TUNE.xy_state_bw_1_s, min=0.0, max=100.0, unit="1/s",
             doc="ASMC position loop: bandwidth at which its horizontal position and velocity, predicted "
                 "from the observer's acceleration, follow the measured ones (0 = the measured ones; "
                 "needs ASMC_OBS_EN = 1)."),
]

# The estimators (firmware_py/modules/estimator.py, ekf.py), built at start.
ESTIMATOR_PARAMS: list[ParamDef] = [
    ParamDef(name="EKF_HGT_REF", default=2, min=0, max=2, unit="",
             doc="Height reference of the fusion estimator (sensor profiles other than ideal): 0 baro "
                 "(GPS vertical velocity fused, GPS height not; as PX4's EKF2_HGT_REF 0), 1 GPS height "
                 "(with its time-correlated error state), 2 auto: GPS height when the first fix is RTK "
                 "fixed, else baro (PX4's 2 is a range finder, which this project has not).",
             type="INT32", reboot_required=True),
    ParamDef(name="FS_EKF_ENABLE", default=1, min=0, max=1, unit="",
             doc="Estimator failsafe (modelled sensors): 1 LAND when no position source (GPS, vision) "
                 "was fused for FS_EKF_TOUT in flight (ArduCopter's FS_EKF_ACTION 1), 0 off.",
             type="INT32"),
    ParamDef(name="FS_EKF_TOUT", default=2.0, min=1.0, max=30.0, unit="s",
             doc="Estimator failsafe: time without a fused position source (simulated time)."),
    ParamDef(name="EKF_TYPE", default=1, min=1, max=2, unit="",
             doc="Estimator on the modelled sensors (as ArduPilot's AHRS_EKF_TYPE): 1 the complementary "
                 "attitude filter with per-axis Kalman filters (FusionEstimator), 2 the error-state EKF "
                 "(firmware_py/modules/ekf.py, docs/estimation.md).",
             type="INT32", reboot_required=True),
    ParamDef(name="INS_GYRO_FILTER", default=0.0, min=0.0, max=150.0, unit="Hz",
             doc="Low-pass cutoff on the body rates the controllers and the landed detector see "
                 "(2nd-order Butterworth at the IMU rate, firmware_py/modules/rate_filter.py); 0 off. "
                 "ArduCopter's default is 20; off here: the study's figures were measured without it.",
             reboot_required=True),
    ParamDef(name="INS_ACCEL_FILTER", default=0.0, min=0.0, max=150.0, unit="Hz",
             doc="Low-pass cutoff on the acceleration the controllers and the landed detector see "
                 "(as INS_GYRO_FILTER); 0 off (ArduCopter: 20).", reboot_required=True),
    ParamDef(name="ARMING_ACCTHRESH", default=0.75, min=0.25, max=3.0, unit="m/s/s",
             doc="IMU-consistency pre-arm check (two IMUs, firmware_py/modules/imu_monitor.py): largest "
                 "difference between the accelerometers, as ArduPilot's ARMING_ACCTHRESH; the gyros may "
                 "differ by 5 deg/s (both on the low-passed difference)."),
]

ALL_PARAMS: list[ParamDef] = [
    *SCHED_PARAMS,
    *FAILSAFE_PARAMS,
    *MISSION_PARAMS,
    *VEHICLE_PARAMS,
    *MOTOR_PARAMS,
    *TELEMETRY_PARAMS,
    *CONTROL_PARAMS,
    *ESTIMATOR_PARAMS,
]

TABLE = ParamTable(ALL_PARAMS)

#: Parameter -> field of :class:`firmware_py.lib.control.asmc.AsmcTuning` it sets (same unit). Two more
#: parameters enter the tuning with a conversion: ATT_TILT_MAX [deg] -> tilt_max_rad, and
#: MOT_SPIN_ARM/MOT_THST_COEF -> spool_thrust_start_n
#: (see firmware_py.modules.flight_control.tuning_from_params).
TUNING_FIELDS: dict[str, str] = {
    "ASMC_XY_K1": "xy_k1_1_s",
    "ASMC_XY_K0": "xy_k0_1_s2",
    "ASMC_XY_KS": "xy_ks_1_s",
    "ASMC_Z_K1": "z_k1_1_s",
    "ASMC_Z_K0": "z_k0_1_s2",
    "ASMC_Z_KS": "z_ks_1_s",
    "ASMC_RP_K1": "rp_k1_1_s",
    "ASMC_RP_K0": "rp_k0_1_s2",
    "ASMC_RP_KS": "rp_ks_1_s",
    "ASMC_YAW_K1": "yaw_k1_1_s",
    "ASMC_YAW_K0": "yaw_k0_1_s2",
    "ASMC_YAW_KS": "yaw_ks_1_s",
    "ASMC_GAMMA_M": "gamma_mass_kg_s3_m2",
    "ASMC_SPOOL_RATE": "spool_rate_1_s",
    "ASMC_OBS_EN": "obs_enabled",
    "ASMC_DOB_TAU": "dob_tau_s",
    "ASMC_ADOB_TAU": "att_dob_tau_s",
    "ASMC_MASS_TAU": "mass_tau_s",
    "ASMC_GAMMA_J": "gamma_inertia_1_s",
    "ASMC_LIFT_ACC": "liftoff_accel_m_s2",
    "ASMC_LIFT_VZ": "liftoff_climb_m_s",
    "ASMC_LIFT_WIN": "liftoff_window_s",
    "ASMC_LIFT_NTAU": "liftoff_noise_tau_s",
    "ASMC_XY_BW": "xy_state_bw_1_s",
}
TUNING_PARAMS: frozenset[str] = frozenset({*TUNING_FIELDS, "ATT_TILT_MAX", "MOT_SPIN_ARM", "MOT_THST_COEF"})
