"""ESTIMATOR_INNOVATIONS (asmc.xml, id 46003): free id and name, MAVLink 2 round trip with NaN."""

from __future__ import annotations

import glob
import math
import re
from pathlib import Path

import mavlink_defs

ASMC = mavlink_defs.load_dialect()


def test_id_and_name_are_ours_alone():
    import pymavlink

    stock = Path(pymavlink.__file__).parent / "dialects" / "v20"
    used = set()
    for f in glob.glob(str(stock / "*.xml")):
        used |= {(int(i), n) for i, n in re.findall(r'<message\s+id="(\d+)"\s+name="(\w+)"',
                                                    Path(f).read_text(encoding="utf-8"))}
    assert len(used) > 300
    msgid = ASMC.MAVLINK_MSG_ID_ESTIMATOR_INNOVATIONS
    assert msgid == 46003 and msgid in mavlink_defs.MSG_ID_RANGE
    assert all(i != msgid and n != "ESTIMATOR_INNOVATIONS" for i, n in used)


def test_round_trip_keeps_values_and_nan():
    tx = ASMC.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = ASMC.MAVLink(None, srcSystem=255, srcComponent=190)
    nan = math.nan
    msg = tx.estimator_innovations_encode(
        12_345_678, [0.5, -0.25, 1.5], [0.0625, 0.0625, 0.25], [0.125, 0.0, -0.5], [0.01, 0.01, 0.02],
        [nan, nan, nan], [nan, nan, nan], -0.75, 0.03125, 5.0, 123, 0, 4_000_000_000)
    got = rx.parse_buffer(msg.pack(tx))[0]
    assert got.get_type() == "ESTIMATOR_INNOVATIONS" and got.time_usec == 12_345_678
    assert list(got.gps_pos_innov) == [0.5, -0.25, 1.5] and got.baro_innov == -0.75
    assert all(math.isnan(x) for x in got.ev_pos_innov) and got.baro_count == 4_000_000_000
