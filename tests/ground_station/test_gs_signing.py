"""The ground station's ``--signing-key FILE`` (``docs/security.md``).

Fast: a bad key file is refused before anything is sent (exit 2, one line); against a real
pymavlink sender of vehicle heartbeats on 127.0.0.1 (signed with another key, or unsigned) the
ground station hears no usable heartbeat and says why (exit 3); with the right key it connects.

Slow: ``python -m sitl --signing-key K`` and ``python -m ground_station --signing-key K fly
hop.waypoints`` as a user runs them: the mission completes (exit 0) and every frame the vehicle
logged from the ground station was signed; the same command without the key cannot even
upload (the vehicle ignores it).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

import mavlink_defs
from ground_station import cli
from sitl.__main__ import free_udp_port

ROOT = Path(__file__).resolve().parents[2]
HOP = ROOT / "ground_station" / "missions" / "hop.waypoints"
D = mavlink_defs.load_dialect()


def _key(tmp: Path, text: str = "gs-pass") -> Path:
    p = tmp / "gs.key"
    p.write_text(text + "\n")
    return p


class _Heartbeats:
    """A pymavlink sender of vehicle heartbeats (sysid 1) to the ground station's UDP port."""

    def __init__(self, port: int, key: bytes | None) -> None:
        self.conn = mavlink_defs.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1
        )
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(0.2):
            self.conn.mav.heartbeat_send(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.conn.close()


def _gs(args: list[str], capsys) -> tuple[int, str, str]:
    capsys.readouterr()
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_bad_key_file_refused_before_anything_is_sent(tmp_path, capsys):
    code, _, err = _gs(["--signing-key", str(tmp_path / "none"), "params", "get", "RTL_ALT"], capsys)
    assert code == 2 and "signing key" in err and "cannot read" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "empty").write_text("")
    code, _, err = _gs(["params", "get", "RTL_ALT", "--signing-key", str(tmp_path / "empty")], capsys)
    assert code == 2 and "empty" in err


@pytest.mark.parametrize(
    ("sender_key", "expect"),
    [
        (hashlib.sha256(b"other").digest(), "bad signature or old timestamp refused (wrong key?)"),
        (None, "unsigned frames refused (is signing on at the vehicle?)"),
    ],
)
def test_signed_gs_ignores_and_explains_foreign_heartbeats(tmp_path, capsys, sender_key, expect):
    port = free_udp_port()
    hb = _Heartbeats(port, sender_key)
    try:
        args = [
            "--connect",
            f"udpin:127.0.0.1:{port}",
            "--timeout",
            "1",
            "--signing-key",
            str(_key(tmp_path)),
        ]
        code, _, err = _gs([*args, "params", "get", "RTL_ALT"], capsys)
    finally:
        hb.close()
    assert code == 3 and "no HEARTBEAT" in err and expect in err


def test_signed_gs_hears_the_right_key(tmp_path):
    from ground_station.link import Vehicle
    from ground_station.output import Out

    port = free_udp_port()
    key = hashlib.sha256(b"gs-pass").digest()
    hb = _Heartbeats(port, key)
    try:
        v = Vehicle(
            f"udpin:127.0.0.1:{port}", baud=0, timeout_s=3.0, out=Out(json=False, quiet=True), signing_key=key
        )
        try:
            v.wait_vehicle()
            assert v.heartbeat.get_signed() and v.sysid == 1
        finally:
            v.close()
    finally:
        hb.close()


@pytest.mark.slow
def test_signed_ground_station_flies_and_unsigned_cannot_upload(sitl_process, tmp_path):
    key_file = _key(tmp_path)
    s = sitl_process("--signing-key", str(key_file))
    base = [sys.executable, "-m", "ground_station", "--connect", s.connect, "--timeout", "10"]
    unsigned = subprocess.run(
        [*base, "--timeout", "3", "upload", str(HOP)], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert unsigned.returncode != 0, unsigned.stdout
    log = tmp_path / "hop.tlog"
    p = subprocess.run(
        [*base, "--signing-key", str(key_file), "fly", str(HOP), "--log", str(log), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert p.returncode == 0, p.stderr[-1500:]
    result = json.loads(p.stdout.strip().splitlines()[-1])
    assert result.get("ok") is True
    # every ground-station frame in the log was signed (the vehicle obeyed nothing else)
    conn = mavlink_defs.mavlink_connection(str(log), robust_parsing=True)
    gs_frames = signed = 0
    while True:
        m = conn.recv_msg()
        if m is None:
            break
        if m.get_type() != "BAD_DATA" and m.get_srcSystem() == 255:
            gs_frames += 1
            signed += bool(m._header.incompat_flags & 1)
    conn.close()
    assert gs_frames > 10 and signed == gs_frames
    assert "signing on" in s.stop()[2]
