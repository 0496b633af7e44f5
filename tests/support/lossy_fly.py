"""``.venv/bin/python tests/support/lossy_fly.py [--flights 10] [--drop 0.3] [--seed 1]``: the
project's ground station flies a mission against ``python -m sitl --speedup max`` through the
fault-injecting proxy (``faultlink.py``: the same drop probability both ways), one fresh SITL per
flight. A benchmark script (prints figures, no assertions): flights completed (``fly`` exit 0),
wall time per flight, and the ground station's last line when it failed.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from faultlink import FaultLink, FaultProfile  # this script's directory
from sitl_process import ROOT, SitlProcess

MISSION = ROOT / "ground_station" / "missions" / "square.waypoints"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=10)
    ap.add_argument("--drop", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    ok, walls, fails = 0, [], []
    for k in range(a.flights):
        tmp = Path(tempfile.mkdtemp(prefix="lossyfly_"))
        prof = FaultProfile(drop=a.drop)
        link = FaultLink(up=prof, down=prof, seed=a.seed + k)
        s = SitlProcess(tmp, ports=[link.server_port])
        try:
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "ground_station", "--connect",
                                f"udpout:127.0.0.1:{link.client_port}", "fly", str(MISSION), "--log",
                                str(tmp / "f.tlog")], cwd=ROOT, capture_output=True, text=True, timeout=600)
            dt = time.monotonic() - t0
        finally:
            s.stop()
            link.close()
        walls.append(dt)
        done = r.returncode == 0
        ok += done
        last = (r.stderr.strip() or r.stdout.strip()).splitlines()[-1:] if not done else []
        if not done:
            fails.append(last)
        print(f"flight {k + 1}: {'completed' if done else 'FAILED rc ' + str(r.returncode)} in {dt:.1f} s "
              f"{last}", flush=True)
    print(f"lossy fly, {a.drop:.0%} drop both ways: {ok}/{a.flights} completed; wall per flight median "
          f"{statistics.median(walls):.1f} s, max {max(walls):.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
