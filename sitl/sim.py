"""In-process SITL: the firmware itself and the plant in one process, lockstep, as fast as possible.

This is ``python -m sitl`` with another HAL. The firmware's :class:`~firmware_py.runtime.FlightStack`
(the one task table, scheduler, estimator, commander, navigator, controllers, mixer) runs on
:class:`~firmware_py.hal.MemorySensorInput` / :class:`~firmware_py.hal.MemoryMotorOutput`
instead of the UDP HIL link; the sensor values and rotor controls are rounded to float32 exactly
as the HIL messages carry them, so a mission flown here and in SITL gives the same flight
(``tests/sitl/test_one_pipeline.py``). Ground-station traffic (mission upload, arm, mode) goes
through a :class:`~firmware_py.hal.MemoryLink` with real MAVLink framing.

Three uses:

- one study flight from the command line, every campaign dimension a flag (``docs/campaigns.md``)::

      python -m sitl.sim [--trajectory thesis|aggressive|square | --mission FILE] [--mass KG]
                         [--gust SIGMA_N TAU_S] [--payload-step T_S KG] [--rotor-efficiency E1 E2 E3 E4]
                         ... [--out DIR] [--json]
      python -m sitl.sim --case CAMPAIGN_DIR ID --out DIR      # re-fly one flight of a campaign

  ``--json``: the last line is the flight's campaign row; ``--out``: row.json, flight.csv, flight.png
  and flight.tlog (the messages the vehicle sends: ``python -m ground_station report
  DIR/flight.tlog`` reads it; a trajectory flight has no mission, the report then measures
  against the vehicle's own reference); ``--case`` takes only ``--out`` and ``--json``;
- the thesis study (:func:`run`, ``sitl.study``, ``sitl.campaign``): the thesis's multi-segment minimum-jerk
  reference enters the firmware as the navigator's ``follow`` procedure
  (``Vehicle.fly_trajectory``); the harness only arms, starts it, and measures;
- a mission file (:func:`run_mission`; a case whose ``trajectory`` names a mission file, or
  ``--mission FILE``), as a user would fly it in SITL: uploads it (mission protocol), arms,
  switches to AUTO, flies until landed and disarmed, measures the true position against the
  reference the navigator gives the position controller while flying (lift-off declared, not
  back on the ground), and returns the same row; with ``--out`` also ``DIR/flight.tlog`` (with the
  mission items: ``ground_station report`` works unchanged) and ``DIR/plant.csv`` (the plant
  log format of ``sitl.plant_proc --log``). The firmware's parameter defaults apply but for the
  case's controller, controller mass, rates, geometry and overrides (a study flight also turns
  the armed spin and the battery failsafe off); the payload step counts from the switch to AUTO.

Rates: physics ``physics_hz`` (1200 Hz), lockstep = the attitude task rate ``inner_hz`` (400 Hz;
1200 Hz for the thesis ASMC as written), position task ``outer_hz`` (100 Hz), as firmware
parameters ATT_RATE_HZ / POS_RATE_HZ. The firmware's wall clock is simulated time here (there is
no real-time peer).

Timeline of a study flight: the vehicle rests on the ground at the trajectory's first point and
is armed; the trajectory is started at once. The project controllers (``asmc``, ``asmc_fixed``)
spool up first and the reference clock starts at lift-off; the thesis controllers (``smc``,
``asmc_thesis``) have no lift-off phase and track from the first mission-task step. Errors are
measured against the reference at each lockstep step from its start to its end plus ``settle_s``.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_py.hal import MemoryLink, MemoryMotorOutput, MemorySensorInput
from firmware_py.lib.control import DESIGN_MASS_KG
from firmware_py.lib.trajectory import MinJerkTrajectory, square_trajectory, thesis_trajectory
from firmware_py.params import ParamStore
from firmware_py.params.table import TABLE
from firmware_py.runtime import CONTROLLER_BY_TYPE, FlightStack
from mavlink_defs import dialect as d
from sitl.plant import GustParams, Plant, VehicleParams
from sitl.plant_proc import ADAMA_HOME, commands_from_controls, hil_sample, sensor_frames
from sitl.sensors import SensorModel, WhiteInputNoise, profile

CTL_TYPE_BY_NAME = {v: k for k, v in CONTROLLER_BY_TYPE.items()}
GCS_SYSID, GCS_COMPID = 255, 190


@dataclass(frozen=True)
class SimConfig:
    controller: str = "asmc"
    trajectory: str = "thesis"
    mass_kg: float = 0.5
    wind_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    model: str = "rigid"
    physics_hz: int = 1200
    inner_hz: int = 400
    outer_hz: int = 100
    segment_s: float | None = None  # None: trajectory default (40 s thesis, 5 s aggressive)
    settle_s: float = 2.0
    max_spool_s: float = 15.0
    record_hz: float = 50.0
    seed: int = 0
    gust: GustParams | None = None
    geometry: str = "thesis"
    controller_mass_kg: float | None = None  # None: the controller's design value
    inertia_rule: str = "linear"
    sensors: str = "ideal"  # sensor profile (sitl.sensors); ideal = the thesis replication
    ready_timeout_s: float = 5.0  # non-ideal profiles: wait this long at most for the estimator
    white_input_noise: bool = False  # ideal profile + issue 10's white noise on the controller inputs
    rotor_efficiency: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # per rotor (plant)
    payload_step: tuple[float, float] | None = None  # (t_s after the reference starts, new mass_kg)
    inertia_kg_m2: tuple[float, float, float] | None = None  # explicit plant inertia (over inertia_rule)
    params: tuple[tuple[str, float], ...] = ()  # firmware parameter overrides, applied last
    latency_ms: float | None = None  # sensor latency over the profile's (GPS / mocap); None: the profile's
    vibration_m_s2: float = 0.0  # rotor vibration at full rotor speed (sitl.sensors.VibrationSpec); 0: none
    takeoff_m: float | None = None  # vertical climb before the trajectory, which is raised by it; None: the
    # profile's (TAKEOFF_M_BY_SENSORS)


@dataclass
class SimResult:
    config: SimConfig
    t_s: list[float] = field(default_factory=list)
    pos_ned_m: list[tuple] = field(default_factory=list)
    ref_ned_m: list[tuple] = field(default_factory=list)
    euler_rad: list[tuple] = field(default_factory=list)
    euler_ref_rad: list[tuple] = field(default_factory=list)
    u: list[tuple] = field(default_factory=list)
    omega_rad_s: list[tuple] = field(default_factory=list)
    internals: list[dict] = field(default_factory=list)
    ref_start_s: float = 0.0
    ref_end_s: float = 0.0
    metrics: dict = field(default_factory=dict)


def make_trajectory(name: str, segment_s: float | None) -> MinJerkTrajectory:
    if name == "thesis":
        return thesis_trajectory(segment_s or 40.0)
    if name == "aggressive":
        return thesis_trajectory(segment_s or 5.0)
    if name == "square":
        return square_trajectory(segment_s or 10.0)
    raise ValueError(f"unknown trajectory {name!r} (thesis|aggressive|square, or a mission file)")


# Vertical takeoff before a trajectory that starts on the ground. The thesis trajectory stays within
# 6 cm of the ground for its first 4 s; on GPS + baro the height estimate wanders by several cm and
# the horizontal one by decimetres, so flown from the ground it hops in and out of ground contact
# (docs/sensors.md, "The gps robustness flights"). A mission begins with a takeoff item; a study
# or campaign flight on gps climbs this much first (10 s per metre, rest to rest) and flies the
# trajectory raised by it. ideal / mocap / rtk fly from the ground as the thesis does.
TAKEOFF_M_BY_SENSORS = {"ideal": 0.0, "mocap": 0.0, "rtk": 0.0, "gps": 0.5}
TAKEOFF_S_PER_M = 10.0


def takeoff_height_m(cfg: SimConfig) -> float:
    h = TAKEOFF_M_BY_SENSORS.get(cfg.sensors, 0.0) if cfg.takeoff_m is None else cfg.takeoff_m
    if not (h >= 0.0 and math.isfinite(h)):
        raise ValueError(f"takeoff_m must be a finite height >= 0 [m], got {h!r}")
    return h


def flight_trajectory(cfg: SimConfig) -> MinJerkTrajectory:
    """The reference a study flight flies: ``cfg.trajectory``, after a vertical climb of
    :func:`takeoff_height_m` from its first point when that is above zero (and raised by it)."""
    traj = make_trajectory(cfg.trajectory, cfg.segment_s)
    h = takeoff_height_m(cfg)
    if h == 0.0:
        return traj
    wps = traj.waypoints_m
    yaws = [traj.sample(t).yaw_rad for t in traj.segment_times_s]  # one per waypoint
    return MinJerkTrajectory([wps[0], *((w[0], w[1], w[2] + h) for w in wps)],
                             durations_s=[max(2.0, TAKEOFF_S_PER_M * h), *traj.segment_durations_s],
                             yaw_rad=[yaws[0], *yaws], t0_s=traj.t0_s)


class TlogLink:
    """A HAL link that writes what the vehicle sends into a .tlog (time = epoch + sim time).

    A message whose fields cannot be encoded (out of range, NaN in an integer field) is dropped
    and counted in ``tx_encode_errors``, as :class:`firmware_py.hal.sitl.MavLink` and
    :class:`firmware_py.hal.MemoryLink` do: a bad message must not stop the flight."""

    def __init__(self, writer, mav, clock_us, link_id: int) -> None:
        self.writer = writer
        self.mav = mav
        self.clock_us = clock_us
        self.link_id = link_id
        self.tx_encode_errors = 0

    def send(self, msg) -> None:
        try:
            buf = msg.pack(self.mav)
        except struct.error:
            self.tx_encode_errors += 1
            return
        self.writer.write(buf, t_us=self.clock_us())

    def recv_pending(self, max_n: int = 200) -> list:
        return []

    def close(self) -> None:
        pass


class InProcessSitl:
    """Plant + FlightStack through the in-memory HAL (see the module docstring).

    ``params``: parameter overrides (name -> value) on top of the table defaults (or of
    ``state_dir/params.json``); ``home``: (lat, lon, alt) of the NED origin (None: none until a
    GCS sets it); ``extra_links``: more HAL links (e.g. a TlogLink); ``state_dir``: parameters
    and mission persist there (None: in memory); ``wall_clock``: the firmware's wall clock
    (default: simulated time); ``sample_filter``: a fault injected at the HAL, ``f(sample) ->
    sample``, applied to every sensor sample while set.
    """

    def __init__(self, plant: Plant, *, params: dict[str, float] | None = None,
                 home: tuple[float, float, float] | None = ADAMA_HOME, controller: str | None = None,
                 rate_hz: int = 400, gcs: bool = True, extra_links=(), epoch_us: int = 0,
                 state_dir: Path | None = None, wall_clock=None, sensors: str = "ideal",
                 seed: int = 0) -> None:
        if plant.physics_hz % rate_hz or 1_000_000 % rate_hz:
            raise ValueError(f"lockstep rate {rate_hz} Hz must divide the physics rate and 1e6")
        self.plant = plant
        self.sample_filter = None
        self.store = ParamStore(TABLE, Path(state_dir) / "params.json" if state_dir is not None else None)
        for k, v in (params or {}).items():
            ok, why = self.store.set(k, float(v))
            if not ok:
                raise ValueError(f"parameter {k}={v}: {why}")
        self.step_us = 1_000_000 // rate_hz
        self.n_phys = int(plant.physics_hz) // rate_hz
        self.t_us = 0
        self.epoch_us = epoch_us
        self.sensors = MemorySensorInput(home)
        self.motors = MemoryMotorOutput(self.store.get("MOT_OMEGA_MAX"))
        sysid = self.store.get_int("SYSID_THISMAV")
        self.gcs_link = None
        links = []
        if gcs:
            veh_end, self.gcs_link = MemoryLink.pair(
                lambda: d.MAVLink(None, srcSystem=sysid, srcComponent=1),
                lambda: d.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID))
            links.append(veh_end)
        for ln in extra_links:
            ln.link_id = len(links)
            links.append(ln)
        self.wall_clock = wall_clock or self.now_s
        prof = profile(sensors)
        self.sensor_model = (SensorModel(prof, home if home is not None else ADAMA_HOME, seed=seed,
                                         rate_hz=rate_hz) if prof is not None else None)
        self.stack = FlightStack(params=self.store, sensors=self.sensors, motors=self.motors, links=links,
                                 state_dir=state_dir, home=home, controller_name=controller,
                                 wall_clock=self.wall_clock, log=None, start_without_home=True,
                                 estimator="passthrough" if prof is None else "fusion")
        self.g_m_s2 = plant.params.g_m_s2
        self.omega_max_rad_s = plant.params.omega_max_rad_s
        self._cmd = [0.0, 0.0, 0.0, 0.0]
        self.received: list = []  # everything the GCS end got (t_s, msg)
        self.gcs_heartbeats = gcs  # the GCS end sends a HEARTBEAT every simulated second
        self.last_gcs_heartbeat_s: float | None = None
        self.on_gcs_send = None  # f(msg) after the GCS end sent msg (e.g. a tlog of both directions)

    def now_s(self) -> float:
        return self.t_us * 1e-6

    def now_epoch_us(self) -> int:
        return self.epoch_us + self.t_us

    @property
    def vehicle(self):
        return self.stack.vehicle

    def step(self, st=None) -> None:
        """One lockstep step: sensors -> firmware -> rotor commands -> physics (``st``: the
        plant's state now, if the caller has it already)."""
        t_us = self.t_us
        if self.gcs_heartbeats and t_us % 1_000_000 == 0:
            self.last_gcs_heartbeat_s = self.now_s()
            self.send(self.gcs_link.mav.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        plant = self.plant
        if st is None:
            st = plant.state()
        if self.sensor_model is None:
            sample = hil_sample(st, t_us, self.g_m_s2)
            if self.sample_filter is not None:
                sample = self.sample_filter(sample)
            self.sensors.put(sample)
        else:  # what the plant process would send (HIL_SENSOR, HIL_GPS, ODOMETRY), decoded alike
            fr = sensor_frames(self.sensor_model, st, t_us, self.g_m_s2)
            if self.sample_filter is not None:
                fr = self.sample_filter(fr)
            self.sensors.put_fields(fr.time_us, fr.accel, fr.gyro, fr.mag, fr.abs_pressure_hpa,
                                    fr.fields_updated, fr.gps, fr.odom, fr.imu2)
        stack = self.stack
        stack.note_sensor_data(self.wall_clock())
        stack.step(t_us)
        plant.set_motor_commands(commands_from_controls(self.motors.controls, self.omega_max_rad_s,
                                                        self._cmd))
        plant.step(self.n_phys)
        self.t_us = t_us + self.step_us

    def run_s(self, seconds: float, until=None) -> bool:
        end_us = self.t_us + int(round(seconds * 1e6))
        while self.t_us < end_us:
            self.step()
            if until is not None and until():
                return True
        return False

    # ------------------------------------------------------------------ the GCS end
    def send(self, msg) -> None:
        self.gcs_link.send(msg)
        if self.on_gcs_send is not None:
            self.on_gcs_send(msg)

    def poll_gcs(self) -> list:
        got = self.gcs_link.recv_pending(10_000)
        t = self.now_s()
        self.received.extend((t, m) for m in got)
        return got

    def exchange(self, msg, want, max_s: float = 2.0):
        """Send ``msg`` and step until a reply ``want(m)`` arrives; returns it (None on timeout)."""
        self.send(msg)
        end_us = self.t_us + int(max_s * 1e6)
        while self.t_us < end_us:
            self.step()
            for m in self.poll_gcs():
                if want(m):
                    return m
        return None

    def command(self, command: int, *p: float):
        params = [*p, *([0.0] * (7 - len(p)))]
        gcs = self.gcs_link.mav
        return self.exchange(gcs.command_long_encode(1, 1, command, 0, *params),
                             lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)

    def upload_mission(self, items) -> int:
        """Mission protocol upload of ``items`` (MissionItem, item 0 = home); returns the ACK type."""
        gcs = self.gcs_link.mav
        want = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        m = self.exchange(gcs.mission_count_encode(1, 1, len(items), 0), lambda m: m.get_type() in want)
        while m is not None and m.get_type() != "MISSION_ACK":
            it = items[m.seq]
            scale = 1e7 if it.frame in (0, 3, 5, 6, 10, 11) else 1.0
            msg = gcs.mission_item_int_encode(1, 1, m.seq, it.frame, it.command, 0, it.autocontinue,
                                              it.param1, it.param2, it.param3, it.param4,
                                              int(round(it.x * scale)), int(round(it.y * scale)), it.z, 0)
            m = self.exchange(msg, lambda m: m.get_type() in want)
        if m is None:
            raise RuntimeError("mission upload: the vehicle stopped answering")
        return int(m.type)


# ---------------------------------------------------------------------------- the study flight
def _study_params(cfg: SimConfig) -> dict[str, float]:
    from firmware_py.lib.airframe import GEOMETRY_NAMES

    return {"CTL_TYPE": CTL_TYPE_BY_NAME[cfg.controller],
            "CTL_MASS_KG": cfg.controller_mass_kg or DESIGN_MASS_KG[cfg.controller],
            "ATT_RATE_HZ": cfg.inner_hz, "POS_RATE_HZ": cfg.outer_hz,
            "MOT_GEOMETRY": GEOMETRY_NAMES.index(cfg.geometry),
            # the thesis's flights start with the rotors at rest; and the default armed spin
            # (100 rad/s, 1.19 N) would lift the 0.1 kg vehicle (weight 0.98 N) off by itself
            "MOT_SPIN_ARM": 0.0,
            # the thesis's vehicle has no battery: the simulated one (2 A/N, 5 Ah) would empty in
            # ~2.5 min at 6 kg and send the vehicle home in the middle of the trajectory
            "FS_BATT_ENABLE": 0}


def _apply_vibration(sim: InProcessSitl, cfg: SimConfig) -> None:
    """Rotor vibration on the sensor model (``cfg.vibration_m_s2`` at full rotor speed)."""
    if cfg.vibration_m_s2 == 0.0:
        return
    from dataclasses import replace

    vib = profile(cfg.sensors, cfg.vibration_m_s2)  # validates (finite, >= 0, not ideal)
    sim.sensor_model.profile = replace(sim.sensor_model.profile, vibration=vib.vibration)


def latency_sensor_model(sensors: str, latency_ms: float, *, seed: int, rate_hz: int,
                         home=ADAMA_HOME) -> SensorModel:
    """The sensor model of profile ``sensors`` with its position-sensor latency (GPS and/or mocap)
    replaced by ``latency_ms``."""
    from dataclasses import replace

    prof = profile(sensors)
    if prof is None:
        raise ValueError("a sensor latency needs a sensor profile (mocap|gps|rtk), not ideal")
    if not (latency_ms >= 0.0 and math.isfinite(latency_ms)):
        raise ValueError(f"latency must be a finite number of ms >= 0, got {latency_ms!r}")
    lat_s = latency_ms * 1e-3
    prof = replace(prof, gps=replace(prof.gps, latency_s=lat_s) if prof.gps is not None else None,
                   mocap=replace(prof.mocap, latency_s=lat_s) if prof.mocap is not None else None)
    return SensorModel(prof, home, seed=seed, rate_hz=rate_hz)


def _study_sitl(cfg: SimConfig, traj: MinJerkTrajectory, extra_links=()) -> InProcessSitl:
    """Plant and firmware of a study flight: the vehicle at rest on the trajectory's first point."""
    if cfg.payload_step is not None and not 0.0 <= cfg.payload_step[0] <= traj.duration_s + cfg.settle_s:
        raise ValueError(f"payload step at {cfg.payload_step[0]} s: outside the flight (0 .. "
                         f"{traj.duration_s + cfg.settle_s:g} s after the reference starts)")
    tau = {"motor_tau_s": 0.0} if cfg.model == "thesis" else {}
    if cfg.inertia_kg_m2 is not None:
        ixx, iyy, izz = cfg.inertia_kg_m2
        tau.update(ixx_kg_m2=ixx, iyy_kg_m2=iyy, izz_kg_m2=izz)
    vp = VehicleParams.for_mass(cfg.mass_kg, geometry=cfg.geometry, inertia_rule=cfg.inertia_rule, **tau)
    start = traj.sample(traj.t0_s).pos_m
    plant = Plant(vp, model=cfg.model, physics_hz=cfg.physics_hz, wind_n=cfg.wind_n,
                  gust=cfg.gust, seed=cfg.seed, pos_ned_m=(start[0], start[1], -start[2]),
                  rotor_efficiency=cfg.rotor_efficiency)
    if cfg.inner_hz % cfg.outer_hz:
        raise ValueError("rates must be integer multiples: inner of outer")
    sim = InProcessSitl(plant, params={**_study_params(cfg), **dict(cfg.params)}, controller=cfg.controller,
                        rate_hz=cfg.inner_hz, gcs=False, sensors=cfg.sensors, seed=cfg.seed,
                        extra_links=extra_links, epoch_us=int(time.time() * 1e6) if extra_links else 0)
    if cfg.latency_ms is not None:
        sim.sensor_model = latency_sensor_model(cfg.sensors, cfg.latency_ms, seed=cfg.seed,
                                                rate_hz=cfg.inner_hz)
    _apply_vibration(sim, cfg)
    if cfg.white_input_noise:
        if cfg.sensors != "ideal":
            raise ValueError("white_input_noise is an experiment on the ideal profile")
        sim.sample_filter = WhiteInputNoise(seed=cfg.seed)
    return sim


def _tlog_streams(sim: InProcessSitl) -> None:
    """Without a ground station: the telemetry ``ground_station fly`` asks for (25 Hz) and the home
    position, straight into the vehicle's stream table (telemetry only, the flight is unchanged)."""
    from firmware_py.modules import telemetry as tm
    from ground_station.fly import PROJECT_STREAMS, REPORT_STREAMS

    v = sim.vehicle
    for msg_id in (*REPORT_STREAMS.values(), *PROJECT_STREAMS.values()):
        v.streams.set_interval_us(msg_id, 1e6 / 25.0)
    home = tm.build("HOME_POSITION", v, sim.now_s())
    if home is not None:
        v.send(home)


def run(cfg: SimConfig, out_dir: Path | None = None) -> SimResult:
    """One study flight through the firmware (see the module docstring); metrics in ``metrics``.
    A ``cfg.trajectory`` that names a mission file flies it (:func:`run_mission`). ``out_dir``:
    also ``flight.tlog``, the messages the vehicle sends (the flight is the same with or without)."""
    if is_mission(cfg.trajectory):
        return run_mission(cfg, out_dir)
    traj = flight_trajectory(cfg)
    writer = links = None
    if out_dir is not None:
        from ground_station.tlog import TlogWriter

        out_dir.mkdir(parents=True, exist_ok=True)
        writer = TlogWriter(out_dir / "flight.tlog")
        links = [TlogLink(writer, d.MAVLink(None, srcSystem=int(dict(cfg.params).get("SYSID_THISMAV", 1)),
                                            srcComponent=1), None, 0)]
    try:
        sim = _study_sitl(cfg, traj, links or ())
        sim.step()  # the vehicle exists and has a state
        if links:
            links[0].clock_us = sim.now_epoch_us
            _tlog_streams(sim)
        return _start_and_fly(sim, traj, cfg)
    finally:
        if writer is not None:
            writer.close()


def _start_and_fly(sim: InProcessSitl, traj: MinJerkTrajectory, cfg: SimConfig) -> SimResult:
    """Wait for the estimator (non-ideal sensors), arm, start the trajectory, fly and measure."""
    plant = sim.plant
    if cfg.sensors != "ideal":  # on the ground until the estimator is ready (as a pre-arm check)
        sim.run_s(cfg.ready_timeout_s, until=lambda: sim.stack.estimator.ready)
        if not sim.stack.estimator.ready:
            raise RuntimeError(f"study flight: estimator not ready after {cfg.ready_timeout_s} s")
        sim.run_s(1.0)  # let the attitude and bias estimates settle a little
    v = sim.vehicle
    ok, why = v.arm()
    if not ok:
        raise RuntimeError(f"study flight: arming refused: {why}")
    offset = (0.0, 0.0, 0.0)
    if cfg.sensors != "ideal":  # relative to where the vehicle believes it starts, as a mission from home
        e, t = sim.stack.state.pos_ned_m, plant.state().pos_ned_m
        offset = (e[0] - t[0], e[1] - t[1], e[2] - t[2])
    r, why = v.fly_trajectory(traj, offset)
    if r != d.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"study flight: trajectory refused: {why}")
    return _fly_and_measure(sim, traj, cfg)


class _Meter:
    """Tracking metrics accumulated step by step: the true position against a reference, attitude
    error against the controller's setpoint, control total variation, rotor peak and saturation."""

    def __init__(self) -> None:
        self.e_peak, self.e_sq = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        self.e3_peak, self.n_e, self.att_peak, self.omega_peak = 0.0, 0, 0.0, 0.0
        self.tv, self.u_prev, self.t_tv0, self.saturated = [0.0, 0.0, 0.0, 0.0], None, None, False
        self.n_sat = 0  # measured steps with a saturation flag set

    def track(self, t: float, ps, ref_now, fc) -> None:
        """One measured step: state ``ps`` (before the step) against ``ref_now`` (NED); ``fc``:
        the vehicle's control glue (its controller's setpoint, control signals, saturation)."""
        u = fc.control_signals
        p = ps.pos_ned_m
        e_peak, e_sq = self.e_peak, self.e_sq
        ex = abs(p[0] - ref_now[0])
        ey = abs(p[1] - ref_now[1])
        ez = abs(p[2] - ref_now[2])
        if ex > e_peak[0]:
            e_peak[0] = ex
        if ey > e_peak[1]:
            e_peak[1] = ey
        if ez > e_peak[2]:
            e_peak[2] = ez
        ex2, ey2, ez2 = ex * ex, ey * ey, ez * ez
        e_sq[0] += ex2
        e_sq[1] += ey2
        e_sq[2] += ez2
        e3 = math.sqrt(ex2 + ey2 + ez2)
        if e3 > self.e3_peak:
            self.e3_peak = e3
        self.n_e += 1
        sp = fc.controller.setpoint
        er = ps.euler_rad
        a_roll, a_pitch = abs(er[0] - sp.roll_rad), abs(er[1] - sp.pitch_rad)
        if a_roll > self.att_peak:
            self.att_peak = a_roll
        if a_pitch > self.att_peak:
            self.att_peak = a_pitch
        up = self.u_prev
        if up is not None:
            tv = self.tv
            tv[0] += abs(u[0] - up[0])
            tv[1] += abs(u[1] - up[1])
            tv[2] += abs(u[2] - up[2])
            tv[3] += abs(u[3] - up[3])
        else:
            self.t_tv0 = t
        self.u_prev = u
        if fc.sat_bits:
            self.saturated = True
            self.n_sat += 1

    def metrics(self, end_s: float, rate_hz: float, omega_max_rad_s: float) -> dict:
        """The error and control metrics (``end_s``: the flight's last simulated time)."""
        flight_s = (end_s - self.t_tv0) if self.t_tv0 is not None else float("nan")
        n = max(self.n_e, 1)
        e_peak, e_sq, tv = self.e_peak, self.e_sq, self.tv
        return {
            "peak_error_m": {"x": e_peak[0], "y": e_peak[1], "z": e_peak[2]},
            "peak_error_3d_m": self.e3_peak,
            "rms_error_m": {"x": math.sqrt(e_sq[0] / n), "y": math.sqrt(e_sq[1] / n),
                            "z": math.sqrt(e_sq[2] / n)},
            "peak_attitude_error_rad": self.att_peak,
            "peak_rotor_speed_rad_s": self.omega_peak,
            "rotor_speed_limit_rad_s": omega_max_rad_s,
            "saturated": self.saturated,
            "saturated_s": self.n_sat / rate_hz,
            "control_tv_per_s": {f"U{i + 1}": tv[i] / flight_s for i in range(4)},
        }


def _record(res: SimResult, t: float, ps, ref_now, v) -> None:
    """One sample of the recorded series (``record_hz``)."""
    res.t_s.append(t)
    res.pos_ned_m.append(ps.pos_ned_m)
    res.ref_ned_m.append(ref_now)
    res.euler_rad.append(ps.euler_rad)
    sp = v.controller.setpoint
    res.euler_ref_rad.append((sp.roll_rad, sp.pitch_rad, sp.yaw_rad))
    res.u.append(tuple(v.control_signals))
    res.omega_rad_s.append(tuple(ps.omega_rad_s))
    res.internals.append(v.controller.internals())


def _fly_and_measure(sim: InProcessSitl, traj: MinJerkTrajectory, cfg: SimConfig) -> SimResult:
    """Step the started study flight to the reference's end plus ``settle_s`` (or the spool-up
    guard), measuring against the trajectory at every lockstep step from its start."""
    v, plant, nav = sim.vehicle, sim.plant, sim.vehicle.nav
    res = SimResult(config=cfg)
    meter = _Meter()
    rec_every = max(1, int(round(cfg.inner_hz / cfg.record_hz)))
    t_guard = traj.duration_s + cfg.settle_s + cfg.max_spool_s
    t0_traj, k = traj.t0_s, 0
    t_true_liftoff = None
    mass_hat_liftoff = None
    step_pending = cfg.payload_step
    fc, position = v.fc, traj.position
    dur_s, settle_s = traj.duration_s, cfg.settle_s  # (a property: once, not every step)
    track = meter.track
    omega_peak = 0.0
    while True:
        ps = plant.state()
        t = ps.time_s
        ref_start = nav.follow_t0_s
        if step_pending is not None and ref_start is not None and t >= ref_start + step_pending[0]:
            plant.set_mass(step_pending[1])  # the payload drops (or is picked up) at once
            step_pending = None
        if t_true_liftoff is None and not ps.on_ground:
            t_true_liftoff = t
        if ref_start is None:
            sp_ = position(t0_traj)
        else:
            if mass_hat_liftoff is None:
                mass_hat_liftoff = v.controller.internals().get("mass_hat_kg")
            if t > ref_start + dur_s + settle_s:
                break
            sp_ = position(t0_traj + (t - ref_start))
        if t > t_guard:
            break
        ref_now = (sp_[0], sp_[1], -sp_[2])
        sim.step(ps)  # the firmware flies the step; the metrics are of the state it saw
        if ref_start is not None:
            track(t, ps, ref_now, fc)
        om = ps.omega_rad_s  # max(omega_peak, max(om)), unrolled
        w = om[0]
        if om[1] > w:
            w = om[1]
        if om[2] > w:
            w = om[2]
        if om[3] > w:
            w = om[3]
        if w > omega_peak:
            omega_peak = w
        if k % rec_every == 0:
            _record(res, t, ps, ref_now, v)
        k += 1
    meter.omega_peak = omega_peak
    ref_start = nav.follow_t0_s
    res.ref_start_s = ref_start if ref_start is not None else float("nan")
    res.ref_end_s = res.ref_start_s + traj.duration_s
    res.metrics = {
        **meter.metrics(plant.time_s, cfg.inner_hz, plant.params.omega_max_rad_s),
        "lifted_off": ref_start is not None,
        "ref_start_s": res.ref_start_s,
        # when the plant really left the ground (None: never), and the mass the controller learnt
        # when it declared lift-off (a declaration well before the true lift-off is a false one)
        "true_liftoff_s": t_true_liftoff,
        "mass_hat_at_liftoff_kg": mass_hat_liftoff,
        "mass_hat_end_kg": v.controller.internals().get("mass_hat_kg"),
        "sim_time_s": plant.time_s,
    }
    return res


# ---------------------------------------------------------------------------- a mission file
TRAJECTORIES = ("thesis", "aggressive", "square")
ROOT = Path(__file__).resolve().parents[1]
MISSION_MAX_FLIGHT_S = 1800.0  # a mission flight not landed and disarmed by then is not completed


def is_mission(trajectory: str) -> bool:
    """A ``trajectory`` that is not one of :data:`TRAJECTORIES` names a mission file."""
    return trajectory not in TRAJECTORIES


def resolve_mission(name: str) -> Path:
    """The mission file ``name``: as given, else relative to the project root (so the bundled
    ``ground_station/missions/*`` resolve on every worker); a one-line ValueError otherwise."""
    p = Path(name)
    if not p.is_file() and not p.is_absolute() and (ROOT / p).is_file():
        p = ROOT / p
    if not p.is_file():
        raise ValueError(f"{name}: no such mission file (trajectory: {'|'.join(TRAJECTORIES)} or a "
                         "mission file)")
    return p


def read_mission(path: Path) -> list:
    """The items of a QGC WPL 110 or .plan mission file (item 0 = home)."""
    from ground_station import missionfile

    return (missionfile.read_plan(path)[0] if str(path).endswith(".plan") else missionfile.read_wpl(path))


class _NullWriter:
    """A tlog writer that keeps nothing (a mission flight without ``out_dir`` sends the same messages)."""

    def write(self, packet: bytes, t_us: int | None = None) -> None:
        pass

    def close(self) -> None:
        pass


def _mission_sitl(cfg: SimConfig, writer, home) -> InProcessSitl:
    """Plant and firmware of a mission flight: the vehicle on the ground at home, the firmware's
    parameter defaults but for the case's controller, rates, geometry and overrides."""
    from firmware_py.lib.airframe import GEOMETRY_NAMES

    if cfg.segment_s is not None or cfg.white_input_noise or cfg.takeoff_m is not None:
        raise ValueError("segment_s, takeoff_m and white_input_noise apply to trajectory flights, not to a "
                         "mission (a mission's takeoff is its NAV_TAKEOFF item)")
    if cfg.inner_hz % cfg.outer_hz:
        raise ValueError("rates must be integer multiples: inner of outer")
    over = {"motor_tau_s": 0.0} if cfg.model == "thesis" else {}
    if cfg.inertia_kg_m2 is not None:
        over.update(zip(("ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2"), cfg.inertia_kg_m2))
    vp = VehicleParams.for_mass(cfg.mass_kg, geometry=cfg.geometry, inertia_rule=cfg.inertia_rule, **over)
    plant = Plant(vp, model=cfg.model, physics_hz=cfg.physics_hz, wind_n=tuple(cfg.wind_n), gust=cfg.gust,
                  seed=cfg.seed, rotor_efficiency=tuple(cfg.rotor_efficiency))
    prm = {"CTL_TYPE": CTL_TYPE_BY_NAME[cfg.controller],
           "CTL_MASS_KG": cfg.controller_mass_kg or DESIGN_MASS_KG[cfg.controller],
           "ATT_RATE_HZ": cfg.inner_hz, "POS_RATE_HZ": cfg.outer_hz,
           "MOT_GEOMETRY": GEOMETRY_NAMES.index(cfg.geometry), **dict(cfg.params)}
    sysid = int(prm.get("SYSID_THISMAV", 1))
    tl = TlogLink(writer, d.MAVLink(None, srcSystem=sysid, srcComponent=1), None, 0)
    sim = InProcessSitl(plant, params=prm, home=home, controller=cfg.controller, rate_hz=cfg.inner_hz,
                        extra_links=[tl], epoch_us=int(time.time() * 1e6), sensors=cfg.sensors,
                        seed=cfg.seed)
    tl.clock_us = sim.now_epoch_us
    if cfg.latency_ms is not None:
        sim.sensor_model = latency_sensor_model(cfg.sensors, cfg.latency_ms, seed=cfg.seed,
                                                rate_hz=cfg.inner_hz, home=home)
    _apply_vibration(sim, cfg)
    sim.on_gcs_send = lambda m: writer.write(m.get_msgbuf(), t_us=sim.now_epoch_us())
    return sim


def _mission_start(sim: InProcessSitl, items, path: Path, sensors: str, arm_wait_s: float = 0.5) -> float:
    """As a ground station would: telemetry streams, home, mission upload, arm, AUTO; returns the
    simulated time of the switch to AUTO."""
    from ground_station.fly import PROJECT_STREAMS, REPORT_STREAMS

    sim.run_s(0.1)
    if sensors != "ideal":
        sim.run_s(5.0, until=lambda: sim.stack.estimator.ready)
    for msg_id in (*REPORT_STREAMS.values(), *PROJECT_STREAMS.values()):  # as `fly` asks
        sim.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / 25.0)
    sim.command(d.MAV_CMD_REQUEST_MESSAGE, d.MAVLINK_MSG_ID_HOME_POSITION)
    ack = sim.upload_mission(items)
    if ack != d.MAV_MISSION_ACCEPTED:
        raise RuntimeError(f"{path}: mission refused by the vehicle (MISSION_ACK type {ack})")
    a = sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    if a is None or a.result != d.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"arming refused: {sim.vehicle.events[-3:]}")
    sim.run_s(arm_wait_s)
    a = sim.command(d.MAV_CMD_DO_SET_MODE, 1.0, 3.0)  # AUTO
    if a is None or a.result != d.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"AUTO refused: {sim.vehicle.events[-3:]}")
    return sim.now_s()


