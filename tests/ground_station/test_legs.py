"""Straight-leg analysis (other autopilots): which target a position sample belongs to."""

from ground_station.legs import completed, waypoint_entries
from ground_station.record import FlightRecord
from ground_station.reference import Target


def test_previous_flights_mission_current_does_not_hide_the_first_waypoints():
    # the vehicle still reports the last item of the previous flight (seq 4) until the new mission
    # starts at t = 10 s; the new flight then goes 1 (takeoff) -> 2 -> 3 -> 4 (land)
    rec = FlightRecord()
    rec.current = [(8.0, 4), (10.1, 1), (11.0, 2), (13.0, 3), (15.0, 4)]
    rec.reached = [(11.0, 1), (13.0, 2), (15.0, 3)]
    targets = [Target(1, 22, (0.0, 0.0, 10.0)), Target(2, 16, (20.0, 0.0, 10.0)),
               Target(3, 16, (40.0, 0.0, 10.0)), Target(4, 21, (40.0, 0.0, 0.0))]
    t_s = [9.0 + 0.25 * k for k in range(40)]
    pos = []
    for t in t_s:  # takeoff 10..11 s, then 10 m/s north, at 40 m from 15 s
        if t < 11.0:
            pos.append((0.0, 0.0, max(0.0, 10.0 * (t - 10.0))))
        else:
            pos.append((min(40.0, 10.0 * (t - 11.0)), 0.0, 10.0))
    wps = waypoint_entries(rec, targets, t_s, pos, (10.0, 18.0), 2.0)
    by_seq = {w["seq"]: w for w in wps}
    assert by_seq[2]["started"] and by_seq[2]["miss_distance_m"] < 1e-9
    assert by_seq[2]["within_acceptance_radius"] and by_seq[3]["within_acceptance_radius"]


def _landing_record(current, reached):
    rec = FlightRecord()
    rec.current, rec.reached = current, reached
    return rec


LAND_TARGETS = [Target(1, 22, (0.0, 0.0, 10.0)), Target(2, 16, (20.0, 0.0, 10.0)),
                Target(3, 16, (40.0, 0.0, 10.0)), Target(4, 21, (40.0, 0.0, 0.0))]


def test_a_lost_mission_current_of_the_final_land_does_not_lose_the_flight():
    # 40 m/s, 30 % loss: the only MISSION_CURRENT naming the LAND (4), sent on the change, was lost;
    # the next one came after the disarm (t_end 8.41). The vehicle did report reaching item 3,
    # after which ArduCopter flies the LAND: the mission completed.
    rec = _landing_record([(6.56, 1), (6.82, 2), (7.38, 3), (8.46, 4)], [(8.0, 3)])
    assert completed(rec, LAND_TARGETS, 8.41)
    assert completed(rec, LAND_TARGETS, 8.41, 6.35)


def test_completion_still_needs_evidence_that_the_land_became_current_in_this_mission():
    # disarmed after item 2: neither item 3 reached nor the LAND current before the disarm
    rec = _landing_record([(6.56, 1), (6.82, 2), (8.46, 4)], [(6.8, 1), (7.3, 2)])
    assert not completed(rec, LAND_TARGETS, 8.41, 6.35)
    # item 3 reached and the LAND current only in the previous flight (before this mission's start)
    rec = _landing_record([(2.0, 4), (6.56, 1), (6.82, 2)], [(1.5, 3), (6.8, 1), (7.3, 2)])
    assert not completed(rec, LAND_TARGETS, 8.41, 6.35)
    # the LAND current inside the window: completed as before
    rec = _landing_record([(6.56, 1), (6.82, 2), (7.38, 3), (8.1, 4)], [])
    assert completed(rec, LAND_TARGETS, 8.41, 6.35)
