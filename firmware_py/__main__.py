"""The firmware process: lockstep main loop around the scheduler, the HAL and the Vehicle.

Run: ``python -m firmware_py --sim udp:127.0.0.1:PORT --out udpout:127.0.0.1:14550
--out udpout:127.0.0.1:14540 --state-dir DIR [--serial /dev/pts/N --baud 57600]
[--home LAT LON ALT] [--controller asmc|smc|asmc_thesis|asmc_fixed]``.

One step of the loop (PX4 simulator interface, lockstep)
--------------------------------------------------------
1. Wait on the HIL socket (``--sim``; this process listens, the plant sends to it) for the
   plant's step datagram: HIL_SENSOR, [HIL_GPS], LOCAL_POSITION_NED, HIL_STATE_QUATERNION.
   HIL_STATE_QUATERNION's ``time_usec`` sets the :class:`~firmware_py.hal.SimClock`.
2. Build the VehicleState (``HilSensorInput.vehicle_state``) and run the due tasks of the task
   table (:data:`TASK_TABLE`) in priority order. Right after the attitude task the rotor
   commands go out as HIL_ACTUATOR_CONTROLS with the same ``time_usec`` (scaling: controls[i] =
   omega_i / MOT_OMEGA_MAX, see ``firmware_py.hal``), so the plant's physics step overlaps with
   the slower tasks of the same step. Consequence: the attitude task sees the position/mission
   outputs of the previous run of those tasks (<= one 400 Hz step later than in
   ``sitl.sim``'s in-process loop); deterministic all the same.
3. Every :data:`GCS_EVERY_STEPS` steps (8 = 50 Hz of sim time at 400 Hz): read every pending
   message of every GCS link and hand it to ``Vehicle.handle_message``, run the protocol retry
   timers (wall clock, at most every 20 ms), send the Vehicle's outbox. Polling GCS sockets on
   every 400 Hz step would cost more than the control itself. 8 is chosen so that a GCS command
   (arm, mode) takes effect on a step aligned with every task of 50 Hz or faster: the flight
   after an arm is then the same whatever the wall-clock moment of the command, which is what
   makes ``--speedup 1`` and ``--speedup max`` give the same trajectory.
A re-sent step (same ``time_usec``) is answered with the previous packet and runs no task; an
older ``time_usec`` is dropped (time never goes backwards).

Without sensor data (before the first step, or when the plant stopped)
---------------------------------------------------------------------
The loop wakes at least every 20 ms of wall time, serves the GCS links, and sends a heartbeat
every wall second (``Vehicle.task_heartbeat``) so ground stations keep the link. Sensor timeout:
more than ``FS_SENSOR_TOUT`` wall seconds without a step after data had arrived (wall time,
because the plant's time freezes when it dies) -> ``Vehicle.on_sensor_timeout`` (cuts motors,
STATUSTEXT "sensor timeout"), a stderr line, and zero motor output from then on until data flows
again. The firmware never hangs and keeps answering the GCS.

Home: ``--home`` if given, else the first HIL_GPS with a 3D fix; the Vehicle is created then.
State: ``--state-dir`` holds ``params.json`` (ParamStore) and whatever the Vehicle keeps there
(mission), plus ``task_stats.json`` written at exit (scheduler statistics, TaskStatsRecord
fields). SIGTERM/SIGINT: clean exit, code 0.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import mavlink_defs
from firmware_py.hal import HalError, HilMotorOutput, HilSensorInput, MavLink, SimClock, UdpHilLink, wall_s
from firmware_py.param_defs import TABLE
from firmware_py.params import ParamStore
from firmware_py.scheduler import Scheduler, TaskSpec, format_stats

GCS_EVERY_STEPS = 8
IDLE_WAKE_S = 0.02
PROTOCOL_PERIOD_S = 0.02
CONTROLLER_BY_TYPE = {0: "asmc", 1: "smc", 2: "asmc_thesis", 3: "asmc_fixed"}

#: The task table: (name, Vehicle method, rate (Hz or parameter name), budget_us, priority).
#: Budgets are CPU time per run on this machine's Python; overruns are counted, not enforced.
TASK_TABLE: tuple[tuple[str, str, float | str, float, int], ...] = (
    ("attitude", "task_attitude", "ATT_RATE_HZ", 400.0, 0),
    ("position", "task_position", "POS_RATE_HZ", 400.0, 1),
    ("mission", "task_mission", "MIS_RATE_HZ", 800.0, 2),
    ("telemetry", "task_telemetry", 50.0, 2000.0, 3),
    ("failsafe", "task_failsafe", 10.0, 500.0, 4),
    ("heartbeat", "task_heartbeat", 1.0, 1000.0, 5),
)


class _Stop:
    flag = False


class Firmware:
    """Owns the HAL objects, the scheduler and the Vehicle; :meth:`run` is the main loop."""

    def __init__(self, *, sim_device: str, out_devices: list[str], state_dir: Path,
                 home: tuple[float, float, float] | None = None, controller_name: str | None = None,
                 baud: int = 57600, vehicle_class: str = "firmware_py.vehicle:Vehicle",
                 log=sys.stderr) -> None:
        self.log = log
        self.state_dir = Path(state_dir)
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self.params = ParamStore(TABLE, self.state_dir / "params.json")
        for w in self.params.warnings:
            self._say(f"params: {w}")
        self.sysid = self.params.get_int("SYSID_THISMAV")
        self.dialect = mavlink_defs.load_dialect()
        self.hil = UdpHilLink(sim_device, mav=self.dialect.MAVLink(None, srcSystem=self.sysid,
                                                                  srcComponent=1))
        self.motors = HilMotorOutput(self.hil, self.params.get("MOT_OMEGA_MAX"))
        self.links: list[Any] = []
        try:
            for i, dev in enumerate(out_devices):
                self.links.append(MavLink(dev, link_id=i, source_system=self.sysid, baud=baud))
        except HalError:
            self.close()
            raise
        self.sensors = HilSensorInput(home)
        self.clock = SimClock()
        self.controller_name = controller_name or CONTROLLER_BY_TYPE.get(
            self.params.get_int("CTL_TYPE"), "asmc")
        mod_name, _, cls_name = vehicle_class.partition(":")
        self._vehicle_cls = getattr(importlib.import_module(mod_name), cls_name)
        self.vehicle: Any = None
        self.scheduler = Scheduler(self._task_specs())
        self.state = None
        self.omega_cmd: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.steps = 0
        self.sensor_timed_out = False
        self.last_sensor_wall: float | None = None
        self._last_protocol_wall = 0.0
        self._last_idle_hb_wall = 0.0
        self._dropped_before_vehicle = 0

    # ------------------------------------------------------------------ setup
    def _say(self, text: str) -> None:
        print(f"firmware: {text}", file=self.log, flush=True)

    def _rate(self, r: float | str) -> float:
        return float(self.params.get(r)) if isinstance(r, str) else float(r)

    def _task_specs(self) -> list[TaskSpec]:
        fns = {
            "attitude": self._t_attitude, "position": self._t_position, "mission": self._t_mission,
            "telemetry": self._t_telemetry, "failsafe": self._t_failsafe, "heartbeat": self._t_heartbeat,
        }
        return [TaskSpec(name=n, fn=fns[n], rate_hz=self._rate(r), budget_us=b, priority=p)
                for n, _m, r, b, p in TASK_TABLE]

    def _mav_factory(self):
        return self.dialect.MAVLink(None, srcSystem=self.sysid, srcComponent=1)

    def _make_vehicle(self, home: tuple[float, float, float]) -> None:
        self.vehicle = self._vehicle_cls(params=self.params, mav_factory=self._mav_factory,
                                         state_dir=self.state_dir, home=home,
                                         controller_name=self.controller_name)
        self.vehicle.set_task_stats_source(self.task_stats_tuples)
        self._say(f"vehicle up: sysid {self.sysid}, controller {self.controller_name}, home "
                  f"{home[0]:.7f} {home[1]:.7f} {home[2]:.2f} m")

    def task_stats_tuples(self) -> list[tuple]:
        """Scheduler statistics as the Vehicle's TASK_STATS builder reads them: per task
        (name, rate_hz, budget_us, mean_us, max_us, p99_us, run_count, overrun_count)."""
        return [(r.name, r.rate_hz, r.budget_us, r.mean_us, r.max_us, r.p99_us, r.run_count,
                 r.overrun_count) for r in self.scheduler.stats()]

    # ------------------------------------------------------------------ tasks
    def _t_attitude(self, now_s: float, dt_s: float) -> None:
        self.omega_cmd = self.vehicle.task_attitude(self.state, now_s, dt_s)

    def _t_position(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_position(self.state, now_s, dt_s)

    def _t_mission(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_mission(self.state, now_s, dt_s)

    def _t_telemetry(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_telemetry(self.state, now_s, wall_s())

    def _t_failsafe(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_failsafe(self.state, now_s, wall_s())

    def _t_heartbeat(self, now_s: float, dt_s: float) -> None:
        self.vehicle.task_heartbeat(now_s, wall_s())

    def _after_task(self, spec: TaskSpec) -> None:
        if spec.name == "attitude":
            self.motors.write(self.clock.now_us, self.omega_cmd, bool(self.vehicle.motors_armed))

    # ------------------------------------------------------------------ GCS
    def service_gcs(self, now_wall: float) -> None:
        v = self.vehicle
        for link in self.links:
            msgs = link.recv_pending()
            if v is None:
                self._dropped_before_vehicle += len(msgs)
                continue
            for m in msgs:
                v.handle_message(m, link.link_id, now_wall)
        if v is None:
            return
        if now_wall - self._last_protocol_wall >= PROTOCOL_PERIOD_S:
            self._last_protocol_wall = now_wall
            v.task_protocols(now_wall)
        self.flush_outbox()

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

    # ------------------------------------------------------------------ main loop
    def step(self, time_us: int) -> None:
        """One lockstep step at plant time ``time_us`` (the sensors are already updated)."""
        if self.vehicle is None:
            home = self.sensors.home
            if home is None:
                return  # no home yet: no answer, the plant re-sends
            self._make_vehicle(home)
        if self.sensor_timed_out:
            self.sensor_timed_out = False
            self._say(f"sensor data again at {time_us * 1e-6:.3f} s")
        self.clock.set_time_us(time_us)
        self.state = self.sensors.vehicle_state(self.clock.now_s, self.motors.last_omega_rad_s)
        self.scheduler.tick(time_us, self._after_task)
        if self.motors.last_time_us != time_us:  # attitude not due this step: hold the command
            self.motors.write(time_us, self.omega_cmd, bool(self.vehicle.motors_armed))
        self.steps += 1
        if self.steps % GCS_EVERY_STEPS == 0:
            self.service_gcs(wall_s())

    def run(self, stop: _Stop) -> int:
        hil = self.hil
        sensors = self.sensors
        last_t: int | None = None
        while not stop.flag:
            msgs = hil.recv(IDLE_WAKE_S)
            now_w = wall_s()
            trig = None
            for m in msgs:
                t = sensors.update(m)
                if t is not None:
                    trig = t
            if trig is not None:
                if last_t is None or trig >= last_t:
                    self.last_sensor_wall = now_w
                if last_t is not None and trig == last_t:
                    self.motors.resend()
                elif last_t is not None and trig < last_t:
                    if self.clock.backwards == 0:
                        self._say(f"plant time went backwards ({trig} us < {last_t} us): ignored")
                    self.clock.backwards += 1
                else:
                    self.step(trig)
                    if self.vehicle is not None:
                        last_t = trig
                continue
            # no step arrived within IDLE_WAKE_S
            self._idle(now_w)
        return 0

    def _idle(self, now_w: float) -> None:
        v = self.vehicle
        if (v is not None and not self.sensor_timed_out and self.last_sensor_wall is not None
                and now_w - self.last_sensor_wall > self.params.get("FS_SENSOR_TOUT")):
            self.sensor_timed_out = True
            self.omega_cmd = (0.0, 0.0, 0.0, 0.0)
            v.on_sensor_timeout(now_w)
            self._say(f"sensor timeout: no plant data for {now_w - self.last_sensor_wall:.2f} s "
                      f"(sim time frozen at {self.clock.now_s:.3f} s), motors cut")
        if v is not None and now_w - self._last_idle_hb_wall >= 1.0:
            self._last_idle_hb_wall = now_w
            v.task_heartbeat(self.clock.now_s, now_w)
        self.service_gcs(now_w)

    def write_stats(self) -> Path:
        p = self.state_dir / "task_stats.json"
        recs = [asdict(r) for r in self.scheduler.stats()]
        p.write_text(json.dumps({"steps": self.steps, "sim_time_s": self.clock.now_s, "tasks": recs},
                                indent=1))
        return p

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.hil.close()


def build_arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m firmware_py", description="ASMC quadcopter firmware (SITL)")
    ap.add_argument("--sim", required=True,
                    help="HIL link to the plant: udp:HOST:PORT (this process listens)")
    ap.add_argument("--out", action="append", default=None,
                    help="GCS link (pymavlink connection string), repeatable; default udpout:127.0.0.1:14550 "
                         "and udpout:127.0.0.1:14540")
    ap.add_argument("--serial", default=None, help="extra GCS link on a serial device (pyserial)")
    ap.add_argument("--baud", type=int, default=57600, help="serial baud rate (default 57600)")
    ap.add_argument("--state-dir", required=True, help="directory for params.json, mission, task_stats.json")
    ap.add_argument("--home", type=float, nargs=3, default=None, metavar=("LAT", "LON", "ALT"),
                    help="home (deg, deg, m AMSL); default: the first HIL_GPS fix")
    ap.add_argument("--controller", default=None, help="control law (default from parameter CTL_TYPE)")
    ap.add_argument("--vehicle-class", default="firmware_py.vehicle:Vehicle", help=argparse.SUPPRESS)
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_arg_parser().parse_args(argv)
    outs = a.out if a.out else ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"]
    if a.serial:
        outs = [*outs, a.serial]
    stop = _Stop()

    def on_signal(_sig, _frm):
        stop.flag = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        fw = Firmware(sim_device=a.sim, out_devices=outs, state_dir=Path(a.state_dir),
                      home=tuple(a.home) if a.home else None, controller_name=a.controller, baud=a.baud,
                      vehicle_class=a.vehicle_class)
    except (HalError, ValueError, OSError, ImportError) as e:
        print(f"firmware: error: {e}", file=sys.stderr)
        return 2
    fw._say(f"HIL on {a.sim} (port {fw.hil.port}); GCS links: {', '.join(outs)}")
    try:
        rc = fw.run(stop)
    finally:
        try:
            fw.write_stats()
        except OSError:
            pass
        fw._say(f"stopped after {fw.steps} steps, sim time {fw.clock.now_s:.3f} s\n"
                f"{format_stats(fw.scheduler.stats())}")
        fw.close()
    return rc


if __name__ == "__main__":
    sys.exit(main())