def _mission_fly(sim: InProcessSitl, cfg: SimConfig, t_auto_s: float, csv, max_flight_s: float,
                 truth=None) -> SimResult:
    """Fly in AUTO until disarmed (or ``max_flight_s``), measuring the true position against the
    reference the navigator gave the position controller; ``csv``: the plant log (or None);
    ``truth``: f(plant state) called every SIM_STATE period (the tlog's SIM_STATE), or None."""
    from sitl.plant_proc import SIM_STATE_PERIOD_US

    v, plant = sim.vehicle, sim.plant
    res, meter = SimResult(config=cfg), _Meter()
    rec_every = max(1, int(round(cfg.inner_hz / cfg.record_hz)))
    cmd, k = sim._cmd, 0
    end_us = sim.t_us + int(max_flight_s * 1e6)
    step_pending = cfg.payload_step
    t_true_liftoff = t_liftoff = mass_hat_liftoff = None
    truth_period = -1
    while v.armed and sim.t_us < end_us:
        if step_pending is not None and sim.now_s() >= t_auto_s + step_pending[0]:
            plant.set_mass(step_pending[1])
            step_pending = None
        st = plant.state()
        t, t_us = st.time_s, sim.t_us
        if t_true_liftoff is None and not st.on_ground:
            t_true_liftoff = t
        # measured: the firmware flying (its lift-off declared), not the plant back on the ground
        measured = v.airborne and not (st.on_ground and t_true_liftoff is not None)
        if t_liftoff is None and v.airborne:
            t_liftoff, mass_hat_liftoff = t, v.controller.internals().get("mass_hat_kg")
        sim.step(st)
        ref_now = v.fc.reference.pos_ned_m
        if measured:
            meter.track(t, st, ref_now, v)
        meter.omega_peak = max(meter.omega_peak, max(st.omega_rad_s))
        if k % rec_every == 0:
            _record(res, t, st, ref_now, v)
        k += 1
        if csv is not None:
            vals = (*st.pos_ned_m, *st.vel_ned_m_s, *st.quat_wxyz, *st.omega_rad_s, *cmd)
            csv.write(f"{t_us}," + ",".join(f"{x:.17g}" for x in vals) + "\n")
        if truth is not None and t_us // SIM_STATE_PERIOD_US != truth_period:  # for tools: estimate vs truth
            truth_period = t_us // SIM_STATE_PERIOD_US
            truth(st)
        if t_us % 20_000 == 0:
            sim.poll_gcs()
    res.ref_start_s = t_liftoff if t_liftoff is not None else float("nan")
    res.ref_end_s = plant.time_s
    res.metrics = {**meter.metrics(plant.time_s, cfg.inner_hz, plant.params.omega_max_rad_s),
                   "lifted_off": t_liftoff is not None, "ref_start_s": res.ref_start_s, "auto_s": t_auto_s,
                   "true_liftoff_s": t_true_liftoff, "mass_hat_at_liftoff_kg": mass_hat_liftoff,
                   "mass_hat_end_kg": v.controller.internals().get("mass_hat_kg"),
                   "sim_time_s": plant.time_s, "disarmed": not v.armed}
    return res


