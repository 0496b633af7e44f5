"""MAVLink 2 signing and the ground-station system id (``docs/security.md``).

Fast tests (real UDP sockets on 127.0.0.1, the firmware's HAL link ``MavLink`` and the real
``Vehicle``, no SITL processes): key files, what the link tags (good, unsigned, bad signature,
replay, a forged far-future timestamp that must not lock the real ground station out, one
replay window for all links), udpin listeners, and the policy in the vehicle (every
state-changing message type refused unsigned and counted, read-only requests only with
MAV_UNSIGNED_RO, MAV_GCS_SYSID, SETUP_SIGNING stored atomically).

Slow tests start ``python -m sitl --signing-key FILE`` (tests/support/sitl_process.py) and talk
to it with pymavlink ground stations and with stock MAVProxy (``signing key`` / ``signing setup``):
a stranger's arm, takeoff, setpoint, parameter set, mode, mission clear, SETUP_SIGNING, badly
signed and replayed frames are refused while the signed ground station arms and takes off; a
key set by SETUP_SIGNING survives a restart; and a seeded fuzz run (``ASMC_SIGN_FUZZ_S`` seconds,
default 20; the issue's floor is 600: ``ASMC_SIGN_FUZZ_S=600 pytest -k fuzz``) in which no
unsigned state change is accepted.
"""

from __future__ import annotations

import hashlib
import os
import random
import re
import socket
import stat
import time
from pathlib import Path

import pytest
from test_sitl_e2e import Gcs

import mavlink_defs
from firmware_py.hal import MavLink
from firmware_py.modules import security as sec
from firmware_py.modules.vehicle import Vehicle
from firmware_py.params import ParamStore
from firmware_py.params.table import TABLE
from sitl.plant_proc import ADAMA_HOME

D = mavlink_defs.load_dialect()
KEY = hashlib.sha256(b"correct horse").digest()
OTHER_KEY = hashlib.sha256(b"battery staple").digest()
REFUSED_RE = re.compile(
    r"Refused(?:: unsig (\d+) badsig (\d+) replay (\d+) sysid (\d+)| u/b/r/s (\d+)/(\d+)/(\d+)/(\d+))$"
)


# ------------------------------------------------------------------------------ helpers
def _peer(port: int, sysid: int = 255, key: bytes | None = None, link_id: int = 0):
    """A pymavlink peer sending to the firmware link on ``port`` (signed with ``key`` if given)."""
    c = mavlink_defs.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190)
    c.mav.robust_parsing = True
    if key is not None:
        c.setup_signing(key, sign_outgoing=True, link_id=link_id)
    return c


def _recv(link: MavLink, n: int, timeout_s: float = 2.0) -> list:
    out: list = []
    end = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < end:
        out += link.recv_pending()
        time.sleep(0.002)
    return out


