"""``python -m sitl.sim --mission FILE --out DIR``: a mission flown in-process through the firmware,
written as a .tlog that the ground station's report reads unchanged."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # starts processes / flies whole missions (make test-fast skips it)

ROOT = Path(__file__).resolve().parents[2]
SQUARE = ROOT / "ground_station" / "missions" / "square.waypoints"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_mission_in_process_then_report(tmp_path):
    r = _run("sitl.sim", "--mission", str(SQUARE), "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout.strip().splitlines()[-1])
    assert row["completed"] and row["items_reached"] == [1, 2, 3, 4, 5, 6, 7]
    assert row["sim_time_s"] > 20.0
    rep = _run("ground_station", "report", str(tmp_path / "flight.tlog"), "--out", str(tmp_path / "report"))
    assert rep.returncode == 0, rep.stderr
    s = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert s["completed"] is True and s["mission_items"] == 8
    assert (tmp_path / "report" / "position.png").stat().st_size > 10_000
    # the plant log has one row per 400 Hz step of the flight
    rows = (tmp_path / "plant.csv").read_text().splitlines()
    assert len(rows) > 400 * 15


def test_bad_input_one_line_nonzero(tmp_path):
    r = _run("sitl.sim", "--mission", str(tmp_path / "missing.waypoints"), "--out", str(tmp_path))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "no such mission file" in r.stderr
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\tnan\t39.27\t1712\t1\n")
    r = _run("sitl.sim", "--mission", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode != 0 and r.stderr.strip().count("\n") == 0, r.stderr
    r = _run("sitl.sim", "--mission", str(SQUARE), "--out", str(tmp_path), "--param", "NOPE")
    assert r.returncode == 2 and "NAME=VALUE" in r.stderr
