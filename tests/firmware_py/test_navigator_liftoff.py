"""The reference on the ground follows the estimate horizontally (the lift-off kick, docs/estimation.md).

The controller's first position step at lift-off runs before the navigator sees ``airborne``; a
reference fixed at arming then kicks it by the estimate's wander on the ground (with GPS,
decimetres over a heavy vehicle's seconds of spool-up). That one-step kick made 4 of 30 gps flights
diverge with a filter that follows its fixes more (``gps_gm_fraction`` 0.5).
"""

from firmware_py.lib.trajectory import thesis_trajectory
from firmware_py.modules.navigator import Navigator, TrajectoryFollower


def _nav() -> Navigator:
    return Navigator(lambda: None)  # the ground stages do not read the limits


def test_follow_reference_on_the_ground_tracks_the_estimate_wander():
    nav = _nav()
    nav.follow(1.0, TrajectoryFollower(thesis_trajectory(20.0), offset_ned_m=(-0.9, -0.6, 0.0)), False)
    p0 = nav.reference(1.0).pos_ned_m
    for k in range(60):  # 6 s of spool-up while the estimate drifts 0.3 m north, 0.2 m east
        est = (-0.9 + 0.005 * k, -0.6 - 0.003 * k, -0.01)
        nav.update(1.0 + 0.1 * k, est, False)
        ref = nav.reference(1.0 + 0.1 * k).pos_ned_m
        assert abs(ref[0] - est[0]) < 1e-9 and abs(ref[1] - est[1]) < 1e-9
        assert ref[2] == p0[2]  # the height is the trajectory's
    nav.update(7.0, est, True)  # lift-off: the clock starts where the vehicle is
    assert nav.stage == "track"
    ref = nav.reference(7.0).pos_ned_m
    assert abs(ref[0] - est[0]) < 1e-9 and abs(ref[1] - est[1]) < 1e-9


def test_takeoff_hold_on_the_ground_tracks_the_estimate_wander():
    nav = _nav()
    nav.takeoff(1.0, (0.4, -0.2, 0.0), 1.0, False)
    nav.reference(1.0)
    nav.update(5.0, (0.7, -0.5, 0.02), False)
    p = nav.reference(5.0).pos_ned_m
    assert (round(p[0], 9), round(p[1], 9), p[2]) == (0.7, -0.5, 0.0)