def _arm(mav) -> object:
    return mav.command_long_encode(1, 1, D.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


# ------------------------------------------------------------------------------ key files
def test_key_file_hex_or_passphrase_and_atomic_save(tmp_path):
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    (tmp_path / "pass").write_text("correct horse\n")
    assert sec.load_key_file(tmp_path / "hex") == KEY
    assert sec.load_key_file(tmp_path / "pass") == KEY  # MAVProxy: sha256(passphrase)
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(sec.KeyFileError, match="empty"):
        sec.load_key_file(tmp_path / "empty")
    with pytest.raises(sec.KeyFileError, match="cannot read"):
        sec.load_key_file(tmp_path / "missing")
    p = tmp_path / "state" / sec.KEY_FILE_NAME
    sec.save_key_file(p, OTHER_KEY)
    assert sec.load_key_file(p) == OTHER_KEY
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert [f.name for f in p.parent.iterdir()] == [sec.KEY_FILE_NAME]  # no temporary left behind
    sec.remove_key_file(p)
    assert not p.exists()


# ------------------------------------------------------------------------------ the HAL link
def test_link_tags_unsigned_bad_replay_and_forgery_cannot_lock_out():
    link = MavLink("udpin:127.0.0.1:0", link_id=0, source_system=1, signing_key=KEY)
    port = link.conn.port.getsockname()[1]
    gcs, stranger, forger = _peer(port, key=KEY), _peer(port, sysid=200), _peer(port, key=OTHER_KEY)
    try:
        frame = _arm(gcs.mav).pack(gcs.mav)
        gcs.write(frame)
        [m] = _recv(link, 1)
        assert m.get_signed() and not hasattr(m, "_sig_fail")
        gcs.write(frame)  # the same frame again: a replay
        [m] = _recv(link, 1)
        assert not m.get_signed() and m._sig_fail == "replay"
        stranger.write(_arm(stranger.mav).pack(stranger.mav))
        [m] = _recv(link, 1)
        assert not m.get_signed() and not hasattr(m, "_sig_fail")  # unsigned
        forger.write(_arm(forger.mav).pack(forger.mav))
        [m] = _recv(link, 1)
        assert m._sig_fail == "bad"
        # a forged frame of the real GCS's stream with a timestamp far in the future: pymavlink
        # alone would store that timestamp and refuse every later frame of the real GCS
        forger.mav.srcSystem = 255
        forger.mav.signing.link_id = gcs.mav.signing.link_id
        forger.mav.signing.timestamp = gcs.mav.signing.timestamp + 10**12
        forger.write(_arm(forger.mav).pack(forger.mav))
        [m] = _recv(link, 1)
        assert m._sig_fail == "bad"
        gcs.write(_arm(gcs.mav).pack(gcs.mav))
        [m] = _recv(link, 1)
        assert m.get_signed(), "the real ground station was locked out by a forged timestamp"
    finally:
        for c in (gcs, stranger, forger):
            c.close()
        link.close()


def test_a_partial_frame_does_not_swallow_the_next_datagram():
    """UDP is parsed per datagram: a stranger's truncated frame must not eat the GCS's next one."""
    link = MavLink("udpin:127.0.0.1:0", link_id=0, source_system=1, signing_key=KEY)
    port = link.conn.port.getsockname()[1]
    gcs = _peer(port, key=KEY)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        stranger = D.MAVLink(None, srcSystem=200, srcComponent=190)
        partial = _arm(stranger).pack(stranger)[:20]  # header says 33 payload bytes; 10 follow
        for _ in range(3):
            raw.sendto(partial, ("127.0.0.1", port))
            gcs.write(_arm(gcs.mav).pack(gcs.mav))
        got = _recv(link, 3)
        assert [(m.get_type(), m.get_signed()) for m in got] == [("COMMAND_LONG", True)] * 3
    finally:
        raw.close()
        gcs.close()
        link.close()


def test_one_replay_window_for_all_links():
    streams: dict = {}
    links = [MavLink("udpin:127.0.0.1:0", link_id=i, source_system=1) for i in range(2)]
    for ln in links:
        ln.set_signing_key(KEY, streams=streams)
    ports = [ln.conn.port.getsockname()[1] for ln in links]
    gcs = _peer(ports[0], key=KEY)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        frame = _arm(gcs.mav).pack(gcs.mav)
        gcs.write(frame)
        [m] = _recv(links[0], 1)
        assert m.get_signed()
        raw.sendto(frame, ("127.0.0.1", ports[1]))  # heard on link 0, replayed into link 1
        [m] = _recv(links[1], 1)
        assert not m.get_signed() and m._sig_fail == "replay"
    finally:
        raw.close()
        gcs.close()
        for ln in links:
            ln.close()


def test_udpin_link_sends_only_to_signed_peers_unless_allowed():
    link = MavLink("udpin:127.0.0.1:0", link_id=0, source_system=1, signing_key=KEY)
    port = link.conn.port.getsockname()[1]
    listener = _peer(port, sysid=200)
    gcs = _peer(port, key=KEY)
    hb = link.conn.mav.heartbeat_encode(2, 3, 0, 0, 3, 3)
    try:
        listener.mav.heartbeat_send(6, 8, 0, 0, 4)
        _recv(link, 1)
        link.send(hb)
        assert listener.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3) is None
        gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        _recv(link, 1)
        link.send(hb)
        m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        assert m is not None and m.get_signed()
        assert listener.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3) is None
        link.set_signing_key(KEY, allow_unsigned_listeners=True)  # MAV_UNSIGNED_RO = 1
        listener.mav.heartbeat_send(6, 8, 0, 0, 4)
        _recv(link, 1)
        link.send(hb)
        assert listener.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0) is not None
    finally:
        for c in (listener, gcs):
            c.close()
        link.close()


