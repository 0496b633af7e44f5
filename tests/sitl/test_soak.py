"""``python -m sitl.soak`` (issue 9): a soak whose vehicle refuses to arm says why and stops.

Issue 9's 30-minute soak "stalled" at 1557.4 s: the firmware's default 5 Ah simulated battery was
empty, the critical-battery failsafe had landed the vehicle in LAND, and every arm was refused;
the soak looped on upload/arm without listening, its clock (ATTITUDE, read only while it listens)
stood still and it blamed the lockstep. Here the battery is small enough to empty in the first
mission: the soak must report the vehicle's reason, find the simulated clock still running, and
exit with code 1, through a real ``python -m sitl`` (two processes, UDP on 127.0.0.1).
"""

from __future__ import annotations

import json

import pytest

from sitl import soak


@pytest.mark.slow
def test_soak_stops_on_a_refused_arm_with_the_battery_reason(capsys) -> None:
    rc = soak.main(["--sim-minutes", "10", "--battery-mah", "60", "--json"])
    out = capsys.readouterr().out
    fig = json.loads(out.strip().splitlines()[-1])
    assert rc == 1, out
    assert fig["stopped"].startswith("arming refused: PreArm: battery low"), out
    assert "simulated time still running" in fig["stopped"], out
    assert "stalled" not in out
    assert fig["completed"] >= 1 and fig["sim_time_s"] < 600.0
