"""The estimator failsafe (firmware_py/modules/failsafe.py ``estimator_action``): a GPS outage in
flight on the gps profile -> no position source fused for FS_EKF_TOUT -> LAND, announced; the
vehicle lands on its baro height and disarms. In-process (sitl.sim's mission path, the firmware
itself); the plant's receiver stops sending fixes (``SensorFaults.gps_outage``)."""

from __future__ import annotations

import pytest

from firmware_py.modules import commander as cm
from firmware_py.modules import telemetry
from mavlink_defs import dialect as D
from sitl import sim as S
from sitl.sensors import SensorFaults

pytestmark = pytest.mark.slow  # flies a mission


def _fly_to(sim, t_s: float) -> None:
    while sim.plant.time_s < t_s:
        sim.step()


@pytest.mark.parametrize("enable", [1, 0])
def test_gps_outage_in_flight_lands(enable: int) -> None:
    cfg = S.SimConfig(trajectory="ground_station/missions/thesis.waypoints", sensors="gps", seed=3,
                      params=(("FS_EKF_ENABLE", float(enable)),))
    path = S.resolve_mission(cfg.trajectory)
    sim = S._mission_sitl(cfg, S._NullWriter(), S.ADAMA_HOME)
    t_auto = S._mission_start(sim, S.read_mission(path), path, cfg.sensors)
    v = sim.vehicle
    t_out = t_auto + 12.0  # on the second leg, ~1 m up
    _fly_to(sim, t_out)
    assert v.airborne and v.mode == cm.AUTO
    sim.sensor_model.faults = SensorFaults(gps_outage=(t_out, 600.0))
    _fly_to(sim, t_out + 1.5)
    assert v.mode == cm.AUTO  # FS_EKF_TOUT 2 s (and the fixes' 150 ms latency) not yet over
    _fly_to(sim, t_out + 2.6)
    if not enable:
        assert v.mode == cm.AUTO and not v.ekf_failsafe
        assert not any("EKF failsafe" in e for e in v.events)
        return
    assert v.mode == cm.LAND and v.ekf_failsafe
    assert "EKF failsafe: position lost, LAND" in v.events  # the STATUSTEXT it sent
    # EKF_STATUS_REPORT (MAVProxy's EKF indicator): no absolute position, the held one fused
    ek = telemetry.build("EKF_STATUS_REPORT", v, sim.plant.time_s)
    assert ek.flags & D.EKF_CONST_POS_MODE and not ek.flags & D.EKF_POS_HORIZ_ABS, ek.flags
    while v.armed and sim.plant.time_s < t_out + 60.0:
        sim.step()
    st = sim.plant.state()
    assert not v.armed, "landed and disarmed on the baro height"
    assert st.on_ground