# ------------------------------------------------------------------------------ the policy
class _Rig:
    """A real Vehicle behind a signed HAL link; a signed GCS and an unsigned stranger send to it."""

    def __init__(self, tmp: Path, *, key: bytes | None = KEY, params: dict | None = None) -> None:
        self.params = ParamStore(TABLE, None)
        for k, v in (params or {}).items():
            self.params.set(k, v)
        self.link = MavLink("udpin:127.0.0.1:0", link_id=0, source_system=1, signing_key=key)
        self.port = self.link.conn.port.getsockname()[1]
        self.key_path = tmp / sec.KEY_FILE_NAME

        def configure(k, ts, allow):
            self.link.set_signing_key(k, ts, allow_unsigned_listeners=allow)

        self.security = sec.Security(self.params, key=key, key_path=self.key_path, configure_links=configure)
        self.vehicle = Vehicle(
            params=self.params,
            mav_factory=lambda: D.MAVLink(None, srcSystem=1, srcComponent=1),
            state_dir=tmp,
            home=ADAMA_HOME,
            security=self.security,
        )
        self.gcs = _peer(self.port, key=key)
        self.stranger = _peer(self.port, sysid=200)

    def deliver(self, conn, msg, n: int = 1) -> list:
        """Send ``msg`` from ``conn``; hand what the link received to the vehicle; its replies."""
        conn.mav.send(msg)
        for m in _recv(self.link, n):
            self.vehicle.handle_message(m, 0, time.monotonic())
        return [m for _lid, m in self.vehicle.take_outbox()]

    def close(self) -> None:
        self.gcs.close()
        self.stranger.close()
        self.link.close()


def _state_changes(mav) -> dict[str, object]:
    """One message of every state-changing type the vehicle handles (as a stranger would send)."""
    return {
        "arm": _arm(mav),
        "takeoff": mav.command_long_encode(1, 1, D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10),
        "mode": mav.set_mode_encode(1, 1, 4),
        "setpoint": mav.set_position_target_local_ned_encode(
            0, 1, 1, D.MAV_FRAME_LOCAL_NED, 0xFF8, 26, 0, -10, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        "param set": mav.param_set_encode(1, 1, b"FS_GCS_TIMEOUT", 99.0, D.MAV_PARAM_TYPE_REAL32),
        "mission clear": mav.mission_clear_all_encode(1, 1, 0),
        "mission count": mav.mission_count_encode(1, 1, 3, 0),
        "set current": mav.mission_set_current_encode(1, 1, 1),
        "streams": mav.request_data_stream_encode(1, 1, 0, 0, 0),
        "setup signing": mav.setup_signing_encode(1, 1, list(OTHER_KEY), 0),
    }


def test_unsigned_state_changes_all_refused_and_counted(tmp_path):
    rig = _Rig(tmp_path)
    try:
        before = rig.params.get("FS_GCS_TIMEOUT")
        msgs = _state_changes(rig.stranger.mav)
        for what, msg in msgs.items():
            replies = rig.deliver(rig.stranger, msg)
            assert all(r.get_type() == "STATUSTEXT" for r in replies), (what, replies)
        v = rig.vehicle
        assert not v.armed and v.mode == 0 and rig.params.get("FS_GCS_TIMEOUT") == before
        assert not v.mission.upload_in_progress and rig.security.key == KEY and not rig.key_path.exists()
        assert rig.security.counters["unsigned"] == len(msgs)
        # read-only requests: refused by default, answered with MAV_UNSIGNED_RO = 1
        read = rig.stranger.mav.param_request_read_encode(1, 1, b"FS_GCS_TIMEOUT", -1)
        assert not [r for r in rig.deliver(rig.stranger, read) if r.get_type() == "PARAM_VALUE"]
        assert rig.security.counters["unsigned"] == len(msgs) + 1
        rig.params.set("MAV_UNSIGNED_RO", 1)
        assert [r for r in rig.deliver(rig.stranger, read) if r.get_type() == "PARAM_VALUE"]
        assert rig.security.counters["unsigned_read"] == 1
        # an unsigned heartbeat is dropped (it must not keep the GCS failsafe quiet), not reported
        rig.deliver(rig.stranger, rig.stranger.mav.heartbeat_encode(6, 8, 0, 0, 4))
        assert not v.gcs_link.seen and rig.security.counters["dropped_other"] == 1
        # the signed ground station is obeyed
        replies = rig.deliver(
            rig.gcs, rig.gcs.mav.param_set_encode(1, 1, b"FS_GCS_TIMEOUT", 9.0, D.MAV_PARAM_TYPE_REAL32)
        )
        assert rig.params.get("FS_GCS_TIMEOUT") == 9.0 and any(r.get_type() == "PARAM_VALUE" for r in replies)
        replies = rig.deliver(rig.gcs, _arm(rig.gcs.mav))
        assert [r.command for r in replies if r.get_type() == "COMMAND_ACK"] == [400]
    finally:
        rig.close()


def test_refusals_reported_by_statustext_at_most_every_period(tmp_path):
    rig = _Rig(tmp_path)
    try:
        first = rig.deliver(rig.stranger, _arm(rig.stranger.mav))
        texts = [r.text for r in first if r.get_type() == "STATUSTEXT"]
        assert texts == ["Refused: unsig 1 badsig 0 replay 0 sysid 0"]
        assert not [
            r for r in rig.deliver(rig.stranger, _arm(rig.stranger.mav)) if r.get_type() == "STATUSTEXT"
        ]
        rig.security._last_report_wall -= sec.REPORT_PERIOD_S  # the period has passed
        later = rig.deliver(rig.gcs, rig.gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))  # any message flushes it
        assert [r.text for r in later if r.get_type() == "STATUSTEXT"] == [
            "Refused: unsig 2 badsig 0 replay 0 sysid 0"
        ]
    finally:
        rig.close()


