"""Failsafes that tell the truth, against ``python -m sitl`` at --speedup 1 and max.

Plant loss in flight: the plant process is killed while the vehicle hovers at 3 m. The firmware
must announce it (STATUSTEXT at EMERGENCY severity, HEARTBEAT system_status EMERGENCY) and apply
its documented action (motors cut: disarmed) within FS_SENSOR_TOUT (0.5 s) plus the time to
notice (one 20 ms wake), and the launcher must keep the firmware answering (heartbeats) for a
few seconds before it exits with code 1 and a one-line reason.

GCS loss in flight: the ground station goes silent while the vehicle hovers; after FS_GCS_TIMEOUT
(5 s on both clocks) the vehicle announces it (STATUSTEXT CRITICAL, HEARTBEAT CRITICAL) and flies
RTL (also in-process, both clocks, in tests/firmware_py/test_vehicle.py). The battery failsafe
(the simulated battery, ``firmware_py/modules/battery.py``) is tested further down and its pre-arm
refusal in tests/sitl/test_soak.py.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from sitl_process import SitlProcess
from test_sitl_e2e import D, Gcs


def _sim_s(msgs) -> float:
    """The vehicle's latest simulated time [s] among ``msgs`` (ATTITUDE's time_boot_ms)."""
    return next((m.time_boot_ms * 1e-3 for m in reversed(msgs) if m.get_type() == "ATTITUDE"), 0.0)


def _hover(gcs: Gcs, alt_m: float = 3.0) -> None:
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 20.0, "HEARTBEAT")
    assert gcs.command(D.MAV_CMD_DO_SET_MODE, 1, 4).result == 0  # GUIDED
    assert gcs.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m).result == 0
    gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -0.8 * alt_m, 60.0, "climb")


@pytest.mark.slow
@pytest.mark.parametrize("speedup", ["1", "max"])
def test_plant_loss_in_flight_is_announced_and_acted_on(tmp_path, speedup):
    s = SitlProcess(tmp_path, speedup=speedup)
    gcs = Gcs(s.port)
    try:
        _hover(gcs)
        since = gcs.drain()
        t_kill = time.monotonic()
        os.kill(s.child_pids[1], signal.SIGKILL)  # the plant
        text = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Sensor timeout" in m.text, 5.0,
                        "sensor-timeout STATUSTEXT", since)
        t_text = time.monotonic()
        assert text.severity == D.MAV_SEVERITY_EMERGENCY and "in flight" in text.text
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and m.system_status == D.MAV_STATE_EMERGENCY, 2.0, "EMERGENCY heartbeat", since)
        assert not hb.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED  # the documented action: motors cut
        # FS_SENSOR_TOUT 0.5 s + one idle wake (20 ms) + the loopback; generous for a loaded machine
        assert t_text - t_kill < 1.0, t_text - t_kill
        # the launcher keeps the firmware answering: heartbeats continue for > 2 s after the loss
        n0 = gcs.drain()
        end = time.monotonic() + 2.2
        while time.monotonic() < end:
            gcs.pump(0.05)
        beats = [m for m in gcs.msgs[n0:] if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
        assert len(beats) >= 2 and all(m.system_status == D.MAV_STATE_EMERGENCY for m in beats)
        s.proc.wait(timeout=10)
    finally:
        gcs.close()
        rc, _, err = s.stop()
    assert rc == 1
    assert "the plant process exited unexpectedly" in err and "keeps answering" in err


@pytest.mark.slow
@pytest.mark.parametrize("speedup", ["1", "max"])
def test_gcs_loss_in_flight_returns_to_launch(tmp_path, speedup):
    """The ground station goes silent while the vehicle hovers: after FS_GCS_TIMEOUT (5 s, judged
    on wall AND simulated time) the vehicle announces it and switches to RTL, at 1x and max."""
    s = SitlProcess(tmp_path, speedup=speedup)
    gcs = Gcs(s.port)
    try:
        _hover(gcs)
        since = gcs.drain()
        gcs.heartbeats = False  # the ground station stops sending anything
        t_quiet = time.monotonic()
        sim_quiet_s = _sim_s(gcs.msgs)
        end = t_quiet + 12.0
        text = None
        while time.monotonic() < end and text is None:
            gcs.pump(0.05)
            text = next((m for m in gcs.msgs[since:] if m.get_type() == "STATUSTEXT"
                         and "GCS heartbeat lost" in m.text), None)
        if text is None:  # say what the vehicle was doing instead (a flake seen once in CI)
            hbs = [m for m in gcs.msgs[since:] if m.get_type() == "HEARTBEAT"
                   and m.get_srcComponent() == 1]
            last = hbs[-1] if hbs else None
            texts = [m.text for m in gcs.msgs if m.get_type() == "STATUSTEXT"][-8:]
            raise AssertionError(
                "no GCS-loss failsafe within 12 s: last heartbeat mode "
                f"{getattr(last, 'custom_mode', None)} "
                f"base_mode {getattr(last, 'base_mode', None)} "
                f"status {getattr(last, 'system_status', None)}; "
                f"packets lost by sequence {gcs.conn.mav_loss} of {gcs.conn.mav_count}; texts {texts}")
        dt = time.monotonic() - t_quiet
        dt_sim = _sim_s(gcs.msgs) - sim_quiet_s
        assert text.severity == D.MAV_SEVERITY_CRITICAL and "RTL" in text.text
        # FS_GCS_TIMEOUT 5 s on both clocks (the last heartbeat was <= 0.5 s before): it acts when
        # the later of the two has passed 5 s. At max speed that is the wall clock, unless the
        # machine is so loaded that the simulation runs slower than real time (seen: 7.6 s of wall
        # time at load 15 on 2 cores); then the simulated clock is the later one
        assert dt >= 4.5 and dt_sim >= 4.5, (dt, dt_sim)
        assert min(dt, dt_sim) < 7.5, (dt, dt_sim)
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and m.custom_mode == 6, 3.0, "RTL heartbeat", since)
        assert hb.system_status == D.MAV_STATE_CRITICAL and hb.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        gcs.close()
        rc, _, err = s.stop()
    assert rc == 0, err


@pytest.mark.slow
@pytest.mark.parametrize("speedup", ["1", "max"])
def test_low_battery_in_flight_returns_then_lands(tmp_path, speedup):
    """The simulated battery drains with the thrust (modules/battery.py). In a hover the thresholds
    are raised above the remaining charge: at BATT_LOW_PCT the vehicle announces it and flies RTL,
    at BATT_CRT_PCT it lands. SYS_STATUS reports the charge, never rising."""
    s = SitlProcess(tmp_path, speedup=speedup)
    gcs = Gcs(s.port)
    try:
        _hover(gcs, 2.0)
        since = gcs.drain()
        gcs.set_param("BATT_LOW_PCT", 99.99)
        low = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Battery low" in m.text, 10.0,
                       "low-battery STATUSTEXT", since)
        assert low.severity == D.MAV_SEVERITY_CRITICAL and "RTL" in low.text
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.custom_mode == 6
                 and m.system_status == D.MAV_STATE_CRITICAL, 3.0, "RTL heartbeat", since)
        gcs.set_param("BATT_CRT_PCT", 99.98)
        crt = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Battery critical" in m.text, 10.0,
                       "critical-battery STATUSTEXT", since)
        assert "LAND" in crt.text
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.custom_mode == 9,
                 3.0, "LAND heartbeat", since)
        rem = [m.battery_remaining for m in gcs.msgs if m.get_type() == "SYS_STATUS"]
        volts = [m.voltage_battery for m in gcs.msgs if m.get_type() == "SYS_STATUS"]
        assert rem[0] == 100 and rem == sorted(rem, reverse=True) and volts[-1] < volts[0]
    finally:
        gcs.close()
        rc, _, err = s.stop()
    assert rc == 0, err
