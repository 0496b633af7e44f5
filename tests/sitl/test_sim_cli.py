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


def test_mission_in_process_row_then_report(tmp_path):
    r = _run("sitl.sim", "--mission", str(SQUARE), "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout.strip().splitlines()[-1])  # the flight's campaign row
    assert row["status"] == "ok" and row["completed"] and not row["diverged"]
    assert row["items_reached"] == [1, 2, 3, 4, 5, 6, 7] and row["mission_items"] == 8
    assert row["case"]["trajectory"] == str(SQUARE) and row["sim_s"] > 20.0 and row["wall_s"] > 0
    for k in ("peak_error_m", "rms_error_m"):
        assert set(row[k]) == {"x", "y", "z", "3d"} and all(0 <= v < 0.5 for v in row[k].values())
    assert row["peak_error_m"]["3d"] > 0 and row["saturated"] in (True, False)
    assert json.loads((tmp_path / "row.json").read_text()) == row
    rep = _run("ground_station", "report", str(tmp_path / "flight.tlog"), "--out", str(tmp_path / "report"))
    assert rep.returncode == 0, rep.stderr
    s = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert s["completed"] is True and s["mission_items"] == 8
    assert (tmp_path / "report" / "position.png").stat().st_size > 10_000
    # the report's tracking error (25 Hz telemetry) is the row's (every 400 Hz step) within 1 cm
    assert abs(s["tracking_error"]["max_m"] - row["peak_error_m"]["3d"]) < 0.01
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


def test_study_flight_flags_json_row(tmp_path):
    """Every campaign dimension is a flag; --json's last line is the flight's row."""
    args = ("sitl.sim", "--trajectory", "square", "--segment-s", "2", "--mass", "1.2", "--gust", "0.1", "2",
            "--payload-step", "4", "0.9", "--rotor-efficiency", "1", "0.9", "1", "1",
            "--wind", "0.05", "0", "0", "--seed", "7", "--out", str(tmp_path / "f"), "--json")
    r = _run(*args)
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout.strip().splitlines()[-1])
    for k in ("peak_error_m", "rms_error_m"):
        assert set(row[k]) == {"x", "y", "z", "3d"} and all(v >= 0 for v in row[k].values())
    assert row["peak_error_m"]["3d"] >= max(row["peak_error_m"][a] for a in "xyz")
    assert row["completed"] is True and row["diverged"] is False and row["saturated"] in (True, False)
    assert row["sim_s"] > 12.0 and row["wall_s"] > 0
    c = row["case"]
    assert (c["mass_kg"], c["gust_sigma_n"], c["payload_step_s"], c["payload_kg"], c["seed"]) == (
        1.2, [0.1, 0.1, 0.1], 4.0, 0.9, 7)
    assert c["rotor_efficiency"] == [1.0, 0.9, 1.0, 1.0]
    assert json.loads((tmp_path / "f" / "row.json").read_text())["id"] == row["id"]
    assert (tmp_path / "f" / "flight.png").stat().st_size > 10_000
    # the same flags give the same flight; another seed other gusts
    def flight(*a):
        row_ = json.loads(_run(*a).stdout.strip().splitlines()[-1])
        return {k: v for k, v in row_.items() if k != "wall_s"}

    assert flight(*args) == {k: v for k, v in row.items() if k != "wall_s"}
    other = flight(*[("8" if a == "7" else a) for a in args])
    assert other["case"]["seed"] == 8 and other["peak_error_m"] != row["peak_error_m"]


@pytest.mark.parametrize("bad", [("--gust", "0.1"), ("--rotor-efficiency", "0", "1", "1", "1"),
                                 ("--latency-ms", "20"), ("--payload-step", "3", "-1"), ("--segment-s", "0"),
                                 ("--inertia", "0.01", "0", "0.02"), ("--vibration", "3"),
                                 ("--sensors", "gps", "--vibration", "-1")])
def test_study_flight_bad_input_one_line(bad, capsys):
    from sitl.sim import main

    assert main(["--trajectory", "square", *bad]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and err.startswith("sim: "), err


def test_study_flight_unknown_parameter_fails_one_line():
    r = _run("sitl.sim", "--trajectory", "square", "--segment-s", "1", "--param", "NO_SUCH_PARAM=1")
    assert r.returncode == 1 and r.stderr.strip().count("\n") == 0 and "NO_SUCH_PARAM" in r.stderr