def _sim_state_writer(sim: InProcessSitl, writer, home):
    """f(plant state) writing the truth as SIM_STATE (the plant's ids) into the tlog, as the SITL
    plant sends it with ``--sim-state``; the firmware never receives it."""
    from firmware_py.lib.geo import LocalFrame
    from sitl.plant_proc import SIM_COMPID, SIM_SYSID, sim_state_bytes, truth_time_bytes

    mav = d.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
    frame = LocalFrame(*(home or ADAMA_HOME))

    def write(st) -> None:  # SYSTEM_TIME stamps the truth with its own (lockstep) time
        writer.write(truth_time_bytes(mav, round(st.time_s * 1e6)), t_us=sim.now_epoch_us())
        writer.write(sim_state_bytes(mav, st, frame, sim.g_m_s2), t_us=sim.now_epoch_us())
    return write


def run_mission(cfg: SimConfig, out_dir: Path | None = None, *, home=ADAMA_HOME,
                max_flight_s: float = MISSION_MAX_FLIGHT_S) -> SimResult:
    """Fly the mission file ``cfg.trajectory`` in-process (see the module docstring) with the
    case's plant and firmware settings; ``cfg.payload_step``'s time counts from the switch to AUTO.
    ``out_dir``: also ``flight.tlog`` (the messages SITL would send, and the GCS's) and
    ``plant.csv`` (the plant log format of ``sitl.plant_proc --log``). Metrics as :func:`run`'s,
    over the steps of AUTO to the disarm where the vehicle flies (its lift-off declared, not
    back on the ground), plus ``completed`` (landed and disarmed, the last item reached)."""
    from ground_station.tlog import TlogWriter

    path = resolve_mission(cfg.trajectory)
    items = read_mission(path)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    writer = TlogWriter(out_dir / "flight.tlog") if out_dir is not None else _NullWriter()
    csv = open(out_dir / "plant.csv", "w", buffering=1 << 16) if out_dir is not None else None  # noqa: SIM115
    try:
        sim = _mission_sitl(cfg, writer, home)
        t_auto_s = _mission_start(sim, items, path, cfg.sensors)
        res = _mission_fly(sim, cfg, t_auto_s, csv, max_flight_s,
                           truth=_sim_state_writer(sim, writer, home) if out_dir is not None else None)
        sim.run_s(0.5)  # the landing's last telemetry
        sim.poll_gcs()
    finally:
        if csv is not None:
            csv.close()
        writer.close()
    reached = sorted({m.seq for _, m in sim.received if m.get_type() == "MISSION_ITEM_REACHED"})
    res.metrics.update(mission_items=len(items), items_reached=reached,
                       completed=res.metrics["disarmed"] and (len(items) - 1) in reached)
    return res


