"""The HIL link over TCP, as PX4 connects to its simulator (``--sim tcp:HOST:4560``).

PX4's SITL is a TCP *client*: ``simulator_mavlink`` connects to the simulator (Gazebo's bridge,
jMAVSim, ...) listening on TCP port 4560 and retries until the simulator accepts; the simulator
sends HIL_SENSOR (lockstep on its ``time_usec``), HIL_GPS, ODOMETRY, and gets back
HIL_ACTUATOR_CONTROLS. This module gives both ends of that:

- :func:`connect` -- the firmware's end: a :class:`TcpHilLink` connected to ``tcp:HOST:PORT``,
  retrying every ``retry_s`` until the simulator listens (or ``timeout_s`` passes);
- :class:`TcpHilListener` -- the simulator's end (``python -m sitl.plant_proc --listen tcp:PORT``):
  listens and hands out one :class:`TcpHilLink` per accepted firmware connection.

:class:`TcpHilLink` has the interface of :class:`~firmware_py.hal.sitl.UdpHilLink` (``recv``,
``send_bytes``, ``fileno``, ``close``, ``port``, ``device``, ``mav``) plus ``reliable = True``
(the stream neither loses nor reorders, so the plant does not resend a step) and ``closed`` (the
peer went away: ``recv`` then waits its timeout and returns nothing, so the firmware's
sensor-timeout failsafe runs exactly as when a UDP plant falls silent). MAVLink frames are parsed
from the byte stream by pymavlink's parser, which keeps partial frames between reads.
"""

from __future__ import annotations

import select
import socket
import time
from typing import Any

from firmware_py.hal.sitl import HalError, parse_port

RECV_CHUNK = 65536
SEND_TIMEOUT_S = 1.0


def parse_tcp_endpoint(device: str) -> tuple[str, int]:
    """``tcp:HOST:PORT`` (or ``tcp:PORT``, host 127.0.0.1) -> (host, port)."""
    kind, sep, rest = device.partition(":")
    if kind != "tcp" or not sep or not rest:
        raise HalError(f"HIL link {device!r}: expected tcp:HOST:PORT")
    host, _, port_s = rest.rpartition(":")
    return host or "127.0.0.1", parse_port(device, port_s)


class TcpHilLink:
    """One connected HIL stream (either end); see the module docstring."""

    reliable = True

    def __init__(self, sock: socket.socket, *, mav: Any, device: str) -> None:
        self.sock = sock
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.mav = mav
        self.mav.robust_parsing = True
        self.device = device
        self.port = sock.getsockname()[1]
        self.peer = sock.getpeername()
        self.closed = False

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self, timeout_s: float) -> list[Any]:
        """Decoded messages of everything pending; waits up to ``timeout_s`` for the first bytes."""
        out: list[Any] = []
        if self.closed:
            if timeout_s > 0.0:
                time.sleep(timeout_s)
            return out
        r, _, _ = select.select((self.sock,), (), (), max(0.0, timeout_s))
        if not r:
            return out
        parse = self.mav.parse_buffer
        while True:
            try:
                data = self.sock.recv(RECV_CHUNK)
            except BlockingIOError:
                return out
            except OSError:
                data = b""
            if not data:  # the peer closed (or reset) the connection
                self.closed = True
                return out
            msgs = parse(data)
            if msgs:
                out.extend(msgs)

    def send_bytes(self, buf: bytes) -> None:
        if self.closed:
            return
        try:
            # a step's frames go out whole (a few hundred bytes); a peer that stops reading for
            # SEND_TIMEOUT_S counts as gone rather than blocking this process for ever
            self.sock.settimeout(SEND_TIMEOUT_S)
            self.sock.sendall(buf)
        except OSError:  # socket.timeout included
            self.closed = True
        finally:
            if not self.closed:
                self.sock.setblocking(False)

    def close(self) -> None:
        self.closed = True
        self.sock.close()


def connect(device: str, *, mav: Any, timeout_s: float = 60.0, retry_s: float = 0.2,
            on_wait=None) -> TcpHilLink:
    """The firmware's end: connect to the simulator at ``tcp:HOST:PORT``, retrying every
    ``retry_s`` while it does not listen yet; ``on_wait(text)`` is told once a second."""
    host, port = parse_tcp_endpoint(device)
    deadline = time.monotonic() + timeout_s
    next_notice = time.monotonic() + 1.0
    while True:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.connect((host, port))
            return TcpHilLink(sock, mav=mav, device=device)
        except OSError as e:
            sock.close()
            now = time.monotonic()
            if now >= deadline:
                raise HalError(f"HIL link {device!r}: no simulator accepted the connection within "
                               f"{timeout_s:g} s ({e.strerror or e})") from None
            if on_wait is not None and now >= next_notice:
                on_wait(f"waiting for the simulator to accept the connection on {device}")
                next_notice = now + 1.0
            time.sleep(retry_s)


class TcpHilListener:
    """The simulator's end: listens on ``tcp:HOST:PORT`` (port 0: a free one, see ``port``)."""

    def __init__(self, device: str) -> None:
        host, port = parse_tcp_endpoint(device)
        self.device = device
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
            self.sock.listen(1)
        except OSError as e:
            self.sock.close()
            raise HalError(f"HIL link {device!r}: cannot listen: {e.strerror or e}") from None
        self.port = self.sock.getsockname()[1]

    def accept(self, timeout_s: float, *, mav: Any) -> TcpHilLink | None:
        """The next firmware connection, or None if none came within ``timeout_s``."""
        r, _, _ = select.select((self.sock,), (), (), max(0.0, timeout_s))
        if not r:
            return None
        try:
            conn, _addr = self.sock.accept()
        except OSError:
            return None
        try:
            return TcpHilLink(conn, mav=mav, device=self.device)
        except OSError:  # the peer reset the connection right after connecting
            conn.close()
            return None

    def close(self) -> None:
        self.sock.close()
