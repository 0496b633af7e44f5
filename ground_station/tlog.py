"""Telemetry logs (.tlog): writer, raw reader, and the hook that records a live link.

Format
------
The standard MAVProxy/QGroundControl telemetry log: per packet an 8-byte big-endian unsigned
timestamp in microseconds since the Unix epoch, then the raw MAVLink packet bytes (v1 or v2,
signed or not), nothing else. pymavlink's ``mavutil.mavlink_connection("x.tlog")`` reads it and
takes the two low bits of the timestamp as a link id, so the writer clears them (as mavutil does).

Durability
----------
`TlogWriter` buffers writes and a daemon thread flushes the file every `flush_interval_s`
(default 0.5 s, always <= 1 s), and `write()` flushes too when the last flush is older than that.
A ground station killed with SIGKILL therefore leaves a log that is complete up to at most one
second before it died, except possibly one torn final record; the readers (ours and pymavlink's)
stop cleanly at a torn record.

Recording a link
----------------
`record_link(master, writer)` installs a message hook (every packet mavutil parses, BAD_DATA
excluded) and a send callback (every packet we send) on a pymavlink connection, so a log holds
both directions, as MAVProxy's do. Both can run on different threads: the writer is locked.

Reading
-------
`read_tlog(path)` yields `TlogRecord(t_us, packet)` by framing the packets itself (MAVLink
header length fields), without decoding: replay re-sends exactly the bytes that were logged.
Decoding is pymavlink's job (``mavlink_defs.mavlink_connection(path)`` for our dialect).
"""

from __future__ import annotations

import os
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

_TS = struct.Struct(">Q")
MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD


class TlogError(ValueError):
    """A .tlog cannot be read (one line, names the file and byte offset)."""


@dataclass(frozen=True)
class TlogRecord:
    """One logged packet: t_us = microseconds since the Unix epoch, packet = raw MAVLink bytes."""

    t_us: int
    packet: bytes

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6


def packet_length(header: bytes) -> int | None:
    """Total length in bytes of the MAVLink packet starting with `header` (>= 3 bytes), or None
    if the first byte is not a MAVLink magic."""
    if not header:
        return None
    if header[0] == MAGIC_V2:
        if len(header) < 3:
            raise ValueError("need 3 header bytes")
        signed = header[2] & 0x01
        return 10 + header[1] + 2 + (13 if signed else 0)
    if header[0] == MAGIC_V1:
        return 6 + header[1] + 2
    return None


class TlogWriter:
    """Append packets to a .tlog; thread-safe; flushed at least every `flush_interval_s` (<= 1 s)."""

    def __init__(
        self, path: str | os.PathLike[str], *, flush_interval_s: float = 0.5, append: bool = False
    ) -> None:
        if not 0.0 < flush_interval_s <= 1.0:
            raise ValueError(f"flush_interval_s must be in (0, 1] s, got {flush_interval_s}")
        self.path = Path(path)
        try:
            self._f: BinaryIO = open(self.path, "ab" if append else "wb")  # noqa: SIM115
        except OSError as exc:
            raise TlogError(f"{self.path}: cannot write log ({exc.strerror})") from None
        self._lock = threading.Lock()
        self._interval = flush_interval_s
        self._last_flush = time.monotonic()
        self._closed = False
        self.count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._flusher, name="tlog-flush", daemon=True)
        self._thread.start()

    def _flusher(self) -> None:
        while not self._stop.wait(self._interval):
            self.flush()

    def write(self, packet: bytes, t_us: int | None = None) -> None:
        """Log one raw packet; `t_us` defaults to now (wall clock, µs since the epoch)."""
        if t_us is None:
            t_us = int(time.time() * 1e6)
        rec = _TS.pack(int(t_us) & ~3) + bytes(packet)
        with self._lock:
            if self._closed:
                return
            self._f.write(rec)
            self.count += 1
            if time.monotonic() - self._last_flush >= self._interval:
                self._flush_locked()

    def write_many(self, packets: list[bytes], t_us: int | None = None) -> None:
        """Log several packets as adjacent records (no other writer's record between them)."""
        if t_us is None:
            t_us = int(time.time() * 1e6)
        stamp = _TS.pack(int(t_us) & ~3)
        with self._lock:
            if self._closed:
                return
            for packet in packets:
                if packet:
                    self._f.write(stamp + bytes(packet))
                    self.count += 1
            if time.monotonic() - self._last_flush >= self._interval:
                self._flush_locked()

    def _flush_locked(self) -> None:
        self._f.flush()
        self._last_flush = time.monotonic()

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._f.flush()
            try:
                os.fsync(self._f.fileno())
            except OSError:
                pass
            self._f.close()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def record_link(master: Any, writer: TlogWriter) -> None:
    """Log every packet received (message hook) and sent (send callback) on a mavutil link."""

    def on_recv(_conn: Any, msg: Any) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        buf = msg.get_msgbuf()
        if buf:
            writer.write(buf)

    def on_send(msg: Any, *_a: Any, **_k: Any) -> None:
        buf = msg.get_msgbuf()
        if buf:
            writer.write(buf)

    master.message_hooks.append(on_recv)
    master.mav.set_send_callback(on_send)


def read_tlog(path: str | os.PathLike[str], *, strict: bool = False) -> Iterator[TlogRecord]:
    """Yield the records of a .tlog. A torn final record (a killed writer) ends the iteration;
    bytes that are not a MAVLink packet raise TlogError if `strict`, else end it too."""
    path = Path(path)
    try:
        f = open(path, "rb")  # noqa: SIM115
    except FileNotFoundError:
        raise TlogError(f"{path}: file not found") from None
    except OSError as exc:
        raise TlogError(f"{path}: cannot read ({exc.strerror})") from None
    with f:
        offset = 0
        while True:
            head = f.read(8 + 3)
            if len(head) < 11:
                return
            (t_us,) = _TS.unpack(head[:8])
            n = packet_length(head[8:])
            if n is None:
                if strict:
                    raise TlogError(
                        f"{path}: byte {offset + 8}: 0x{head[8]:02x} is not a MAVLink packet start"
                    )
                return
            rest = f.read(n - 3)
            if len(rest) < n - 3:
                return
            yield TlogRecord(t_us=t_us, packet=head[8:] + rest)
            offset += 8 + n