def test_summary_fits_statustext():
    s = sec.Security(ParamStore(TABLE, None))
    assert s.summary() == "Refused: unsig 0 badsig 0 replay 0 sysid 0"
    s.counters.update(unsigned=1234567, bad_signature=7654321, replay=100000, sysid=3)
    assert s.summary() == "Refused u/b/r/s 1234567/7654321/100000/3"
    assert REFUSED_RE.search(s.summary()) and len(s.summary()) <= 50


def test_gcs_sysid_refuses_control_from_other_systems(tmp_path):
    rig = _Rig(tmp_path, key=None, params={"MAV_GCS_SYSID": 255})
    try:
        replies = rig.deliver(rig.stranger, _arm(rig.stranger.mav))
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result, a.target_system) for a in acks] == [(400, D.MAV_RESULT_DENIED, 200)]
        rig.deliver(rig.stranger, rig.stranger.mav.param_set_encode(1, 1, b"RTL_ALT", 50.0, 9))
        rig.deliver(rig.stranger, rig.stranger.mav.heartbeat_encode(6, 8, 0, 0, 4))
        assert rig.params.get("RTL_ALT") != 50.0 and not rig.vehicle.gcs_link.seen
        assert rig.security.counters["sysid"] == 2
        read = rig.stranger.mav.param_request_read_encode(1, 1, b"RTL_ALT", -1)
        assert [r for r in rig.deliver(rig.stranger, read) if r.get_type() == "PARAM_VALUE"]  # may still read
        replies = rig.deliver(rig.gcs, rig.gcs.mav.param_set_encode(1, 1, b"RTL_ALT", 50.0, 9))
        assert rig.params.get("RTL_ALT") == 50.0
    finally:
        rig.close()


def test_setup_signing_sets_rotates_and_disables_the_key(tmp_path):
    rig = _Rig(tmp_path, key=None)
    try:
        # signing off: SETUP_SIGNING from anyone (as ArduPilot); the key is stored atomically
        ts = sec.signing_timestamp_now() + 5_000
        rig.deliver(rig.stranger, rig.stranger.mav.setup_signing_encode(1, 1, list(KEY), ts))
        assert rig.security.key == KEY and sec.load_key_file(rig.key_path) == KEY
        assert rig.link.signing_on and rig.link.conn.mav.signing.timestamp >= ts
        # now an unsigned SETUP_SIGNING is refused; one signed with the current key rotates it
        rig.deliver(rig.stranger, rig.stranger.mav.setup_signing_encode(1, 1, list(OTHER_KEY), ts))
        assert rig.security.key == KEY and rig.security.counters["unsigned"] == 1
        rig.gcs.setup_signing(KEY, sign_outgoing=True)
        rig.deliver(rig.gcs, rig.gcs.mav.setup_signing_encode(1, 1, list(OTHER_KEY), ts))
        assert rig.security.key == OTHER_KEY and sec.load_key_file(rig.key_path) == OTHER_KEY
        # a frame signed with the old key is now a bad signature
        rig.deliver(rig.gcs, _arm(rig.gcs.mav))
        assert rig.security.counters["bad_signature"] == 1 and not rig.vehicle.armed
        # all-zero key and timestamp 0: signing off, the file removed
        rig.gcs.setup_signing(OTHER_KEY, sign_outgoing=True)
        rig.deliver(rig.gcs, rig.gcs.mav.setup_signing_encode(1, 1, [0] * 32, 0))
        assert rig.security.key is None and not rig.key_path.exists() and not rig.link.signing_on
    finally:
        rig.close()


