"""Issue 10's mocap floor at its hardest case: 0.1 kg lifting off into a 0.1 N (1 m/s^2) wind.

Before the rotor-lag thrust compensation (firmware_py/lib/mixer_lag.py) the lean into the wind
swung the rotors between ~20 and ~130 rad/s around a hover at 88 while the vehicle was 1 mm above
the ground; the lagged rotors lost up to a quarter of the weight, the vehicle touched down, the
contact levelled it and the observers read the snap as torque and the wind dropping: 45 / 55 / 28
mm on this flight, 36-620 mm over sensor seeds 0-5 (docs/control.md, "Rotor-lag thrust loss").

Since the faster torque observer after lift-off, the 3 /s spool-up and the 1 mm/s climb floor
(docs/control.md, "The first 0.3 s after lift-off") the case was 15.1-17.0 mm over sensor seeds 0-5
(17.3-22.3 before: seeds 1 and 5 above the floor, declared airborne 65 ms after the true lift-off
against 45 ms); since the warm-up holds the idle thrust (the lift-off 0.5 s later) 12.9-17.4 mm,
except seed 4 at 21.7 mm; since the take-off clearance grows with the lean the lift-off wind needs
(docs/control.md, "The lean-scaled take-off clearance") 13.5-17.4 mm, seed 4 16.3. Asserted on the
study's seed 0, on seed 1, the worst before, on seed 3 (a clipped-gyro tumble, 545 mm, before the
compensation) and on seed 4, at the issue's floor.

The fixed-point controller flies the same case with the integer compensator (FixedRotorLagCompensator)
in front of its integer mixer and the integer observer window, within 0.1 mm of the float: held to the
same floor on the study's seed (one flight, ~11 s)."""

import pytest


@pytest.mark.heavy  # started first under xdist (tests/conftest.py)
@pytest.mark.slow  # one whole study flight each (thesis trajectory, ~7 s; asmc_fixed ~11 s)
@pytest.mark.parametrize("controller, seed, bound_m", [("asmc", 0, 0.02), ("asmc", 1, 0.02),
                                                       ("asmc", 3, 0.02), ("asmc", 4, 0.02),
                                                       ("asmc_fixed", 0, 0.02)])
def test_mocap_0_1_kg_against_a_0_1_n_wind_meets_issue_10s_floor(controller: str, seed: int, bound_m: float):
    from sitl.sim import SimConfig, run

    r = run(SimConfig(controller=controller, mass_kg=0.1, wind_n=(-0.1, -0.1, -0.1), sensors="mocap",
                      seed=seed))
    m = r.metrics
    assert m["lifted_off"] and m["true_liftoff_s"] <= m["ref_start_s"] < m["true_liftoff_s"] + 0.1
    assert max(m["peak_error_m"].values()) <= bound_m, m["peak_error_m"]  # of the true position, per axis


@pytest.mark.slow  # one campaign flight (20 s segments, ~5 s)
def test_light_weak_rotor_lift_off_meets_issue_12s_floor_in_3d():
    """The robustness campaign's flight 0e54350bf348 (0.605 kg, rotor 2 at 80 %): 21.7 mm 3-D before
    the torque observer's lift-off window (15.6 mm per axis; the weak rotor tipped the vehicle
    +0.12 -> -0.13 rad in the first 0.25 s); 18.1 mm with the window, 7.5 mm with the window and the
    3 /s spool-up with its 1 mm/s climb floor (docs/control.md, "The first 0.3 s after lift-off")."""
    from sitl.sim import SimConfig, run

    r = run(SimConfig(mass_kg=0.6051128054630835, segment_s=20.0, rotor_efficiency=(1.0, 0.8, 1.0, 1.0),
                      seed=538476))
    m = r.metrics
    assert m["lifted_off"] and max(m["peak_error_m"].values()) <= 0.02
    assert m["peak_error_3d_m"] <= 0.02, m["peak_error_3d_m"]


@pytest.mark.slow  # one mission flight (~3 s)
def test_light_vehicle_on_the_default_parameters_lifts_off_after_the_warm_up():
    """``python -m sitl``'s defaults (MOT_SPIN_ARM 60 rad/s: 0.43 N of idle thrust) at 0.1 kg
    (0.98 N): with the 3 /s spool-up growing from arming the vehicle left the ground inside the
    lift-off test's 0.5 s warm-up and was declared airborne ~210 ms late, 0.095 m 3-D on the square
    mission (review, 2026-12-16); the warm-up now holds the idle thrust."""
    from pathlib import Path

    from sitl.sim import SimConfig, run_mission

    square = Path(__file__).resolve().parents[2] / "ground_station" / "missions" / "square.waypoints"
    r = run_mission(SimConfig(mass_kg=0.1, trajectory=str(square)))
    m = r.metrics
    assert m["completed"] and m["true_liftoff_s"] <= m["ref_start_s"] < m["true_liftoff_s"] + 0.05, m
    assert m["peak_error_3d_m"] <= 0.02, m["peak_error_3d_m"]


@pytest.mark.slow  # one campaign flight (20 s segments, ~5 s)
def test_light_vehicle_lifting_off_into_a_strong_gust_does_not_skim_the_ground():
    """The robustness campaign's worst gust_0.1kg flight (seed 413022; the gust at lift-off 0.28 N
    horizontal, 0.16 N up on a 0.98 N vehicle): with the 5 mm clearance it leant into the gust 1-5 mm
    above the ground, the lean's thrust swings put it down four times in the first second, each touch
    levelled it, 0.102 m per axis / 0.130 m 3-D. The lean-scaled clearance (19 mm here) keeps it up:
    0.041 / 0.0505 m (docs/control.md, "The lean-scaled take-off clearance")."""
    from sitl.plant import GustParams
    from sitl.sim import SimConfig, run

    r = run(SimConfig(mass_kg=0.1, segment_s=20.0, gust=GustParams(sigma_n=(0.1, 0.1, 0.1), tau_s=2.0),
                      seed=413022))
    m = r.metrics
    assert m["lifted_off"] and max(m["peak_error_m"].values()) <= 0.05, m["peak_error_m"]
    assert m["peak_error_3d_m"] <= 0.06, m["peak_error_3d_m"]
