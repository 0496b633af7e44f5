"""Modes and mission starts: what the commander does when a mode, a takeoff, a trajectory or a
mission is asked for (by a command, the mission executor, a failsafe or a tool).

Functions of the vehicle ``v`` (``firmware_py.modules.vehicle.Vehicle``, whose methods of the
same names call them); each returns (MAV_RESULT, reason) where it answers a request.

- ``set_mode``: ArduCopter mode numbers (``commander``); position modes need a home; AUTO needs
  a mission. Entering a mode while armed starts its procedure (AUTO: the mission; LOITER/BRAKE/
  GUIDED: hold; RTL/LAND: return or land, or disarm on the ground; ALT_HOLD: hold the altitude).
  AUTO while already in AUTO with the mission not running (re-armed after an AUTO landing)
  starts the mission, as MAVProxy's ``mode AUTO`` means.
- ``takeoff``: GUIDED takeoff (NAV_TAKEOFF); ``fly_trajectory``: a planned trajectory from the
  ground (the navigator's ``follow`` procedure; the thesis study's entry point);
  ``mission_start``: MISSION_START (does not restart a running mission).
- mission hooks: a changed mission while running -> LOITER; MISSION_ITEM_REACHED events; at the
  end of a mission without a land item -> LOITER at the last point.
- ``mission_rate_step``: the commander at the mission rate (``Vehicle.task_mission``): lift-off
  start, navigator stages, adaptation held at a suspected touchdown, landed detector, mission
  executor, GUIDED takeoff completion, disarm after landing, MISSION_CURRENT and
  EXTENDED_SYS_STATE when they change.
"""

from __future__ import annotations

from typing import Any

from firmware_py.lib.trajectory import MinJerkTrajectory
from firmware_py.modules import commander as cm
from firmware_py.modules import telemetry as tm
from firmware_py.modules.navigator import TrajectoryFollower
from mavlink_defs import dialect as d

ACCEPTED, DENIED, FAILED = d.MAV_RESULT_ACCEPTED, d.MAV_RESULT_DENIED, d.MAV_RESULT_FAILED
SEV_WARNING = d.MAV_SEVERITY_WARNING
SEV_INFO = d.MAV_SEVERITY_INFO


def set_mode(v: Any, mode: int) -> tuple[int, str]:
    """Enter ``mode``; returns (MAV_RESULT, reason)."""
    if mode not in cm.MODE_NAMES:
        v.text("No such mode", SEV_WARNING)
        return DENIED, "no such mode"
    if mode == v.mode:
        if mode == cm.AUTO and v.armed and not v.executor.running and v.executor.n_real:
            # armed in AUTO with the mission not running (e.g. re-armed after an AUTO landing):
            # MAVProxy's `mode AUTO` means "fly the mission", as entering AUTO does
            for e in v.executor.start():
                mission_event(v, e)
            v.mission_current_changed()
            return ACCEPTED, "started"
        return ACCEPTED, "unchanged"
    if mode in cm.POSITION_MODES and v.frame is None:
        v.text(f"Mode {cm.mode_name(mode)} needs a home position", SEV_WARNING)
        return FAILED, "no home"
    if mode == cm.AUTO and v.executor.n_real == 0:
        v.text("Mode AUTO refused: no mission", SEV_WARNING)
        return FAILED, "no mission"
    old = v.mode
    v.mode = mode
    if old == cm.AUTO:
        v.executor.pause()
    now, pos = v.now_s, v.pos()
    if v.armed:
        if mode == cm.AUTO:
            for e in v.executor.start():
                mission_event(v, e)
        elif mode in (cm.LOITER, cm.BRAKE, cm.GUIDED):
            if v.airborne:
                v.nav.hold(now, pos)
        elif mode == cm.RTL:
            if v.airborne:
                v.nav.rtl(now, pos)
            else:
                v.disarm("landed")
        elif mode == cm.LAND:
            if v.airborne:
                v.nav.land(now, pos)
            else:
                v.disarm("landed")
        elif mode == cm.ALT_HOLD:
            v.alt_hold_z = v.reference.pos_ned_m[2] if v.airborne else pos[2]
    v.text(f"Mode {cm.mode_name(mode)}", SEV_INFO)
    v.send(v.heartbeat_msg())  # ground stations show the new mode at once
    v.mission_current_changed()
    return ACCEPTED, ""


def _ground_start_refusal(v: Any, what: str) -> tuple[int, str] | None:
    """A start from the ground (takeoff, trajectory) needs an armed vehicle that is not flying."""
    if not v.armed:
        v.text(f"{what} refused: not armed", SEV_WARNING)
        return FAILED, "not armed"
    if v.airborne:
        v.text(f"{what} refused: already flying", SEV_WARNING)
        return FAILED, "flying"
    return None


def takeoff(v: Any, alt_m: float) -> tuple[int, str]:
    refused = _ground_start_refusal(v, "Takeoff")
    if refused is not None:
        return refused
    if v.mode == cm.AUTO:
        return FAILED, "in AUTO"
    if v.mode != cm.GUIDED:
        r, why = set_mode(v, cm.GUIDED)
        if r != ACCEPTED:
            return r, why
    v.nav.takeoff(v.now_s, v.pos(), alt_m, False)
    v.guided_takeoff = True
    v.text(f"Takeoff to {alt_m:.1f} m", SEV_INFO)
    return ACCEPTED, ""


