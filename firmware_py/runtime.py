"""The flight stack's runtime: the one task table, the scheduler and the stages, behind a HAL.

:class:`FlightStack` is the firmware minus its devices. It is driven one lockstep step at a
time (:meth:`FlightStack.step`) by whichever HAL surrounds it:

- SITL (``firmware_py.__main__``): UDP HIL link to the plant process, pymavlink GCS links;
- in-process (``sitl.sim``): :class:`~firmware_py.hal.MemorySensorInput` /
  :class:`~firmware_py.hal.MemoryMotorOutput`, the plant stepped in the same process.

Nothing else differs: the same task table, scheduler, estimator, commander, navigator,
controllers and mixer run in both, so the thesis study flies the code SITL flies.

One step (see ``docs/architecture.md`` for the picture)
------------------------------------------------------
1. The HAL has put the step's :class:`~firmware_py.modules.estimator.SensorSample` in ``sensors``;
   ``step(time_us)`` sets the clock and runs the estimator stage (sample -> VehicleState).
2. The due tasks of :data:`TASK_TABLE` run in priority order: position, then attitude, so the
   chain state -> position control -> attitude control -> mixer adds no step of delay (the
   thesis ASMC as written, with its 950 /s surface, loses its altitude with one step of delay
   between its thrust and the mixer). Right after the attitude task (the row whose
   ``outputs_motors`` is True) the rotor commands go to the motor HAL with the step's time, so
   in SITL the plant's physics overlaps with the slower tasks of the step (mission, telemetry,
   failsafe, heartbeat), which see the step's state and act on the next step.
3. Every :data:`GCS_EVERY_STEPS` steps (8 = 50 Hz at the 400 Hz lockstep): every pending
   message of every link goes to the vehicle, the protocol retry timers run (wall clock, at
   most every :data:`PROTOCOL_PERIOD_S`), the outbox is sent. A GCS command therefore takes
   effect on a step aligned with every task of 50 Hz or faster, whatever the wall-clock moment
   it arrived: a flight is the same at ``--speedup 1``, ``max`` and in-process. The exception:
   while a mission upload runs, mission-transfer messages are answered at once
   (:meth:`FlightStack.service_mission_transfer`, also between steps in SITL) and everything
   else is held for the aligned service, so a 500-item upload takes well under a second.

Sensor timeout (:meth:`FlightStack.idle`): more than ``FS_SENSOR_TOUT`` wall seconds without
a step after data had arrived -> ``Vehicle.on_sensor_timeout`` (motors cut, STATUSTEXT) and
zero motor output until data flows again.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mavlink_defs
from firmware_py.lib.scheduler import Scheduler, TaskSpec
from firmware_py.modules.estimator import make_estimator
from firmware_py.modules.imu_monitor import ImuMonitor
from firmware_py.modules.rate_filter import make_rate_filter
from firmware_py.params import ParamStore

GCS_EVERY_STEPS = 8
PROTOCOL_PERIOD_S = 0.02
#: Served the moment they arrive while an upload runs (MissionServer.upload_in_progress): the
#: ground station's wall-clock round trip, not the lockstep, then paces the upload. Every other
#: message (commands, modes, MISSION_SET_CURRENT, MISSION_CLEAR_ALL, heartbeats, ...) is held for
#: the aligned service every GCS_EVERY_STEPS steps, so --speedup 1 and max still fly the same.
MISSION_TRANSFER_MSGS = frozenset({"MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_REQUEST",
                                   "MISSION_REQUEST_INT", "MISSION_REQUEST_LIST", "MISSION_ACK"})
CONTROLLER_BY_TYPE = {0: "asmc", 1: "smc", 2: "asmc_thesis", 3: "asmc_fixed"}


@dataclass(frozen=True)
class TaskRow:
    """One row of the task table. ``rate``: Hz, or the name of the parameter that holds it;
    ``budget_us``: CPU time per run on this machine's Python (overruns counted, not enforced);
    ``priority``: 0 runs first; ``outputs_motors``: the motor HAL is written right after it."""

    name: str
    method: str
    rate: float | str
    budget_us: float
    priority: int
    outputs_motors: bool = False


#: THE task table (the only place that decides what runs when).
TASK_TABLE: tuple[TaskRow, ...] = (
    TaskRow("position", "task_position", "POS_RATE_HZ", 400.0, 0),
    TaskRow("attitude", "task_attitude", "ATT_RATE_HZ", 400.0, 1, outputs_motors=True),
    TaskRow("mission", "task_mission", "MIS_RATE_HZ", 800.0, 2),
    TaskRow("telemetry", "task_telemetry", 50.0, 2000.0, 3),
    TaskRow("failsafe", "task_failsafe", 10.0, 500.0, 4),
    TaskRow("heartbeat", "task_heartbeat", 1.0, 1000.0, 5),
)


class FlightStack:
    """The firmware's stages and scheduler; the HAL objects are handed in.

    ``sensors``: has ``sample()`` and ``home``; ``motors``: ``write(time_us, omega, armed)``,
    ``last_omega_rad_s``; ``links``: objects with ``link_id``, ``recv_pending()``, ``send(msg)``;
    ``wall_clock()``: wall seconds (protocol timers; in-process a clock of the caller's).
    """

    def __init__(self, *, params: ParamStore, sensors: Any, motors: Any, links: Sequence[Any],
                 state_dir: Path | None, home: tuple[float, float, float] | None = None,
                 controller_name: str | None = None, wall_clock: Callable[[], float],
                 vehicle_factory: Callable[..., Any] | None = None, log=sys.stderr,
                 start_without_home: bool = False, security: Any = None,
                 estimator: str = "passthrough") -> None:
        self.params = params
        self.sensors = sensors
        self.motors = motors
        self.links = list(links)
        self.state_dir = Path(state_dir) if state_dir is not None else None
        self.home = home
        self.wall_clock = wall_clock
        self.log = log
        self.start_without_home = start_without_home  # else steps wait (unanswered) for a home
        self.security = security  # the signing / GCS-sysid policy (None: no signing)
        self.sysid = params.get_int("SYSID_THISMAV")
        self.dialect = mavlink_defs.load_dialect()
        self.controller_name = controller_name or CONTROLLER_BY_TYPE.get(params.get_int("CTL_TYPE"), "asmc")
        if vehicle_factory is None:
            from firmware_py.modules.vehicle import Vehicle

            vehicle_factory = Vehicle
        self._vehicle_factory = vehicle_factory
        self.vehicle: Any = None
        # "passthrough" (sensor profile ideal: the simulator's truth) or "fusion" (raw sensors)
        self.estimator = make_estimator(estimator, float(params.get("ATT_RATE_HZ")),
                                        params.get_int("EKF_HGT_REF"), params.get_int("EKF_TYPE"))
        # the two IMUs compared, vibration (the modelled sensors' raw samples only)
        self.imu_monitor = ImuMonitor(float(params.get("ATT_RATE_HZ")))
        self._raw_sensors = estimator != "passthrough"
        # INS_GYRO_FILTER / INS_ACCEL_FILTER on the estimate's rates and acceleration (None: off)
        self.rate_filter = make_rate_filter(float(params.get("ATT_RATE_HZ")), params.get("INS_GYRO_FILTER"),
                                            params.get("INS_ACCEL_FILTER"))
        self.scheduler = Scheduler(self._task_specs())
        self.state = None
        self.omega_cmd: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.now_us = 0
        self.steps = 0
        self.sensor_timed_out = False
        self.last_sensor_wall: float | None = None
        self._last_protocol_wall = -1e9
        self._last_idle_hb_wall = -1e9
        self.dropped_before_vehicle = 0
        self._deferred: list[tuple[int, Any]] = []  # (link_id, msg) held for the aligned service

    # ------------------------------------------------------------------ setup
    def say(self, text: str) -> None:
        if self.log is not None:
            print(f"firmware: {text}", file=self.log, flush=True)

    def _task_specs(self) -> list[TaskSpec]:
        specs = []
        for row in TASK_TABLE:
            rate = float(self.params.get(row.rate)) if isinstance(row.rate, str) else float(row.rate)
            specs.append(TaskSpec(name=row.name, fn=getattr(self, "_t_" + row.name), rate_hz=rate,
                                  budget_us=row.budget_us, priority=row.priority,
                                  after=self._write_motors if row.outputs_motors else None))
        return specs

    def _mav_factory(self):
        return self.dialect.MAVLink(None, srcSystem=self.sysid, srcComponent=1)

    def _make_vehicle(self, home: tuple[float, float, float] | None) -> None:
        self.vehicle = self._vehicle_factory(params=self.params, mav_factory=self._mav_factory,
                                             state_dir=self.state_dir, home=home,
                                             controller_name=self.controller_name, security=self.security)
        self.vehicle.set_task_stats_source(self.task_stat)
        self.vehicle.estimator = self.estimator  # pre-arm readiness, ESTIMATOR_STATUS
        self.vehicle.imu_monitor = self.imu_monitor  # pre-arm IMU consistency
        where = f"home {home[0]:.7f} {home[1]:.7f} {home[2]:.2f} m" if home else "no home yet"
        self.say(f"vehicle up: sysid {self.sysid}, controller {self.controller_name}, {where}")

    def task_stats_tuples(self) -> list[tuple]:
        """Per task (name, rate_hz, budget_us, mean_us, max_us, p99_us, run_count, overrun_count)."""
        return [(r.name, r.rate_hz, r.budget_us, r.mean_us, r.max_us, r.p99_us, r.run_count,
                 r.overrun_count) for r in self.scheduler.stats()]

    def task_stat(self, index: int) -> tuple[int, int, tuple]:
        """(i, task count, the tuple of :meth:`task_stats_tuples` of task i = index mod count):
        one TASK_STATS message's worth, without the other tasks' percentiles."""
        n = len(self.scheduler.table)
        r = self.scheduler.stats(index % n)[0]
        return r.task_index, n, (r.name, r.rate_hz, r.budget_us, r.mean_us, r.max_us, r.p99_us,
                                 r.run_count, r.overrun_count)

    # ------------------------------------------------------------------ tasks (table rows)
    def _t_attitude(self, now_s: float, dt_s: float) -> None:
        self.omega_cmd = self.vehicle.task_attitude(self.state, now_s, dt_s)

    def _t_position(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_position(self.state, now_s, dt_s)

    def _t_mission(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_mission(self.state, now_s, dt_s)

    def _t_telemetry(self, now_s: float, dt_s: float) -> None:
        if self.links:  # no link, no streams (as PX4's mavlink module without an instance)
            self.vehicle.task_telemetry(self.state, now_s, self.wall_clock())

    def _t_failsafe(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_failsafe(self.state, now_s, self.wall_clock(), dt_s)

    def _t_heartbeat(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_heartbeat(now_s, self.wall_clock())

    def _write_motors(self) -> None:
        """Right after the motor task (its row's ``outputs_motors``): the rotor commands out."""
        self.motors.write(self.now_us, self.omega_cmd, bool(self.vehicle.armed))

    # ------------------------------------------------------------------ GCS
    def service_gcs(self, now_wall: float) -> None:
        v = self.vehicle
        if self._deferred and v is not None:
            held, self._deferred = self._deferred, []
            for lid, m in held:
                v.handle_message(m, lid, now_wall)
        for link in self.links:
            msgs = link.recv_pending()
            if v is None:
                self.dropped_before_vehicle += len(msgs)
                continue
            for m in msgs:
                v.handle_message(m, link.link_id, now_wall)
        if v is None:
            return
        if now_wall - self._last_protocol_wall >= PROTOCOL_PERIOD_S:
            self._last_protocol_wall = now_wall
            v.task_protocols(now_wall)
        self.flush_outbox()

    def service_mission_transfer(self, now_wall: float) -> None:
        """Between aligned services during an upload: mission-transfer messages now, the rest held."""
        v = self.vehicle
        for link in self.links:
            for m in link.recv_pending():
                if m.get_type() in MISSION_TRANSFER_MSGS:
                    v.handle_message(m, link.link_id, now_wall)
                else:
                    self._deferred.append((link.link_id, m))
        if now_wall - self._last_protocol_wall >= PROTOCOL_PERIOD_S:
            self._last_protocol_wall = now_wall
            v.task_protocols(now_wall)
        self.flush_outbox()

    @property
    def upload_in_progress(self) -> bool:
        return self.vehicle is not None and self.vehicle.mission.upload_in_progress

    def flush_outbox(self) -> None:
        out = self.vehicle.take_outbox()
        if not out:
            return
        links = self.links
        for lid, msg in out:
            if lid is None:
                for link in links:
                    link.send(msg)
            elif 0 <= lid < len(links):
                links[lid].send(msg)

    # ------------------------------------------------------------------ stepping
    def step(self, time_us: int) -> bool:
        """One lockstep step at plant time ``time_us`` (the HAL has the step's sample).

        Returns False when no vehicle exists yet (no home): the step is answered with the rotors
        stopped (so a lockstep simulator's time goes on and the GPS fix that brings home can come;
        waiting for it unanswered froze both ends for good), and nothing else runs."""
        home = self.home if self.home is not None else self.sensors.home
        v = self.vehicle
        if v is None:
            if home is None and not self.start_without_home:
                self.motors.write(time_us, (0.0, 0.0, 0.0, 0.0), False)
                return False
            self._make_vehicle(home)
            v = self.vehicle
        elif home is not None and v.frame is None:
            v.set_home(*home)  # the first GPS fix after a start without one
        if self.sensor_timed_out:
            self.sensor_timed_out = False
            self.say(f"sensor data again at {time_us * 1e-6:.3f} s")
        self.now_us = time_us
        motors = self.motors
        sample = self.sensors.sample()
        self.state = self.estimator.update(sample, motors.last_omega_rad_s)
        if self.rate_filter is not None:
            self.state = self.rate_filter.apply(self.state)
        if self._raw_sensors and sample is not None:
            mon = self.imu_monitor
            mon.vibe_step(sample.accel_m_s2)
            if sample.imu2 is not None:  # a second-IMU sample (50 Hz): compare the two
                mon.update(sample)
        self.scheduler.tick(time_us)
        if motors.last_time_us != time_us:  # attitude not due this step: hold the command
            motors.write(time_us, self.omega_cmd, bool(v.armed))
        steps = self.steps = self.steps + 1
        if steps % GCS_EVERY_STEPS == 0:
            self.service_gcs(self.wall_clock())
        elif v.mission.upload_in_progress:
            self.service_mission_transfer(self.wall_clock())
        return True

    def note_sensor_data(self, now_wall: float) -> None:
        self.last_sensor_wall = now_wall

    def idle(self, now_wall: float) -> None:
        """No step arrived for a while: sensor-timeout failsafe, idle heartbeat, GCS service."""
        v = self.vehicle
        if (v is not None and not self.sensor_timed_out and self.last_sensor_wall is not None
                and now_wall - self.last_sensor_wall > self.params.get("FS_SENSOR_TOUT")):
            self.sensor_timed_out = True
            self.omega_cmd = (0.0, 0.0, 0.0, 0.0)
            v.on_sensor_timeout(now_wall)
            self.say(f"sensor timeout: no plant data for {now_wall - self.last_sensor_wall:.2f} s "
                     f"(sim time frozen at {self.now_us * 1e-6:.3f} s), motors cut")
        if v is not None and now_wall - self._last_idle_hb_wall >= 1.0:
            self._last_idle_hb_wall = now_wall
            v.task_heartbeat(self.now_us * 1e-6, now_wall)
        self.service_gcs(now_wall)
