"""A small seeded lossy UDP proxy for the ground-station tests (loopback only).

    vehicle --udp--> proxy.vehicle_port ==(drop p)==> 127.0.0.1:gcs_port (the GCS's udpin)
    GCS reply --> proxy (it is the GCS's peer) ==(drop p)==> the vehicle's address

Each datagram is dropped with probability `drop` in each direction, from `random.Random(seed)`.
"""

from __future__ import annotations

import random
import select
import socket
import threading


class LossyLink:
    def __init__(self, gcs_port: int, drop: float, seed: int = 1) -> None:
        self.gcs_addr = ("127.0.0.1", gcs_port)
        self.drop = drop
        self.rng = random.Random(seed)
        self.from_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.from_vehicle.bind(("127.0.0.1", 0))
        self.vehicle_port = self.from_vehicle.getsockname()[1]
        self.vehicle_addr: tuple[str, int] | None = None
        self.passed = [0, 0]
        self.dropped = [0, 0]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        s = self.from_vehicle
        while not self._stop.is_set():
            r, _w, _x = select.select([s], [], [], 0.05)
            if not r:
                continue
            try:
                data, addr = s.recvfrom(65536)
            except OSError:
                continue
            up = addr != self.gcs_addr  # from the vehicle, towards the GCS
            if up:
                self.vehicle_addr = addr
            k = 0 if up else 1
            if self.rng.random() < self.drop:
                self.dropped[k] += 1
                continue
            dest = self.gcs_addr if up else self.vehicle_addr
            if dest is None:
                continue
            try:
                s.sendto(data, dest)
                self.passed[k] += 1
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.from_vehicle.close()
