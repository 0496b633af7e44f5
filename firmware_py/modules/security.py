"""Who may change the vehicle's state: MAVLink 2 signing policy and the ground-station system id.

One call at the top of the message routing (``router.route``, :func:`admit`) decides whether a received
message reaches the vehicle. The signature itself is checked by pymavlink in the link
(``firmware_py.hal.sitl.MavLink``: SHA-256 over key + frame, 48-bit timestamp per stream
(link id, sysid, compid) that must grow, a new stream at most one minute behind our own
timestamp); the link tags every signed frame that failed the check with why (``_sig_fail``:
``"bad"`` signature or ``"replay"``, an old timestamp). This module is the policy; the whole
design, threat model and limits are in ``docs/security.md``.

With signing ON (a key is set):

- A message with a good signature passes (then the system-id rule below).
- Anything else -- unsigned, badly signed, replayed -- is dropped and counted by reason. Only
  the read-only requests of :data:`READ_ONLY` (parameter and mission download, REQUEST_MESSAGE
  and friends) may pass unsigned, and only when ``MAV_UNSIGNED_RO`` = 1 (default 0). An
  unsigned HEARTBEAT never passes (it would keep the GCS-loss failsafe quiet).
- SETUP_SIGNING is handled here: accepted only signed with the current key (when signing is
  off: from anyone, as on ArduPilot), it sets the key on every link and stores it in the state
  directory (``signing.key``, written atomically); an all-zero key with timestamp 0 turns
  signing off and removes the file.

With ``MAV_GCS_SYSID`` != 0, state-changing messages (:data:`STATE_CHANGING`) and heartbeats
from any other system id are dropped too (commands and SET_MODE get COMMAND_ACK DENIED, as the
sender is then known: signed, or signing is off). Read-only requests from other systems are
still answered.

Nothing refused is answered to the sender when the refusal is about its signature (no ACK to an
unauthenticated peer). Refused requests (state-changing, and read-only ones not allowed unsigned)
are reported to every link by STATUSTEXT, at most one every :data:`REPORT_PERIOD_S` of wall time
while the totals change, as ``Refused: unsig N badsig N replay N sysid N`` (totals since start;
:meth:`Security.summary`); the counters are :attr:`Security.counters`. "replay" is pymavlink's
"old timestamp": a frame refused on its timestamp before its signature is looked at, so a forgery
with an old timestamp counts there too.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

MAVLINK_IFLAG_SIGNED = 1
KEY_FILE_NAME = "signing.key"
REPORT_PERIOD_S = 2.0
SEV_WARNING = 4
SEV_NOTICE = 5
MAV_RESULT_DENIED = 2
SET_MODE_MSG_ID = 11
#: MAVLink 2 signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC.
SIGNING_EPOCH_S = 1420070400

#: Messages that change the vehicle's state (or a protocol transaction's): never accepted
#: unsigned when signing is on, nor from another system id when MAV_GCS_SYSID is set.
STATE_CHANGING = frozenset({
    "COMMAND_LONG", "COMMAND_INT", "COMMAND_CANCEL", "SET_MODE",
    "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_WRITE_PARTIAL_LIST",
    "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MISSION_ACK",
    "PARAM_SET", "PARAM_EXT_SET",
    "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET",
    "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE", "SET_HOME_POSITION", "SET_GPS_GLOBAL_ORIGIN",
    "REQUEST_DATA_STREAM", "FILE_TRANSFER_PROTOCOL", "SETUP_SIGNING",
})
#: Requests that only read: may pass unsigned when MAV_UNSIGNED_RO = 1.
READ_ONLY = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
                       "MISSION_REQUEST_INT", "MISSION_REQUEST"})
#: Commands that only ask for information (REQUEST_MESSAGE, AUTOPILOT_CAPABILITIES, PROTOCOL_VERSION).
READ_ONLY_COMMANDS = frozenset({512, 519, 520})

COUNTER_NAMES = ("unsigned", "bad_signature", "replay", "sysid",  # refused state changes, by reason
                 "dropped_other",  # other unsigned/badly signed messages dropped (heartbeats, telemetry)
                 "unsigned_read",  # read-only requests served unsigned (MAV_UNSIGNED_RO = 1)
                 "signed_ok")      # messages with a good signature


def signing_timestamp_now(now_s: float | None = None) -> int:
    """The current MAVLink 2 signing timestamp (10 us units since 2015) from the wall clock."""
    t = time.time() if now_s is None else now_s
    return int(max(0.0, t - SIGNING_EPOCH_S) * 100_000)


class KeyFileError(ValueError):
    """A signing key file cannot be read or holds no usable key; the message names the file."""


def parse_key_text(text: str) -> bytes:
    """The 32-byte key of a key file's text: 64 hex digits are the key itself; any other first
    line is a passphrase, whose SHA-256 is the key (as MAVProxy's ``signing key PASSPHRASE``)."""
    line = text.strip().splitlines()[0].strip() if text.strip() else ""
    if not line:
        raise ValueError("empty (expected 64 hex digits or a passphrase)")
    if len(line) == 64:
        try:
            return bytes.fromhex(line)
        except ValueError:
            pass
    return hashlib.sha256(line.encode("utf-8")).digest()


def load_key_file(path: str | os.PathLike) -> bytes:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise KeyFileError(f"signing key {p}: cannot read: {getattr(e, 'strerror', None) or e}") from None
    try:
        return parse_key_text(text)
    except ValueError as e:
        raise KeyFileError(f"signing key {p}: {e}") from None


def save_key_file(path: str | os.PathLike, key: bytes) -> None:
    """Write ``key`` as 64 hex digits, atomically (tmp file in the same directory, mode 0600,
    fsync, ``os.replace``, directory fsync): a crash leaves the old key or the new one."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=p.name + ".", suffix=".tmp", dir=p.parent)
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(key.hex() + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(p.parent)


def remove_key_file(path: str | os.PathLike) -> None:
    p = Path(path)
    try:
        p.unlink()
    except FileNotFoundError:
        return
    _fsync_dir(p.parent)


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


#: ``configure(key or None, initial_timestamp, allow_unsigned_listeners)``: applies to every link.
LinkConfigurator = Callable[[bytes | None, int, bool], None]


class Security:
    """Signing state and policy of one vehicle (see the module docstring).

    ``key``: the active key (None = signing off); ``key_path``: where SETUP_SIGNING stores a new
    key (None = not persisted); ``configure_links``: puts a key on every link (None: the vehicle
    has no signing-capable link, e.g. in-process, and SETUP_SIGNING is refused)."""

    def __init__(self, params: Any, *, key: bytes | None = None, key_path: Path | None = None,
                 configure_links: LinkConfigurator | None = None,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        self.params = params
        self.key = key
        self.key_path = Path(key_path) if key_path is not None else None
        self.configure_links = configure_links
        self.wall_clock = wall_clock
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        self._reported: tuple[int, ...] = self._refusals()
        self._last_report_wall = -1e9
        if hasattr(params, "subscribe"):
            params.subscribe(self._on_param)

    # ------------------------------------------------------------------ state
    @property
    def signing_on(self) -> bool:
        return self.key is not None

    def allow_unsigned_read(self) -> bool:
        return self.params.get_int("MAV_UNSIGNED_RO") == 1

    def gcs_sysid(self) -> int:
        return self.params.get_int("MAV_GCS_SYSID")

    def apply(self, initial_timestamp: int | None = None) -> None:
        """(Re)configure every link with the current key and listener policy."""
        if self.configure_links is not None:
            ts = max(signing_timestamp_now(), int(initial_timestamp or 0))
            self.configure_links(self.key, ts, self.allow_unsigned_read())

    def _on_param(self, name: str, _value: float) -> None:
        if name == "MAV_UNSIGNED_RO" and self.signing_on:
            self.apply()

    def _refusals(self) -> tuple[int, ...]:
        c = self.counters
        return (c["unsigned"], c["bad_signature"], c["replay"], c["sysid"])

    def summary(self) -> str:
        """``Refused: unsig N badsig N replay N sysid N``, or ``Refused u/b/r/s N/N/N/N`` once the
        totals no longer fit STATUSTEXT's 50 characters."""
        u, b, r, s = self._refusals()
        text = f"Refused: unsig {u} badsig {b} replay {r} sysid {s}"
        return text if len(text) <= 50 else f"Refused u/b/r/s {u}/{b}/{r}/{s}"

    # ------------------------------------------------------------------ the gate
    def trusted(self, msg: Any) -> bool:
        """The message may count as the ground station's (refresh the GCS-loss timer): signing is
        off, or it is correctly signed (an admitted unsigned read request does not count)."""
        return not self.signing_on or bool(msg.get_signed())

    def admit(self, vehicle: Any, msg: Any, link_id: int, now_wall_s: float) -> bool:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return False
        ok = self._check(vehicle, msg, mtype, link_id)
        self._maybe_report(vehicle)
        if ok and mtype == "SETUP_SIGNING":
            self._setup_signing(vehicle, msg)
            return False
        return ok

    def _check(self, vehicle: Any, msg: Any, mtype: str, link_id: int) -> bool:
        c = self.counters
        changing = mtype in STATE_CHANGING
        if self.signing_on:
            if msg.get_signed():
                c["signed_ok"] += 1
            else:
                if (self.allow_unsigned_read() and (mtype in READ_ONLY or (
                        mtype in ("COMMAND_LONG", "COMMAND_INT") and msg.command in READ_ONLY_COMMANDS))):
                    c["unsigned_read"] += 1
                    return True
                if changing or mtype in READ_ONLY:
                    c[self._reason(msg)] += 1
                else:
                    c["dropped_other"] += 1
                return False
        gcs = self.gcs_sysid()
        if gcs and msg.get_srcSystem() != gcs and (changing or mtype == "HEARTBEAT"):
            if changing:
                c["sysid"] += 1
                if mtype in ("COMMAND_LONG", "COMMAND_INT"):
                    vehicle.ack(link_id, msg, int(msg.command), MAV_RESULT_DENIED)
                elif mtype == "SET_MODE":
                    vehicle.ack(link_id, msg, SET_MODE_MSG_ID, MAV_RESULT_DENIED)
            return False
        return True

    @staticmethod
    def _reason(msg: Any) -> str:
        if not msg._header.incompat_flags & MAVLINK_IFLAG_SIGNED:
            return "unsigned"
        return "replay" if getattr(msg, "_sig_fail", None) == "replay" else "bad_signature"

    def _maybe_report(self, vehicle: Any) -> None:
        now = self.wall_clock()
        refusals = self._refusals()
        if refusals == self._reported or now - self._last_report_wall < REPORT_PERIOD_S:
            return
        self._reported = refusals
        self._last_report_wall = now
        vehicle.text(self.summary(), SEV_WARNING)

    # ------------------------------------------------------------------ SETUP_SIGNING
    def _setup_signing(self, vehicle: Any, msg: Any) -> None:
        if not vehicle._for_us(msg):
            return
        if self.configure_links is None:
            vehicle.text("Signing: not available on this link", SEV_WARNING)
            return
        key = bytes(bytearray(msg.secret_key))[:32]
        ts = int(msg.initial_timestamp)
        if len(key) != 32 or (not any(key) and ts != 0):
            vehicle.text("Signing: bad SETUP_SIGNING refused", SEV_WARNING)
            return
        try:
            if not any(key):
                self.key = None
                if self.key_path is not None:
                    remove_key_file(self.key_path)
            else:
                if self.key_path is not None:
                    save_key_file(self.key_path, key)
                self.key = key
        except OSError as e:
            vehicle.text(f"Signing: key not stored: {e.strerror or e}"[:50], SEV_WARNING)
            return
        self.apply(ts)
        vehicle.text("Signing key set" if self.key else "Signing disabled", SEV_NOTICE)