# ------------------------------------------------------------------------------ SITL processes
def _key_file(tmp: Path, text: str = "correct horse") -> Path:
    p = tmp / "signing.pass"
    p.write_text(text + "\n")
    return p


def _signed_gcs(port: int, key: bytes = KEY, sysid: int = 255) -> Gcs:
    g = Gcs(port, sysid=sysid)
    g.conn.setup_signing(key, sign_outgoing=True)
    g.conn.mav.robust_parsing = True
    return g


def _hb(g: Gcs, pred, timeout_s: float, what: str, since: int | None = None):
    return g.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and pred(m),
        timeout_s,
        what,
        since,
    )


def _vehicle_addr(g: Gcs) -> tuple[str, int]:
    """The address of the vehicle's link socket (a udpin pymavlink connection knows its peers)."""
    return next(iter(g.conn.clients))


def _param(g: Gcs, name: str) -> float:
    since = g.drain()
    g.mav.param_request_read_send(1, 1, name.encode(), -1)
    return g.wait(
        lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3.0, name, since
    ).param_value


def _armed(m) -> bool:
    return bool(m.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED)


def _refused(g: Gcs, since: int = 0) -> tuple[int, ...]:
    last = (0, 0, 0, 0)
    for m in g.msgs[since:]:
        if m.get_type() == "STATUSTEXT":
            r = REFUSED_RE.search(m.text)
            if r:
                last = tuple(int(x) for x in r.groups() if x is not None)
    return last


@pytest.mark.slow
def test_sitl_stranger_refused_signed_gcs_flies(sitl_process, tmp_path):
    s = sitl_process("--signing-key", str(_key_file(tmp_path)), n_links=2)
    g = _signed_gcs(s.ports[0])
    st = Gcs(s.ports[1], sysid=200)
    st.heartbeats = False  # as in the issue: a stranger without a heartbeat
    try:
        hb = _hb(g, lambda m: True, 20.0, "HEARTBEAT")
        assert hb.get_signed()
        _hb(st, lambda m: True, 5.0, "HEARTBEAT (an unsigned listener can read what is sent to it)")
        # the stranger: parameter set, arm, takeoff, setpoint, mode, mission clear, key change
        for msg in _state_changes(st.mav).values():
            st.mav.send(msg)
        # a frame signed with another key, and a replay of the signed GCS's own frame
        bad = _peer(_vehicle_addr(st)[1], sysid=255, key=OTHER_KEY)
        since = g.drain()
        gframe = g.mav.command_long_encode(1, 1, D.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0).pack(g.mav)
        g.conn.write(gframe)  # GUIDED, signed: accepted
        _hb(g, lambda m: m.custom_mode == 4, 5.0, "GUIDED", since)
        g.command(D.MAV_CMD_DO_SET_MODE, 1, 0)  # back to STABILIZE
        _hb(g, lambda m: m.custom_mode == 0, 5.0, "STABILIZE")
        since = len(g.msgs)
        bad.mav.send(_arm(bad.mav))
        st.conn.write(gframe)  # the captured GUIDED frame, replayed on the other link
        time.sleep(0.5)
        _hb(g, lambda m: True, 3.0, "HEARTBEAT")
        assert not any(
            _armed(m) or m.custom_mode != 0
            for m in g.msgs[since:]
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
        )
        assert _param(g, "FS_GCS_TIMEOUT") == 5.0  # the stranger's 99 did not land
        g.wait(
            lambda m: (
                m.get_type() == "STATUSTEXT" and REFUSED_RE.search(m.text) and _refused(g) >= (10, 1, 1, 0)
            ),
            8.0,
            "Refused report",
        )
        assert _refused(g) == (10, 1, 1, 0)
        # the signed ground station still flies: arm and take off
        for name, value in {"MIS_VZ_M_S": 2.0}.items():
            g.set_param(name, value)
        assert g.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == D.MAV_RESULT_ACCEPTED
        assert g.command(D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == D.MAV_RESULT_ACCEPTED
        lp = g.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -1.8, 30.0, "climb to 2 m")
        assert lp.z < -1.8
        bad.close()
    finally:
        g.conn.close()
        st.conn.close()
    rc, _, err = s.stop()
    assert rc == 0, err


