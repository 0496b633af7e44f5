"""The vehicle: everything the firmware does between its HAL inputs and outputs.

The runtime (scheduler, HAL, links) owns no behaviour; it calls this class's tasks at their
rates and hands it every message from a ground-station link:

================  ======  =====================================================================
task_attitude     400 Hz  controller inner loop + mixer -> four rotor speed commands [rad/s]
task_position     100 Hz  reference for the active mode -> controller outer loop
task_mission       50 Hz  navigator stages, mission executor, landed detector, mode logic
task_telemetry     50 Hz  streams due (simulated-time rates, see firmware_py.modules.telemetry)
task_heartbeat      1 Hz  HEARTBEAT
task_failsafe      10 Hz  GCS-link loss, battery, estimator (position lost: LAND)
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

Split by concern: message routing in ``firmware_py.modules.router``, command handlers in
``firmware_py.modules.commands`` (parameter validation there), GUIDED targets in
``firmware_py.modules.guided``, MAVLink FTP in ``firmware_py.modules.ftp``, message builders (HEARTBEAT,
MISSION_CURRENT, the streams) in ``firmware_py.modules.telemetry``, the mission-rate commander step in
``firmware_py.modules.modes``, the GCS-link and sensor-loss failsafe actions in
``firmware_py.modules.failsafe``, arming and disarming in ``firmware_py.modules.arming``.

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
from firmware_py.modules import arming, modes, router
from firmware_py.modules import commander as cm
from firmware_py.modules import failsafe as fs
from firmware_py.modules import security as security_mod
from firmware_py.modules import telemetry as tm
from firmware_py.modules.battery import BatterySim
from firmware_py.modules.failsafe import GcsLinkMonitor
from firmware_py.modules.flight_control import FlightControl
from firmware_py.modules.mission_exec import MissionExecutor
from firmware_py.modules.mission_protocol import MissionServer, encode
from firmware_py.modules.navigator import Navigator, NavLimits
from firmware_py.params import ParamProtocol, ParamStore
from firmware_py.topics import PositionReference, VehicleState
from mavlink_defs import dialect as d

SEV_CRITICAL = d.MAV_SEVERITY_CRITICAL
SEV_NOTICE = d.MAV_SEVERITY_NOTICE
SEV_INFO = d.MAV_SEVERITY_INFO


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
        self.nav = Navigator(lambda: NavLimits.from_params(params.get))
        self.nav.fixed_point = controller_name == "asmc_fixed"  # integer references too
        self.executor = MissionExecutor(self.nav, default_radius_m=lambda: params.get("MIS_ACC_RAD_M"))
        self.executor.frame = self.frame
        self.executor.load(self.mission.items)
        self.land_detector = cm.LandDetector()
        self.contact_monitor = cm.GroundContactMonitor()
        # state
        self.mode = cm.STABILIZE
        self.armed = False
        self.state: VehicleState | None = None
        self.estimator = self.imu_monitor = None  # set by the runtime: estimate stage, IMU monitor
        self.ekf_failsafe = False  # the estimator failsafe acted for this loss (failsafe.estimator_action)
        self.now_s = 0.0
        self.sensor_ok = True
        self.sensor_loss_in_flight = False
        self._have_state = False
        self.alt_hold_z = 0.0
        self.guided_takeoff = False
        self._last_mission_current: tuple[int, int] | None = None
        self.reported_landed_state = d.MAV_LANDED_STATE_ON_GROUND  # last EXTENDED_SYS_STATE sent
        self._outbox: list[tuple[int | None, Any]] = []
        self.streams = tm.StreamTable(self.params.get)
        # failsafe
        self.gcs_link = GcsLinkMonitor()
        self.battery = BatterySim()
        self.battery_failsafe = 0  # 0 none, 1 low, 2 critical (latched)
        # task statistics
        self.task_stats = tm.TaskStatsCycle()
        self.mission_link: int | None = None  # the mission uploader's link (re-requests go there)
        self.param_link: int | None = None  # the parameter-list requester's link
        self.events: list[str] = []  # short log of notable events (tests, diagnostics)

    # ================================================================== configuration
    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Set home = the NED origin (the frame the state is measured in)."""
        self.frame = LocalFrame(float(lat_deg), float(lon_deg), float(alt_m))
        if hasattr(self, "executor"):
            self.executor.frame = self.frame

    def set_task_stats_source(self, fn: Callable[[int], tuple | None]) -> None:
        self.task_stats.source = fn

    def _on_param(self, name: str, value: float) -> None:
        self.fc.on_param(name)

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
        return arming.prearm_reason(self)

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
        return tm.mission_current_msg(self)

    def mission_current_changed(self) -> None:
        key = (self.executor.current, self.executor.state)
        if key != self._last_mission_current:
            self._last_mission_current = key
            self.mission.current_seq = self.executor.current
            self.send(self.mission_current_msg())

    # ================================================================== arming (firmware_py.modules.arming)
    def arm(self, force: bool = False) -> tuple[bool, str]:
        return arming.arm(self, force)

    def disarm(self, reason: str = "") -> None:
        arming.disarm(self, reason)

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

    # ================================================================== messages (firmware_py.modules.router)
    def handle_message(self, msg: Any, link_id: int, now_wall_s: float) -> None:
        router.route(self, msg, link_id, now_wall_s)

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    # ================================================================== tasks
    def task_attitude(self, state: VehicleState, now_s: float,
                      dt_s: float) -> tuple[float, ...]:
        self.state = state
        self.now_s = now_s
        self._have_state = True
        if not self.sensor_ok:
            self.sensor_ok = True
            self.text("Sensor data resumed", SEV_NOTICE)
        e = self.estimator
        if e is not None:  # the land state the estimator's next step uses (vehicle_land_detected)
            e.landed = not self.airborne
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
                                    yaw_rad=self.nav.yaw_rad, xy_free=True)
        else:
            # anchored on the ground until the lift-off: not once the controller is airborne (the
            # navigator sees that at its next mission-rate update only)
            ref = self.nav.reference(now_s, None if self.airborne else state.pos_ned_m)
        self.fc.position(state, ref, dt_s)
        if self.nav.descending_final:  # ground contact: no horizontal thrust (commander.LandDetector)
            t = self.controller.setpoint.thrust_n
            if self.land_detector.ground_contact(active=self.airborne, thrust_n=t,
                                                 hover_n=self.hover_thrust_n,
                                                 thr_frac=self.params.get("LAND_THR_FRAC")):
                self.controller.hold_level(self.nav.yaw_rad, t, now_s)
                self.controller.reset_attitude_integrators()

    def task_mission(self, state: VehicleState, now_s: float, dt_s: float) -> None:
        self.state = state
        self.now_s = now_s
        modes.mission_rate_step(self, now_s)

    def task_telemetry(self, state: VehicleState, now_s: float, now_wall_s: float) -> None:
        self.state = state
        self.now_s = now_s
        for name in self.streams.due(now_s):
            self.send(tm.build(name, self, now_s))

    def heartbeat_msg(self) -> Any:
        return tm.heartbeat_msg(self)

    def task_heartbeat(self, now_s: float, now_wall_s: float) -> None:
        self.send(self.heartbeat_msg())

    def task_failsafe(self, state: VehicleState, now_s: float, now_wall_s: float,
                      dt_s: float = 0.1) -> None:
        self.state = state
        self.now_s = now_s
        self._battery_failsafe(dt_s)
        fs.gcs_link_action(self, now_s, now_wall_s)
        fs.estimator_action(self, now_s)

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
        router.serve_protocols(self, now_wall_s)

    def on_sensor_timeout(self, now_wall_s: float) -> None:
        """No sensor sample for FS_SENSOR_TOUT (wall time): ``failsafe.sensor_timeout``."""
        fs.sensor_timeout(self)
