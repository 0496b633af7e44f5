"""PX4's simulator interface over TCP: the plant listens, the firmware connects (as PX4 to 4560).

``python -m sitl --hil tcp`` starts the firmware first: it must retry until the plant listens,
then fly on HIL_SENSOR / HIL_GPS only (``--sensors gps``) through the stream. A firmware that
goes away is waited for by the plant (time frozen), and a new one picks the stream up.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from sitl_process import ROOT, SitlProcess
from test_failsafes import _hover
from test_sitl_e2e import D, Gcs

from firmware_py.hal import HalError, tcp_hil
from sitl.__main__ import free_tcp_port, free_udp_port


@pytest.mark.slow
def test_sitl_over_tcp_flies_on_raw_sensors(tmp_path):
    s = SitlProcess(tmp_path, "--hil", "tcp", "--sensors", "gps")
    gcs = Gcs(s.port)
    try:
        assert "lockstep HIL on tcp 127.0.0.1:" in s.stdout()
        # as with PX4: the estimator reports its position solution before the vehicle will arm
        want = D.ESTIMATOR_ATTITUDE | D.ESTIMATOR_POS_HORIZ_REL | D.ESTIMATOR_POS_VERT_ABS
        gcs.wait(lambda m: m.get_type() == "ESTIMATOR_STATUS" and m.flags & want == want, 30.0,
                 "ESTIMATOR_STATUS with a position solution")
        _hover(gcs, 3.0)
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 5.0, "HEARTBEAT")
        assert hb.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        gcs.close()
        rc, out, err = s.stop()
    assert "firmware connected from 127.0.0.1:" in err


@pytest.mark.slow
def test_plant_waits_for_a_restarted_firmware(tmp_path):
    port, gcs_port = free_tcp_port(), free_udp_port()
    plant = subprocess.Popen([sys.executable, "-m", "sitl.plant_proc", "--listen", f"tcp:127.0.0.1:{port}",
                              "--speedup", "4", "--duration", "60", "--home", "-35.363261", "149.165230",
                              "584.09"],
                             cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    fw_cmd = [sys.executable, "-m", "firmware_py", "--sim", f"tcp:127.0.0.1:{port}", "--out",
              f"udpout:127.0.0.1:{gcs_port}", "--state-dir", str(tmp_path / "st"),
              "--home", "-35.363261", "149.165230", "584.09"]
    procs = [plant]
    gcs = Gcs(gcs_port)
    try:
        for _run in range(2):
            fw = subprocess.Popen(fw_cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            procs.append(fw)
            since = gcs.drain()
            hb = gcs.wait(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > 0, 20.0,
                          "ATTITUDE from the firmware", since)
            t1 = hb.time_boot_ms
            gcs.wait(lambda m, t1=t1: m.get_type() == "ATTITUDE" and m.time_boot_ms > t1 + 1000, 20.0,
                     "simulated time going on", since)
            fw.terminate()
            fw.wait(timeout=10)
        assert plant.poll() is None  # the plant outlived both firmwares
    finally:
        gcs.close()
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    err = plant.stderr.read()
    assert err.count("firmware connected from") == 2 and "the firmware closed the connection" in err


def test_connect_gives_up_with_one_line_when_nobody_listens():
    port = free_tcp_port()
    t0 = time.monotonic()
    with pytest.raises(HalError, match=r"no simulator accepted the connection within 0.5 s"):
        tcp_hil.connect(f"tcp:127.0.0.1:{port}", mav=None, timeout_s=0.5, retry_s=0.05)
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(HalError, match="expected tcp:HOST:PORT"):
        tcp_hil.parse_tcp_endpoint("udp:127.0.0.1:4560")
