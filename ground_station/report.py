"""Flight record, analysis and report (PNG figures, summary.json, summary.md).

Design
------
`FlightRecord.feed(msg)` takes decoded pymavlink messages one at a time, from a live link
(`fly` feeds it from its receive loop) or from a log (`read_log()` opens the .tlog with
``mavlink_defs.mavlink_connection`` and feeds every message): one reader for both.

Time base: VEHICLE time (seconds since the vehicle booted), taken from the last `time_boot_ms`
(ATTITUDE, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ...) or `time_usec` of our dialect messages
(ASMC_STATUS, ROTOR_STATUS: since boot) seen. Messages without a time stamp (MISSION_CURRENT,
MISSION_ITEM_REACHED, HEARTBEAT) get the vehicle time of the last stamped message. This keeps the
rebuilt reference right when the SITL runs faster or slower than the wall clock.

Mission: the vehicle's MISSION_ITEM_INT (a complete 0..count-1 set, e.g. from the verify download
of `fly`) is the mission; if the log holds none, the items the ground station uploaded are used.
Item 0 is home (ArduPilot convention). Frame for everything: north, east, up [m] from home;
actual position from GLOBAL_POSITION_INT (lat/lon, relative_alt), else LOCAL_POSITION_NED.

Planned reference (the vehicle's mission executor, rebuilt with the navigator's own code,
firmware_py.modules.navigator ``plan_segment`` and ``final_descent``): between consecutive
navigation targets the navigator's rest-to-rest minimum-jerk segment (duration from
``min_duration_s`` on the distance and the vertical distance, MIS_SPEED_M_S, MIS_VZ_M_S,
MIS_ACC_M_S2); parameters from PARAM_VALUE in the log, else the firmware defaults (the summary
says which). Targets: TAKEOFF climbs to its altitude
above the previous position, WAYPOINT/LOITER_TIME go to their position, LAND descends to the
ground at its position (previous position when lat/lon are 0), RTL goes to home on the ground
(the vehicle's real RTL climbs first; the reference here is a straight approximation),
DO_CHANGE_SPEED changes the speed of the following segments, DO_JUMP is not followed. Segment k
starts when the vehicle's MISSION_CURRENT first names item k (its own clock), and the reference
holds at the target until the next segment starts. The vehicle's own reference
(ASMC_STATUS.pos_ref_ned) is drawn too, and the largest gap between the two is reported.

Simulator truth and estimator (ground_station.analysis.estimate_vs_truth, ground_station.
report_estimator): SIM_STATE's truth is taken at the time of the SYSTEM_TIME its sender sent just
before it (the project's plant stamps every SIM_STATE so; else the vehicle's last time stamp) and
compared with the estimate interpolated to that instant (estimate_vs_truth.png); ESTIMATOR_STATUS
and the dialect's ESTIMATOR_INNOVATIONS give innovations.png (innovations with their gate bound,
test ratios) and summary.json's ``estimator``.

Figures use matplotlib's Agg backend (no display), constrained layout, labelled axes with units;
reference lines are dashed black/grey, actual solid colour.
"""

from ground_station.analysis import Analysis, actual_positions, analyse, vehicle_reference  # noqa: F401
from ground_station.figures import write_report  # noqa: F401
from ground_station.record import (  # noqa: F401
    ARDUCOPTER_MODES,
    COPTER_MODE_AUTO,
    FlightRecord,
    ReportError,
    mode_name,
    read_log,
)
from ground_station.reference import (  # noqa: F401
    NAV_PARAM_DEFAULTS,
    Segment,
    Target,
    build_reference,
    mission_targets,
)
from ground_station.summary import clean_json, summary_lines, summary_markdown  # noqa: F401
