"""GCS-link failsafe: is a ground station still there?

The link counts as lost only when no GCS HEARTBEAT arrived for FS_GCS_TIMEOUT seconds of wall
time AND of simulated time. Wall time is required because a ground station sends at 1 Hz of
wall time: judged on simulated time alone, a run at 10x would see 10 s of silence between
heartbeats and trip a 5 s failsafe with a healthy GCS. Simulated time is required too so that,
when the simulation runs slower than real time, the vehicle still gets the full timeout of
flight before it acts. Besides a GCS HEARTBEAT, any request only a ground station sends (see
:data:`GCS_TRAFFIC`) also refreshes the timer once a GCS has been seen: a client that connects
after another one left (MAVSDK sends its first heartbeat up to 1 s after it starts talking)
must not be failsafed on the silence of the one that left. The action (RTL or LAND in flight,
disarm on the ground) is :func:`gcs_link_action`, run by ``Vehicle.task_failsafe``; the sensor-loss
failsafe (no sensor sample for FS_SENSOR_TOUT of wall time) is :func:`sensor_timeout`; the
estimator failsafe (FS_EKF_ENABLE: no position source fused for FS_EKF_TOUT of simulated time in
flight -> LAND, as ArduCopter's EKF failsafe FS_EKF_ACTION 1) is :func:`estimator_action`.
"""

from __future__ import annotations

from typing import Any

from firmware_py.modules import commander as cm
from mavlink_defs import dialect as d

#: Requests only a ground station sends; each one refreshes the GCS-link timer like a heartbeat.
GCS_TRAFFIC = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MISSION_COUNT", "MISSION_ITEM_INT",
                         "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                         "MISSION_SET_CURRENT", "MISSION_CLEAR_ALL", "PARAM_SET", "PARAM_REQUEST_LIST",
                         "PARAM_REQUEST_READ", "SET_POSITION_TARGET_LOCAL_NED",
                         "SET_POSITION_TARGET_GLOBAL_INT"})


class GcsLinkMonitor:
    """``heard(wall, sim)`` on GCS traffic; ``lost(wall, sim, timeout_s)``; ``failsafe`` latched
    by the vehicle when it acts, cleared when the link is heard again."""

    def __init__(self) -> None:
        self.seen = False
        self.last_wall_s = 0.0
        self.last_sim_s = 0.0
        self.failsafe = False

    def heard(self, now_wall_s: float, now_sim_s: float) -> bool:
        """A GCS was heard; True when this ends a failsafe (the link is regained)."""
        self.seen = True
        self.last_wall_s = now_wall_s
        self.last_sim_s = now_sim_s
        regained = self.failsafe
        self.failsafe = False
        return regained

    def lost(self, now_wall_s: float, now_sim_s: float, timeout_s: float) -> bool:
        return (self.seen and now_wall_s - self.last_wall_s >= timeout_s
                and now_sim_s - self.last_sim_s >= timeout_s)


def gcs_link_action(v: Any, now_s: float, now_wall_s: float) -> None:
    """The vehicle ``v``'s GCS-link failsafe (FS_GCS_ENABLE 1 RTL, 2 LAND), once per loss: in
    flight RTL or LAND (unless already returning or landing), on the ground disarm."""
    action = v.params.get_int("FS_GCS_ENABLE")
    if action == 0 or v.gcs_link.failsafe:
        return
    if not v.armed or not v.gcs_link.lost(now_wall_s, now_s, v.params.get("FS_GCS_TIMEOUT")):
        return
    v.gcs_link.failsafe = True
    if not v.airborne:
        v.text("GCS heartbeat lost: disarming", d.MAV_SEVERITY_CRITICAL)
        v.disarm("GCS failsafe")
        return
    mode = cm.RTL if action == 1 else cm.LAND
    if v.mode in (cm.RTL, cm.LAND):
        return
    v.text(f"GCS heartbeat lost: {cm.mode_name(mode)}", d.MAV_SEVERITY_CRITICAL)
    v.set_mode(mode)


def sensor_timeout(v: Any) -> None:
    """No sensor sample for FS_SENSOR_TOUT (wall time): nothing can be controlled any more, so
    the documented action is to cut the motors (disarm). Announced at once: STATUSTEXT
    (EMERGENCY in flight, CRITICAL on the ground) and a HEARTBEAT with that system_status."""
    if not v.sensor_ok:
        return
    v.sensor_ok = False
    v.sensor_loss_in_flight = v.airborne
    if v.sensor_loss_in_flight:
        v.text("Sensor timeout in flight: motors cut", d.MAV_SEVERITY_EMERGENCY)
    else:
        v.text("Sensor timeout: motors cut", d.MAV_SEVERITY_CRITICAL)
    if v.armed:
        v.disarm("sensor timeout")
    v.fc.cut()
    v.send(v.heartbeat_msg())


def estimator_action(v: Any, now_s: float) -> None:
    """The estimator failsafe (modelled sensors only): airborne with no position sample (GPS fix or
    vision pose, accepted by the gate or not: a persistently rejected GPS ends in the estimator's
    own reset after ``pos_reset_s``) processed for FS_EKF_TOUT s (the estimator's
    ``last_pos_fuse_us``), switch to LAND once per loss (the
    height stays on the baro, the horizontal estimate drifts on the IMU: land where it is); the
    latch clears when a position source is fused again (the mode stays LAND, as ArduCopter's)."""
    e = v.estimator
    last = getattr(e, "last_pos_fuse_us", None)
    t_us = getattr(e, "t_us", None)
    if last is None or t_us is None or v.params.get_int("FS_EKF_ENABLE") == 0:
        return
    lost = (t_us - last) * 1e-6 >= v.params.get("FS_EKF_TOUT")
    if not lost:
        v.ekf_failsafe = False
        return
    if v.ekf_failsafe or not v.armed or not v.airborne:
        return
    v.ekf_failsafe = True
    v.text("EKF failsafe: position lost, LAND", d.MAV_SEVERITY_CRITICAL)
    if v.mode != cm.LAND:
        v.set_mode(cm.LAND)
