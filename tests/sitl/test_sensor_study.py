"""The sensor study's TV comparison (issue 10's floor: asmc no rougher than smc on every channel)."""

from __future__ import annotations

import math

from sitl.sensor_study import tv_ratios


def _row(profile: str, ctl: str, mass: float, tv: tuple[float, float, float, float]) -> dict:
    return {"profile": profile, "controller": ctl, "mass_kg": mass,
            "control_tv_per_s": dict(zip(("U1", "U2", "U3", "U4"), tv))}


def test_tv_ratios_pair_smc_with_asmc_at_0_1_kg_per_profile():
    rows = [_row("gps", "asmc", 0.1, (1.0, 0.4, 0.2, 0.0)), _row("gps", "smc", 0.1, (10.0, 0.2, 0.2, 1.0)),
            _row("gps", "asmc", 6.0, (99.0, 99.0, 99.0, 99.0)),  # another mass: not part of the pair
            _row("white", "asmc", 0.1, (1.0, 1.0, 1.0, 1.0))]  # no smc flight: no ratio
    r = tv_ratios(rows)
    assert list(r) == ["gps"]
    assert r["gps"]["U1"] == 10.0 and r["gps"]["U2"] == 0.5 and r["gps"]["U3"] == 1.0
    assert math.isinf(r["gps"]["U4"])  # asmc flat on a channel: never the rougher one
