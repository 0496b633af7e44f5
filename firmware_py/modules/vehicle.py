"""The vehicle: everything the firmware does between its HAL inputs and outputs.

The runtime (scheduler, HAL, links) owns no behaviour; it calls this class's tasks at their
rates and hands it every message from a ground-station link:

================  ======  =====================================================================
task_attitude     400 Hz  controller inner loop + mixer -> four rotor speed commands [rad/s]
task_position     100 Hz  reference for the active mode -> controller outer loop
task_mission       50 Hz  navigator stages, mission executor, landed detector, mode logic
task_telemetry     50 Hz  streams due (simulated-time rates, see firmware_py.modules.telemetry)
task_heartbeat      1 Hz  HEARTBEAT
task_failsafe      10 Hz  GCS-link loss
task_protocols     (any)  mission/parameter protocol retry timers (wall clock)
================  ======  =====================================================================

Modules: ``commander`` (identity, modes, pre-arm checks, landed detector), ``navigator``
(minimum-jerk reference procedures), ``mission_exec`` (mission items), ``telemetry`` (streams),
``geo`` (lat/lon <-> NED about home), ``mission_protocol`` and ``params`` (micro-services).

Clocks: which timer uses which, and why
---------------------------------------
- SIMULATED time (``now_s``, from the plant in lockstep): control, the reference trajectories,
  mission hold/loiter times, the landed detector and auto-disarm, telemetry stream rates and the
  heartbeat. So a flight is the same at any speedup.
- WALL time (``now_wall_s``): the retry/time-out timers of the mission and parameter protocols
  (``task_protocols``). Their peers are ground stations whose own time-outs run on the wall clock;
  a 1.5 s re-request must be 1.5 real seconds at any speedup, or a fast simulation would flood
  and time out a GCS and a slow one would stall it (the speedup complaints in ArduPilot's and
  PX4's trackers).
- GCS heartbeat loss (FS_GCS_ENABLE / FS_GCS_TIMEOUT) is judged on BOTH clocks: see
  ``firmware_py.modules.failsafe`` for why. The action (RTL or LAND, disarm on the ground)
  happens in the simulated timeline. With a GCS gone while disarmed, arming is still allowed;
  the failsafe acts only once the link is silent again for the timeout.

Identity and modes: see ``firmware_py.modules.commander`` (ArduPilot identity, ArduCopter mode numbers).
Arming: COMPONENT_ARM_DISARM runs the pre-arm checks; arming never starts a flight by itself.
A flight starts with NAV_TAKEOFF (GUIDED; other manual/hold modes switch to GUIDED), entering
AUTO while armed (MAVProxy's ``mode AUTO``; also when already in AUTO with the mission not
running, as after an AUTO landing and a re-arm), or MISSION_START (MAVSDK's ``start_mission``; it does
not restart a running mission). After landing (landed detector) the vehicle disarms itself.

Replies (COMMAND_ACK, mission and parameter replies) go back on the link the request came from,
addressed to the sender's system/component; telemetry, HEARTBEAT, STATUSTEXT and PARAM_VALUE
after a PARAM_SET go to every link. Everything is sent as component 1 (MAVSDK needs it).

Split by concern: command handlers in ``firmware_py.modules.commands`` (parameter validation there),
GUIDED targets in ``firmware_py.modules.guided``, MAVLink FTP in ``firmware_py.modules.ftp``, message builders
in ``firmware_py.modules.telemetry``.

Coordinates: ``VehicleState.pos_ned_m`` is NED about ``home`` (the SITL plant's origin); with
``home=None`` no global frame exists until ``set_home`` (or DO_SET_HOME) provides it, and arming
is refused ("PreArm: no home position").
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from firmware_py.lib.control import CONTROLLERS
from firmware_py.lib.control.interface import Controller
from firmware_py.lib.geo import LocalFrame
from firmware_py.lib.physics import G_M_S2
from firmware_py.lib.trajectory import MinJerkTrajectory
from firmware_py.modules import commander as cm
from firmware_py.modules import modes
from firmware_py.modules import security as security_mod
from firmware_py.modules import telemetry as tm
from firmware_py.modules.battery import BatterySim
from firmware_py.modules.commands import handle_command
from firmware_py.modules.failsafe import GCS_TRAFFIC, GcsLinkMonitor
from firmware_py.modules.flight_control import FlightControl
from firmware_py.modules.ftp import ftp_reply
from firmware_py.modules.guided import handle_position_target
from firmware_py.modules.mission_exec import MISSION_STATE_NO_MISSION, MissionExecutor
from firmware_py.modules.mission_protocol import MissionServer, encode
from firmware_py.modules.navigator import Navigator, NavLimits
from firmware_py.params import ParamProtocol, ParamStore
from firmware_py.topics import PositionReference, VehicleState
from mavlink_defs import dialect as d

ACCEPTED, DENIED, FAILED = d.MAV_RESULT_ACCEPTED, d.MAV_RESULT_DENIED, d.MAV_RESULT_FAILED
SEV_CRITICAL = d.MAV_SEVERITY_CRITICAL
SEV_WARNING = d.MAV_SEVERITY_WARNING
SEV_NOTICE = d.MAV_SEVERITY_NOTICE
SEV_INFO = d.MAV_SEVERITY_INFO

SET_MODE_MSG_ID = 11  # ArduPilot answers the SET_MODE message with COMMAND_ACK(command=11)
class Vehicle:
    """See the module docstring. ``mav_factory()`` returns an encoder of the ``asmc`` dialect."""

    def __init__(self, *, params: ParamStore, mav_factory: Callable[[], Any], state_dir: Path | None,
                 home: tuple[float, float, float] | None, controller_name: str | None = None,
                 security: security_mod.Security | None = None) -> None:
        self.params = params
        # signing / GCS-sysid policy (firmware_py.modules.security); without one: no signing
        self.security = security if security is not None else security_mod.Security(params)
        self.mav = mav_factory()
        self.sysid = int(self.mav.srcSystem)
        self.compid = int(self.mav.srcComponent)
        self.param_proto = ParamProtocol(params, self.mav)
        self.mission = MissionServer(self.mav, storage_path=(Path(state_dir) / "mission.json"
                                                             if state_dir is not None else None))
        self.mission.on_change = lambda items, mission_id: modes.on_mission_change(self, items, mission_id)
        self.mission.on_set_current = lambda seq: modes.on_mission_set_current(self, seq)
        self.frame: LocalFrame | None = None
        self.home_ned_m = (0.0, 0.0, 0.0)
        if home is not None:
            self.set_home(*home)
        # control
        if controller_name is None:
            controller_name = CONTROLLERS[params.get_int("CTL_TYPE")]
        self.controller_name = controller_name
        self.controller_id = CONTROLLERS.index(controller_name) if controller_name in CONTROLLERS else 0
        self.design_mass_kg = params.get("CTL_MASS_KG")
        self.fc = FlightControl(params, controller_name, self.design_mass_kg)  # the control glue
        self.g_m_s2 = G_M_S2
        params.subscribe(self._on_param)
        # navigation
        self.nav = Navigator(self._nav_limits)
        self.nav.fixed_point = controller_name == "asmc_fixed"  # integer references too
        self.executor = MissionExecutor(self.nav, default_radius_m=lambda: params.get("MIS_ACC_RAD_M"))
        self.executor.frame = self.frame
        self.executor.load(self.mission.items)
        self.land_detector = cm.LandDetector()
        # state
        self.mode = cm.STABILIZE
        self.armed = False
        self.state: VehicleState | None = None
        self.estimator: Any = None  # the state-estimate stage (set by the runtime): readiness, status
        self.now_s = 0.0
        self.sensor_ok = True
        self.sensor_loss_in_flight = False
        self._have_state = False
        self.alt_hold_z = 0.0
        self.guided_takeoff = False
        self._last_mission_current: tuple[int, int] | None = None
        self._last_landed_state = d.MAV_LANDED_STATE_ON_GROUND
        self._outbox: list[tuple[int | None, Any]] = []
        self.streams = tm.StreamTable(self.params.get)
        # failsafe
        self.gcs_link = GcsLinkMonitor()
        self.battery = BatterySim()
        self.battery_failsafe = 0  # 0 none, 1 low, 2 critical (latched)
        # task statistics
        self.task_stats = tm.TaskStatsCycle()
        self._mission_link: int | None = None
        self._param_link: int | None = None
        self.events: list[str] = []  # short log of notable events (tests, diagnostics)

    # ================================================================== configuration
    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Set home = the NED origin (the frame the state is measured in)."""
        self.frame = LocalFrame(float(lat_deg), float(lon_deg), float(alt_m))
        if hasattr(self, "executor"):
            self.executor.frame = self.frame

    def set_task_stats_source(self, fn: Callable[[], list]) -> None:
        self.task_stats.source = fn

    def _on_param(self, name: str, value: float) -> None:
        self.fc.on_param(name)

    def _nav_limits(self) -> NavLimits:
        g = self.params.get
        return NavLimits(speed_m_s=g("MIS_SPEED_M_S"), acc_m_s2=g("MIS_ACC_M_S2"), vz_m_s=g("MIS_VZ_M_S"),
                         land_speed_m_s=g("LAND_SPEED"), land_alt_slow_m=g("LAND_ALT_SLOW"),
                         land_undershoot_m=g("LAND_UNDERSHOOT"), rtl_alt_m=g("RTL_ALT"))

    # ================================================================== public state
    @property
    def motors_armed(self) -> bool:
        return self.armed

    @property
    def airborne(self) -> bool:
        return self.armed and self.fc.airborne

    @property
    def gcs_failsafe(self) -> bool:
        return self.gcs_link.failsafe

    # the control glue's outputs, read by telemetry and the tools
    @property
    def controller(self) -> Controller:
        return self.fc.controller

    @property
    def mixer(self):
        return self.fc.mixer

    @property
    def omega_cmd(self) -> tuple[float, ...]:
        return self.fc.omega_cmd

    @property
    def control_signals(self) -> tuple[float, float, float, float]:
        return self.fc.control_signals

    @property
    def sat_bits(self) -> int:
        return self.fc.sat_bits

    @property
    def reference(self) -> PositionReference:
        return self.fc.reference

    @property
    def omega_max_rad_s(self) -> float:
        return self.params.get("MOT_OMEGA_MAX")

    @property
    def design_inertia_kg_m2(self) -> tuple[float, float, float]:
        return self.controller.design_inertia_kg_m2

    @property
    def hover_thrust_n(self) -> float:
        return self.fc.hover_thrust_n

    @property
    def throttle_pct(self) -> float:
        full = 4.0 * self.params.get("MOT_THST_COEF") * self.omega_max_rad_s ** 2
        return 100.0 * self.control_signals[0] / full if self.armed else 0.0

    @property
    def landed_state(self) -> int:
        if not self.armed or not self.fc.started:
            return d.MAV_LANDED_STATE_ON_GROUND
        if not self.airborne or (self.nav.proc == "takeoff" and self.nav.stage == "liftoff"):
            return d.MAV_LANDED_STATE_TAKEOFF
        if self.nav.proc in ("land", "rtl") and self.nav.stage in ("descend", "final"):
            return d.MAV_LANDED_STATE_LANDING
        return d.MAV_LANDED_STATE_IN_AIR

    def prearm_reason(self) -> str | None:
        g = self.params.get
        return cm.prearm_failure(cm.ArmContext(
            have_state=self._have_state, sensor_ok=self.sensor_ok, home_known=self.frame is not None,
            state=self.state, flying=self.airborne, upload_in_progress=self.mission.upload_in_progress,
            mode=self.mode, battery_pct=self.battery.remaining_pct(g("BATT_CAPACITY")),
            battery_low_pct=g("BATT_LOW_PCT") if self.params.get_int("FS_BATT_ENABLE") else None,
            estimator_ready=getattr(self.estimator, "ready", True)))

    def take_outbox(self) -> list[tuple[int | None, Any]]:
        out, self._outbox = self._outbox, []
        return out

    # ================================================================== output helpers
    def send(self, msg: Any, link_id: int | None = None) -> None:
        if msg is not None:
            self._outbox.append((link_id, msg))

    def text(self, text: str, severity: int = SEV_INFO) -> None:
        self.events.append(text)
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def ack(self, link_id: int, msg: Any, command: int, result: int, progress: int = 0) -> None:
        self.send(encode(self.mav, "command_ack", command=command, result=result, progress=progress,
                          result_param2=0, target_system=msg.get_srcSystem(),
                          target_component=msg.get_srcComponent()), link_id)

    def mission_current_msg(self) -> Any:
        ex = self.executor
        state = ex.state if self.mission.items else MISSION_STATE_NO_MISSION
        seq = min(ex.current, max(len(ex.items) - 1, 0))  # complete: the last item, state COMPLETE
        return self.mission.mission_current(seq, mission_state=state,
                                            mission_mode=1 if self.mode == cm.AUTO else 0)

    def mission_current_changed(self) -> None:
        key = (self.executor.current, self.executor.state)
        if key != self._last_mission_current:
            self._last_mission_current = key
            self.mission.current_seq = self.executor.current
            self.send(self.mission_current_msg())

    # ================================================================== arming and modes
    def arm(self, force: bool = False) -> tuple[bool, str]:
        if self.armed:
            return True, "already armed"
        if not force:
            reason = self.prearm_reason()
            if reason is not None:
                self.text(f"PreArm: {reason}", SEV_CRITICAL)
                return False, reason
        if self.state is None:
            return False, "no vehicle state"
        self.armed = True
        self.battery_failsafe = 0  # a still-low battery triggers again in this flight
        self._reset_flight()
        self.nav.yaw_rad = self.state.euler_rad[2]
        self.nav.ground_alt_m = -self.state.pos_ned_m[2]
        self.text("Arming motors", SEV_INFO)
        self.send(self.heartbeat_msg())
        return True, ""

    def disarm(self, reason: str = "") -> None:
        if not self.armed:
            return
        self.armed = False
        self._reset_flight()
        self.executor.pause()
        self.text(f"Disarming motors{': ' + reason if reason else ''}", SEV_INFO)
        self.send(self.heartbeat_msg())

    def _reset_flight(self) -> None:
        self.fc.reset()
        self.guided_takeoff = False
        self.nav.reset()
        self.nav.speed_override_m_s = None
        self.land_detector.reset()

    def pos(self) -> tuple[float, float, float]:
        return self.state.pos_ned_m if self.state is not None else (0.0, 0.0, 0.0)

    # ================================================================== modes (firmware_py.modules.modes)
    def set_mode(self, mode: int) -> tuple[int, str]:
        """Enter ``mode``; returns (MAV_RESULT, reason)."""
        return modes.set_mode(self, mode)

    def takeoff(self, alt_m: float) -> tuple[int, str]:
        return modes.takeoff(self, alt_m)

    def fly_trajectory(self, traj: MinJerkTrajectory, offset_ned_m=(0.0, 0.0, 0.0)) -> tuple[int, str]:
        """Fly a planned trajectory from the ground (the thesis study's entry point)."""
        return modes.fly_trajectory(self, traj, offset_ned_m)

    def mission_start(self, first: int | None) -> tuple[int, str]:
        return modes.mission_start(self, first)

    def _mission_event(self, e: Any) -> None:
        modes.mission_event(self, e)

    # ================================================================== messages
    def handle_message(self, msg: Any, link_id: int, now_wall_s: float) -> None:
        if not self.security.admit(self, msg, link_id, now_wall_s):
            return  # signing / GCS-sysid policy (firmware_py.modules.security)
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            return  # our own message reflected back
        if mtype == "HEARTBEAT":
            if msg.type == d.MAV_TYPE_GCS or msg.autopilot == d.MAV_AUTOPILOT_INVALID:
                self._gcs_heartbeat(now_wall_s)
            return
        if mtype in GCS_TRAFFIC and self.gcs_link.seen and self.security.trusted(msg):
            self._gcs_heartbeat(now_wall_s)  # a request addressed to us proves a live GCS link too
        if mtype.startswith("PARAM_"):
            if mtype == "PARAM_REQUEST_LIST":
                self._param_link = link_id
            for m in self.param_proto.handle(msg):
                broadcast = mtype == "PARAM_SET" or m.get_type() == "STATUSTEXT"
                self.send(m, None if broadcast else link_id)
            return
        if mtype.startswith("MISSION_"):
            if mtype == "MISSION_COUNT":
                self._mission_link = link_id
            for m in self.mission.handle(msg, now_wall_s):
                self.send(m, None if m.get_type() == "STATUSTEXT" else link_id)
            if mtype == "MISSION_SET_CURRENT":
                self.send(self.mission_current_msg())
            return
        if not self._for_us(msg):
            return
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            handle_command(self, msg, link_id)
        elif mtype == "SET_MODE":
            mode = cm.parse_mode_request(msg.base_mode, msg.custom_mode)
            result = DENIED if mode is None else self.set_mode(mode)[0]
            if mode is None:
                self.text("No such mode", SEV_WARNING)
            self.ack(link_id, msg, SET_MODE_MSG_ID, result)
        elif mtype == "REQUEST_DATA_STREAM":
            self.streams.set_data_stream(int(msg.req_stream_id), float(msg.req_message_rate),
                                         bool(msg.start_stop))
        elif mtype in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            handle_position_target(self, msg)
        elif mtype == "FILE_TRANSFER_PROTOCOL":
            self.send(ftp_reply(self.mav, msg), link_id)

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def _gcs_heartbeat(self, now_wall_s: float) -> None:
        if self.gcs_link.heard(now_wall_s, self.now_s):
            self.text("GCS link regained", SEV_NOTICE)

    # ================================================================== tasks
    def task_attitude(self, state: VehicleState, now_s: float,
                      dt_s: float) -> tuple[float, ...]:
        self.state = state
        self.now_s = now_s
        self._have_state = True
        if not self.sensor_ok:
            self.sensor_ok = True
            self.text("Sensor data resumed", SEV_NOTICE)
        return self.fc.attitude(state, dt_s, self.armed)

    def task_position(self, state: VehicleState, now_s: float, dt_s: float) -> None:
        self.state = state
        self.now_s = now_s
        if not self.armed or not self.fc.started:
            return
        if self.mode == cm.STABILIZE and self.airborne:
            self.fc.hold_level(self.nav.yaw_rad, now_s)
            return
        if self.mode == cm.ALT_HOLD and self.airborne:
            p = state.pos_ned_m
            ref = PositionReference(pos_ned_m=(p[0], p[1], self.alt_hold_z), vel_ned_m_s=(0.0, 0.0, 0.0),
                                    yaw_rad=self.nav.yaw_rad)
        else:
            ref = self.nav.reference(now_s)
        self.fc.position(state, ref, dt_s)

    def task_mission(self, state: VehicleState, now_s: float, dt_s: float) -> None:
        self.state = state
        self.now_s = now_s
        if not self.armed:
            self.mission_current_changed()
            self._landed_state_changed()
            return
        pos = state.pos_ned_m
        nav = self.nav
        # start the controller's lift-off phase when a procedure asks for it
        if nav.wants_liftoff:
            self.fc.start()
        nav.update(now_s, pos, self.airborne)
        # touchdown suspected (final descent, no vertical motion): hold the adaptation, the
        # ground's reaction force is not a disturbance or a mass change to learn
        self.controller.hold_adaptation = bool(nav.descending_final and abs(state.vel_ned_m_s[2]) < 0.15)
        landed = self.land_detector.update(
            now_s, active=nav.descending_final and self.airborne, vel_ned_m_s=state.vel_ned_m_s,
            accel_down_m_s2=state.accel_ned_m_s2[2], rates_body_rad_s=state.rates_body_rad_s,
            thrust_n=self.controller.setpoint.thrust_n, hover_n=self.hover_thrust_n,
            thr_frac=self.params.get("LAND_THR_FRAC"), hold_s=self.params.get("LAND_DET_S"),
            g_m_s2=self.g_m_s2)
        if self.mode == cm.AUTO and self.executor.running:
            for e in self.executor.step(now_s, pos, airborne=self.airborne, landed=landed):
                self._mission_event(e)
            if nav.wants_liftoff:
                self.fc.start()
        if self.guided_takeoff and nav.proc == "takeoff" and nav.arrived:
            self.guided_takeoff = False
            nav.hold(now_s, pos, nav.target_ned_m)
            self.text("Takeoff complete", SEV_INFO)
        if landed:
            self.text("Landed", SEV_INFO)
            self.disarm("landed")
        self.mission_current_changed()
        self._landed_state_changed()

    def _landed_state_changed(self) -> None:
        """EXTENDED_SYS_STATE at once when the landed state changes (MAVSDK's in-air flag)."""
        ls = self.landed_state
        if ls != self._last_landed_state:
            self._last_landed_state = ls
            self.send(tm.build("EXTENDED_SYS_STATE", self, self.now_s))

    def task_telemetry(self, state: VehicleState, now_s: float, now_wall_s: float) -> None:
        self.state = state
        self.now_s = now_s
        for name in self.streams.due(now_s):
            self.send(tm.build(name, self, now_s))

    def heartbeat_msg(self) -> Any:
        """HEARTBEAT; system_status EMERGENCY after a sensor loss in flight (the motors were cut in
        the air), CRITICAL for a sensor loss on the ground or a GCS-link failsafe."""
        if not self.sensor_ok:
            status = d.MAV_STATE_EMERGENCY if self.sensor_loss_in_flight else d.MAV_STATE_CRITICAL
        elif self.gcs_link.failsafe or self.battery_failsafe:
            status = d.MAV_STATE_CRITICAL
        elif self.armed:
            status = d.MAV_STATE_ACTIVE
        else:
            status = d.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                         cm.base_mode_flags(self.mode, self.armed), self.mode, status, 3)

    def task_heartbeat(self, now_s: float, now_wall_s: float) -> None:
        self.send(self.heartbeat_msg())

    def task_failsafe(self, state: VehicleState, now_s: float, now_wall_s: float,
                      dt_s: float = 0.1) -> None:
        self.state = state
        self.now_s = now_s
        self._battery_failsafe(dt_s)
        action = self.params.get_int("FS_GCS_ENABLE")
        if action == 0 or self.gcs_link.failsafe:
            return
        if not self.armed or not self.gcs_link.lost(now_wall_s, now_s, self.params.get("FS_GCS_TIMEOUT")):
            return
        self.gcs_link.failsafe = True
        if not self.airborne:
            self.text("GCS heartbeat lost: disarming", SEV_CRITICAL)
            self.disarm("GCS failsafe")
            return
        mode = cm.RTL if action == 1 else cm.LAND
        if self.mode in (cm.RTL, cm.LAND):
            return
        self.text(f"GCS heartbeat lost: {cm.mode_name(mode)}", SEV_CRITICAL)
        self.set_mode(mode)

    def _battery_failsafe(self, dt_s: float) -> None:
        """Simulated battery (``modules.battery``); low -> RTL (or LAND), critical -> LAND, once each."""
        g = self.params.get
        self.battery.update(dt_s, self.control_signals[0], self.armed, idle_a=0.2, a_per_n=g("BATT_A_PER_N"))
        action = self.params.get_int("FS_BATT_ENABLE")
        rem = self.battery.remaining_pct(g("BATT_CAPACITY"))
        if action == 0 or not self.airborne:
            return
        level = 2 if rem <= g("BATT_CRT_PCT") else (1 if rem <= g("BATT_LOW_PCT") else 0)
        if level <= self.battery_failsafe:
            return
        self.battery_failsafe = level
        mode = cm.LAND if (level == 2 or action == 2) else cm.RTL
        self.text(f"Battery {'critical' if level == 2 else 'low'} ({rem:.0f} %): {cm.mode_name(mode)}",
                  SEV_CRITICAL)
        if self.mode != mode and not (mode == cm.RTL and self.mode == cm.LAND):
            self.set_mode(mode)

    def task_protocols(self, now_wall_s: float) -> None:
        # re-requests go to the uploader's link, a paced parameter list to the requester's
        for m in self.mission.poll(now_wall_s):
            self.send(m, None if m.get_type() == "STATUSTEXT" else self._mission_link)
        for m in self.param_proto.poll(now_wall_s):
            self.send(m, self._param_link)

    def on_sensor_timeout(self, now_wall_s: float) -> None:
        """No sensor sample for FS_SENSOR_TOUT (wall time): nothing can be controlled any more, so
        the documented action is to cut the motors (disarm). Announced at once: STATUSTEXT
        (EMERGENCY in flight, CRITICAL on the ground) and a HEARTBEAT with that system_status."""
        if not self.sensor_ok:
            return
        self.sensor_ok = False
        self.sensor_loss_in_flight = self.airborne
        if self.sensor_loss_in_flight:
            self.text("Sensor timeout in flight: motors cut", d.MAV_SEVERITY_EMERGENCY)
        else:
            self.text("Sensor timeout: motors cut", SEV_CRITICAL)
        if self.armed:
            self.disarm("sensor timeout")
        self.fc.cut()
        self.send(self.heartbeat_msg())