def fly_trajectory(v: Any, traj: MinJerkTrajectory, offset_ned_m=(0.0, 0.0, 0.0)) -> tuple[int, str]:
    """Fly a planned trajectory from the ground (GUIDED, navigator procedure ``follow``):
    the controller's lift-off phase first, then the trajectory with its clock started at
    lift-off. This is how the thesis study's reference enters the firmware. ``offset_ned_m`` is
    added to its positions (the study flies it from the *estimated* start with modelled sensors)."""
    refused = _ground_start_refusal(v, "Trajectory")
    if refused is not None:
        return refused
    if v.mode != cm.GUIDED:
        r, why = set_mode(v, cm.GUIDED)
        if r != ACCEPTED:
            return r, why
    v.nav.follow(v.now_s, TrajectoryFollower(traj, fixed=v.nav.fixed_point, offset_ned_m=tuple(offset_ned_m)),
                 False)
    v.text(f"Trajectory of {traj.duration_s:.1f} s", SEV_INFO)
    return ACCEPTED, ""


def mission_start(v: Any, first: int | None) -> tuple[int, str]:
    if v.executor.n_real == 0:
        v.text("Mission start refused: no mission", SEV_WARNING)
        return FAILED, "no mission"
    if not v.armed:
        v.text("Mission start refused: not armed", SEV_WARNING)
        return FAILED, "not armed"
    if v.mode == cm.AUTO and v.executor.running:
        return ACCEPTED, "running"  # a running mission is not restarted
    if v.mode != cm.AUTO:
        r, why = set_mode(v, cm.AUTO)
        if r != ACCEPTED:
            return r, why
        if first is None or v.executor.running:
            return ACCEPTED, ""
    for e in v.executor.start(first):
        mission_event(v, e)
    v.mission_current_changed()
    return ACCEPTED, ""


def on_mission_change(v: Any, items: tuple, mission_id: int) -> None:
    was_running = v.executor.running
    v.executor.load(items)
    if was_running:
        v.text("Mission changed: holding", SEV_WARNING)
        set_mode(v, cm.LOITER)
    v.mission_current_changed()


def on_mission_set_current(v: Any, seq: int) -> None:
    if v.executor.set_current(seq):
        v.mission_current_changed()


def mission_event(v: Any, e: Any) -> None:
    if e.kind == "reached":
        v.send(v.mav.mission_item_reached_encode(e.seq))
        v.events.append(f"reached {e.seq}")
    elif e.kind == "text":
        v.text(e.text, SEV_INFO)
    elif e.kind == "complete":
        v.text("Mission complete", SEV_INFO)
        # no land item at the end -> hold; after a land/RTL item the vehicle is disarming in AUTO
        if v.armed and v.airborne and v.nav.proc not in ("land", "rtl"):
            set_mode(v, cm.LOITER)
            v.nav.hold(v.now_s, v.pos(), v.nav.target_ned_m)
    v.mission_current_changed()


def mission_rate_step(v: Any, now_s: float) -> None:
    """The commander's step at the mission rate (see the module docstring), on ``v.state``."""
    if not v.armed:
        v.mission_current_changed()
        report_landed_state(v)
        return
    state = v.state
    pos = state.pos_ned_m
    nav = v.nav
    # start the controller's lift-off phase when a procedure asks for it
    if nav.wants_liftoff:
        v.fc.start()
    nav.update(now_s, pos, v.airborne)
    # touchdown suspected (final descent, no vertical motion) or ground contact in flight (the
    # attitude held away from its setpoint): hold the adaptation, the ground's reaction force is
    # not a disturbance or a mass change to learn
    sp = v.controller.setpoint
    contact = v.contact_monitor.update(airborne=v.airborne, roll_sp_rad=sp.roll_rad,
                                       pitch_sp_rad=sp.pitch_rad, state=state)
    v.controller.hold_adaptation = bool(nav.descending_final and abs(state.vel_ned_m_s[2]) < 0.15) or contact
    landed = v.land_detector.update(
        now_s, active=nav.descending_final and v.airborne, vel_ned_m_s=state.vel_ned_m_s,
        accel_down_m_s2=state.accel_ned_m_s2[2], rates_body_rad_s=state.rates_body_rad_s,
        thrust_n=v.controller.setpoint.thrust_n, hover_n=v.hover_thrust_n,
        thr_frac=v.params.get("LAND_THR_FRAC"), hold_s=v.params.get("LAND_DET_S"), g_m_s2=v.g_m_s2)
    if v.mode == cm.AUTO and v.executor.running:
        for e in v.executor.step(now_s, pos, airborne=v.airborne, landed=landed):
            mission_event(v, e)
        if nav.wants_liftoff:
            v.fc.start()
    if v.guided_takeoff and nav.proc == "takeoff" and nav.arrived:
        v.guided_takeoff = False
        nav.hold(now_s, pos, nav.target_ned_m)
        v.text("Takeoff complete", SEV_INFO)
    if landed:
        v.text("Landed", SEV_INFO)
        v.disarm("landed")
    v.mission_current_changed()
    report_landed_state(v)


def report_landed_state(v: Any) -> None:
    """EXTENDED_SYS_STATE at once when the landed state changes (MAVSDK's in-air flag)."""
    ls = v.landed_state
    if ls != v.reported_landed_state:
        v.reported_landed_state = ls
        v.send(tm.build("EXTENDED_SYS_STATE", v, v.now_s))
