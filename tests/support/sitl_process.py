"""The one SITL launcher of the test suite: ``python -m sitl`` as a subprocess on loopback.

``SitlProcess(tmp, *extra, n_links=1, speedup="max")`` starts ``python -m sitl --speedup S
--state-dir TMP/state --out udpout:127.0.0.1:P ...`` with one free UDP port per GCS link
(``ports``, or the given ones; ``connect`` is the pymavlink string a ground station listens
with on the first), stdout/stderr in files under ``tmp``, and reads the children's pids from its first line.
Without ``--sensors`` in ``extra`` it adds ``--sensors ideal`` (the protocol, failsafe and interop
tests assert figures of flights on the truth); ``sensors=None`` leaves ``python -m sitl``'s default
(gps).
``stop()`` sends SIGTERM, waits (kills after 15 s), checks that the plant and firmware children
are gone, and returns ``(exit code, stdout, stderr)``; it is idempotent. Use it as a context
manager or through the ``sitl_process`` fixture of ``tests/conftest.py``, which stops every
launcher a test started.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from sitl.__main__ import free_udp_port, parse_child_pids

ROOT = Path(__file__).resolve().parents[2]


class SitlProcess:
    def __init__(self, tmp: Path, *extra: str, n_links: int = 1, speedup: str = "max",
                 state_dir: Path | None = None, ports: list[int] | None = None,
                 sensors: str | None = "ideal") -> None:
        tmp = Path(tmp)
        tmp.mkdir(parents=True, exist_ok=True)
        self.tmp = tmp
        self.ports = list(ports) if ports else [free_udp_port() for _ in range(n_links)]
        self.port = self.ports[0]
        self.connect = f"udpin:127.0.0.1:{self.port}"
        self.state_dir = state_dir if state_dir is not None else tmp / "state"
        self.out_path = tmp / f"sitl_{self.port}.out"
        self.err_path = tmp / f"sitl_{self.port}.err"
        # protocol tests fly on the truth; ``sensors=None``: python -m sitl's default (gps)
        if not any(a == "--sensors" or a.startswith("--sensors=") for a in extra):
            extra = (*extra, "--sensors", sensors) if sensors else extra
        cmd = [sys.executable, "-m", "sitl", "--speedup", speedup, "--state-dir", str(self.state_dir), *extra]
        for p in self.ports:
            cmd += ["--out", f"udpout:127.0.0.1:{p}"]
        self._out = open(self.out_path, "w")  # noqa: SIM115
        self._err = open(self.err_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=self._out, stderr=self._err, text=True)
        self.result: tuple[int, str, str] | None = None
        self.child_pids = self._read_pids()

    def _read_pids(self) -> list[int]:
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            pids = parse_child_pids(self.out_path.read_text())
            if pids is not None:
                return pids
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        self.stop()
        raise AssertionError(f"python -m sitl did not report its children: {self.stderr()[-800:]}")

    def stdout(self) -> str:
        return self.out_path.read_text()

    def stderr(self) -> str:
        return self.err_path.read_text()

    def stop(self) -> tuple[int, str, str]:
        if self.result is not None:
            return self.result
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        alive = []
        for pid in getattr(self, "child_pids", []):
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                continue
            alive.append(pid)
            os.kill(pid, signal.SIGKILL)  # ours: started by our python -m sitl
        self._out.close()
        self._err.close()
        self.result = (rc, self.stdout(), self.stderr())
        assert not alive, f"children still running after python -m sitl stopped: {alive}"
        return self.result

    def __enter__(self) -> SitlProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
