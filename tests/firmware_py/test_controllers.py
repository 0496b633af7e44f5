"""Closed-loop checks of each controller on a short trajectory at the mass extremes."""

import pytest

from firmware_py.lib.control import make_controller
from firmware_py.lib.control.asmc import attitude_from_force
from sitl.sim import SimConfig, run


def test_attitude_from_force_signs():
    # accelerating north needs nose down (negative pitch), east needs right roll (positive)
    roll, pitch = attitude_from_force(1.0, 0.0, -10.0, 0.0)
    assert pitch < 0 and abs(roll) < 1e-12
    roll, pitch = attitude_from_force(0.0, 1.0, -10.0, 0.0)
    assert roll > 0 and abs(pitch) < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("mass", [0.1, 6.0])
def test_asmc_short_trajectory_with_wind(mass):
    r = run(SimConfig(controller="asmc", mass_kg=mass, wind_n=(0.1, -0.1, 0.1), segment_s=10.0))
    m = r.metrics
    assert m["lifted_off"]
    assert max(m["peak_error_m"].values()) < 0.02
    assert m["peak_rotor_speed_rad_s"] <= 1000.0
    # it learned the mass (lumped with the vertical wind) at lift-off and kept it
    assert r.internals[-1]["mass_hat_kg"] == pytest.approx(mass + 0.1 / 9.8, rel=0.05)  # +z wind pushes down


@pytest.mark.slow
def test_smc_tracks_at_design_mass_and_chatters():
    r_smc = run(SimConfig(controller="smc", mass_kg=0.1, segment_s=10.0))
    r_asmc = run(SimConfig(controller="asmc", mass_kg=0.1, segment_s=10.0))
    assert max(r_smc.metrics["peak_error_m"].values()) < 0.05
    for k in ("U1", "U2", "U3"):
        assert r_smc.metrics["control_tv_per_s"][k] > 10 * r_asmc.metrics["control_tv_per_s"][k]


def test_smc_fails_far_from_its_design_mass():
    r = run(SimConfig(controller="smc", mass_kg=6.0, segment_s=10.0))
    assert max(r.metrics["peak_error_m"].values()) > 0.5


@pytest.mark.slow
def test_asmc_thesis_as_written_runs_on_thesis_model():
    r = run(SimConfig(controller="asmc_thesis", mass_kg=0.1, model="thesis", physics_hz=1000, inner_hz=1000,
                      outer_hz=1000, segment_s=10.0))
    assert r.metrics["peak_error_m"]["z"] < 0.05


def test_make_controller_rejects_unknown():
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("pid")


@pytest.mark.slow
def test_asmc_thesis_at_6kg_holds_altitude_but_loses_position():
    """As written (controller mass 0.1 kg), at 6 kg its integral surface recovers the altitude to
    tenths of a metre (thesis: 0.23 m) while its slow attitude poles lose the horizontal track."""
    r = run(SimConfig(controller="asmc_thesis", mass_kg=6.0, model="thesis", physics_hz=1000, inner_hz=1000,
                      outer_hz=1000, segment_s=10.0))
    pk = r.metrics["peak_error_m"]
    assert 0.05 < pk["z"] < 1.0
    assert pk["x"] > 1.0 and pk["y"] > 1.0
