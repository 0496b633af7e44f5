"""Vehicle behaviour, flown through the one pipeline: ``sitl.sim.InProcessSitl`` (the firmware's
FlightStack with its task table, in-memory HAL, the plant in lockstep), GCS over real framing.

Every message between the test's ground station and the vehicle is packed to MAVLink 2 bytes and
parsed back (``firmware_py.hal.MemoryLink``); the vehicle serves its links every 8 lockstep steps
as in SITL. Simulated time comes from the plant (400 Hz control, 1200 Hz physics); the "wall
clock" handed to the firmware is a test clock equal to simulated time unless a test moves it, so
timers are deterministic.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from firmware_py.modules.mission_protocol import MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
from mavlink_defs import dialect as d
from sitl.plant import Plant, VehicleParams
from sitl.sim import InProcessSitl

HOME = (8.5400, 39.2700, 1600.0)  # Adama, Ethiopia (approximately)
M_PER_DEG_LAT = 110_600.0  # rough, for building test waypoints only


class Sim:
    """InProcessSitl + a test ground station; ``run_s`` advances simulated time."""

    def __init__(self, tmp: Path, *, home=HOME, params: dict | None = None) -> None:
        self.wall_offset_s = 0.0
        self.sitl = InProcessSitl(Plant(VehicleParams.for_mass(0.5), physics_hz=1200.0), params=params,
                                  home=home, state_dir=tmp, wall_clock=lambda: self.wall)
        self.vehicle = None
        self.gcs = self.sitl.gcs_link.mav
        self.received = self.sitl.received
        self.max_alt_m = 0.0
        self.step()  # the vehicle exists from the first step (home given)

    @property
    def t(self) -> float:
        return self.sitl.now_s()

    @property
    def wall(self) -> float:
        return self.sitl.now_s() + self.wall_offset_s

    def send(self, msg) -> None:
        """GCS -> vehicle through real framing (read by the vehicle at its next GCS service)."""
        self.sitl.send(msg)

    def _drain(self) -> None:
        self.sitl.poll_gcs()

    def step(self) -> None:
        self.sitl.step()  # its GCS end sends a HEARTBEAT every second (sitl.gcs_heartbeats)
        self.vehicle = self.sitl.vehicle
        self.max_alt_m = max(self.max_alt_m, -self.sitl.plant.state().pos_ned_m[2])
        self._drain()

    def run_s(self, seconds: float, until=None) -> bool:
        end = self.t + seconds
        while self.t < end:
            self.step()
            if until is not None and until():
                return True
        return False

    # ------------------------------------------------------------------ GCS helpers
    def of_type(self, name: str, since_s: float = -1.0) -> list:
        return [m for t, m in self.received if m.get_type() == name and t >= since_s]

    def command(self, cmd: int, *p: float, use_int: bool = False):
        """Send a command, step until its COMMAND_ACK, return it (exactly one must come)."""
        n0 = len(self.received)
        params = list(p) + [0.0] * (7 - len(p))
        if use_int:
            self.send(self.gcs.command_int_encode(1, 1, 0, cmd, 0, 0, *params[:4], int(params[4]),
                                                  int(params[5]), params[6]))
        else:
            self.send(self.gcs.command_long_encode(1, 1, cmd, 0, *params))
        self.run_s(0.1, until=lambda: any(m.get_type() == "COMMAND_ACK" and m.command == cmd
                                          for _, m in self.received[n0:]))
        self.run_s(0.05)  # a second ACK would have arrived by now
        acks = [m for _, m in self.received[n0:] if m.get_type() == "COMMAND_ACK" and m.command == cmd]
        assert len(acks) == 1, f"expected one COMMAND_ACK for {cmd}, got {len(acks)}"
        a = acks[0]
        assert (a.target_system, a.target_component) == (self.gcs.srcSystem, self.gcs.srcComponent)
        return a

    def texts(self, since_s: float = -1.0) -> list[str]:
        return [m.text for m in self.of_type("STATUSTEXT", since_s)]

    def upload(self, items: list[tuple]) -> int:
        """Upload (frame, command, p1, p2, p3, p4, x, y, z) items; returns the MISSION_ACK type."""
        n0 = len(self.received)
        self.send(self.gcs.mission_count_encode(1, 1, len(items), 0))
        for _ in range(3 * len(items) + 5):
            self.run_s(0.1, until=lambda n0=n0: len(self.received) > n0)
            new = [m for _, m in self.received[n0:]]
            n0 = len(self.received)
            for m in new:
                if m.get_type() == "MISSION_ACK":
                    return m.type
                if m.get_type() == "MISSION_REQUEST_INT":
                    f, c, p1, p2, p3, p4, x, y, z = items[m.seq]
                    self.send(self.gcs.mission_item_int_encode(1, 1, m.seq, f, c, 0, 1, p1, p2, p3, p4,
                                                               x, y, z, 0))
        raise AssertionError("mission upload did not finish")


def gpoint(north_m: float, east_m: float) -> tuple[int, int]:
    lat = HOME[0] + north_m / M_PER_DEG_LAT
    lon = HOME[1] + east_m / (M_PER_DEG_LAT * math.cos(math.radians(HOME[0])))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


FAST = {"MIS_SPEED_M_S": 5.0, "MIS_ACC_M_S2": 2.5, "LAND_SPEED": 1.0, "MIS_VZ_M_S": 2.0}


@pytest.fixture
def sim(tmp_path: Path) -> Sim:
    s = Sim(tmp_path, params=FAST)
    s.run_s(0.5)
    return s


def _mission_items(alt_m: float = 5.0) -> list[tuple]:
    rel = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    home_lat, home_lon = gpoint(0.0, 0.0)
    legs = [(20.0, 0.0, 1.0), (20.0, 20.0, 1.5), (0.0, 20.0, 1.0)]
    items = [(MAV_FRAME_GLOBAL, 16, 0, 0, 0, 0, home_lat, home_lon, HOME[2]),  # ArduPilot home item 0
             (rel, 22, 0, 0, 0, 0, 0, 0, alt_m)]
    for n, e, radius in legs:
        lat, lon = gpoint(n, e)
        items.append((rel, 16, 0.5, radius, 0, 0, lat, lon, alt_m))
    items.append((rel, 21, 0, 0, 0, 0, 0, 0, 0.0))
    return items


def test_arm_refused_without_home_and_when_tilted(tmp_path: Path) -> None:
    s = Sim(tmp_path, home=None)
    s.run_s(0.2)
    a = s.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert a.result == d.MAV_RESULT_FAILED and not s.vehicle.motors_armed
    assert any("PreArm: no home position" in t for t in s.texts())
    sys_status = s.of_type("SYS_STATUS")[-1]
    assert not sys_status.onboard_control_sensors_health & d.MAV_SYS_STATUS_PREARM_CHECK
    # home given by the GCS, then a bad state: a tilted vehicle
    a = s.command(d.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, HOME[0], HOME[1], HOME[2])
    assert a.result == d.MAV_RESULT_ACCEPTED
    # a sensor that reads 0.5 rad of roll (fault injected at the HAL, the plant stays level)
    c, sn = math.cos(0.25), math.sin(0.25)
    s.sitl.sample_filter = lambda smp: smp._replace(quat_wxyz=(c, sn, 0.0, 0.0))
    t0 = s.t
    assert s.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == d.MAV_RESULT_FAILED
    assert any("PreArm: not level" in t for t in s.texts(t0))
    s.sitl.sample_filter = None
    s.run_s(1.2)  # real level state again
    assert s.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == d.MAV_RESULT_ACCEPTED
    assert s.vehicle.motors_armed
    s.run_s(1.05)
    hb = s.of_type("HEARTBEAT")[-1]
    assert hb.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED and hb.autopilot == d.MAV_AUTOPILOT_ARDUPILOTMEGA


def test_arm_refused_on_a_low_battery_with_the_reason(sim: Sim) -> None:
    """A battery at or below BATT_LOW_PCT (as after a battery-failsafe landing, issue 9's soak)
    refuses arming with "PreArm: battery low", whatever the mode; with FS_BATT_ENABLE 0 it arms."""
    v = sim.vehicle
    v.battery.used_mah = 0.92 * v.params.get("BATT_CAPACITY")  # 8 % left, below the 20 % default
    t0 = sim.t
    a = sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert a.result == d.MAV_RESULT_FAILED and not v.motors_armed
    assert "PreArm: battery low (8 %)" in sim.texts(t0)
    sim.run_s(0.6)
    status = sim.of_type("SYS_STATUS", t0)[-1]
    assert status.battery_remaining == 8
    assert not status.onboard_control_sensors_health & d.MAV_SYS_STATUS_PREARM_CHECK
    sim.send(sim.gcs.param_set_encode(1, 1, b"FS_BATT_ENABLE", 0.0, d.MAV_PARAM_TYPE_INT32))
    sim.run_s(0.1)
    assert sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == d.MAV_RESULT_ACCEPTED


def test_mission_flown_to_completion(sim: Sim) -> None:
    items = _mission_items()
    assert sim.upload(items) == d.MAV_MISSION_ACCEPTED
    assert sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == d.MAV_RESULT_ACCEPTED
    # MAVProxy style: mode AUTO while armed starts the mission
    assert sim.command(d.MAV_CMD_DO_SET_MODE, 1, 3).result == d.MAV_RESULT_ACCEPTED
    v = sim.vehicle
    # track distance to each waypoint at the moment it is reported reached
    reached_at: dict[int, float] = {}
    n_seen = 0

    def check() -> bool:
        nonlocal n_seen
        for _, m in sim.received[n_seen:]:
            if m.get_type() == "MISSION_ITEM_REACHED":
                st = v.state
                tgt = v.frame.to_ned(*_target_of(items[m.seq]))
                reached_at[m.seq] = math.dist(st.pos_ned_m, tgt) if items[m.seq][1] == 16 else 0.0
        n_seen = len(sim.received)
        return not v.motors_armed

    assert sim.run_s(90.0, until=check), "mission did not end with a disarm"
    sim.run_s(0.1)  # the landing's messages leave at the next GCS service (every 8 steps)
    check()
    assert sorted(reached_at) == [1, 2, 3, 4, 5]
    for seq in (2, 3, 4):
        assert reached_at[seq] <= items[seq][3], f"waypoint {seq} reached {reached_at[seq]:.2f} m away"
    st = v.state
    assert abs(st.pos_ned_m[2]) < 0.05 and math.hypot(st.pos_ned_m[0], st.pos_ned_m[1] - 20.0) < 1.0
    assert 4.5 < sim.max_alt_m < 5.6
    ext = sim.of_type("EXTENDED_SYS_STATE")[-1]
    assert ext.landed_state == d.MAV_LANDED_STATE_ON_GROUND
    cur = sim.of_type("MISSION_CURRENT")
    assert [m.seq for m in cur if m.seq >= 1][:1] == [1] and cur[-1].seq == 5
    assert any(m.mission_state == d.MISSION_STATE_ACTIVE for m in cur)
    assert cur[-1].mission_state == d.MISSION_STATE_COMPLETE
    hb = sim.of_type("HEARTBEAT")[-1]
    assert not hb.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED


def _target_of(item: tuple) -> tuple[float, float, float]:
    _, _, _, _, _, _, x, y, z = item
    return x / 1e7, y / 1e7, HOME[2] + z


def test_unknown_command_and_mode(sim: Sim) -> None:
    assert sim.command(31999, 1, 2).result == d.MAV_RESULT_UNSUPPORTED
    assert sim.command(31999, use_int=True).result == d.MAV_RESULT_UNSUPPORTED
    t0 = sim.t
    assert sim.command(d.MAV_CMD_DO_SET_MODE, 1, 77).result == d.MAV_RESULT_DENIED
    assert any("No such mode" in t for t in sim.texts(t0))
    assert sim.command(d.MAV_CMD_DO_SET_MODE, 0, 4).result == d.MAV_RESULT_DENIED  # no custom-mode flag
    assert sim.vehicle.mode == 0
    assert sim.command(d.MAV_CMD_DO_SET_MODE, 1, 3).result == d.MAV_RESULT_FAILED  # AUTO, no mission


def test_nan_params_guided_takeoff_and_rtl(sim: Sim) -> None:
    nan = math.nan
    v = sim.vehicle
    # MAVSDK sends unset params as NaN
    assert sim.command(d.MAV_CMD_DO_SET_MODE, 129, 4, nan, nan, nan, nan, nan).result == d.MAV_RESULT_ACCEPTED
    assert sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1, nan, nan, nan, nan, nan, nan).result == 0
    assert sim.command(d.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, 4.0).result == 0
    assert sim.run_s(20.0, until=lambda: any("Takeoff complete" in t for t in sim.texts()))
    assert abs(-v.state.pos_ned_m[2] - 4.0) < 0.3
    # guided move 12 m north
    sim.send(sim.gcs.set_position_target_local_ned_encode(0, 1, 1, d.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                          12.0, 0.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0))
    sim.run_s(10.0)
    assert math.dist(v.state.pos_ned_m, (12.0, 0.0, -4.0)) < 0.5
    assert sim.command(d.MAV_CMD_NAV_RETURN_TO_LAUNCH, nan, nan, nan, nan, nan, nan, nan).result == 0
    assert v.mode == 6
    assert sim.run_s(60.0, until=lambda: not v.motors_armed)
    assert math.hypot(*v.state.pos_ned_m[:2]) < 0.5 and abs(v.state.pos_ned_m[2]) < 0.05
    assert sim.max_alt_m > 9.5  # climbed to RTL_ALT (10 m) before returning


def test_gcs_loss_triggers_rtl(sim: Sim) -> None:
    v = sim.vehicle
    sim.command(d.MAV_CMD_DO_SET_MODE, 1, 4)
    sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.command(d.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    assert sim.run_s(20.0, until=lambda: v.airborne and v.nav.arrived)
    sim.sitl.gcs_heartbeats = False
    t0 = sim.sitl.last_gcs_heartbeat_s
    sim.run_s(3.0)
    assert v.mode == 4
    sim.run_s(4.0, until=lambda: v.mode == 6)
    assert v.mode == 6 and 5.0 <= sim.t - t0 < 5.2  # FS_GCS_TIMEOUT = 5 s (both clocks)
    sim.run_s(0.05)  # its STATUSTEXT leaves at the next GCS service
    assert any("GCS heartbeat lost: RTL" in t for t in sim.texts())
    assert sim.run_s(60.0, until=lambda: not v.motors_armed)


def test_gcs_loss_needs_wall_time_too(sim: Sim) -> None:
    v = sim.vehicle
    sim.command(d.MAV_CMD_DO_SET_MODE, 1, 4)
    sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.command(d.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    assert sim.run_s(20.0, until=lambda: v.airborne and v.nav.arrived)
    # a GCS on a wall clock that runs 10x slower than the simulation: heartbeats every 10 sim s
    sim.sitl.gcs_heartbeats = False
    for _ in range(2):
        start_wall, start_t = sim.wall, sim.t
        while sim.t - start_t < 9.0:
            sim.step()
            sim.wall_offset_s = start_wall + (sim.t - start_t) / 10.0 - sim.t
        sim.send(sim.gcs.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    assert v.mode == 4 and not v.gcs_failsafe


def test_mission_start_does_not_restart_running_mission(sim: Sim) -> None:
    v = sim.vehicle
    assert sim.upload(_mission_items()) == d.MAV_MISSION_ACCEPTED
    # MAVSDK style: arm, then DO_SET_MODE(129, 3) + MISSION_START
    assert sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert sim.command(d.MAV_CMD_DO_SET_MODE, 129, 3, math.nan).result == 0
    assert sim.command(d.MAV_CMD_MISSION_START, 0, 0).result == 0
    reached = lambda: [m.seq for m in sim.of_type("MISSION_ITEM_REACHED")]  # noqa: E731
    assert sim.run_s(40.0, until=lambda: 2 in reached())
    cur = v.executor.current
    assert cur == 3
    assert sim.command(d.MAV_CMD_MISSION_START, 0, 0).result == 0
    sim.run_s(0.5)
    assert v.executor.current == 3 and v.executor.running
    # DO_SET_MISSION_CURRENT jumps; an invalid one is denied
    assert sim.command(d.MAV_CMD_DO_SET_MISSION_CURRENT, 99).result == d.MAV_RESULT_DENIED
    assert sim.command(d.MAV_CMD_DO_SET_MISSION_CURRENT, 5).result == 0
    sim.run_s(0.2)
    assert v.executor.current == 5 and sim.of_type("MISSION_CURRENT")[-1].seq == 5


def test_streams_requests_and_identity(sim: Sim) -> None:
    t0 = sim.t
    sim.run_s(1.05)
    hb = sim.of_type("HEARTBEAT", t0)[-1]
    assert (hb.type, hb.autopilot) == (d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.base_mode & d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.system_status == d.MAV_STATE_STANDBY
    assert len(sim.of_type("ATTITUDE", t0)) in (10, 11)
    for name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS", "EXTENDED_SYS_STATE", "VFR_HUD",
                 "ASMC_STATUS", "ROTOR_STATUS", "LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW"):
        assert sim.of_type(name, t0), name
    gp = sim.of_type("GLOBAL_POSITION_INT", t0)[-1]
    assert abs(gp.lat - HOME[0] * 1e7) < 2 and abs(gp.alt - HOME[2] * 1000) < 20
    a = sim.command(d.MAV_CMD_REQUEST_MESSAGE, d.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert a.result == 0
    av = sim.of_type("AUTOPILOT_VERSION")[-1]
    assert av.capabilities & d.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert av.capabilities & d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not av.capabilities & d.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert sim.command(d.MAV_CMD_GET_HOME_POSITION).result == 0
    assert sim.of_type("HOME_POSITION")[-1].latitude == int(round(HOME[0] * 1e7))
    # SET_MESSAGE_INTERVAL: ATTITUDE at 50 Hz, then off
    assert sim.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAVLINK_MSG_ID_ATTITUDE, 20000).result == 0
    t1 = sim.t
    sim.run_s(1.0)
    assert 45 <= len(sim.of_type("ATTITUDE", t1)) <= 51
    assert sim.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAVLINK_MSG_ID_ATTITUDE, -1).result == 0
    t2 = sim.t
    sim.run_s(0.5)
    assert not sim.of_type("ATTITUDE", t2 + 0.03)
    assert sim.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, 60000, 1000).result == d.MAV_RESULT_DENIED
    # MAVProxy's REQUEST_DATA_STREAM (all streams at 2 Hz)
    sim.send(sim.gcs.request_data_stream_encode(1, 1, 0, 2, 1))
    t3 = sim.t
    sim.run_s(1.0)
    assert 2 <= len(sim.of_type("ATTITUDE", t3)) <= 3
    # parameters over the vehicle's message entry point
    sim.send(sim.gcs.param_set_encode(1, 1, b"MIS_SPEED_M_S", 3.5, d.MAV_PARAM_TYPE_REAL32))
    sim.run_s(0.05)
    pv = sim.of_type("PARAM_VALUE")[-1]
    assert pv.param_id == "MIS_SPEED_M_S" and abs(pv.param_value - 3.5) < 1e-6
    assert sim.vehicle.params.get("MIS_SPEED_M_S") == pytest.approx(3.5)


def test_mission_persisted_across_restart(tmp_path: Path) -> None:
    s = Sim(tmp_path, params=FAST)
    s.run_s(0.1)
    assert s.upload(_mission_items()) == d.MAV_MISSION_ACCEPTED
    mid = s.vehicle.mission.mission_id
    s2 = Sim(tmp_path)
    assert s2.vehicle.mission.mission_id == mid and len(s2.vehicle.executor.items) == 6
    assert s2.vehicle.executor.first_seq == 1 and s2.vehicle.params.get("MIS_SPEED_M_S") == 5.0


def test_jump_speed_and_hold_at_mission_end(sim: Sim) -> None:
    """DO_CHANGE_SPEED, DO_JUMP (one repeat), LOCAL_NED items, no land item -> LOITER at the end."""
    v = sim.vehicle
    local = 1  # MAV_FRAME_LOCAL_NED: x, y in m * 1e4, z down
    items = [(6, 22, 0, 0, 0, 0, 0, 0, 3.0),
             (2, 178, 0, 3.0, -1, 0, 0, 0, 0),
             (local, 16, 0, 0.6, 0, 0, 80000, 0, -3.0),
             (local, 16, 0, 0.6, 0, 0, 0, 0, -3.0),
             (2, 177, 2, 1, 0, 0, 0, 0, 0)]
    assert sim.upload(items) == d.MAV_MISSION_ACCEPTED
    assert v.executor.first_seq == 0  # a takeoff first: no home item to skip
    sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.command(d.MAV_CMD_DO_SET_MODE, 1, 3)
    assert sim.run_s(60.0, until=lambda: v.mode == 5)
    sim.run_s(0.05)  # the last MISSION_ITEM_REACHED leaves at the next GCS service
    reached = [m.seq for m in sim.of_type("MISSION_ITEM_REACHED")]
    assert reached == [0, 2, 3, 2, 3]
    assert v.nav.speed_override_m_s == 3.0 and v.motors_armed
    assert any("Mission complete" in t for t in sim.texts())
    sim.run_s(2.0)
    assert math.dist(v.state.pos_ned_m, (0.0, 0.0, -3.0)) < 0.3


def test_sensor_timeout_cuts_motors(sim: Sim) -> None:
    v = sim.vehicle
    sim.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.run_s(0.1)
    assert v.motors_armed and max(v.omega_cmd) > 0
    # the plant stops: no step for longer than FS_SENSOR_TOUT of wall time; the runtime idles
    stack = sim.sitl.stack
    k = 0
    while v.motors_armed and k < 80:
        k += 1
        sim.wall_offset_s += 0.02
        stack.idle(sim.wall)
    assert 0.45 < 0.02 * k <= sim.vehicle.params.get("FS_SENSOR_TOUT") + 0.05
    sim._drain()
    assert not v.motors_armed and any("Sensor timeout" in t for t in sim.texts())
    assert stack.motors.controls == (0.0, 0.0, 0.0, 0.0) or stack.omega_cmd == (0.0, 0.0, 0.0, 0.0)
    stack.idle(sim.wall + 1.0)  # idle heartbeat
    sim._drain()
    assert sim.of_type("HEARTBEAT")[-1].system_status == d.MAV_STATE_CRITICAL
    assert v.prearm_reason() == "sensor timeout"
