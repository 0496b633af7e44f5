"""A firmware started on a plant that has been running for seconds (``--sensors gps``, no
``--home``: home from the first fix) flies on a sane estimate and stays up. Its first GPS fixes
are older (150 ms latency) than anything in the estimator's history; they used to be fused at an
unwritten history slot, the estimate went to ~1e23 m within 0.1 s and the GLOBAL_POSITION_INT
encoder's struct.error stopped the firmware (``docs/sensors.md``, delayed measurements).

The plant's head start: a stand-in answers its lockstep with zero rotor commands for 3 s and
stops answering; the firmware then connects (``tcp``: ``plant_proc --listen tcp``, as PX4) or
gets the re-sent step (``udp``). The stand-in stops where the firmware's first GPS fix comes
within its first 20 steps, so its first two fixes are older than its history (with one, the
reset to that fix leaves nothing to correct and the bug stays hidden: a plain firmware restart
hit it or not depending on the phase of the 10 Hz GPS)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import mavlink_defs
from firmware_py.hal import UdpHilLink, tcp_hil
from sitl.__main__ import free_tcp_port, free_udp_port
from sitl.bench import Gcs

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
D = mavlink_defs.load_dialect()
HEAD_START_US = 3_000_000


def _stand_in_lockstep(link, until_us: int, steps_after_gps: int, timeout_s: float = 30.0) -> int:
    """Answer the plant with zero rotor commands until its time reaches ``until_us``; the step left
    unanswered is the ``steps_after_gps``-th after one carrying a HIL_GPS (0: that one). Returns
    its time."""
    mav = link.mav
    end = time.monotonic() + timeout_s
    gps_in_step = False
    since_gps = None
    while time.monotonic() < end:
        for m in link.recv(0.2):
            t = m.get_type()
            if t == "HIL_GPS":
                gps_in_step = True
            elif t == "HIL_SENSOR":
                if gps_in_step and m.time_usec >= until_us:
                    since_gps = 0
                elif since_gps is not None:
                    since_gps += 1
                gps_in_step = False
                if since_gps == steps_after_gps:
                    return m.time_usec
                link.send_bytes(mav.hil_actuator_controls_encode(m.time_usec, [0.0] * 16, 0, 1).pack(mav))
    raise AssertionError(f"the plant did not reach {until_us} us within {timeout_s} s")


def _stop(p: subprocess.Popen | None) -> None:
    if p is not None and p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _local_positions(gcs: Gcs, fw: subprocess.Popen, until_ms: int, timeout_s: float):
    """LOCAL_POSITION_NED (and the GLOBAL_POSITION_INT count) until ``until_ms`` of sim time."""
    local, n_global = [], 0
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and fw.poll() is None:
        m = gcs.pump(0.1)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED":
            local.append(m)
            if m.time_boot_ms >= until_ms:
                break
        elif m.get_type() == "GLOBAL_POSITION_INT":
            n_global += 1
    return local, n_global


@pytest.mark.slow
@pytest.mark.parametrize("hil", ["tcp", "udp"])
def test_firmware_started_on_a_running_plant_without_home(tmp_path, hil):
    port = free_tcp_port() if hil == "tcp" else free_udp_port()
    sim = f"{hil}:127.0.0.1:{port}"
    plant_opt = ["--listen", sim] if hil == "tcp" else ["--port", str(port)]
    logs = {n: open(tmp_path / f"{n}.err", "w") for n in ("plant", "fw")}  # noqa: SIM115
    plant = subprocess.Popen([PY, "-m", "sitl.plant_proc", *plant_opt, "--speedup", "max", "--sensors", "gps",
                              "--duration", "120"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=logs["plant"])
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    stand_in = None
    fw = None
    gcs_port = free_udp_port()
    gcs = Gcs(gcs_port)
    try:
        if hil == "udp":  # the plant re-sends the unanswered datagram (with its HIL_GPS) as it is
            stand_in = UdpHilLink(sim, mav=mav)
            t0_ms = _stand_in_lockstep(stand_in, HEAD_START_US, 0) // 1000
        else:  # a new connection gets the step built again; GPS ~10 steps later (10 Hz: every 40)
            stand_in = tcp_hil.connect(sim, mav=mav, timeout_s=20.0)
            t0_ms = _stand_in_lockstep(stand_in, HEAD_START_US, 30) // 1000
        stand_in.close()
        fw = subprocess.Popen([PY, "-m", "firmware_py", "--sim", sim, "--out", f"udpout:127.0.0.1:{gcs_port}",
                               "--state-dir", str(tmp_path / "fw"), "--sensors", "gps"],  # no --home
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=logs["fw"])
        local, n_global = _local_positions(gcs, fw, t0_ms + 3000, 25.0)  # 3 s on the estimate
        err = (tmp_path / "fw.err").read_text()
        assert fw.poll() is None, f"firmware stopped (rc {fw.returncode}): {err[-1500:]}"
        assert len(local) >= 20, (len(local), err[-800:])
        assert local[0].time_boot_ms >= t0_ms  # it started on the running plant
        assert all(math.isfinite(v) for m in local for v in (m.x, m.y, m.z, m.vx, m.vy, m.vz))
        worst = max(max(abs(m.x), abs(m.y), abs(m.z), abs(m.vx), abs(m.vy), abs(m.vz)) for m in local)
        assert worst < 5.0, worst  # on the ground: within the GPS error of home (the first fix)
        assert n_global > 0, "no GLOBAL_POSITION_INT"
    finally:
        _stop(fw)
        _stop(plant)
        for f in logs.values():
            f.close()
        gcs.close()
        if stand_in is not None:
            stand_in.close()
