"""Straight-leg analysis (other autopilots): which target a position sample belongs to."""

from ground_station.legs import waypoint_entries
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
