"""The ground station's link to one vehicle: connection, heartbeats, identification, commands.

* `Vehicle.wait_vehicle()` waits for a vehicle HEARTBEAT, then sends ours (MAV_TYPE_GCS) at 1 Hz
  from a thread, so the vehicle's GCS failsafe stays quiet and udpout/tcp peers learn our address.
* `Vehicle.identify()` asks for AUTOPILOT_VERSION (REQUEST_MESSAGE 148, re-sent every 0.25 s for
  at most 2 s) and picks the autopilot profile (ground_station.profiles) from it and the
  HEARTBEAT; a vehicle that never answers is profiled from its HEARTBEAT alone. An answer to the
  first request is the connection's first round-trip sample, so the mission transaction that
  follows starts with a measured time-out instead of the unmeasured 250 ms.
* `Vehicle.command()` sends COMMAND_LONG with `confirmation` incremented on each re-send, until a
  final COMMAND_ACK. The time-out adapts to the measured round trip (the connection's
  firmware_py.lib.rtt.RoundTrip: replies to first transmissions only), between 0.2 s and the spec's
  1.5 s. `Vehicle.request()` sends a command once and does not wait: for optional setup that must
  never hold up or abort a flight (message intervals, home, parameters for the report).
* The vehicle's state (mode, armed, last message) is tracked from every received message by a
  pymavlink message hook, so waits elsewhere never miss a HEARTBEAT.
* MAVLink 2 signing (`--signing-key FILE`, `docs/security.md`): every frame we send is signed
  (one lock around pymavlink's send, so the heartbeat thread and the main thread never sign
  two frames with timestamps out of order); every frame received must carry a good signature
  with a fresh timestamp (pymavlink's check), others are dropped as BAD_DATA and counted, and
  a vehicle that never sends a good one is reported as such.

Every error is a `CliError`: one line, naming the endpoint and what was expected, and an exit code.
"""

from __future__ import annotations

import os
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from ground_station import profiles as pf
from ground_station.mission_client import round_trip
from ground_station.output import Out

EXIT_OK = 0
EXIT_MISSION_FAILED = 1
EXIT_USAGE = 2
EXIT_LINK = 3
EXIT_REFUSED = 4
EXIT_INTERRUPTED = 130

GCS_SYSID = 255
GCS_COMPID = 190
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MSG_ID_AUTOPILOT_VERSION = 148
MSG_ID_HOME_POSITION = 242
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}
MAV_DATA_STREAM_ALL = 0
COMMAND_TIMEOUT_S = 1.5
COMMAND_MIN_TIMEOUT_S = 0.2
IDENTIFY_BUDGET_S = 2.0

DEFAULT_CONNECT = "udpin:0.0.0.0:14550"


class CliError(Exception):
    """A failure reported as one line with an exit code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def result_name(res: int) -> str:
    return MAV_RESULT_NAMES.get(res, str(res))


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def big_receive_buffer(master: Any) -> None:
    """Ask for a 4 MiB UDP receive buffer: a SITL running many times faster than real time streams
    telemetry in bursts that overflow the default buffer of a busy machine (lost packets, lost
    MISSION_ITEM_REACHED events). Serial and TCP links are left alone."""
    sock = getattr(master, "port", None)
    if isinstance(sock, socket.socket) and sock.type == socket.SOCK_DGRAM:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        except OSError:
            pass


def load_signing_key(path: str | os.PathLike) -> bytes:
    """The 32-byte key of a `--signing-key` file (the firmware's format: 64 hex digits, or a
    passphrase whose SHA-256 is the key, as MAVProxy's `signing key PASSPHRASE`)."""
    from firmware_py.modules.security import KeyFileError, load_key_file

    try:
        return load_key_file(path)
    except KeyFileError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None


def enable_signing(master: Any, key: bytes) -> None:
    """Sign everything we send with `key` and accept only correctly signed frames."""
    # the callback refuses every unsigned frame, and makes pymavlink count them (reject_count)
    master.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda _mav, _msg_id: False)
    master.mav.robust_parsing = True  # a refused frame is BAD_DATA, not an exception
    lock = threading.Lock()
    send = master.mav.send

    def locked_send(*a: Any, **kw: Any) -> None:
        with lock:
            send(*a, **kw)

    master.mav.send = locked_send  # the *_send helpers call self.send: signed in timestamp order


