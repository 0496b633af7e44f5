"""Rotor saturation at 6 kg on a too-fast trajectory (issue 12, docs/control.md "Saturation and
wind-up"): the aggressive trajectory with 2 s segments saturates the 6 kg vehicle's rotors; the
flight must stay bounded (before sat12: 18.6 m off, roll +79 deg; asmc_fixed 0.41 m, 74 deg)."""

from __future__ import annotations

import math

import pytest

from sitl.sim import SimConfig, run

pytestmark = pytest.mark.slow  # whole flights (make test-fast skips them)


@pytest.mark.parametrize("controller", ["asmc", "asmc_fixed"])
def test_6kg_2s_aggressive_bounded(controller):
    r = run(SimConfig(controller=controller, trajectory="aggressive", mass_kg=6.0, segment_s=2.0))
    m = r.metrics
    assert m["saturated"]  # the case does exercise the saturation handling
    pk = m["peak_error_m"]
    # 0.17 / 0.12 / 0.04 m measured: what the 35 deg tilt limit costs every mass on this trajectory
    assert max(pk["x"], pk["y"], pk["z"]) < 0.3, pk
    tilt_deg = max(math.degrees(math.acos(min(1.0, math.cos(e[0]) * math.cos(e[1])))) for e in r.euler_rad)
    assert tilt_deg < 55.0  # 48 deg measured (the light vehicles: 41-46 deg)