def build_arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sitl.sim", description=__doc__.split("\n")[0],
        epilog="A study flight (--trajectory, the default) or a mission file (--mission) prints its "
               "campaign row (docs/campaigns.md); --case DIR ID re-flies a campaign's flight.")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--trajectory", choices=("thesis", "aggressive", "square"), default=None,
                     help="study flight on this reference (default thesis)")
    src.add_argument("--mission", type=Path, help="mission file (QGC WPL 110 or .plan): the same row")
    src.add_argument("--case", nargs=2, metavar=("DIR", "ID"),
                     help="re-fly flight ID of campaign DIR (only --out and --json apply)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output directory: row.json, flight.csv, flight.png, flight.tlog (and a "
                         "mission's plant.csv)")
    ap.add_argument("--segment-s", type=float, default=None,
                    help="trajectory: segment duration [s] (not with --mission)")
    ap.add_argument("--model", choices=("rigid", "thesis"), default="rigid",
                    help="plant model (thesis: eq. 3.50 as written, instant rotors)")
    ap.add_argument("--rates", type=int, nargs=3, default=(1200, 400, 100),
                    metavar=("PHYSICS_HZ", "ATT_HZ", "POS_HZ"), help="loop rates")
    ap.add_argument("--mass", type=float, default=0.5, help="vehicle mass [kg] (default 0.5)")
    inr = ap.add_mutually_exclusive_group()
    inr.add_argument("--inertia-rule", default="linear", choices=("linear", "fixed"),
                     help="plant inertia vs mass: linear (the controller's rule) or fixed (Table 5.1)")
    inr.add_argument("--inertia", type=float, nargs=3, metavar=("IXX", "IYY", "IZZ"),
                     help="explicit plant inertia [kg m^2]")
    ap.add_argument("--wind", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("N", "E", "D"),
                    help="constant wind force NED [N]")
    ap.add_argument("--gust", type=float, nargs="*", metavar="X", default=None,
                    help="Gauss-Markov gusts: SIGMA_N TAU_S (sigma on every axis) or SN SE SD TAU_S; "
                         "bare --gust: the default gust (0.05/0.05/0.02 N, 2 s)")
    ap.add_argument("--payload-step", type=float, nargs=2, metavar=("T_S", "KG"),
                    help="the mass becomes KG at T_S after the reference starts (mission: after AUTO)")
    ap.add_argument("--rotor-efficiency", type=float, nargs=4, metavar=("E1", "E2", "E3", "E4"),
                    help="thrust and torque factor per rotor (1 = nominal)")
    ap.add_argument("--sensors", choices=("ideal", "mocap", "gps", "rtk"), default="ideal",
                    help="sensor profile (docs/sensors.md); default ideal (the truth)")
    ap.add_argument("--latency-ms", type=float, default=None,
                    help="position-sensor (GPS/mocap) latency over the profile's [ms]")
    ap.add_argument("--vibration", type=float, default=0.0, metavar="M_S2",
                    help="rotor vibration on the IMUs: amplitude at full rotor speed [m/s^2], scaling "
                         "with (rotor speed / 1000 rad/s)^2 (docs/sensors.md); default 0")
    ap.add_argument("--takeoff-m", type=float, default=None,
                    help="trajectory: climb this much [m] first and fly it raised by it (default: "
                         "0.5 with --sensors gps, else 0)")
    ap.add_argument("--controller", default=None, choices=sorted(CTL_TYPE_BY_NAME))
    ap.add_argument("--controller-mass", type=float, default=None,
                    help="the controller's mass [kg] (default its design value)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="firmware parameter override (repeatable)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print the summary / row as one JSON line (the last)")
    return ap


def _case_from_args(a, params: dict[str, float]) -> dict:
    """The campaign case (``sitl.campaign.CASE_DEFAULTS`` keys) of the study-flight flags."""
    case = {"controller": a.controller or "asmc", "trajectory": a.trajectory or "thesis",
            "segment_s": a.segment_s, "model": a.model, "rates_hz": list(a.rates), "mass_kg": a.mass,
            "inertia_rule": a.inertia_rule, "inertia_kg_m2": a.inertia, "wind_n": list(a.wind),
            "sensors": a.sensors, "vibration_m_s2": a.vibration or None,  # None: the id of a case without
            "latency_ms": a.latency_ms, "controller_mass_kg": a.controller_mass, "params": params,
            "seed": a.seed, "takeoff_m": a.takeoff_m}
    if a.gust is not None:
        g = _gust_params(a.gust)
        case.update(gust_sigma_n=list(g.sigma_n), gust_tau_s=g.tau_s)
    if a.payload_step:
        case.update(payload_step_s=a.payload_step[0], payload_kg=a.payload_step[1])
    if a.rotor_efficiency:
        case["rotor_efficiency"] = list(a.rotor_efficiency)
    return case


def _gust_params(vals: list[float]) -> GustParams:
    if not vals:
        return GustParams()
    if len(vals) == 2:
        return GustParams(sigma_n=(vals[0],) * 3, tau_s=vals[1])
    if len(vals) == 4:
        return GustParams(sigma_n=tuple(vals[:3]), tau_s=vals[3])
    raise ValueError(f"--gust takes SIGMA_N TAU_S or SN SE SD TAU_S, got {len(vals)} numbers")


def _check_numbers(a) -> str | None:
    """A one-line complaint about the numeric flags, or None."""
    fin = lambda xs: all(math.isfinite(x) for x in xs)  # noqa: E731
    if not (a.mass > 0 and math.isfinite(a.mass)) or not fin(a.wind):
        return "--mass must be a positive number and --wind finite"
    if a.inertia is not None and not all(x > 0 and math.isfinite(x) for x in a.inertia):
        return "--inertia needs three positive numbers [kg m^2]"
    if a.gust is not None and (not fin(a.gust) or any(x < 0 for x in a.gust) or (a.gust and a.gust[-1] <= 0)):
        return "--gust needs sigma >= 0 [N] and TAU_S > 0"
    if a.payload_step and not (fin(a.payload_step) and a.payload_step[0] >= 0 and a.payload_step[1] > 0):
        return "--payload-step needs T_S >= 0 and a positive mass KG"
    if a.rotor_efficiency and not all(0 < e <= 1.5 and math.isfinite(e) for e in a.rotor_efficiency):
        return "--rotor-efficiency needs four numbers in (0, 1.5]"
    if a.segment_s is not None and not (a.segment_s > 0 and math.isfinite(a.segment_s)):
        return "--segment-s must be a positive number of seconds"
    if a.latency_ms is not None and not (a.latency_ms >= 0 and math.isfinite(a.latency_ms)):
        return "--latency-ms must be >= 0"
    if a.takeoff_m is not None and not (a.takeoff_m >= 0 and math.isfinite(a.takeoff_m)):
        return "--takeoff-m must be a height >= 0 [m]"
    if a.latency_ms is not None and a.sensors == "ideal":
        return "--latency-ms needs a sensor profile (--sensors mocap|gps|rtk)"
    if not (a.vibration >= 0 and math.isfinite(a.vibration)):
        return "--vibration must be an amplitude >= 0 [m/s^2]"
    if a.vibration > 0 and a.sensors == "ideal":
        return "--vibration needs a sensor profile (--sensors mocap|gps|rtk)"
    return None


def write_flight_outputs(res: SimResult, row: dict, out_dir: Path) -> None:
    """A study flight's outputs: ``row.json`` (the campaign row), ``flight.csv`` (the recorded
    series, 50 Hz) and ``flight.png`` (position vs reference and error per axis)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "row.json").write_text(json.dumps(row, indent=1))
    with open(out_dir / "flight.csv", "w") as f:
        f.write("t_s,n_m,e_m,d_m,ref_n_m,ref_e_m,ref_d_m,roll_rad,pitch_rad,yaw_rad,"
                "U1,U2,U3,U4,w1_rad_s,w2_rad_s,w3_rad_s,w4_rad_s\n")
        for t, p, r, e, u, w in zip(res.t_s, res.pos_ned_m, res.ref_ned_m, res.euler_rad, res.u,
                                    res.omega_rad_s):
            f.write(",".join(f"{x:.9g}" for x in (t, *p, *r, *e, *u, *w)) + "\n")
    if res.t_s:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for i, lab in enumerate(("north", "east", "down")):
            ax[0].plot(res.t_s, [p[i] for p in res.pos_ned_m], label=f"{lab}")
            ax[0].plot(res.t_s, [r[i] for r in res.ref_ned_m], "k--", lw=0.8)
            ax[1].plot(res.t_s, [p[i] - r[i] for p, r in zip(res.pos_ned_m, res.ref_ned_m)], label=lab)
        ax[0].set_ylabel("position NED [m]")
        ax[0].set_title(f"flight {row['id']} (dashed: reference)")
        ax[0].legend(loc="best", fontsize=8)
        ax[1].set_ylabel("error [m]")
        ax[1].set_xlabel("simulated time [s]")
        ax[1].legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(out_dir / "flight.png", dpi=100)
        plt.close(fig)


def _study_flight(case: dict, a) -> int:
    from sitl.campaign import fly_case

    row, res = fly_case(case, keep_result=True, out_dir=a.out)
    if row["status"] == "error":
        print(f"sim: {row['error']}", file=sys.stderr)
        return 1
    if a.out is not None:
        write_flight_outputs(res, row, a.out)
    if a.json:
        print(json.dumps(row))
    else:
        pk = row["peak_error_m"]
        items = (f"; mission items reached {row['items_reached']} of {row['mission_items']}"
                 if "items_reached" in row else "")
        print(f"sim: {'completed' if row['completed'] else 'NOT completed'}"
              f"{', DIVERGED' if row['diverged'] else ''}: peak error x/y/z/3d {pk['x']:.4g}/{pk['y']:.4g}/"
              f"{pk['z']:.4g}/{pk['3d']:.4g} m, rms 3d {row['rms_error_m']['3d']:.4g} m, saturated "
              f"{'yes' if row['saturated'] else 'no'}; {row['sim_s']:.1f} s simulated in "
              f"{row['wall_s']:.1f} s{items}"
              + (f"; outputs in {a.out}" if a.out is not None else ""))
    return 0 if row["completed"] and not row["diverged"] else 1


def parse_param_assignment(kv: str) -> dict[str, float]:
    """``NAME=VALUE`` (a finite number) -> {NAME: value}; a one-line ValueError otherwise."""
    name, sep, val = kv.partition("=")
    try:
        value = float(val)
    except ValueError:
        sep = ""
    if not sep or not name.strip() or not math.isfinite(value):
        raise ValueError(f"{kv!r}: expected NAME=VALUE with a finite number")
    return {name.strip().upper(): value}


def _flag_given(ap: argparse.ArgumentParser, a, allowed: set[str]) -> str | None:
    """The first flag given on the command line (not at its default) whose dest is not in ``allowed``."""
    for act in ap._actions:
        if act.option_strings and act.dest not in allowed | {"help"} and getattr(a, act.dest) != act.default:
            return act.option_strings[0]
    return None


def _refusal(ap: argparse.ArgumentParser, a) -> str | None:
    """A one-line complaint about flags that do not apply to the flight asked for, or None."""
    if a.case is not None:
        flag = _flag_given(ap, a, {"case", "out", "json"})
        if flag:
            return (f"{flag} does not apply with --case (the flight's parameters are the campaign's; "
                    "only --out and --json)")
    if a.mission is not None:
        if a.segment_s is not None:
            return "--segment-s applies to a trajectory, not to --mission"
        if a.takeoff_m is not None:
            return "--takeoff-m applies to a trajectory, not to --mission (its takeoff is its item)"
        try:
            resolve_mission(str(a.mission))
        except ValueError:
            return f"{a.mission}: no such mission file"
    return None


def _case_of_campaign(dir_: str, flight_id: str) -> dict | str:
    """The case of flight ``flight_id`` of campaign ``dir_`` (or a one-line complaint)."""
    from sitl.campaign.executor import read_rows

    rows = {r["id"]: r for r in read_rows(Path(dir_) / "results.jsonl")}
    if flight_id not in rows:
        return f"no flight {flight_id!r} in {dir_}/results.jsonl"
    row = rows[flight_id]
    return {**row["case"], **({"group": row["group"]} if row.get("group") else {})}


def main(argv: list[str] | None = None) -> int:
    ap = build_arg_parser()
    a = ap.parse_args(argv)
    params: dict[str, float] = {}
    for kv in a.param:
        try:
            params.update(parse_param_assignment(kv))
        except ValueError as e:
            print(f"sim: --param {e}", file=sys.stderr)
            return 2
    bad = _check_numbers(a) or _refusal(ap, a)
    if bad is None and a.gust is not None and len(a.gust) not in (0, 2, 4):
        bad = "--gust takes SIGMA_N TAU_S or SN SE SD TAU_S"
    if bad is None and a.case is not None:
        case = _case_of_campaign(*a.case)
        bad = case if isinstance(case, str) else None
    if bad:
        print(f"sim: {bad}", file=sys.stderr)
        return 2
    if a.case is not None:
        return _study_flight(case, a)
    if a.mission is not None:
        a.trajectory = str(a.mission)
    return _study_flight(_case_from_args(a, params), a)


if __name__ == "__main__":
    raise SystemExit(main())