def signing_problem(master: Any) -> str:
    """Why a signed link heard nothing usable, from pymavlink's counters ('' if signing is off)."""
    sg = master.mav.signing
    if sg.secret_key is None:
        return ""
    if sg.badsig_count:
        return f"; {sg.badsig_count} frames with a bad signature or old timestamp refused (wrong key?)"
    if sg.reject_count:
        return f"; {sg.reject_count} unsigned frames refused (is signing on at the vehicle?)"
    return ""


def open_connection(conn: str, baud: int, signing_key: bytes | None = None) -> Any:
    import mavlink_defs

    try:
        master = mavlink_defs.mavlink_connection(
            conn, baud=baud, source_system=GCS_SYSID, source_component=GCS_COMPID, autoreconnect=False
        )
    except Exception as exc:  # serial.SerialException, OSError, socket.gaierror ...
        raise CliError(f"{conn}: cannot open link ({one_line(exc)})", EXIT_LINK) from None
    big_receive_buffer(master)
    if signing_key is not None:
        enable_signing(master, signing_key)
    return master


class Vehicle:
    """A pymavlink connection to one vehicle, with our heartbeat, its profile and request helpers."""

    def __init__(
        self,
        conn: str,
        *,
        baud: int,
        timeout_s: float,
        out: Out,
        profile: str = "auto",
        signing_key: bytes | None = None,
    ) -> None:
        self.conn_str = conn
        self.timeout_s = timeout_s
        self.out = out
        self.forced_profile = None if profile == "auto" else pf.by_name(profile)
        self.master = open_connection(conn, baud, signing_key)
        self.sysid = 1
        self.compid = 1
        self.profile: pf.Profile = self.forced_profile or pf.ARDUCOPTER
        self.heartbeat: Any | None = None
        self.autopilot_version: Any | None = None
        self.custom_mode: int | None = None
        self.armed = False
        self.last_rx_s = 0.0
        self.last_vehicle_hb = 0.0
        self.command_acks: list[tuple[int, int]] = []  # (command, result) of every ACK seen
        self.first_hb_s = 0.0  # monotonic time of the vehicle's first HEARTBEAT on this link
        self.texts: deque[tuple[float, str]] = deque(maxlen=16)  # (monotonic s, text) of its STATUSTEXT
        self._hb_stop = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self.master.message_hooks.append(self._track)

    # ------------------------------------------------------------------ state
    def _track(self, _conn: Any, m: Any) -> None:
        if self.heartbeat is None or m.get_srcSystem() != self.sysid:
            return
        now = time.monotonic()
        self.last_rx_s = now
        mtype = m.get_type()
        if mtype == "HEARTBEAT" and m.get_srcComponent() == self.compid:
            self.last_vehicle_hb = now
            self.custom_mode = int(m.custom_mode)
            self.armed = bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        elif mtype == "AUTOPILOT_VERSION":
            self.autopilot_version = m
        elif mtype == "COMMAND_ACK":
            self.command_acks.append((int(m.command), int(m.result)))
        elif mtype == "STATUSTEXT":
            self.texts.append((now, str(m.text)))

    def said_since(self, t_s: float) -> str:
        """What the vehicle said (STATUSTEXT) since monotonic time `t_s`, for a one-line error:
        '' or "; the vehicle said: "A" / "B"" (the first three)."""
        said = [text for t, text in self.texts if t >= t_s][:3]
        return "; the vehicle said: " + " / ".join(f'"{x}"' for x in said) if said else ""

    @property
    def mode_name(self) -> str:
        return "?" if self.custom_mode is None else self.profile.mode_name(self.custom_mode)

    def close(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        try:
            self.master.close()
        except Exception:
            pass

    def send_heartbeat(self) -> None:
        try:
            self.master.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
        except OSError:
            pass  # udpin before the peer is known, or a serial hiccup: the next one will do

    def _heartbeats(self) -> None:
        while not self._hb_stop.wait(1.0):
            self.send_heartbeat()

    def wait_vehicle(self) -> None:
        """Wait for a vehicle HEARTBEAT; start sending ours at 1 Hz."""
        deadline = time.monotonic() + self.timeout_s
        next_hb = 0.0
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise CliError(
                    f"{self.conn_str}: no HEARTBEAT from a vehicle within {self.timeout_s:g} s "
                    f"(expected an autopilot sending to this endpoint){signing_problem(self.master)}",
                    EXIT_LINK,
                )
            if now >= next_hb:
                self.send_heartbeat()
                next_hb = now + 1.0
            m = self.master.recv_match(type="HEARTBEAT", blocking=True, timeout=min(0.25, deadline - now))
            if m is not None and m.type != MAV_TYPE_GCS and m.autopilot != MAV_AUTOPILOT_INVALID:
                self.sysid, self.compid = m.get_srcSystem(), m.get_srcComponent()
                self.master.target_system, self.master.target_component = self.sysid, self.compid
                self.heartbeat = m
                self.first_hb_s = now
                self._track(None, m)
                break
        self._hb_thread = threading.Thread(target=self._heartbeats, name="gcs-heartbeat", daemon=True)
        self._hb_thread.start()

    def identify(self) -> pf.Profile:
        """Ask for AUTOPILOT_VERSION (2 s at most) and choose the profile."""
        if self.forced_profile is not None:
            self.profile = self.forced_profile
            return self.profile
        t_end = time.monotonic() + IDENTIFY_BUDGET_S
        first = True
        while self.autopilot_version is None and time.monotonic() < t_end:
            t_sent = time.monotonic()
            self.request(MAV_CMD_REQUEST_MESSAGE, [MSG_ID_AUTOPILOT_VERSION])
            m = self.wait(["AUTOPILOT_VERSION"], lambda m: True, min(0.25, t_end - time.monotonic()))
            if m is not None and first:  # Karn: only the answer to a first request times the link
                round_trip(self.master).sample(time.monotonic() - t_sent)
            first = False
        hb = self.heartbeat
        try:
            self.profile = pf.detect(hb.autopilot, hb.type, self.autopilot_version)
        except pf.UnsupportedAutopilot as exc:
            raise CliError(f"{self.conn_str}: {exc}", EXIT_REFUSED) from None
        return self.profile

    def from_vehicle(self, m: Any) -> bool:
        if m.get_srcSystem() != self.sysid:
            return False
        ts = getattr(m, "target_system", 0)
        return ts in (0, GCS_SYSID)

    def wait(self, types: Sequence[str], accept: Callable[[Any], bool], timeout_s: float) -> Any | None:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.master.recv_match(type=list(types), blocking=True, timeout=min(left, 0.25))
            if m is not None and self.from_vehicle(m) and accept(m):
                return m

    def pump(self, duration_s: float) -> None:
        """Receive (and so log and track) for `duration_s`."""
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            self.master.recv_match(blocking=True, timeout=max(0.0, min(0.1, t_end - time.monotonic())))

    # ------------------------------------------------------------------ commands
    def request(self, cmd: int, params: Sequence[float]) -> None:
        """Send a COMMAND_LONG once, without waiting for its ACK (optional requests)."""
        p = list(params) + [0.0] * (7 - len(params))
        try:
            self.master.mav.command_long_send(self.sysid, self.compid, cmd, 0, *p)
        except OSError:
            pass

    def command(
        self,
        cmd: int,
        params: Sequence[float],
        *,
        what: str,
        retries: int = 3,
        timeout_s: float = COMMAND_TIMEOUT_S,
        on_retry: Callable[[str, int], None] | None = None,
    ) -> int:
        """COMMAND_LONG with re-send (confirmation + 1) until a final COMMAND_ACK; returns result."""
        p = list(params) + [0.0] * (7 - len(params))
        rtt = round_trip(self.master)
        for confirmation in range(retries + 1):
            if confirmation and on_retry is not None:
                on_retry(f"COMMAND_ACK for {what}", confirmation)
            t_sent = time.monotonic()
            self.master.mav.command_long_send(self.sysid, self.compid, cmd, confirmation, *p)
            deadline = t_sent + rtt.timeout_s(timeout_s, COMMAND_MIN_TIMEOUT_S)
            while time.monotonic() < deadline:
                ack = self.wait(["COMMAND_ACK"], lambda m: m.command == cmd, deadline - time.monotonic())
                if ack is None:
                    break
                if ack.result == MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + timeout_s
                    continue
                if confirmation == 0:
                    rtt.sample(time.monotonic() - t_sent)
                return int(ack.result)
        raise CliError(
            f"{self.conn_str}: no COMMAND_ACK for {what} from {self.sysid}/{self.compid} after "
            f"{retries + 1} attempts (time-out {rtt.timeout_s(timeout_s, COMMAND_MIN_TIMEOUT_S):.2f} s)",
            EXIT_LINK,
        )

    def set_mode(
        self, name: str, *, retries: int = 3, on_retry: Callable[[str, int], None] | None = None
    ) -> int:
        """DO_SET_MODE in the profile's encoding. A lost ACK is not a failure when the vehicle's
        HEARTBEAT shows the mode (a re-sent duplicate may be answered TEMPORARILY_REJECTED)."""
        mode = self.profile.mode(name)
        try:
            res = self.command(
                MAV_CMD_DO_SET_MODE,
                list(mode.set_params),
                what=f"DO_SET_MODE {name}",
                retries=retries,
                on_retry=on_retry,
            )
        except CliError:
            self.wait(["HEARTBEAT"], lambda m: True, 1.5)
            if self.custom_mode == mode.custom_mode:
                return MAV_RESULT_ACCEPTED
            raise
        if res != MAV_RESULT_ACCEPTED and self.custom_mode == mode.custom_mode:
            return MAV_RESULT_ACCEPTED
        return res

    # ------------------------------------------------------------------ parameters
    def param_get(self, name: str) -> Any:
        for _ in range(3):
            self.master.mav.param_request_read_send(self.sysid, self.compid, name.encode("ascii"), -1)
            m = self.wait(["PARAM_VALUE"], lambda m: m.param_id == name, self.timeout_s / 3)
            if m is not None:
                return m
        raise CliError(
            f"{self.conn_str}: no PARAM_VALUE for {name} from {self.sysid}/{self.compid} within "
            f"{self.timeout_s:g} s (unknown parameter?)",
            EXIT_LINK,
        )

    def param_request(self, name: str) -> None:
        """Ask for a parameter once, without waiting (the answer is logged and tracked)."""
        try:
            self.master.mav.param_request_read_send(self.sysid, self.compid, name.encode("ascii"), -1)
        except OSError:
            pass

    def param_set(self, name: str, value: float) -> Any:
        current = self.param_get(name)
        for _ in range(3):
            self.master.mav.param_set_send(
                self.sysid, self.compid, name.encode("ascii"), value, current.param_type
            )
            m = self.wait(["PARAM_VALUE"], lambda m: m.param_id == name, self.timeout_s / 3)
            if m is not None:
                if f32(m.param_value) != f32(value):
                    raise CliError(
                        f"{self.conn_str}: vehicle refused {name} = {value:g}, kept {m.param_value:g}",
                        EXIT_REFUSED,
                    )
                return m
        raise CliError(
            f"{self.conn_str}: no PARAM_VALUE after PARAM_SET {name} within {self.timeout_s:g} s", EXIT_LINK
        )

    def param_list(self, progress: Any) -> dict[str, float]:
        self.master.mav.param_request_list_send(self.sysid, self.compid)
        values: dict[int, tuple[str, float]] = {}
        total: int | None = None
        asked_again = 0
        while True:
            m = self.wait(["PARAM_VALUE"], lambda m: True, self.timeout_s if total is None else 1.0)
            if m is None:
                if total is None:
                    raise CliError(
                        f"{self.conn_str}: no PARAM_VALUE after PARAM_REQUEST_LIST within "
                        f"{self.timeout_s:g} s",
                        EXIT_LINK,
                    )
                missing = [i for i in range(total) if i not in values]
                if not missing:
                    break
                if asked_again >= 3:
                    raise CliError(
                        f"{self.conn_str}: parameter list incomplete: {len(missing)} of {total} "
                        f"missing (first index {missing[0]})",
                        EXIT_LINK,
                    )
                asked_again += 1
                for i in missing:
                    self.master.mav.param_request_read_send(self.sysid, self.compid, b"", i)
                continue
            total = int(m.param_count)
            if 0 <= m.param_index < total:
                values[int(m.param_index)] = (m.param_id, float(m.param_value))
            progress(len(values), total)
            if len(values) >= total:
                break
        progress.done()
        return {name: v for _i, (name, v) in sorted(values.items())}


def open_vehicle(args: Any, out: Out, *, wait: bool = True) -> Vehicle:
    key_file = getattr(args, "signing_key", None)
    v = Vehicle(
        args.connect,
        baud=args.baud,
        timeout_s=args.timeout,
        out=out,
        profile=getattr(args, "autopilot", "auto"),
        signing_key=load_signing_key(key_file) if key_file else None,
    )
    if wait:
        try:
            v.wait_vehicle()
        except BaseException:
            v.close()
            raise
    return v
