"""Issue 10's mocap floor at its hardest case: 0.1 kg lifting off into a 0.1 N (1 m/s^2) wind.

Before the rotor-lag thrust compensation (firmware_py/lib/mixer_lag.py) the lean into the wind
swung the rotors between ~20 and ~130 rad/s around a hover at 88 while the vehicle was 1 mm above
the ground; the lagged rotors lost up to a quarter of the weight, the vehicle touched down, the
contact levelled it and the observers read the snap as torque and the wind dropping: 45 / 55 / 28
mm on this flight, 36-620 mm over sensor seeds 0-5 (docs/control.md, "Rotor-lag thrust loss").

Margins are thin and said so: seed 0 (the study's case, the issue's floor) is 19.5 mm, and over
sensor seeds 0-5 the case is 17.3-22.3 mm, so the floor holds on the study's seed, not on every
seed. Seed 3 (545 mm before the compensation: a tumble with the gyro clipped) is held to the
spread's bound, 25 mm.

The fixed-point controller flies the same case with the integer compensator (FixedRotorLagCompensator)
in front of its integer mixer: seed 0 19.51 / 18.36 / 4.8 mm (float 19.51 / 18.36 / 4.8), the same
0.5 mm margin, so it is held to the same floor on the study's seed (one flight, ~11 s)."""

import pytest


@pytest.mark.slow  # one whole study flight each (thesis trajectory, ~7 s; asmc_fixed ~11 s)
@pytest.mark.parametrize("controller, seed, bound_m", [("asmc", 0, 0.02), ("asmc", 3, 0.025),
                                                       ("asmc_fixed", 0, 0.02)])
def test_mocap_0_1_kg_against_a_0_1_n_wind_meets_issue_10s_floor(controller: str, seed: int, bound_m: float):
    from sitl.sim import SimConfig, run

    r = run(SimConfig(controller=controller, mass_kg=0.1, wind_n=(-0.1, -0.1, -0.1), sensors="mocap",
                      seed=seed))
    m = r.metrics
    assert m["lifted_off"] and m["true_liftoff_s"] <= m["ref_start_s"] < m["true_liftoff_s"] + 0.1
    assert max(m["peak_error_m"].values()) <= bound_m, m["peak_error_m"]  # of the true position, per axis