@pytest.mark.slow
def test_sitl_key_from_setup_signing_survives_restart(sitl_process, tmp_path):
    state = tmp_path / "state"
    s = sitl_process(state_dir=state)
    g = Gcs(s.port)
    try:
        _hb(g, lambda m: not m.get_signed(), 20.0, "unsigned HEARTBEAT (signing off)")
        g.mav.setup_signing_send(1, 1, list(KEY), sec.signing_timestamp_now())
        g.conn.setup_signing(KEY, sign_outgoing=True)
        g.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text == "Signing key set", 5.0, "Signing key set")
    finally:
        g.conn.close()
    assert s.stop()[0] == 0
    assert sec.load_key_file(state / sec.KEY_FILE_NAME) == KEY
    s2 = sitl_process(state_dir=state)
    g = _signed_gcs(s2.port)
    stranger = D.MAVLink(None, srcSystem=200, srcComponent=190)
    try:
        _hb(g, lambda m: m.get_signed(), 20.0, "signed HEARTBEAT after the restart")
        since = g.drain()
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(_arm(stranger).pack(stranger), _vehicle_addr(g))
        raw.close()
        g.wait(
            lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("Refused: unsig 1"),
            3.0,
            "Refused report",
            since,
        )
        _hb(g, lambda m: not _armed(m), 3.0, "still disarmed")
        assert g.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == D.MAV_RESULT_ACCEPTED
        assert "signing on (key from" in s2.stop()[2]
    finally:
        g.conn.close()


def _fuzz_frames(rng: random.Random, st_mav, bad_mav, captured: list[bytes]) -> tuple[bytes, bool]:
    """One fuzz datagram and whether the vehicle must refuse and count it: an unsigned or badly signed
    message of a random state-changing (or read-only) type with random fields, a replayed signed
    frame, or garbage (not counted)."""
    kind = rng.random()
    if kind < 0.1 and captured:
        return rng.choice(captured), True  # replay
    if kind < 0.15:
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 80))), False  # garbage
    mav = bad_mav if kind < 0.4 else st_mav
    f = rng.uniform
    r = rng.choice(
        [
            lambda: mav.command_long_encode(
                1,
                rng.choice([0, 1]),
                rng.choice([400, 22, 176, 300, 21, 20, 179, 511, rng.randint(0, 65535)]),
                rng.randint(0, 3),
                *(rng.choice([1.0, 21196.0, float("nan"), f(-1e6, 1e6)]) for _ in range(7)),
            ),
            lambda: mav.command_int_encode(
                1,
                1,
                rng.randint(0, 11),
                rng.choice([400, 22, 192, 176]),
                0,
                0,
                f(-10, 10),
                f(-10, 10),
                f(-10, 10),
                f(-10, 10),
                rng.randint(-(2**31), 2**31 - 1),
                rng.randint(-(2**31), 2**31 - 1),
                f(-100, 100),
            ),
            lambda: mav.set_mode_encode(1, rng.randint(0, 255), rng.randint(0, 20)),
            lambda: mav.param_set_encode(
                1,
                1,
                rng.choice(
                    [
                        b"FS_GCS_TIMEOUT",
                        b"FS_GCS_ENABLE",
                        b"RTL_ALT",
                        b"MOT_SPIN_ARM",
                        b"MAV_GCS_SYSID",
                        b"MAV_UNSIGNED_RO",
                    ]
                ),
                f(-10, 200),
                9,
            ),
            lambda: mav.set_position_target_local_ned_encode(
                0, 1, 1, 1, rng.randint(0, 4095), f(-50, 50), f(-50, 50), f(-20, 0), 0, 0, 0, 0, 0, 0, 0, 0
            ),
            lambda: mav.set_position_target_global_int_encode(
                0, 1, 1, 6, 0xFF8, 85400000, 392700000, 10.0, 0, 0, 0, 0, 0, 0, 0, 0
            ),
            lambda: mav.mission_count_encode(1, 1, rng.randint(0, 20), 0),
            lambda: mav.mission_item_int_encode(
                1, 1, rng.randint(0, 5), 3, 16, 0, 1, 0, 0, 0, 0, 85400000, 392700000, 5.0, 0
            ),
            lambda: mav.mission_clear_all_encode(1, 1, 0),
            lambda: mav.mission_set_current_encode(1, 1, rng.randint(0, 5)),
            lambda: mav.mission_ack_encode(1, 1, rng.randint(0, 15), 0),
            lambda: mav.request_data_stream_encode(1, 1, 0, 0, 0),
            lambda: mav.setup_signing_encode(
                1, 1, [rng.getrandbits(8) for _ in range(32)], rng.getrandbits(40)
            ),
            lambda: mav.setup_signing_encode(1, 1, [0] * 32, 0),
            lambda: mav.heartbeat_encode(6, 8, 0, 0, 4),
            lambda: mav.param_request_list_encode(1, 1),
        ]
    )()
    return r.pack(mav), r.get_type() in sec.STATE_CHANGING or r.get_type() in sec.READ_ONLY


