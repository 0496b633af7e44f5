"""The bundled example missions, generated from local north/east/up waypoints around home.

    python -m ground_station.example_missions [--check]

writes ``ground_station/missions/{thesis,square,hop}.waypoints`` and ``thesis.plan`` (``--check``
exits 1 if a bundled file differs from what would be written). Waypoints are converted to
latitude/longitude with the vehicle's own local tangent plane (``firmware_py.lib.geo.LocalFrame``),
rounded to 1e-7 deg as MISSION_ITEM_INT carries them, so the vehicle flies to the local
points within ~1 cm. Home: Adama, Ethiopia (8.5400 N, 39.2700 E, 1712 m AMSL), where the thesis
was written. Altitudes are relative to home (frame GLOBAL_RELATIVE_ALT).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from firmware_py.lib.geo import LocalFrame
from ground_station.missionfile import MissionItem, with_home, write_plan, write_wpl

HOME = (8.54, 39.27, 1712.0)
MISSIONS_DIR = Path(__file__).resolve().parent / "missions"
NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF = 16, 21, 22
FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT = 0, 3

# (takeoff altitude m, [(north m, east m, up m), ...]); a landing follows the last waypoint
PATHS = {
    # thesis ch. 5: x 0 -> 4 -> 2 -> -2, y 0 -> 1 -> -3 -> 0, altitude 0 -> 1 -> 2 -> 4
    "thesis": (1.0, [(4.0, 1.0, 1.0), (2.0, -3.0, 2.0), (-2.0, 0.0, 4.0)]),
    # thesis fig. 5.12: a 2 m square at 2 m
    "square": (2.0, [(0.0, 0.0, 2.0), (2.0, 0.0, 2.0), (2.0, 2.0, 2.0), (0.0, 2.0, 2.0), (0.0, 0.0, 2.0)]),
    # a short hop: 1 m up, 1 m north, land
    "hop": (1.0, [(1.0, 0.0, 1.0)]),
}


def mission_items(name: str) -> list[MissionItem]:
    """Items without home (seq from 0): takeoff, waypoints, land."""
    takeoff_alt, wps = PATHS[name]
    frame = LocalFrame(*HOME)

    def geo(n: float, e: float) -> tuple[float, float]:
        lat, lon, _ = frame.to_global(n, e, 0.0)
        return round(lat, 7), round(lon, 7)

    items = []

    def add(cmd: int, n: float, e: float, up: float) -> None:
        lat, lon = geo(n, e)
        items.append(MissionItem(seq=len(items), frame=FRAME_GLOBAL_RELATIVE_ALT, command=cmd, current=0,
                                 autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                                 x=lat, y=lon, z=up))

    add(NAV_TAKEOFF, 0.0, 0.0, takeoff_alt)
    for n, e, up in wps:
        add(NAV_WAYPOINT, n, e, up)
    n, e, _ = wps[-1]
    add(NAV_LAND, n, e, 0.0)
    return items


def write_all(out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in PATHS:
        p = out_dir / f"{name}.waypoints"
        write_wpl(p, with_home(mission_items(name), HOME))
        paths.append(p)
    p = out_dir / "thesis.plan"
    write_plan(p, mission_items("thesis"), HOME)
    paths.append(p)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ground_station.example_missions", description=__doc__)
    ap.add_argument("--check", action="store_true", help="fail if the bundled files are stale")
    a = ap.parse_args(argv)
    if not a.check:
        for p in write_all(MISSIONS_DIR):
            print(f"wrote {p}")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        stale = []
        for p in write_all(Path(tmp)):
            bundled = MISSIONS_DIR / p.name
            if not bundled.exists() or bundled.read_bytes() != p.read_bytes():
                stale.append(p.name)
    if stale:
        print(f"stale example missions: {', '.join(stale)} (run python -m ground_station.example_missions)")
        return 1
    print("example missions up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
