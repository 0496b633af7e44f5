"""Mission files: QGC WPL 110 and QGroundControl .plan round trips, QGC conventions, bad input."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from ground_station.missionfile import (
    MissionFileError,
    MissionItem,
    read_plan,
    read_wpl,
    split_home,
    validate,
    with_home,
    write_plan,
    write_wpl,
)


def item(seq: int, command: int, frame: int, x: float, y: float, z: float, p1: float = 0.0, p2: float = 0.0,
         p4: float = math.nan) -> MissionItem:
    return MissionItem(seq=seq, frame=frame, command=command, current=0, autocontinue=1, param1=p1,
                       param2=p2, param3=0.0, param4=p4, x=x, y=y, z=z)


MISSION = [
    item(0, 16, 0, 47.397742, 8.545594, 488.0, p4=0.0),       # home line (MAVProxy convention)
    item(1, 22, 3, 47.397742, 8.545594, 10.0),
    item(2, 16, 3, 47.39801234567, 8.54612345678, 15.0, p1=2.0),
    item(3, 19, 6, -33.8688197, 151.2092955, 20.0, p1=5.5),
    item(4, 178, 2, 0.0, 0.0, 0.0, p1=1.0, p2=6.5),
    item(5, 16, 1, 12.5, -3.25, -10.0),
    item(6, 177, 2, 0.0, 0.0, 0.0, p1=2.0, p2=1.0),
    item(7, 20, 2, 0.0, 0.0, 0.0),
]


FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "x", "y", "z")


def eq_items(a: list[MissionItem], b: list[MissionItem]) -> bool:
    def eq(u: float, v: float) -> bool:
        return (math.isnan(u) and math.isnan(v)) or u == v
    return len(a) == len(b) and all(
        (p.seq, p.frame, p.command, p.current, p.autocontinue) == (q.seq, q.frame, q.command, q.current,
                                                                   q.autocontinue)
        and all(eq(getattr(p, k), getattr(q, k)) for k in FLOAT_FIELDS)
        for p, q in zip(a, b, strict=True))


def test_wpl_round_trip_exact(tmp_path: Path) -> None:
    path = tmp_path / "m.waypoints"
    write_wpl(path, MISSION)
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110" and len(lines) == len(MISSION) + 1
    assert all(len(ln.split("\t")) == 12 for ln in lines[1:])
    assert eq_items(read_wpl(path), MISSION)


def test_wpl_mavproxy_style_with_spaces(tmp_path: Path) -> None:
    path = tmp_path / "mavproxy.txt"
    path.write_text("QGC WPL 110\n"
                    "0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363262\t149.165237\t584.090000\t1\n"
                    "1 0 3 22 0.0 0.0 0.0 0.0 -35.363262 149.165237 20.0 1\n"
                    "\n"
                    "2  0  3  16  0 0 0 nan   -35.364   149.166   20   1\n"
                    "3\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1\n")
    got = read_wpl(path)
    assert [i.command for i in got] == [16, 22, 16, 21]
    assert got[0].current == 1 and got[0].z == pytest.approx(584.09)
    assert math.isnan(got[2].param4) and got[2].x == pytest.approx(-35.364)


def test_plan_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "m.plan"
    body, home = split_home(MISSION)
    assert home == (47.397742, 8.545594, 488.0)
    assert body[5].command == 177 and body[5].param1 == 1.0  # jump to vehicle seq 2 = plan index 1
    write_plan(path, body, home)
    doc = json.loads(path.read_text())
    assert doc["fileType"] == "Plan" and doc["mission"]["version"] == 2
    assert doc["mission"]["plannedHomePosition"] == [47.397742, 8.545594, 488.0]
    assert doc["mission"]["items"][0]["params"][3] is None           # NaN -> null
    assert doc["mission"]["items"][5]["params"][0] == 2.0            # DO_JUMP -> doJumpId 2
    got, got_home = read_plan(path)
    assert got_home == home and eq_items(got, body)
    assert eq_items(with_home(got, got_home), MISSION[:1] + with_home(body, home)[1:])
    assert with_home(got, got_home)[6].param1 == 2.0


QGC_PLAN = {
    "fileType": "Plan",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 3,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            {"AMSLAltAboveTerrain": None, "Altitude": 30, "AltitudeMode": 1, "autoContinue": True,
             "command": 22, "doJumpId": 1, "frame": 3,
             "params": [0, 0, 0, None, 47.3977419, 8.5455938, 30], "type": "SimpleItem"},
            {"AMSLAltAboveTerrain": None, "Altitude": 30, "AltitudeMode": 1, "autoContinue": True,
             "command": 16, "doJumpId": 2, "frame": 3,
             "params": [0, 0, 0, None, 47.3985, 8.5462, 30], "type": "SimpleItem"},
            {"autoContinue": True, "command": 178, "doJumpId": 3, "frame": 2,
             "params": [1, 8, -1, 0, 0, 0, 0], "type": "SimpleItem"},
            {"autoContinue": True, "command": 177, "doJumpId": 4, "frame": 2,
             "params": [2, 3, 0, 0, 0, 0, 0], "type": "SimpleItem"},
            {"autoContinue": True, "command": 20, "doJumpId": 5, "frame": 2,
             "params": [0, 0, 0, 0, 0, 0, 0], "type": "SimpleItem"},
        ],
        "plannedHomePosition": [47.3977419, 8.5455938, 488.2],
        "vehicleType": 2,
        "version": 2,
    },
    "rallyPoints": {"points": [], "version": 2},
    "version": 1,
}


def test_plan_in_qgc_conventions(tmp_path: Path) -> None:
    path = tmp_path / "qgc.plan"
    path.write_text(json.dumps(QGC_PLAN, indent=4))
    items, home = read_plan(path)
    assert home == (47.3977419, 8.5455938, 488.2)
    assert [i.seq for i in items] == [0, 1, 2, 3, 4] and [i.command for i in items] == [22, 16, 178, 177, 20]
    assert math.isnan(items[0].param4) and items[0].x == 47.3977419 and items[0].z == 30.0
    assert items[3].param1 == 1.0 and items[3].param2 == 3.0  # doJumpId 2 -> index 1
    vehicle = with_home(items, home)                            # ArduPilot identity: item 0 = home
    assert vehicle[0].command == 16 and (vehicle[0].x, vehicle[0].y, vehicle[0].z) == home
    assert [i.seq for i in vehicle] == list(range(6))
    assert vehicle[4].param1 == 2.0  # QGC doJumpId 2 == vehicle seq 2
    validate(vehicle, source="vehicle")


def err(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


WPL_HDR = "QGC WPL 110\n"


def row(fields: str) -> str:
    """A WPL line from space-separated fields (written tab-separated); a leading space = blank line."""
    return ("\n" if fields.startswith(" ") else "") + "\t".join(fields.split()) + "\n"


GOOD = "0\t0\t0\t16\t0\t0\t0\t0\t47.39\t8.54\t10\t1\n"
BASE = WPL_HDR + GOOD


@pytest.mark.parametrize(("text", "expected"), [
    ("", r"line 1: expected header 'QGC WPL 110'"),
    ("QGC WPL 120\n" + GOOD, r"line 1: unsupported format 'QGC WPL 120'"),
    (WPL_HDR, r": mission is empty$"),
    (BASE + row("1 0 3 16 0 0 0 47.39 8.54 10 1"), r"item 1 \(line 3\): expected 12 fields.*got 11"),
    (BASE + row("1 0 3 16 0 0 0 0 abc 8.54 10 1"), r"item 1 \(line 3\): LAT is not a number: 'abc'"),
    (BASE + row("1 0 3.5 16 0 0 0 0 1 8.54 10 1"), r"item 1 \(line 3\): FRAME is not an integer"),
    (BASE + row("5 0 3 16 0 0 0 0 47.39 8.54 10 1"), r"item 1 \(line 3\): INDEX is 5, expected 1"),
    (BASE + row(" 1 0 3 183 1 1500 0 0 0 0 0 1"),
     r"item 1 \(line 4\): unsupported command 183 \(MAV_CMD_DO_SET_SERVO\)"),
    (BASE + row("1 0 3 16 0 0 0 0 91.5 8.54 10 1"),
     r"item 1 \(line 3\): latitude 91.5 is not within -90..90"),
    (BASE + row("1 0 3 16 0 0 0 0 47.3 -181 10 1"),
     r"item 1 \(line 3\): longitude -181.0 is not within"),
    (BASE + row("1 0 3 16 0 0 0 0 nan 8.54 10 1"), r"item 1 \(line 3\): latitude nan"),
    (BASE + row("1 0 3 16 0 0 0 0 47.3 8.54 nan 1"), r"item 1 \(line 3\): altitude nan"),
    (BASE + row("1 0 3 19 nan 0 0 0 47.3 8.54 10 1"), r"item 1 \(line 3\): hold time \(param1\)"),
    (BASE + row("1 0 4 16 0 0 0 0 47.3 8.54 10 1"), r"item 1 \(line 3\): unsupported frame 4"),
    (BASE + row("1 0 2 177 7 1 0 0 0 0 0 1"), r"item 1 \(line 3\): DO_JUMP target \(param1\)"),
])
def test_wpl_bad_input(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(MissionFileError) as exc:
        read_wpl(path)
    msg = err(exc)
    assert msg.startswith(f"{path}: ") and re.search(expected, msg), msg


def test_missing_files(tmp_path: Path) -> None:
    for reader in (read_wpl, read_plan):
        with pytest.raises(MissionFileError) as exc:
            reader(tmp_path / "nope.plan")
        assert err(exc) == f"{tmp_path / 'nope.plan'}: file not found"


def _plan_with(items: list) -> dict:
    doc = json.loads(json.dumps(QGC_PLAN))
    doc["mission"]["items"] = items
    return doc


SIMPLE = QGC_PLAN["mission"]["items"][1]


@pytest.mark.parametrize(("doc", "expected"), [
    ("{not json", r": line 1: not valid JSON"),
    ({"fileType": "Mission"}, r"not a QGroundControl plan"),
    (_plan_with([]), r": mission is empty$"),
    (_plan_with([SIMPLE, {"type": "ComplexItem", "complexItemType": "survey", "version": 5}]),
     r"item 1 \(mission.items\[1\]\): ComplexItem 'survey'.*not supported"),
    (_plan_with([dict(SIMPLE, params=[0, 0, 0, None, 47.0, 8.0])]),
     r"item 0 \(mission.items\[0\]\): params must be a list of 7"),
    (_plan_with([dict(SIMPLE, params=[0, 0, 0, None, "47", 8.0, 10])]),
     r"item 0 \(mission.items\[0\]\): params\[4\] is not a number"),
    (_plan_with([SIMPLE, dict(SIMPLE, command=31000)]),
     r"item 1 \(mission.items\[1\]\): unsupported command 31000"),
    (_plan_with([dict(SIMPLE, params=[0, 0, 0, None, None, 8.0, 10])]),
     r"item 0 \(mission.items\[0\]\): latitude nan is not within"),
    (_plan_with([SIMPLE, {"autoContinue": True, "command": 177, "doJumpId": 2, "frame": 2,
                          "params": [9, 1, 0, 0, 0, 0, 0], "type": "SimpleItem"}]),
     r"item 1 \(mission.items\[1\]\): DO_JUMP to doJumpId 9, which no item has"),
])
def test_plan_bad_input(tmp_path: Path, doc, expected: str) -> None:
    path = tmp_path / "bad.plan"
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    with pytest.raises(MissionFileError) as exc:
        read_plan(path)
    msg = err(exc)
    assert msg.startswith(f"{path}: ") and re.search(expected, msg), msg


def test_validate_in_memory_items() -> None:
    with pytest.raises(MissionFileError, match=r"^upload: item 1: sequence number 5, expected 1$"):
        validate([MISSION[0], item(5, 16, 3, 1.0, 2.0, 3.0)], source="upload")
    validate(MISSION, source="upload")


def test_bundled_example_missions_are_current_and_valid() -> None:
    """The bundled missions are what ground_station.example_missions generates, and they are valid."""
    from ground_station import example_missions
    from ground_station.missionfile import read_plan, read_wpl, validate

    assert example_missions.main(["--check"]) == 0
    for name in example_missions.PATHS:
        items = read_wpl(example_missions.MISSIONS_DIR / f"{name}.waypoints")
        validate(items, source=name)
        assert items[1].command == 22 and items[-1].command == 21
    plan_items, home = read_plan(example_missions.MISSIONS_DIR / "thesis.plan")
    assert home == pytest.approx(example_missions.HOME)
    assert len(plan_items) == len(read_wpl(example_missions.MISSIONS_DIR / "thesis.waypoints")) - 1