@pytest.mark.slow
def test_sitl_fuzz_no_unsigned_state_change_accepted(sitl_process, tmp_path):
    duration_s = float(os.environ.get("ASMC_SIGN_FUZZ_S", "20"))
    rate = 400.0  # datagrams per second
    rng = random.Random(20240909)
    s = sitl_process("--signing-key", str(_key_file(tmp_path)), n_links=1)
    g = _signed_gcs(s.port)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    st_mav = D.MAVLink(None, srcSystem=200, srcComponent=190)
    bad_mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
    bad_mav.signing.secret_key, bad_mav.signing.sign_outgoing = OTHER_KEY, True
    bad_mav.signing.timestamp = sec.signing_timestamp_now()
    try:
        _hb(g, lambda m: m.get_signed(), 20.0, "signed HEARTBEAT")
        # frames the signed GCS really sent (arm, disarm, a parameter set), captured for replay
        captured = []
        for msg in (
            _arm(g.mav),
            g.mav.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0),
            g.mav.param_set_encode(1, 1, b"RTL_ALT", 10.0, 9),
        ):
            buf = msg.pack(g.mav)
            g.conn.write(buf)
            captured.append(buf)
            time.sleep(0.2)
        g.pump(0.3)
        watched = (
            "FS_GCS_TIMEOUT",
            "FS_GCS_ENABLE",
            "RTL_ALT",
            "MOT_SPIN_ARM",
            "MAV_GCS_SYSID",
            "MAV_UNSIGNED_RO",
        )
        before = {n: _param(g, n) for n in watched}
        since0 = g.drain()
        dest = _vehicle_addr(g)
        sent = changes = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < duration_s:
            buf, change = _fuzz_frames(rng, st_mav, bad_mav, captured)
            raw.sendto(buf, dest)
            sent += 1
            changes += change
            if sent % 20 == 0:
                g.pump(0.0)
                time.sleep(max(0.0, t0 + sent / rate - time.monotonic()))
        g.pump(0.5)
        hbs = [m for m in g.msgs[since0:] if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
        assert hbs and not any(_armed(m) or m.custom_mode != 0 for m in hbs)
        gaps = [b._timestamp - a._timestamp for a, b in zip(hbs, hbs[1:], strict=False)]
        assert {n: _param(g, n) for n in watched} == before
        g.mav.mission_request_list_send(1, 1, 0)
        cnt = g.wait(lambda m: m.get_type() == "MISSION_COUNT", 3.0, "MISSION_COUNT")
        assert cnt.count == 0
        time.sleep(sec.REPORT_PERIOD_S + 0.2)
        g.pump(1.5)
        refused = _refused(g, since0)
        print(
            f"fuzz {duration_s:.0f} s: {sent} datagrams, {changes} to refuse (unsigned, badly signed, "
            f"replayed), refused {refused} (unsig, badsig, replay, sysid), heartbeats {len(hbs)}, "
            f"max heartbeat gap {max(gaps):.2f} s, armed 0, mode changes 0, parameters changed 0, mission 0"
        )
        # every one counted (UDP parsed per datagram) and none obeyed; on a machine busy with other
        # work the loopback may still drop a few datagrams while the firmware is descheduled
        assert changes - 10 - changes // 1000 <= sum(refused) <= changes
        assert max(gaps) < 5.0  # the vehicle kept answering (FS_GCS_TIMEOUT); measured 0.2 s when idle
        g.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # the signed GCS is still obeyed
        _hb(g, _armed, 3.0, "armed by the signed GCS")
    finally:
        raw.close()
        g.conn.close()


# ------------------------------------------------------------------------------ stock MAVProxy
@pytest.mark.slow
def test_mavproxy_signing_key_and_setup_interoperate(sitl_process, tmp_path):
    """Stock MAVProxy against ``python -m sitl --signing-key FILE``: unsigned ``arm throttle``
    refused; after ``signing key PASSPHRASE`` its arm is accepted; ``signing setup NEWPASS``
    rotates the vehicle's key (stored in the state directory) and MAVProxy goes on signed."""
    from test_interop import MavProxy

    key = hashlib.sha256(b"interop-pass").digest()  # MAVProxy: one word, its SHA-256 is the key
    s = sitl_process("--signing-key", str(_key_file(tmp_path, "interop-pass")), n_links=2)
    w = _signed_gcs(s.ports[1], key=key, sysid=250)  # watcher: what the vehicle really did
    mp = MavProxy(s.ports[0], tmp_path / "mavproxy")
    try:
        _hb(w, lambda m: m.get_signed(), 20.0, "signed HEARTBEAT")
        mp.expect("online system 1", 20.0)  # MAVProxy without a key still reads the vehicle
        since = w.drain()
        k = mp.send("arm throttle")
        mp.expect("Refused: unsig", 10.0, k)  # the vehicle's STATUSTEXT, printed by MAVProxy
        _hb(w, lambda m: not _armed(m), 3.0, "disarmed", since)
        assert not any("ARM_DISARM: ACCEPTED" in ln for ln in mp.lines[k:])
        assert not any(_armed(m) for m in w.msgs[since:] if m.get_type() == "HEARTBEAT")
        k = mp.send("signing key interop-pass")
        mp.expect("Setup signing key", 5.0, k)
        since = w.drain()
        k = mp.send("arm throttle")
        mp.expect("ARM_DISARM: ACCEPTED", 10.0, k)
        _hb(w, _armed, 5.0, "armed by signed MAVProxy", since)
        k = mp.send("disarm")
        mp.expect("ARM_DISARM: ACCEPTED", 10.0, k)
        _hb(w, lambda m: not _armed(m), 5.0, "disarmed")
        # key rotation through SETUP_SIGNING (signed with the current key)
        k = mp.send("signing setup new-pass")
        mp.expect("Sent secret_key", 5.0, k)
        new_key = hashlib.sha256(b"new-pass").digest()
        key_file = s.state_dir / sec.KEY_FILE_NAME
        end = time.monotonic() + 5.0
        while not key_file.exists() and time.monotonic() < end:
            time.sleep(0.05)
        assert sec.load_key_file(key_file) == new_key
        w.conn.setup_signing(new_key, sign_outgoing=True)
        since = w.drain()
        k = mp.send("arm throttle")
        mp.expect("ARM_DISARM: ACCEPTED", 10.0, k)
        _hb(w, _armed, 5.0, "armed with the new key", since)
        # a pymavlink sender still on the old key is refused
        old = D.MAVLink(None, srcSystem=255, srcComponent=190)
        old.signing.secret_key, old.signing.sign_outgoing = key, True
        old.signing.timestamp = sec.signing_timestamp_now()
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(old.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0).pack(old), _vehicle_addr(w))
        raw.close()
        w.wait(
            lambda m: (
                m.get_type() == "STATUSTEXT" and (REFUSED_RE.search(m.text) or [0]) and _refused(w)[1] >= 1
            ),
            5.0,
            "badsig refusal",
        )
        _hb(w, _armed, 3.0, "still armed")
    finally:
        mp.stop()
        w.conn.close()
    rc, _, err = s.stop()
    assert rc == 0, err
