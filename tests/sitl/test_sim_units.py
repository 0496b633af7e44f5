"""``sitl.sim`` without whole flights: the tlog link's encode guard, mission files as the
``trajectory`` of a case, flags that do not apply refused with one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavlink_defs import dialect as d
from sitl.campaign import case_id, config_from_case, normalise_case
from sitl.sim import ROOT, TlogLink, is_mission, main, resolve_mission

HOP = "ground_station/missions/hop.waypoints"


class _Writer:
    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, packet: bytes, t_us: int | None = None) -> None:
        self.packets.append(packet)


def test_tlog_link_drops_and_counts_messages_that_cannot_be_encoded():
    w = _Writer()
    ln = TlogLink(w, d.MAVLink(None, srcSystem=1, srcComponent=1), lambda: 123, 1)
    ln.send(d.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3))
    ln.send(d.MAVLink_global_position_int_message(0, float("nan"), 0, 0, 0, 0, 0, 0, 0))  # NaN in an int
    ln.send(d.MAVLink_global_position_int_message(0, int(3e9), 0, 0, 0, 0, 0, 0, 0))  # out of range
    assert len(w.packets) == 1 and ln.tx_encode_errors == 2
    m = d.MAVLink(None).parse_buffer(w.packets[0])
    assert [x.get_type() for x in m] == ["HEARTBEAT"]


def test_mission_file_is_a_trajectory_of_a_case(tmp_path, monkeypatch):
    assert not is_mission("square") and is_mission(HOP)
    monkeypatch.chdir(tmp_path)
    assert resolve_mission(HOP) == ROOT / HOP  # relative to the project root, wherever we are
    with pytest.raises(ValueError, match="no such mission file"):
        resolve_mission("nowhere.waypoints")
    c = normalise_case({"trajectory": HOP, "mass_kg": 1.0})
    assert c["trajectory"] == HOP and config_from_case(c).trajectory == HOP
    assert case_id(c) != case_id({"mass_kg": 1.0})
    with pytest.raises(ValueError, match="segment_s applies to a trajectory"):
        normalise_case({"trajectory": HOP, "segment_s": 2.0})


@pytest.mark.parametrize("argv, needle", [
    (["--mission", HOP, "--segment-s", "3"], "--segment-s"),
    (["--mission", "nowhere.waypoints"], "no such mission file"),
    (["--case", "DIR", "ID", "--mass", "2"], "--mass does not apply with --case"),
    (["--case", "DIR", "ID", "--param", "X=1"], "--param does not apply with --case"),
    (["--case", "DIR", "ID", "--sensors", "gps"], "--sensors does not apply with --case"),
])
def test_flags_that_do_not_apply_are_refused_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and err.startswith("sim: ") and needle in err, err


def test_case_of_an_unknown_flight_one_line(tmp_path, capsys):
    (tmp_path / "results.jsonl").write_text(json.dumps({"id": "abc", "case": {}}) + "\n")
    assert main(["--case", str(tmp_path), "nope", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "no flight 'nope'" in err


def test_root_is_the_project():
    assert (ROOT / "ground_station" / "missions").is_dir() and Path(__file__).resolve().is_relative_to(ROOT)


def test_bundled_missions_spec_names_existing_mission_files():
    from sitl.campaign import expand_spec, load_spec

    cases = expand_spec(load_spec(ROOT / "campaigns" / "missions.toml"))
    assert len(cases) == 20 and len({case_id(c) for c in cases}) == 20
    assert all(is_mission(c["trajectory"]) and resolve_mission(c["trajectory"]).is_file() for c in cases)
