"""A fault-injecting UDP proxy on 127.0.0.1 for tests: seeded drop, duplicate, reorder, corrupt
(bit flips), delay + jitter and periodic outages, independently per direction.

Topology::

    client  <-->  [client_port]  FaultLink  [server side socket]  <-->  server

* ``client_port``: the client sends here (e.g. pymavlink ``udpout:127.0.0.1:<client_port>``);
  the proxy answers the last address it heard a client datagram from.
* server side: give ``server_addr`` (the proxy sends the client's datagrams there), or leave it
  None and let the server send first to ``server_port`` (e.g. ``python -m sitl --out
  udpout:127.0.0.1:<server_port>``); the proxy then talks to the last address it heard from.

"up" is client -> server, "down" is server -> client. Each direction has its own
:class:`FaultProfile` and its own ``random.Random`` seeded from ``seed``, so a run is
reproducible up to the order in which datagrams arrive. One thread does everything (select on
both sockets and a timer heap for delayed datagrams); :meth:`close` (or the context manager)
stops it and closes the sockets. Counters per direction are in :attr:`stats`.
"""

from __future__ import annotations

import heapq
import itertools
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class FaultProfile:
    """Faults of one direction. Probabilities are per datagram, times in seconds."""

    drop: float = 0.0          # lost
    duplicate: float = 0.0     # delivered twice (the copy after `duplicate_gap_s`)
    reorder: float = 0.0       # held back by `reorder_hold_s`, so later datagrams overtake it
    corrupt: float = 0.0       # 1..3 random bits flipped
    delay_s: float = 0.0       # fixed one-way latency
    jitter_s: float = 0.0      # + uniform 0..jitter_s
    outage_every_s: float = 0.0  # an outage starts every outage_every_s (0 = never) ...
    outage_s: float = 0.0        # ... and lasts outage_s: everything is lost
    outage_phase_s: float = 0.0  # first outage starts at outage_phase_s after the link starts
    duplicate_gap_s: float = 0.0
    reorder_hold_s: float = 0.02

    def scaled(self, factor: float) -> FaultProfile:
        """The same profile with every time multiplied by `factor` (e.g. 0.1 for tests)."""
        return replace(self, delay_s=self.delay_s * factor, jitter_s=self.jitter_s * factor,
                       outage_every_s=self.outage_every_s * factor, outage_s=self.outage_s * factor,
                       outage_phase_s=self.outage_phase_s * factor,
                       duplicate_gap_s=self.duplicate_gap_s * factor,
                       reorder_hold_s=self.reorder_hold_s * factor)

    def in_outage(self, since_start_s: float) -> bool:
        if self.outage_every_s <= 0.0 or self.outage_s <= 0.0:
            return False
        t = since_start_s - self.outage_phase_s
        return t >= 0.0 and (t % self.outage_every_s) < self.outage_s


@dataclass
class DirectionStats:
    received: int = 0
    delivered: int = 0
    dropped: int = 0
    dropped_outage: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0


@dataclass
class _Dir:
    profile: FaultProfile
    rng: random.Random
    stats: DirectionStats = field(default_factory=DirectionStats)


class FaultLink:
    """The proxy (see the module docstring). Start with the constructor, stop with close()."""

    def __init__(self, *, up: FaultProfile, down: FaultProfile, seed: int,
                 server_addr: tuple[str, int] | None = None, host: str = "127.0.0.1") -> None:
        if host not in ("127.0.0.1", "localhost"):
            raise ValueError("FaultLink is for loopback tests only")
        self._client_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._server_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for s in (self._client_sock, self._server_sock):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # Linux caps it at rmem_max
            s.bind((host, 0))
            s.setblocking(False)
        self.client_port = self._client_sock.getsockname()[1]
        self.server_port = self._server_sock.getsockname()[1]
        self._server_addr = server_addr
        self._client_addr: tuple[str, int] | None = None
        self._dirs = {"up": _Dir(up, random.Random(f"{seed}/up")),
                      "down": _Dir(down, random.Random(f"{seed}/down"))}
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._tie = itertools.count()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="faultlink", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public
    @property
    def stats(self) -> dict[str, DirectionStats]:
        return {k: d.stats for k, d in self._dirs.items()}

    def set_profiles(self, *, up: FaultProfile | None = None, down: FaultProfile | None = None) -> None:
        """Change the faults while running (e.g. a clean link for a verification download)."""
        with self._lock:
            if up is not None:
                self._dirs["up"].profile = up
            if down is not None:
                self._dirs["down"].profile = down

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._client_sock.close()
        self._server_sock.close()

    def __enter__(self) -> FaultLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _run(self) -> None:
        socks = [self._client_sock, self._server_sock]
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = 0.05
            if self._heap:
                timeout = min(timeout, max(0.0, self._heap[0][0] - now))
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                return
            for s in ready:
                while True:
                    try:
                        data, addr = s.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # e.g. ICMP port unreachable reported on a UDP socket
                    if s is self._client_sock:
                        self._client_addr = addr
                        self._admit("up", data)
                    else:
                        if self._server_addr is None or addr != self._server_addr:
                            self._server_addr = addr
                        self._admit("down", data)
            self._release(time.monotonic())

    def _admit(self, direction: str, data: bytes) -> None:
        with self._lock:
            d = self._dirs[direction]
            p = d.profile
        st, rng = d.stats, d.rng
        st.received += 1
        now = time.monotonic()
        if p.in_outage(now - self._t0):
            st.dropped_outage += 1
            return
        if rng.random() < p.drop:
            st.dropped += 1
            return
        copies = 1
        if rng.random() < p.duplicate:
            copies = 2
            st.duplicated += 1
        for i in range(copies):
            buf = data
            if rng.random() < p.corrupt:
                buf = self._flip_bits(buf, rng)
                st.corrupted += 1
            at = now + p.delay_s + (rng.uniform(0.0, p.jitter_s) if p.jitter_s > 0.0 else 0.0)
            if i == 1:
                at += p.duplicate_gap_s
            if rng.random() < p.reorder:
                at += p.reorder_hold_s
                st.reordered += 1
            heapq.heappush(self._heap, (at, next(self._tie), direction, buf))

    @staticmethod
    def _flip_bits(data: bytes, rng: random.Random) -> bytes:
        if not data:
            return data
        b = bytearray(data)
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(b) * 8)
            b[i // 8] ^= 1 << (i % 8)
        return bytes(b)

    def _release(self, now: float) -> None:
        while self._heap and self._heap[0][0] <= now:
            _, _, direction, buf = heapq.heappop(self._heap)
            if direction == "up":
                sock, dest = self._server_sock, self._server_addr
            else:
                sock, dest = self._client_sock, self._client_addr
            if dest is None:
                continue  # nobody to deliver to yet (the other side has not spoken)
            try:
                sock.sendto(buf, dest)
                self._dirs[direction].stats.delivered += 1
            except OSError:
                pass
