"""Arming and disarming: the pre-arm checks' context, what arming and disarming reset, and the
messages they send.

Functions of the vehicle ``v`` (``firmware_py.modules.vehicle.Vehicle``, whose methods
``prearm_reason``, ``arm`` and ``disarm`` call them), in the style of ``firmware_py.modules.modes``.
Arming never starts a flight by itself (a takeoff, AUTO or MISSION_START does); the pre-arm
checks themselves are ``commander.prearm_failure``.
"""

from __future__ import annotations

from typing import Any

from firmware_py.modules import commander as cm
from firmware_py.modules import telemetry
from mavlink_defs import dialect as d


def prearm_reason(v: Any) -> str | None:
    """Why arming would be refused now (None: it would not)."""
    g = v.params.get
    return cm.prearm_failure(cm.ArmContext(
        have_state=v._have_state, sensor_ok=v.sensor_ok, home_known=v.frame is not None,
        state=v.state, flying=v.airborne, upload_in_progress=v.mission.upload_in_progress,
        mode=v.mode, battery_pct=v.battery.remaining_pct(g("BATT_CAPACITY")),
        battery_low_pct=g("BATT_LOW_PCT") if v.params.get_int("FS_BATT_ENABLE") else None,
        estimator_ready=getattr(v.estimator, "ready", True),
        gps_fix_type=telemetry.gps_fix_type(v.estimator),
        imu_inconsistent=_imu_failure(v)))


def _imu_failure(v: Any) -> str | None:
    mon = getattr(v, "imu_monitor", None)
    state = v.state
    if mon is None or state is None:
        return None
    return mon.failure(int(round(state.time_s * 1e6)), v.params.get("ARMING_ACCTHRESH"))


def arm(v: Any, force: bool = False) -> tuple[bool, str]:
    """Arm (pre-arm checks unless ``force``); returns (armed, reason refused)."""
    if v.armed:
        return True, "already armed"
    if not force:
        reason = prearm_reason(v)
        if reason is not None:
            v.text(f"PreArm: {reason}", d.MAV_SEVERITY_CRITICAL)
            return False, reason
    if v.state is None:
        return False, "no vehicle state"
    v.armed = True
    v.battery_failsafe = 0  # a still-low battery triggers again in this flight
    reset_flight(v)
    v.nav.yaw_rad = v.state.euler_rad[2]
    v.nav.ground_alt_m = -v.state.pos_ned_m[2]
    v.text("Arming motors", d.MAV_SEVERITY_INFO)
    v.send(v.heartbeat_msg())
    return True, ""


def disarm(v: Any, reason: str = "") -> None:
    """Disarm (the mission pauses where it was)."""
    if not v.armed:
        return
    v.armed = False
    reset_flight(v)
    v.executor.pause()
    v.text(f"Disarming motors{': ' + reason if reason else ''}", d.MAV_SEVERITY_INFO)
    v.send(v.heartbeat_msg())


def reset_flight(v: Any) -> None:
    """What arming and disarming forget: the control law's flight, the navigator's procedure,
    the landed and ground-contact detectors."""
    v.fc.reset()
    v.guided_takeoff = False
    v.nav.reset()
    v.nav.speed_override_m_s = None
    v.land_detector.reset()
    v.contact_monitor.reset()
